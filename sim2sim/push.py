"""Push recovery: impulses at the trunk over a grid of magnitude × direction × gait phase.

Each cell: the deploy controller in lockstep stands up, settles, then at ``2 s + phase · T`` a
horizontal force of ``magnitude / duration`` pushes the trunk for ``duration`` (0.08 s, as in
public harnesses). Measures per cell: survival (no supervisor fault, trunk above 0.3 m, for
``after`` s), recovery time (until the body speed stays under 0.1 m/s), peak horizontal
speed (the largest horizontal trunk speed after the push, m/s). Cells run on a ``sweep.Runner``
(a local process pool by default, or Ray), batched (``run_cells``: many robots per MuJoCo call,
``sim2sim.batch_loop``) where it says so, else each on its own lockstep ``Controller`` (``run_cell``).
"""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import numpy as np

from hound_deploy import bundle as bundle_mod
from hound_deploy.commands import CommandSchedule
from sim2sim.actuator_params import ActuatorParams
from sim2sim.batch_robot import model_key, unsupported
from sim2sim.episode import make_batch, make_episode, named_fidelity
from sim2sim.plotting import drawn_alone, pyplot
from sim2sim.sweep import Runner, run_all, run_batched, run_split

PUSH_AT = 2.0  # s after start (stand-up 1 s + settling)
DURATION = 0.08  # s
FALL_HEIGHT = 0.3  # m: the trunk below this after the push is a fall
MOVING = 0.1  # m/s: the horizontal speed under which the robot has recovered


def run_cell(policy: str, impulse: float, direction_deg: float, phase: float, fidelity: str = "ideal",
             after: float = 3.0, command=(0.0, 0.0, 0.0), params: ActuatorParams | None = None) -> dict:
    """One push; impulse [N·s], direction in the horizontal plane [deg, 0 = +x], gait phase [0, 1);
    ``fidelity`` a ``NAMED_FIDELITIES`` name (``params``: a fidelity file's figures, ``named_fidelity``)."""
    period = bundle_mod.read_manifest(policy).gait.period
    at = PUSH_AT + phase * period
    ep = make_episode(policy, at + after, named_fidelity(fidelity, params))
    clock, r, c = ep.clock, ep.robot, ep.controller
    a = math.radians(direction_deg)
    force = impulse / DURATION * np.array([math.cos(a), math.sin(a), 0.0])
    start_xy = []

    def hook():
        t = clock.now() - c.t0
        if not start_xy and t >= at:
            start_xy.append(r.physics.data.qpos[0:2].copy())
            r.physics.push(force, DURATION)
        if start_xy and r.physics.data.qpos[2] < FALL_HEIGHT:
            return "fell"
        return None

    res = c.run(at + after, CommandSchedule.constant(command), should_stop=hook, damp_time=0.0)
    tele = ep.telemetry()
    t = tele["t"][:, 0] - c.t0
    post = t >= at
    speed = np.linalg.norm(tele["vel_true"][post, :2], axis=1)
    moving = np.flatnonzero(speed > MOVING)
    survived = res.stopped_by == "duration" and not res.faults
    return {"impulse": impulse, "direction_deg": direction_deg, "phase": phase, "survived": bool(survived),
            "recovery_s": float(t[post][moving[-1]] - at) if len(moving) and survived else (0.0 if survived else None),
            "peak_speed": float(speed.max()) if len(speed) else None,
            "faults": [f["reason"] for f in res.faults]}


def run_cells(policy: str, cells: list[tuple[float, float, float]], fidelity: str | list[str] = "ideal", after: float = 3.0,
              command=(0.0, 0.0, 0.0), params: ActuatorParams | None = None, seed: int | None = None, nthread: int = 0) -> list[dict]:
    """``run_cell`` for every (impulse, direction, phase) at once, a robot each, on the batched loop
    (``sim2sim.batch_loop``; ``fidelity`` one name for all or one per cell; every robot's draws
    seeded by ``seed``, None: its fidelity's, as every lockstep cell's); ``nthread``: MuJoCo's
    threads (0: every CPU)."""
    n = len(cells)
    f = named_fidelity(fidelity, params) if isinstance(fidelity, str) else [named_fidelity(x, params) for x in fidelity]
    c = make_batch(policy, n, f, None if seed is None else [seed] * n, nthread=nthread)
    robots, period = c.robots, c.manifest.gait.period
    impulse, direction, phase = (np.array(x, float) for x in zip(*cells))
    at = PUSH_AT + phase * period
    end = at + after
    a = np.radians(direction)
    force = (impulse / DURATION)[:, None] * np.stack([np.cos(a), np.sin(a), np.zeros(n)], axis=1)
    pushed, fell, ended_at = np.zeros(n, bool), np.zeros(n, bool), np.full(n, np.inf)
    rows: list[tuple[float, np.ndarray]] = []  # (tick time, true horizontal velocity (n, 2) after it)

    def hook(elapsed: float) -> np.ndarray:
        if elapsed > 0:  # the state after the last tick: its telemetry row's truth, in the policy's frame
            v = robots.velocity_body() if c.frame is None else robots.velocity_body() @ c.frame.T
            rows.append((elapsed - c.period, v[:, :2]))
        start = c.live & ~pushed & (elapsed >= at)
        if start.any():
            robots.push(np.flatnonzero(start), force[start], DURATION)
            pushed[start] = True
        fell[:] |= c.live & pushed & (robots.qpos[:, 2] < FALL_HEIGHT)
        ended = c.live & (fell | (elapsed >= end))
        ended_at[ended] = elapsed
        return ended

    c.run(float(end.max()), lambda elapsed: np.broadcast_to(np.asarray(command, float), (n, 3)), hook)
    t = np.array([r[0] for r in rows])
    speeds = np.linalg.norm(np.stack([r[1] for r in rows], axis=1), axis=2)  # (n, ticks)
    out = []
    for i in range(n):
        post = (t < ended_at[i]) & (t >= at[i])  # its telemetry: the ticks it ran, from the push on
        speed = speeds[i, post]
        moving = np.flatnonzero(speed > MOVING)
        survived = not fell[i] and not c.faults[i]
        out.append({"impulse": float(impulse[i]), "direction_deg": float(direction[i]), "phase": float(phase[i]),
                    "survived": bool(survived),
                    "recovery_s": float(t[post][moving[-1]] - at[i]) if len(moving) and survived else (0.0 if survived else None),
                    "peak_speed": float(speed.max()) if len(speed) else None,
                    "faults": [x.reason for x in c.faults[i]]})
    return out


def grids(policy: str, impulses, directions, phases, fidelities, runner: Runner = Runner(),
          params: ActuatorParams | None = None) -> list[list[dict]]:
    """Per fidelity of ``fidelities``, every cell of impulse × direction × phase, in that order, on
    ``runner``: batched where ``runner.batch`` and the batch models the fidelity (runs of up to
    ``runner.batch`` cells, the fidelities that share a model in the same runs, ``model_key``),
    else each cell on the lockstep."""
    named = {f: named_fidelity(f, params) for f in fidelities}
    tasks = [{"policy": policy, "impulse": i, "direction_deg": d, "phase": p, "fidelity": f, "params": params}
             for f in fidelities for i, d, p in itertools.product(impulses, directions, phases)]
    on = [bool(runner.batch) and not unsupported(named[t["fidelity"]]) for t in tasks]
    out = run_split(tasks, on, lambda ts: run_batched(
        run_cells, [dict(t, model=model_key(named[t["fidelity"]]), cell=(t["impulse"], t["direction_deg"], t["phase"]))
                    for t in ts], runner,
        keys=("policy", "params"), group=("model",), per_task={"cells": "cell", "fidelity": "fidelity"},
        desc=f"push ({runner.batch} robots a run)"), lambda ts: run_all(run_cell, ts, runner, desc="push"))
    k = len(tasks) // len(fidelities)
    return [out[i * k:(i + 1) * k] for i in range(len(fidelities))]


@drawn_alone
def heatmap(cells: list[dict], path: Path, title: str) -> None:
    """Survival rate over magnitude × direction (averaged over phases)."""
    plt = pyplot()

    imps = sorted({c["impulse"] for c in cells})
    dirs = sorted({c["direction_deg"] for c in cells})
    rate = np.array([[np.mean([c["survived"] for c in cells if c["impulse"] == i and c["direction_deg"] == d])
                      for d in dirs] for i in imps])
    fig, ax = plt.subplots(figsize=(1.2 * len(dirs) + 2, 0.6 * len(imps) + 1.5))
    im = ax.imshow(rate, vmin=0, vmax=1, cmap="RdYlGn", origin="lower", aspect="auto")
    ax.set_xticks(range(len(dirs)), [f"{d:g}°" for d in dirs])
    ax.set_yticks(range(len(imps)), [f"{i:g}" for i in imps])
    ax.set_xlabel("push direction (0° = forward)")
    ax.set_ylabel("impulse [N·s]")
    for (y, x), v in np.ndenumerate(rate):
        ax.text(x, y, f"{v:.0%}", ha="center", va="center", fontsize=8)
    fig.colorbar(im, label="survival")
    ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def evaluate(policy: str, impulses, directions, phases, out: Path, runner: Runner = Runner(),
             params: ActuatorParams | None = None) -> dict:
    """The grid ideal and faithful (``params``: the faithful robot's figures, if not the robot
    file's), survival and its transfer ratio (faithful / ideal); JSON-ready, and a heatmap PNG per fidelity."""
    out.mkdir(parents=True, exist_ok=True)
    report = {"scenario": "push", "policy": policy, "duration_s": DURATION, "runs": {}}
    names = ("ideal", "faithful")
    for name, cells in zip(names, grids(policy, impulses, directions, phases, names, runner, params)):
        engine = runner.engine if runner.batch and not unsupported(named_fidelity(name, params)) else "lockstep"
        report["runs"][name] = {"survival": float(np.mean([c["survived"] for c in cells])), "engine": engine,
                                "cells": cells}
        heatmap(cells, out / f"push_{name}.png", f"{Path(policy).name}: push survival ({name})")
    ideal, faithful = report["runs"]["ideal"]["survival"], report["runs"]["faithful"]["survival"]
    report["transfer_ratio"] = faithful / ideal if ideal else None
    return report
