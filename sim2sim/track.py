"""Velocity-tracking battery: randomised commands over many episodes (the paper's δ-sensitivity measure).

Each episode: the deploy controller in lockstep stands up (``WARMUP`` s at a zero command), then
holds one command (v_x, v_y [m/s], ω_z [rad/s], body frame) drawn uniformly from
``CommandRanges`` for ``duration`` s. Over the ticks in POLICY from ``SETTLE`` s after the command
starts: mean tracking-error norms |v_x − v_x*|, |v_y − v_y*|, |ω_z − ω_z*| (true body-frame
velocity and yaw rate) and their RMSE, survival, cost of transport Σ|τ_m ω_m| dt / (M g d) with d
the horizontal path length, and the share of time any motor is at its current limit (|τ_m| at
τ_peak or the driver's range) or its voltage limit (back-EMF), judged against ``MotorRegion()``
in both fidelities. A battery runs every condition (policy × fidelity × scene × seed) on a
``sweep.Runner``; each episode's command and noise come from its seed.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hound_deploy.commands import CommandSchedule
from hound_deploy.errors import HoundInputError
from hound_deploy.robot import TRUNK_BODY
from hound_deploy.supervisor import Mode
from sim2sim.actuator_params import ActuatorParams
from sim2sim.batch_robot import model_key, unsupported
from sim2sim.episode import FALL_HEIGHT, FIDELITIES, NAMED_FIDELITIES, fall_reason, make_batch, make_episode, named_fidelity
from sim2sim.lockstep import Fidelity
from sim2sim.models import MotorRegion
from sim2sim.plotting import drawn_alone, pyplot
from sim2sim.saturation import at_limits
from sim2sim.sweep import Runner, run_all, run_batched, run_split
from sim2sim.terrain import Scene

WARMUP = 2.0  # s at a zero command: stand-up (1 s) and settling
SETTLE = 1.0  # s after the command starts, not measured
G = 9.81
MIN_DISTANCE = 0.5  # m: below this the cost of transport is not reported
AXES = ("vx", "vy", "wz")


@dataclass(frozen=True)
class CommandRanges:
    """Uniform command ranges, (low, high): v_x, v_y [m/s], ω_z [rad/s]. Defaults: the trot task's
    training ranges (``trainer.config.CommandConfig``; sim2sim does not import the trainer)."""

    vx: tuple[float, float] = (-0.6, 1.2)
    vy: tuple[float, float] = (-0.4, 0.4)
    wz: tuple[float, float] = (-0.8, 0.8)

    def __post_init__(self) -> None:
        for name in AXES:
            lo, hi = getattr(self, name)
            if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
                raise HoundInputError(f"command range {name} must be finite (low, high) with low <= high, got {(lo, hi)}")
        if not (-3 <= self.vx[0] and self.vx[1] <= 6 and max(map(abs, self.vy)) <= 2 and max(map(abs, self.wz)) <= 3):
            raise HoundInputError(f"command ranges beyond the robot (|vx| <= 6, |vy| <= 2 m/s, |wz| <= 3 rad/s): {self}")

    def sample(self, rng: np.random.Generator) -> tuple[float, float, float]:
        return tuple(float(rng.uniform(*getattr(self, name))) for name in AXES)

    def within(self, trained: dict[str, tuple[float, float]] | None) -> "CommandRanges":
        """These ranges cut to a bundle's trained ones (``TrainingContract.command_ranges``; None:
        any): a battery asks a policy only for commands it was trained on (the deploy loop clamps
        the others, and their error would measure the clamp). An axis the two do not share keeps
        the trained range."""
        if trained is None:
            return self
        cut = {}
        for name in AXES:
            (lo, hi), (t_lo, t_hi) = getattr(self, name), trained[name]
            cut[name] = (max(lo, t_lo), min(hi, t_hi)) if max(lo, t_lo) <= min(hi, t_hi) else (t_lo, t_hi)
        return CommandRanges(**cut)


@dataclass(frozen=True)
class TrackConfig:
    episodes: int = 20  # per condition
    duration: float = 20.0  # s of command per episode (after the warm-up)
    ranges: CommandRanges = field(default_factory=CommandRanges)
    estimator: bool = False  # the deploy loop's state estimator in the loop (the full stack)

    def __post_init__(self) -> None:
        if self.episodes < 1:
            raise HoundInputError(f"episodes must be >= 1, got {self.episodes}")
        if not (math.isfinite(self.duration) and self.duration > SETTLE):
            raise HoundInputError(f"duration must be longer than {SETTLE} s, got {self.duration}")


def episode_seed(seed: int, index: int) -> int:
    """Seed of episode ``index`` of a battery seeded ``seed`` (spaced by 4: a fidelity uses seed..seed+3)."""
    return 4 * (seed * 100_000 + index)


def _rows(v_body: np.ndarray, qvel: np.ndarray, tau: np.ndarray, omega: np.ndarray, region: MotorRegion,
          t_range: tuple[np.ndarray, np.ndarray], frame: np.ndarray | None) -> np.ndarray:
    """(k, 7) measured rows of k robots: v_x, v_y [m/s] and ω_z [rad/s] in the policy's frame, the
    command's (``frame``: the mode's ``rotations.nominal_frame``, None: the body frame; the free joint's
    angular velocity is the body's), speed over ground [m/s], mechanical power Σ|τ_m ω_m| [W], any motor
    at its current limit, any at its voltage limit."""
    v, w = v_body, qvel[:, 3:6]
    if frame is not None:  # an upright biped's forward is its body's +z
        v, w = v @ frame.T, w @ frame.T
    current, voltage = at_limits(tau, omega, region, t_range)
    return np.column_stack([v[:, 0], v[:, 1], w[:, 2], np.hypot(qvel[:, 0], qvel[:, 1]),
                            np.abs(tau * omega).sum(axis=1), current.any(axis=1), voltage.any(axis=1)])


def _summary(command, seed: int, fell: str | None, fall_s: float | None, rows: list, period: float,
             mass: float) -> dict:
    """One episode's measures (module docstring) from its rows (``_rows``), the same for either engine."""
    out = {"command": list(command), "seed": seed, "survived": fell is None, "fall": fell,
           "fall_s": fall_s, "measured_s": len(rows) * period}
    if not rows:
        return out | {"error": None, "rmse": None, "distance_m": 0.0, "cost_of_transport": None,
                      "torque_limit_time": None, "speed_limit_time": None}
    a = np.array(rows, float)
    err = a[:, :3] - np.asarray(command)
    distance = float(a[:, 3].sum() * period)
    return out | {
        "error": dict(zip(AXES, np.abs(err).mean(axis=0).tolist())),
        "rmse": dict(zip(AXES, np.sqrt((err ** 2).mean(axis=0)).tolist())),
        "distance_m": distance,
        "cost_of_transport": float(a[:, 4].sum() * period / (mass * G * distance)) if distance >= MIN_DISTANCE else None,
        "torque_limit_time": float(a[:, 5].mean()), "speed_limit_time": float(a[:, 6].mean()),
    }


def _trunk_mass(model) -> float:
    """[kg] robot + payload."""
    return float(model.body_subtreemass[model.body(TRUNK_BODY).id])


def run_episode(policy: str, command: tuple[float, float, float], fidelity: Fidelity, seed: int,
                duration: float, scene: Scene | None = None, estimator: bool = False) -> dict:
    """One episode at one command on the lockstep deploy loop; the measures of the module docstring."""
    ep = make_episode(policy, WARMUP + duration, fidelity, seed=seed, scene=scene, estimator=estimator)
    ph, c, period = ep.robot.physics, ep.controller, ep.bundle.manifest.control_period
    region, t_range = fidelity.motor_region or MotorRegion(), (ph.ranges.t_min, ph.ranges.t_max)
    rows: list[np.ndarray] = []
    fell: list[str] = []

    def hook() -> str | None:
        reason = fall_reason(ep)
        if reason:
            fell.append(reason)
            return reason
        if ep.elapsed() >= WARMUP + SETTLE and c.supervisor.mode == Mode.POLICY:
            rows.append(_rows(ph.truth()["velocity_body"][None], ph.data.qvel[None], ph.motor_tau[None],
                              ph.motor_vel[None], region, t_range, c.frame)[0])
        return None

    schedule = CommandSchedule(np.array([0.0, WARMUP]), np.array([[0.0, 0.0, 0.0], command]))
    c.run(WARMUP + duration, schedule, should_stop=hook, damp_time=0.0)
    return _summary(command, seed, fell[0] if fell else None, ep.elapsed() - WARMUP if fell else None, rows, period,
                    _trunk_mass(ph.model))


def run_batch(policy: str, commands: list[tuple[float, float, float]], fidelity: Fidelity | list[Fidelity],
              seeds: list[int], duration: float, scene: Scene | None = None, nthread: int = 0) -> list[dict]:
    """``run_episode`` for every command at once, one robot each, on ``RobotBatch`` and the
    ``BatchController`` (their docstrings: what they model and what not); ``fidelity`` one for all
    or one per episode, each robot's draws seeded by its episode's seed (the same episode whatever
    runs beside it), each result labelled with it; ``nthread``: MuJoCo's threads (0: every CPU)."""
    n = len(commands)
    c = make_batch(policy, n, fidelity, seeds, scene=scene, nthread=nthread)
    robots = c.robots
    ph, period = robots.physics, c.period
    region, t_range = robots.motor_region or MotorRegion(), (ph.ranges.t_min, ph.ranges.t_max)
    command = np.asarray(commands, float).reshape(n, 3)
    rows: list[list[np.ndarray]] = [[] for _ in range(n)]
    fell: list[str | None] = [None] * n
    fall_s: list[float | None] = [None] * n

    def hook(elapsed: float) -> np.ndarray:
        ended = c.live & (c.latched | (robots.trunk_over_feet() < FALL_HEIGHT))
        for i in np.flatnonzero(ended):
            faults = c.faults[i]
            fell[i], fall_s[i] = ("fault: " + faults[0].reason) if faults else "fell", elapsed - WARMUP
        live = np.flatnonzero(c.live & ~ended)
        if elapsed >= WARMUP + SETTLE and c.supervisor.mode == Mode.POLICY and len(live):
            new = _rows(robots.velocity_body()[live], robots.qvel[live], robots.motor_tau[live], robots.motor_vel[live],
                        region, t_range, c.frame)
            for i, row in zip(live, new):
                rows[i].append(row)
        return ended

    zero = np.zeros((n, 3))
    c.run(WARMUP + duration, lambda elapsed: command if elapsed >= WARMUP else zero, hook)
    mass = _trunk_mass(ph.model)
    return [_summary(tuple(command[i]), seeds[i], fell[i], fall_s[i], rows[i], period, mass) for i in range(n)]


def aggregate(episodes: list[dict]) -> dict:
    """Survival rate and, over the surviving episodes, mean ± std of each measure."""
    ok = [e for e in episodes if e["survived"] and e["error"] is not None]

    def stat(values: list[float | None]) -> dict | None:
        v = np.array([x for x in values if x is not None], float)
        return {"mean": float(v.mean()), "std": float(v.std()), "n": int(len(v))} if len(v) else None

    return {"episodes": len(episodes), "survival": float(np.mean([e["survived"] for e in episodes])),
            "error": {k: stat([e["error"][k] for e in ok]) for k in AXES},
            "rmse": {k: stat([e["rmse"][k] for e in ok]) for k in AXES},
            "cost_of_transport": stat([e["cost_of_transport"] for e in ok]),
            "torque_limit_time": stat([e["torque_limit_time"] for e in ok]),
            "speed_limit_time": stat([e["speed_limit_time"] for e in ok])}


@dataclass(frozen=True)
class Condition:
    """One row of a sweep: a policy at a fidelity on a scene, battery seed ``seed``."""

    policy: str
    fidelity: str = "ideal"  # a NAMED_FIDELITIES name
    scene: Scene = field(default_factory=Scene)
    seed: int = 0
    params: ActuatorParams | None = None  # a fidelity file's figures for the faithful robot (``named_fidelity``)
    params_file: str | None = None  # where they came from (the row's label)

    def label(self) -> dict:
        return {"policy": self.policy, "fidelity": self.fidelity, "fidelity_file": self.params_file,
                "terrain": self.scene.terrain_label, "payload_kg": self.scene.payload, "seed": self.seed}


def battery(conditions: list[Condition], config: TrackConfig, runner: Runner = Runner()) -> list[dict]:
    """Every condition's episodes on ``runner`` (one pool for all; batched where ``runner.batch`` and
    the batch models the fidelity, else each on the lockstep ``Controller``); per condition its label,
    the engine, the aggregate and the episodes. The commands depend only on the seed, so conditions that share a
    seed see the same commands."""
    for cond in conditions:
        if cond.fidelity not in NAMED_FIDELITIES:
            raise HoundInputError(f"unknown fidelity {cond.fidelity!r}; known: {sorted(NAMED_FIDELITIES)}")
    if runner.batch and config.estimator:
        raise HoundInputError("the batched battery runs without the state estimator: leave out --batch or --estimator")
    tasks = []
    for cond, i in itertools.product(conditions, range(config.episodes)):
        seed = episode_seed(cond.seed, i)
        tasks.append({"policy": cond.policy, "command": config.ranges.sample(np.random.default_rng(seed)),
                      "fidelity": named_fidelity(cond.fidelity, cond.params), "seed": seed, "duration": config.duration,
                      "scene": cond.scene, "estimator": config.estimator})
    batched = [bool(runner.batch) and not unsupported(t["fidelity"]) for t in tasks]
    results = run_split(tasks, batched, lambda ts: run_batched(  # the fidelities that share a model side by side
        run_batch, [dict(t, model=model_key(t["fidelity"])) for t in ts], runner, keys=("policy", "duration", "scene"),
        group=("model",), per_task={"commands": "command", "fidelity": "fidelity", "seeds": "seed"},
        desc=f"track ({runner.batch} robots a run)"),
        lambda ts: run_all(run_episode, ts, runner, desc="track"))
    n = config.episodes
    return [{**cond.label(), "engine": runner.engine if batched[k * n] else "lockstep",
             **aggregate(results[k * n:(k + 1) * n]), "runs": results[k * n:(k + 1) * n]}
            for k, cond in enumerate(conditions)]


def transfer(ideal: dict, faithful: dict) -> dict:
    """Faithful / ideal for the tracking errors, cost of transport and survival (None where undefined)."""

    def ratio(a: dict | None, b: dict | None) -> float | None:
        return b["mean"] / a["mean"] if a and b and a["mean"] > 0 else None

    return {"error": {k: ratio(ideal["error"][k], faithful["error"][k]) for k in AXES},
            "cost_of_transport": ratio(ideal["cost_of_transport"], faithful["cost_of_transport"]),
            "survival": faithful["survival"] / ideal["survival"] if ideal["survival"] else None}


def evaluate(policy: str, config: TrackConfig, out: Path, scene: Scene = Scene(), seed: int = 0,
             runner: Runner = Runner(), params: ActuatorParams | None = None) -> dict:
    """Ideal and faithful batteries on the same commands (``params``: the faithful robot's figures,
    if not the robot file's), their transfer ratio; JSON-ready, and a PNG."""
    out.mkdir(parents=True, exist_ok=True)
    rows = battery([Condition(policy, name, scene, seed, params) for name in FIDELITIES], config, runner)
    runs = {r["fidelity"]: r for r in rows}
    report = {"scenario": "track", "policy": policy, "duration_s": config.duration, "episodes": config.episodes,
              "ranges": {k: list(getattr(config.ranges, k)) for k in AXES}, "scene": rows[0]["terrain"],
              "payload_kg": scene.payload, "seed": seed, "runs": runs,
              "transfer": transfer(runs["ideal"], runs["faithful"])}
    plot(runs, out / "track.png", f"{Path(policy).name}: velocity tracking, {config.episodes} episodes × "
                                  f"{config.duration:g} s")
    return report


@drawn_alone
def plot(runs: dict, path: Path, title: str) -> None:
    """Mean tracking-error norms of v_x, v_y, ω_z per fidelity (the δ-sensitivity figure's bars),
    and each episode's |e_vx| against its commanded v_x."""
    plt = pyplot()

    fig, (ax, axs) = plt.subplots(1, 2, figsize=(10, 4))
    width = 0.8 / len(runs)
    for k, (name, r) in enumerate(runs.items()):
        means = [r["error"][a]["mean"] if r["error"][a] else np.nan for a in AXES]
        stds = [r["error"][a]["std"] if r["error"][a] else 0.0 for a in AXES]
        ax.bar(np.arange(3) + (k - (len(runs) - 1) / 2) * width, means, width, yerr=stds, capsize=3,
               label=f"{name} (survival {r['survival']:.0%})")
        eps = [e for e in r["runs"] if e["error"] is not None]
        axs.scatter([e["command"][0] for e in eps], [e["error"]["vx"] for e in eps], s=12, label=name,
                    marker="o" if k == 0 else "x")
        fallen = [e for e in r["runs"] if not e["survived"]]
        axs.scatter([e["command"][0] for e in fallen], np.zeros(len(fallen)), s=30, marker="v", color="red",
                    label=f"{name}: fell" if fallen else None)
    ax.set_xticks(range(3), ["$v_x$ [m/s]", "$v_y$ [m/s]", "$\\omega_z$ [rad/s]"])
    ax.set_ylabel("mean tracking-error norm")
    ax.legend(fontsize=8)
    axs.set_xlabel("commanded $v_x$ [m/s]")
    axs.set_ylabel("|$v_x$ error| per episode [m/s]")
    axs.legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
