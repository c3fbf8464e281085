"""Run many independent episodes: in this process, on a local process pool, or on a Ray cluster.

``run_all(fn, tasks)`` returns ``[fn(**task) for task in tasks]`` in task order, whichever backend
runs them, so a sweep gives the same numbers everywhere (each episode is seeded by its task).
``fn`` must be a module-level function (it is pickled by reference). The pool's processes are
forked from a ``forkserver`` (``_processes``) that imported the evaluation stack once, without
torch (whose thread pools do not survive ``fork``): a worker starts in milliseconds, not the
second of imports a ``spawn``-ed one took. Ray is optional (``pip install -e ".[ray]"``):
``address`` as for ``ray.init`` ("local" starts a local instance, "auto" or "HOST:PORT" joins a
cluster whose nodes have this package installed; policies go by absolute path, so each node needs
the file there, e.g. on a shared filesystem).
"""

from __future__ import annotations

import dataclasses
import multiprocessing
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Executor, ProcessPoolExecutor, as_completed
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from tqdm import tqdm

from hound_deploy.errors import HoundInputError


BATCH_ROBOTS = 64
"""Robots a batched run holds by default (``hound-eval --batch``): past ~50 the per-tick Python is
a small share of the physics; smaller runs keep the progress bar moving and both workers busy."""


@dataclass(frozen=True)
class Runner:
    """Where episodes run: ``workers`` local processes (1: in this process), or Ray at ``ray_address``."""

    workers: int = 2
    ray_address: str | None = None
    batch: int = 0
    """Robots per batched run where a scenario has one (``sim2sim.batch_loop``: many robots per
    MuJoCo call and one policy call per tick); 0: every episode on its own lockstep robot."""
    pool: Executor | None = field(default=None, compare=False, repr=False)
    """A started pool (``started``) that every ``run_all`` of this runner submits to, instead of
    starting its own: its processes, imports and loaded bundles serve one scenario after another."""

    def __post_init__(self) -> None:
        if self.workers < 1:
            raise HoundInputError(f"workers must be >= 1, got {self.workers}")
        if self.batch < 0:
            raise HoundInputError(f"batch must be >= 0 robots, got {self.batch}")

    @property
    def engine(self) -> str:
        """How the episodes run, for reports."""
        return f"batched ({self.batch} robots a run)" if self.batch else "lockstep"

    def for_runs(self, runs: int) -> tuple["Runner", int]:
        """Where ``runs`` batched runs go, and each one's MuJoCo threads: as many runs as workers or
        fewer run in this process one after another, their physics on ``workers`` threads (a pool's
        start-up, seconds, would cost more than its parallel Python saves); more on the pool, a
        thread each."""
        if self.ray_address is None and runs <= self.workers and self.pool is None:
            return dataclasses.replace(self, workers=1), self.workers
        return self, 1

    @contextmanager
    def started(self, extra: int = 0) -> Iterator["Runner"]:
        """This runner with a pool of ``workers + extra`` processes kept for the block
        (``pool``); itself unchanged when it runs in this process (``workers`` 1) or on Ray.
        ``extra``: processes for the caller's own submissions (the scorecard's lockstep treadmill
        beside the batched runs)."""
        if self.workers == 1 or self.ray_address is not None:
            yield self
            return
        with ProcessPoolExecutor(self.workers + extra, mp_context=_processes()) as pool:
            yield dataclasses.replace(self, pool=pool)


PRELOAD = ["sim2sim.episode"]
"""What the forkserver imports before it forks workers (MuJoCo, Pinocchio, ONNX Runtime, the deploy
stack; no torch: ``episode`` loads a ``.pt`` through its ONNX twin)."""


def _processes() -> multiprocessing.context.BaseContext:
    """The pools' start method: ``forkserver`` with ``PRELOAD`` (module docstring)."""
    ctx = multiprocessing.get_context("forkserver")
    ctx.set_forkserver_preload(PRELOAD)
    return ctx


def group_runs(tasks: Sequence[dict], keys: Sequence[str], size: int, runs: int = 1,
               longest: str | None = None) -> list[list[int]]:
    """Task indices in runs: tasks equal in ``keys`` share runs (values compared by ``==``, as a
    ``Fidelity`` is not hashable), each group in at least ``runs`` runs (as it has tasks) of up to
    ``size``, near equal; in task order, or by the field ``longest`` descending (a run lasts as long
    as its longest episode: episodes of like length share runs)."""
    groups: list[tuple[list, list[int]]] = []
    for i, t in enumerate(tasks):
        key = [t[k] for k in keys]
        group = next((ix for k, ix in groups if k == key), None)
        if group is None:
            groups.append((key, group := []))
        group.append(i)
    out = []
    for _, ix in groups:
        if longest is not None:
            ix = sorted(ix, key=lambda i: -tasks[i][longest])
        count = max(-(-len(ix) // size), min(runs, len(ix)))
        out += [part.tolist() for part in np.array_split(ix, count)]
    return out


def run_batched(fn: Callable[..., list], tasks: Sequence[dict], runner: "Runner", keys: Sequence[str],
                per_task: dict[str, str], group: Sequence[str] = (), longest: str | None = None,
                desc: str = "episodes") -> list:
    """``fn`` over runs of up to ``runner.batch`` tasks equal in ``keys`` and ``group``, each group
    in as many runs as ``runner.workers`` at least (``group_runs``; ``longest``: its field), each run
    given the shared ``keys`` (from its first task), every task's ``per_task`` fields as lists (run
    argument: task field) and its ``nthread``; one result per task (``fn`` returns a run's in its
    order), in task order."""
    chunks = group_runs(tasks, [*keys, *group], runner.batch, runner.workers, longest)
    where, threads = runner.for_runs(len(chunks))
    runs = [{k: tasks[ix[0]][k] for k in keys} | {a: [tasks[i][f] for i in ix] for a, f in per_task.items()}
            | {"nthread": threads} for ix in chunks]
    results: list = [None] * len(tasks)
    for ix, rs in zip(chunks, run_all(fn, runs, where, desc=desc)):
        for i, r in zip(ix, rs):
            results[i] = r
    return results


def run_split(tasks: Sequence[dict], on: Sequence[bool], when_on: Callable[[list], list],
              when_off: Callable[[list], list]) -> list:
    """``when_on`` over the tasks where ``on``, ``when_off`` over the rest (each given its tasks in
    order, returning a result per task); the results in task order."""
    results: list = [None] * len(tasks)
    for flag, run in ((True, when_on), (False, when_off)):
        index = [i for i, b in enumerate(on) if bool(b) == flag]
        if index:
            for i, r in zip(index, run([tasks[i] for i in index])):
                results[i] = r
    return results


def run_all(fn: Callable[..., Any], tasks: Sequence[dict], runner: Runner = Runner(), desc: str = "episodes") -> list:
    """``fn(**task)`` for every task, results in task order; a tqdm bar on a terminal."""
    if not tasks:
        return []
    bar = tqdm(total=len(tasks), desc=desc, unit="ep", disable=None, leave=False)
    try:
        if runner.ray_address is not None:
            return _ray(fn, tasks, runner.ray_address, bar)
        if runner.pool is None and (runner.workers == 1 or len(tasks) == 1):
            out = []
            for t in tasks:
                out.append(fn(**t))
                bar.update()
            return out
        if runner.pool is not None:
            return _gather(runner.pool, fn, tasks, bar)
        with ProcessPoolExecutor(min(runner.workers, len(tasks)), mp_context=_processes()) as pool:
            return _gather(pool, fn, tasks, bar)
    finally:
        bar.close()


def _gather(pool: Executor, fn: Callable[..., Any], tasks: Sequence[dict], bar: tqdm) -> list:
    """``fn(**task)`` for every task on ``pool``, results in task order."""
    results: list = [None] * len(tasks)
    futures = {pool.submit(fn, **t): i for i, t in enumerate(tasks)}
    for f in as_completed(futures):
        results[futures[f]] = f.result()
        bar.update()
    return results


def _ray(fn: Callable[..., Any], tasks: Sequence[dict], address: str, bar: tqdm) -> list:
    try:
        import ray
    except ImportError:
        raise HoundInputError("--ray needs Ray: pip install -e '.[ray]'") from None
    started = not ray.is_initialized()
    if started:
        ray.init(address=address, log_to_driver=False, include_dashboard=False)
    try:
        remote = ray.remote(num_cpus=1)(fn)
        refs = [remote.remote(**t) for t in tasks]
        pending = list(refs)
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            bar.update(len(done))
        return ray.get(refs)
    finally:
        if started:
            ray.shutdown()
