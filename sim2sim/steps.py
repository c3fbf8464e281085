"""Step climbing: Max-Height per command speed, the paper's measure.

A trial: the deploy controller in lockstep stands up (``WARMUP`` s), then walks at (v, 0, 0) towards
three consecutive steps of one rise (``terrain.steps``; the first edge 1 m ± 0.25 m ahead, drawn
from the trial's seed: the random initial condition). It succeeds when every roll joint (hip
module) is past the third step's edge by ``PAST`` m within the time limit without falling.
Max-Height at a speed is the highest tested rise whose success rate exceeds 50 %.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hound_deploy.commands import CommandSchedule
from hound_deploy.errors import HoundInputError
from hound_deploy.robot import ROLL_BODIES
from sim2sim.actuator_params import ActuatorParams
from sim2sim.batch_robot import model_key, unsupported
from sim2sim.episode import FALL_HEIGHT, FIDELITIES, fall_reason, make_batch, make_episode, named_fidelity
from sim2sim.lockstep import Fidelity
from sim2sim.plotting import drawn_alone, pyplot
from sim2sim.sweep import Runner, run_all, run_batched, run_split
from sim2sim.terrain import COURSE_PAST as PAST, Scene, Staircase, steps

WARMUP = 2.0  # s at a zero command
START_JITTER = 0.25  # m, ± on the first edge's distance
HALF_LENGTH = 0.35  # m, trunk origin to the hind roll joints


@dataclass(frozen=True)
class StepsConfig:
    heights: tuple[float, ...] = (0.05, 0.10, 0.15, 0.20, 0.25, 0.30)  # m, rise of each of the three steps
    speeds: tuple[float, ...] = (0.3, 0.6, 1.0)  # m/s, forward command
    trials: int = 4  # per (height, speed) and fidelity
    time_factor: float = 1.5  # time limit = WARMUP + time_factor × course length / speed
    estimator: bool = False

    def __post_init__(self) -> None:
        if not self.heights or any(not (math.isfinite(h) and 0 <= h <= 1.0) for h in self.heights):
            raise HoundInputError(f"step heights must be 0..1 m, got {self.heights}")
        if not self.speeds or any(not (math.isfinite(v) and 0 < v <= 3) for v in self.speeds):
            raise HoundInputError(f"step speeds must be in (0, 3] m/s, got {self.speeds}")
        if self.trials < 1 or not self.time_factor >= 1:
            raise HoundInputError("steps need trials >= 1 and time_factor >= 1")

    def time_limit(self, speed: float) -> float:
        """s from the first tick: the course (first edge + two treads + the robot past the last edge)."""
        t = steps(0.0)
        course = t.start + START_JITTER + 2 * t.tread + PAST + HALF_LENGTH
        return WARMUP + self.time_factor * course / speed


def run_trial(policy: str, rise: float, speed: float, fidelity: Fidelity, seed: int, time_limit: float,
              payload: float = 0.0, estimator: bool = False) -> dict:
    """One climb of three steps of ``rise`` [m] at ``speed`` [m/s]: success, time, how far it got."""
    course = trial_course(rise, seed)
    ep = make_episode(policy, time_limit, fidelity, seed=seed, scene=Scene(course, payload=payload),
                      estimator=estimator)
    ph = ep.robot.physics
    roll = [ph.model.body(b).id for b in ROLL_BODIES]
    goal = course.edge(course.count - 1) + PAST
    outcome: list[str] = []

    def hook() -> str | None:
        reason = fall_reason(ep)
        if reason is None and ph.data.xpos[roll, 0].min() > goal:
            reason = "climbed"
        if reason:
            outcome.append(reason)
        return reason

    schedule = CommandSchedule(np.array([0.0, WARMUP]), np.array([[0.0, 0.0, 0.0], [speed, 0.0, 0.0]]))
    ep.controller.run(time_limit, schedule, should_stop=hook, damp_time=0.0)
    x = ph.data.xpos[roll, 0]
    steps_done = sum(x.min() > course.edge(k) + PAST for k in range(course.count))
    return {"rise": rise, "speed": speed, "seed": seed, "start_m": course.start,
            "success": outcome[:1] == ["climbed"], "outcome": outcome[0] if outcome else "time limit",
            "time_s": ep.elapsed() - WARMUP, "steps_climbed": int(steps_done)}


def trial_course(rise: float, seed: int) -> Staircase:
    """A trial's three steps of ``rise`` [m], the first edge where its seed puts it."""
    return steps(rise, start=1.0 + float(np.random.default_rng(seed).uniform(-START_JITTER, START_JITTER)))


def run_trials(policy: str, rises: list[float], speeds: list[float], fidelity: Fidelity | list[Fidelity],
               seeds: list[int], time_limits: list[float], payload: float = 0.0, nthread: int = 0) -> list[dict]:
    """``run_trial`` for every (rise, speed, seed, time limit) at once, a robot each on its own
    course (``trial_course``; rises all > 0, or one rise for all), on the batched loop
    (``sim2sim.batch_loop``; ``fidelity`` one for all or one per trial, each robot's draws seeded
    by its trial's seed); ``nthread``: MuJoCo's threads (0: every CPU)."""
    n = len(speeds)
    courses = [trial_course(r, s) for r, s in zip(rises, seeds)]
    c = make_batch(policy, n, fidelity, seeds, scene=Scene(courses[0], payload=payload), nthread=nthread)
    robots = c.robots
    if courses[0].rise > 0:
        robots.set_courses(courses)
    roll = np.array([robots.model.body(x).id for x in ROLL_BODIES])
    goal = np.array([cr.edge(cr.count - 1) + PAST for cr in courses])
    limit = np.asarray(time_limits, float)
    outcome: list[str | None] = [None] * n
    ended_at, final_x = np.zeros(n), np.zeros((n, len(roll)))

    def hook(elapsed: float) -> np.ndarray:
        x = robots.xpos[:, roll, 0]
        fallen = c.latched | (robots.trunk_over_feet() < FALL_HEIGHT)
        climbed = ~fallen & (x.min(axis=1) > goal)
        ended = c.live & (fallen | climbed | (elapsed >= limit))
        for i in np.flatnonzero(ended):
            outcome[i] = (f"fault: {c.faults[i][0].reason}" if c.faults[i] else "fell") if fallen[i] else \
                ("climbed" if climbed[i] else None)
        ended_at[ended], final_x[ended] = elapsed, x[ended]
        return ended

    command = np.stack([np.asarray(speeds, float), np.zeros(n), np.zeros(n)], axis=1)
    zero = np.zeros((n, 3))
    c.run(float(limit.max()), lambda elapsed: command if elapsed >= WARMUP else zero, hook)
    return [{"rise": rises[i], "speed": float(speeds[i]), "seed": seeds[i], "start_m": courses[i].start,
             "success": outcome[i] == "climbed", "outcome": outcome[i] or "time limit",
             "time_s": float(ended_at[i] - WARMUP),
             "steps_climbed": int(sum(final_x[i].min() > courses[i].edge(k) + PAST for k in range(courses[i].count)))}
            for i in range(n)]


def max_height(trials: list[dict]) -> dict:
    """Per speed: success rate per rise and Max-Height (highest rise with rate > 50 %, None if none)."""
    out = {}
    for v in sorted({t["speed"] for t in trials}):
        rates = {}
        for h in sorted({t["rise"] for t in trials if t["speed"] == v}):
            rates[h] = float(np.mean([t["success"] for t in trials if t["speed"] == v and t["rise"] == h]))
        passing = [h for h, r in rates.items() if r > 0.5]
        out[v] = {"success_rate": rates, "max_height": max(passing) if passing else None}
    return out


def batched(task: dict, runner: Runner) -> bool:
    """Whether ``run_trial``'s ``task`` runs batched on ``runner`` (the batch models its fidelity; no estimator)."""
    return bool(runner.batch) and not task["estimator"] and not unsupported(task["fidelity"])


def _run(tasks: list[dict], runner: Runner) -> list:
    """``run_trial``'s tasks, in order: batched (the fidelities that share a model together,
    ``model_key``: the ideal and faithful trials side by side; the rises > 0 together, flat courses
    apart) in runs of up to ``runner.batch`` robots where ``batched``, else each on the lockstep."""
    return run_split(tasks, [batched(t, runner) for t in tasks], lambda ts: run_batched(
        run_trials, [dict(t, flat=t["rise"] == 0, model=model_key(t["fidelity"])) for t in ts], runner,
        keys=("policy", "payload"), group=("flat", "model"), longest="time_limit", per_task={
            "rises": "rise", "speeds": "speed", "fidelity": "fidelity", "seeds": "seed", "time_limits": "time_limit"},
        desc=f"steps ({runner.batch} robots a run)"), lambda ts: run_all(run_trial, ts, runner, desc="steps"))


def evaluate(policy: str, config: StepsConfig, out: Path, seed: int = 0, payload: float = 0.0,
             runner: Runner = Runner(), params: ActuatorParams | None = None) -> dict:
    """Ideal and faithful trials (``params``: the faithful robot's figures, if not the robot file's),
    Max-Height per speed for each and their ratio; JSON-ready, and a PNG."""
    out.mkdir(parents=True, exist_ok=True)
    grid = list(itertools.product(FIDELITIES, config.speeds, config.heights, range(config.trials)))
    tasks = [{"policy": policy, "rise": h, "speed": v, "fidelity": named_fidelity(name, params),
              "seed": 4 * (seed * 100_000 + i), "time_limit": config.time_limit(v), "payload": payload,
              "estimator": config.estimator} for name, v, h, i in grid]
    results = _run(tasks, runner)
    runs = {}
    for name in FIDELITIES:
        trials = [r for r, (n, *_) in zip(results, grid) if n == name]
        mine = [t for t, (n, *_) in zip(tasks, grid) if n == name]
        runs[name] = {"per_speed": max_height(trials), "engine": runner.engine if batched(mine[0], runner) else "lockstep",
                      "trials": trials}
    ratio = {}
    for v in config.speeds:
        a, b = runs["ideal"]["per_speed"][v]["max_height"], runs["faithful"]["per_speed"][v]["max_height"]
        ratio[v] = (b or 0.0) / a if a else None
    report = {"scenario": "steps", "policy": policy, "steps": 3, "trials": config.trials, "payload_kg": payload,
              "seed": seed, "runs": _json_keys(runs), "transfer": {"max_height_ratio": _json_keys(ratio)}}
    plot(runs, out / "steps.png", f"{Path(policy).name}: three consecutive steps, {config.trials} trials per cell")
    return report


def _json_keys(d):
    """Float keys (speeds, rises) as strings, recursively (JSON objects have string keys)."""
    if isinstance(d, dict):
        return {(f"{k:g}" if isinstance(k, float) else k): _json_keys(v) for k, v in d.items()}
    if isinstance(d, list):
        return [_json_keys(x) for x in d]
    return d


@drawn_alone
def plot(runs: dict, path: Path, title: str) -> None:
    """Success rate against step height per speed (solid ideal, dashed faithful) and Max-Height per speed."""
    plt = pyplot()

    fig, (ax, axm) = plt.subplots(1, 2, figsize=(10, 4))
    speeds = sorted(runs["ideal"]["per_speed"])
    colours = plt.cm.viridis(np.linspace(0, 0.85, len(speeds)))
    width = 0.8 / len(runs)
    top = 0.0
    for k, (name, r) in enumerate(runs.items()):
        for v, col in zip(speeds, colours):
            rates = r["per_speed"][v]["success_rate"]
            ax.plot([h * 100 for h in rates], list(rates.values()), "-o" if k == 0 else "--x", color=col,
                    label=f"{v:g} m/s ({name})")
        mh = [(r["per_speed"][v]["max_height"] or 0.0) * 100 for v in speeds]
        top = max(top, *mh)
        axm.bar(np.arange(len(speeds)) + (k - (len(runs) - 1) / 2) * width, mh, width, label=name)
    ax.axhline(0.5, color="0.5", lw=0.8)
    ax.set_xlabel("step height [cm]")
    ax.set_ylabel("success rate (three steps)")
    ax.set_ylim(-0.05, 1.05)
    ax.legend(fontsize=7)
    axm.set_xticks(range(len(speeds)), [f"{v:g}" for v in speeds])
    axm.set_xlabel("command speed [m/s]")
    axm.set_ylabel("Max-Height [cm] (0: no height above 50 %)")
    axm.set_ylim(0, 1.2 * top if top > 0 else 5.0)
    axm.legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
