"""Task configurations: barrier tables (paper Table I), standard reward, env, PPO — data, not code.

A task is a :class:`TaskConfig`; ``TASKS`` maps the CLI's task names to builders and
:func:`get_task` returns a validated copy. Every bad value raises :class:`TaskConfigError`
(a ``ValueError``) naming the field.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import asdict, dataclass, field, replace
from typing import Callable

import numpy as np

from hound_deploy import robot
from hound_deploy.errors import HoundInputError
from hound_deploy.gait import PRESETS, GaitSpec
from hound_deploy.interface import CONTROL_PERIOD_S
from hound_deploy.observation import DEFAULT_TERMS, ObsTerm
from hound_deploy.supervisor import SupervisorConfig, fault_limits

PI = math.pi


class TaskConfigError(HoundInputError):
    """A task or config value is invalid (unknown task, out-of-range number, ...)."""


# ------------------------------------------------------------------------------------------------
# Barrier reward table (paper Table I)
# ------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class BarrierTerm:
    """One row of Table I: constraint variable ``name`` with d_lower <= C <= d_upper, relaxation delta.

    ``name`` selects the constraint variable the env computes (see ``hound_deploy.constraints.CONSTRAINTS``);
    vector variables (per leg / per joint) contribute one constraint per element, each weighted alpha.
    """

    name: str
    lower: float | tuple[float, ...] | None
    """None (``FROM_GAIT``) for the rows whose lower bound is the gait's (``GAIT_BOUNDS``)."""
    upper: float | tuple[float, ...]
    delta: float
    alpha: float = 0.1
    fast: tuple[float, float, float] | None = None
    """(v_x^cmd threshold [m/s], lower, upper): the bounds where the forward command exceeds the
    threshold (the gallop's pitch velocity above 3 m/s, paper section III-C)."""


FROM_GAIT = None
GAIT_BOUNDS = {"gait": "gait_bound", "foot_clearance": "clearance_bound"}
"""Barrier rows whose lower bound is the ``GaitSpec``'s field: one source, used by the gait
clock's enforced windows, the barrier, the dashboard and the evaluation alike."""


def bind_gait_bounds(table: tuple[BarrierTerm, ...], gait: GaitSpec) -> tuple[BarrierTerm, ...]:
    """``table`` with the ``FROM_GAIT`` lower bounds set from ``gait``; TaskConfigError for a number there."""
    out = []
    for b in table:
        if b.name in GAIT_BOUNDS:
            if b.lower is not FROM_GAIT:
                raise TaskConfigError(f"barrier {b.name!r}: its lower bound is the gait's {GAIT_BOUNDS[b.name]} "
                                  f"(set it on the GaitSpec), not {b.lower!r}")
            b = replace(b, lower=getattr(gait, GAIT_BOUNDS[b.name]))
        out.append(b)
    return tuple(out)


def joint_pos_barrier(mode: str, lower: tuple[float, float, float], upper: tuple[float, float, float],
                      delta: float) -> BarrierTerm:
    """The ``joint_pos`` row (q - q_nom [rad]) of a mode: Table I's per-kind (roll, hip, knee) bounds,
    narrowed per joint where they reach past the supervisor's joint-limit approach (the robot file's
    limits less ``SupervisorConfig.joint_limit_margin``, where a deployed policy is faulted) by less
    than the relaxation ``delta``, so that what training allows never faults on the robot (the
    biped's hips, turned 90° toward their upper stop). Per kind where nothing is narrowed."""
    fault_lo, fault_hi = fault_limits(SupervisorConfig())
    nominal = robot.NOMINAL_POSES[mode]
    tiled_lo, tiled_hi = np.tile(lower, 4), np.tile(upper, 4)
    lo = np.maximum(tiled_lo, fault_lo + delta - nominal)
    hi = np.minimum(tiled_hi, fault_hi - delta - nominal)
    if np.array_equal(lo, tiled_lo) and np.array_equal(hi, tiled_hi):
        return BarrierTerm("joint_pos", lower, upper, delta)
    return BarrierTerm("joint_pos", tuple(np.round(lo, 6).tolist()), tuple(np.round(hi, 6).tolist()), delta)


def _quadruped_table() -> tuple[BarrierTerm, ...]:
    return (
        BarrierTerm("gait", FROM_GAIT, 2.0, 0.1),
        BarrierTerm("foot_clearance", FROM_GAIT, 1.0, 0.01),
        # joint positions relative to nominal, per leg (roll, hip, knee)
        joint_pos_barrier("quadruped", (-PI / 6, -PI / 4, -2 * PI / 5), (PI / 6, PI / 4, PI / 4), 0.08),
        BarrierTerm("body_height_front", 0.52, 0.66, 0.04),
        BarrierTerm("body_height_hind", 0.52, 0.66, 0.04),
        BarrierTerm("vel_error_x", -0.4, 0.4, 0.2),
        BarrierTerm("vel_error_y", -0.4, 0.4, 0.2),
        BarrierTerm("yaw_rate_error", -0.4, 0.4, 0.2),
        BarrierTerm("ang_vel_x", -0.3, 0.3, 0.3),
        BarrierTerm("ang_vel_y", -0.3, 0.3, 0.3),
        BarrierTerm("lin_vel_z", -0.3, 0.3, 0.2),
        BarrierTerm("joint_vel", -8.0, 8.0, 2.0),
    )


def _biped_table() -> tuple[BarrierTerm, ...]:
    """Table I's biped column, with one change said here: the paper lists h_F 0.35–0.85 m and
    h_H 1.05–1.55 m, but standing on its hind legs the robot's front roll joints are the high ones
    (1.28 m in the nominal biped stance, the hind ones 0.58 m: ``trainer.env`` at reset), so the
    rows are taken as swapped in the table. Its hips' upper joint_pos bound is the supervisor's
    (``joint_pos_barrier``): the folded front legs rested at the hips' stop otherwise."""
    return (
        BarrierTerm("gait", FROM_GAIT, 2.0, 0.1),
        BarrierTerm("foot_clearance", FROM_GAIT, 1.0, 0.01),
        joint_pos_barrier("biped", (-PI / 7, -2 * PI / 5, -PI / 5), (PI / 7, 2 * PI / 5, PI / 5), 0.08),
        BarrierTerm("body_height_front", 1.05, 1.55, 0.03),
        BarrierTerm("body_height_hind", 0.35, 0.85, 0.03),
        BarrierTerm("vel_error_x", -0.4, 0.4, 0.2),
        BarrierTerm("vel_error_y", -0.4, 0.4, 0.2),
        BarrierTerm("yaw_rate_error", -0.4, 0.4, 0.2),
        BarrierTerm("ang_vel_x", -0.3, 0.3, 0.3),
        BarrierTerm("ang_vel_y", -0.3, 0.3, 0.3),
        BarrierTerm("lin_vel_z", -0.3, 0.3, 0.2),
        BarrierTerm("joint_vel", -12.0, 12.0, 2.0),
    )


QUADRUPED_BARRIERS = _quadruped_table()
BIPED_BARRIERS = _biped_table()


# ------------------------------------------------------------------------------------------------
# Standard reward (r_pos * exp(0.2 r_neg)), env, PPO
# ------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class StandardRewardConfig:
    """R_standard = r_pos * exp(0.2 * r_neg); coefficients of each term (r_neg terms are penalties >= 0)."""

    lin_vel_tracking: float = 1.0
    ang_vel_tracking: float = 0.5
    tracking_sigma: float = 0.25
    foot_slip: float = 0.4
    torque: float = 2e-5
    action_smoothness: float = 0.05
    orientation: float = 0.0
    """Orientation penalty (biped mode); quadruped uses the front/hind height difference instead."""
    height_difference: float = 10.0
    foot_position: float = 1.0
    air_time: float = 0.0
    """Baseline only: reward per touchdown for air time up to half the gait period (Ji et al.)."""
    termination_penalty: float = 10.0
    exp_scale: float = 0.2


@dataclass(frozen=True)
class SpeedCurriculum:
    """The forward command's upper bound starts at ``start`` [m/s] and rises by ``step`` (up to
    ``CommandConfig.vx[1]``) whenever ``success`` of the last ``pool`` finished command segments
    in the top ``band`` [m/s] of the current range were tracked: survived, mean |v_x error| below
    ``max_error`` [m/s] after the segment's first ``settle_s`` [s]."""

    start: float = 2.0
    step: float = 0.25
    band: float = 0.5
    max_error: float = 0.4
    """The target-velocity constraint's bound (Table I)."""
    settle_s: float = 2.0
    """The speed change at a segment's start is not judged (the treadmill's ``SETTLE``): from a
    standstill or a slow command, reaching 3 m/s takes 1-2 s, whose error alone fails the segment."""
    success: float = 0.7
    pool: int = 256


@dataclass(frozen=True)
class StepCurriculum:
    """The step course's rise (``sim2sim.terrain.steps``: three consecutive steps, the paper's) is
    drawn per episode from [0, ``level``], flat with probability ``flat``; the level starts at
    ``start`` [m] and rises by ``step`` (up to ``top``) whenever ``success`` of the last ``pool``
    episodes with a rise in the top ``band`` [m] crossed the course: the trunk over its last tread
    without a fall (the paper: up to 69 cm over 7,600 iterations)."""

    start: float = 0.05
    step: float = 0.02
    top: float = 0.69
    band: float = 0.1
    success: float = 0.6
    pool: int = 128
    flat: float = 0.1


@dataclass(frozen=True)
class CommandConfig:
    vx: tuple[float, float] = (-0.6, 1.2)
    vy: tuple[float, float] = (-0.4, 0.4)
    wz: tuple[float, float] = (-0.8, 0.8)
    forward_fraction: float = 0.5
    """Share of commands that are mostly forward: vx in [0, vx_max], |vy|, |wz| small."""
    zero_fraction: float = 0.1
    """Share of zero commands (stand mode)."""
    resample_s: float = 5.0
    curriculum: SpeedCurriculum | None = None


@dataclass(frozen=True)
class EnvConfig:
    num_envs: int = 2048
    """Parallel simulations. 2048 x ``PPOConfig.steps_per_env`` = 49,152 samples an iteration (the
    paper's batch is 160,000): on 2 CPU cores the fastest whole iterations measured
    (``benchmarks/bench_trainer.py``: ~16 k env-steps/s against ~12.5 k at 1024 and ~9.5 k at 4096)."""
    physics_dt: float = 0.005
    decimation: int = 2
    """Physics steps per control step: physics_dt * decimation = ``CONTROL_PERIOD_S`` (100 Hz)."""
    episode_s: float = 10.0
    nthread: int = 2
    action_scale: float = 0.25
    action_clip: float = 4.0
    # randomisation
    friction: tuple[float, float] = (0.4, 1.25)
    added_mass: tuple[float, float] = (-2.0, 5.0)
    gain_scale: tuple[float, float] = (0.9, 1.1)
    latency_substeps: tuple[int, int] = (1, 2)
    """Action delay in physics steps (inclusive range); decimation = one full control tick."""
    reading_age_ticks: tuple[int, int] = (0, 1)
    """Age of the joint readings (q, dq and the feet from them) the policy observes, in control
    periods (inclusive range, drawn per episode): the deploy loop reads the drivers' replies to
    the previous tick's command, about one period old; the IMU's are fresh."""
    push_interval_s: float = 4.0
    push_velocity: float = 0.5
    obs_noise: float = 1.0
    """Scale of observation noise (0 disables)."""
    init_noise: float = 0.1
    terrain: str = "flat"
    """'flat' or 'steps' (each env its own consecutive-step course ahead, ``step_curriculum``)."""
    step_curriculum: StepCurriculum = field(default_factory=StepCurriculum)
    commands: CommandConfig = field(default_factory=CommandConfig)
    actuator_figures: dict | None = None
    """A fidelity file's tables (``sim2sim.actuator_params``: ``hound-train --fidelity FILE``, e.g.
    what ``hound-eval sysid`` identified) over the robot file's: the joints' armature, damping and
    friction, the drivers' gain scales (the gain randomisation is around them) and torque limits."""


UPDATE_PRECISIONS = ("bfloat16", "float32")


@dataclass(frozen=True)
class PPOConfig:
    steps_per_env: int = 24
    learning_epochs: int = 4
    num_minibatches: int = 4
    clip: float = 0.2
    gamma: float = 0.99
    lam: float = 0.95
    learning_rate: float = 1e-3
    desired_kl: float = 0.01
    value_loss_coef: float = 1.0
    entropy_coef: float = 0.005
    estimator_loss_coef: float = 1.0
    max_grad_norm: float = 1.0
    init_noise_std: float = 0.5
    actor_hidden: tuple[int, ...] = (256, 128, 64)
    critic_hidden: tuple[int, ...] = (256, 128, 64)
    estimator_hidden: tuple[int, ...] = (256, 128)
    update_precision: str = "bfloat16"
    """'bfloat16': the update's hidden layers in bfloat16 autocast (weights, Adam and the output
    layers stay float32), used where the CPU multiplies bfloat16 natively (AVX512-BF16/AMX: ~4x
    float32's matrix rate), float32 elsewhere; 'float32': always float32. The rollout's sampling and
    the old policy's recompute run under the same precision (``PPO.autocast``)."""


@dataclass(frozen=True)
class TaskConfig:
    name: str
    gait: GaitSpec
    barriers: tuple[BarrierTerm, ...]
    mode: str = "quadruped"
    """'quadruped' or 'biped' (biped: upright nominal orientation for the orientation term)."""
    observation_terms: tuple[ObsTerm, ...] = DEFAULT_TERMS
    standard: StandardRewardConfig = field(default_factory=StandardRewardConfig)
    env: EnvConfig = field(default_factory=EnvConfig)
    ppo: PPOConfig = field(default_factory=PPOConfig)
    baseline: bool = False
    """Paper's baseline: no barrier reward (one critic), with an air-time reward."""

    @property
    def barrier_table(self) -> tuple[BarrierTerm, ...]:
        """Table I as the reward uses it: ``barriers`` with the gait's bounds bound in."""
        return bind_gait_bounds(self.barriers, self.gait)

    @property
    def critics(self) -> tuple[str, ...]:
        return ("standard",) if self.baseline else ("barrier", "standard")

    def to_dict(self) -> dict:
        d = asdict(self)
        d["gait"] = self.gait.to_dict()
        d["observation_terms"] = [t.to_dict() for t in self.observation_terms]
        return d

    def config_hash(self) -> str:
        return hashlib.sha256(json.dumps(self.to_dict(), sort_keys=True, default=str).encode()).hexdigest()[:16]

    def validate(self) -> "TaskConfig":
        validate(self)
        return self


def _check(cond: bool, msg: str) -> None:
    if not cond:
        raise TaskConfigError(msg)


def _finite(*xs) -> bool:
    flat = []
    for x in xs:
        flat.extend(x if isinstance(x, (tuple, list)) else [x])
    return all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in flat)


def validate(task: TaskConfig) -> None:
    """Raise TaskConfigError naming the first bad value of ``task``."""
    from hound_deploy.constraints import CONSTRAINTS

    e, p = task.env, task.ppo
    _check(task.mode in ("quadruped", "biped"), f"task {task.name!r}: mode must be 'quadruped' or 'biped', got {task.mode!r}")
    _check(isinstance(e.num_envs, int) and e.num_envs >= 1, f"num_envs must be a positive integer, got {e.num_envs!r}")
    _check(_finite(e.physics_dt) and 0 < e.physics_dt <= CONTROL_PERIOD_S,
           f"physics_dt must be in (0, {CONTROL_PERIOD_S:g}] s, got {e.physics_dt!r}")
    _check(isinstance(e.decimation, int) and e.decimation >= 1, f"decimation must be an integer >= 1, got {e.decimation!r}")
    _check(abs(e.physics_dt * e.decimation - CONTROL_PERIOD_S) < 1e-9,
           f"physics_dt * decimation must be the {CONTROL_PERIOD_S:g} s control period, got {e.physics_dt * e.decimation:g}")
    _check(_finite(e.episode_s) and e.episode_s > 0, f"episode_s must be positive, got {e.episode_s!r}")
    _check(_finite(e.action_scale) and e.action_scale > 0, f"action_scale must be positive, got {e.action_scale!r}")
    _check(_finite(e.action_clip) and e.action_clip > 0, f"action_clip must be positive, got {e.action_clip!r}")
    for nm in ("friction", "added_mass", "gain_scale", "latency_substeps"):
        lo, hi = getattr(e, nm)
        _check(_finite(lo, hi) and lo <= hi, f"env.{nm} must be a (low, high) range with low <= high, got {(lo, hi)!r}")
    _check(e.friction[0] > 0 and e.gain_scale[0] > 0, "env.friction and env.gain_scale must be positive")
    _check(0 <= e.latency_substeps[0] and e.latency_substeps[1] <= 2 * e.decimation,
           f"env.latency_substeps must lie in [0, 2*decimation], got {e.latency_substeps!r}")
    _check(isinstance(e.reading_age_ticks[0], int) and isinstance(e.reading_age_ticks[1], int)
           and 0 <= e.reading_age_ticks[0] <= e.reading_age_ticks[1] <= 1,
           f"env.reading_age_ticks must be a range of whole periods within [0, 1], got {e.reading_age_ticks!r}")
    if e.actuator_figures is not None:
        from sim2sim.actuator_params import ActuatorParams, ActuatorParamsError, params_from_dict

        try:
            params_from_dict(e.actuator_figures, ActuatorParams.defaults())
        except ActuatorParamsError as err:
            raise TaskConfigError(f"env.actuator_figures: {err}") from None
    _check(e.terrain in ("flat", "steps"), f"env.terrain must be 'flat' or 'steps', got {e.terrain!r}")
    k = e.step_curriculum
    _check(_finite(k.start, k.step, k.top, k.band) and 0 <= k.start <= k.top and k.step > 0 and k.band >= 0
           and 0 < k.success <= 1 and k.pool >= 1 and 0 <= k.flat < 1,
           f"env.step_curriculum must rise from start to top by step > 0, success in (0, 1], got {k!r}")
    c = e.commands
    for nm in ("vx", "vy", "wz"):
        lo, hi = getattr(c, nm)
        _check(_finite(lo, hi) and lo <= hi, f"commands.{nm} must be a (low, high) range, got {(lo, hi)!r}")
    _check(0 <= c.forward_fraction + c.zero_fraction <= 1, "commands.forward_fraction + zero_fraction must be in [0, 1]")
    _check(_finite(c.resample_s) and c.resample_s > 0, "commands.resample_s must be positive")
    if c.curriculum is not None:
        k = c.curriculum
        _check(_finite(k.start, k.step, k.band, k.max_error, k.success) and max(0.0, c.vx[0]) < k.start <= c.vx[1]
               and k.step > 0 and k.band > 0 and k.max_error > 0 and 0 < k.success <= 1,
               f"commands.curriculum: start must lie in (max(0, vx low), vx high], the rest positive; got {k!r}")
        _check(isinstance(k.pool, int) and k.pool >= 1, f"commands.curriculum.pool must be a positive integer, got {k.pool!r}")
    _check(isinstance(p.steps_per_env, int) and p.steps_per_env >= 2, f"ppo.steps_per_env must be an integer >= 2, got {p.steps_per_env!r}")
    _check(0 < p.gamma <= 1 and 0 <= p.lam <= 1, "ppo.gamma must be in (0, 1] and ppo.lam in [0, 1]")
    _check(_finite(p.learning_rate) and p.learning_rate > 0, f"ppo.learning_rate must be positive, got {p.learning_rate!r}")
    _check(p.clip > 0 and p.learning_epochs >= 1 and p.num_minibatches >= 1, "ppo.clip, learning_epochs, num_minibatches must be positive")
    _check(p.num_minibatches <= e.num_envs * p.steps_per_env, "ppo.num_minibatches exceeds the batch size")
    _check(p.update_precision in UPDATE_PRECISIONS,
           f"ppo.update_precision must be one of {UPDATE_PRECISIONS}, got {p.update_precision!r}")
    names = [b.name for b in task.barriers]
    _check(len(set(names)) == len(names), f"barrier terms repeat: {names}")
    for b in task.barrier_table:
        _check(b.name in CONSTRAINTS, f"unknown barrier constraint {b.name!r}; known: {sorted(CONSTRAINTS)}")
        _check(_finite(b.lower, b.upper), f"barrier {b.name!r}: bounds must be finite numbers")
        lo = b.lower if isinstance(b.lower, tuple) else (b.lower,)
        hi = b.upper if isinstance(b.upper, tuple) else (b.upper,)
        _check(len(lo) == len(hi) and all(a < z for a, z in zip(lo, hi)), f"barrier {b.name!r}: lower must be < upper")
        _check(_finite(b.delta) and b.delta > 0, f"barrier {b.name!r}: delta must be positive, got {b.delta!r}")
        _check(_finite(b.alpha) and b.alpha >= 0, f"barrier {b.name!r}: alpha must be non-negative")
        if b.fast is not None:
            _check(len(b.fast) == 3 and _finite(*b.fast) and b.fast[1] < b.fast[2],
                   f"barrier {b.name!r}: fast must be (speed, lower, upper) with lower < upper, got {b.fast!r}")
    _check(not task.baseline or task.standard.air_time > 0, "baseline mode needs standard.air_time > 0")


# ------------------------------------------------------------------------------------------------
# Tasks
# ------------------------------------------------------------------------------------------------
def _trot() -> TaskConfig:
    return TaskConfig("trot", PRESETS["trot"], QUADRUPED_BARRIERS)


def _tripod() -> TaskConfig:
    cmd = CommandConfig(vx=(-0.3, 0.6), vy=(-0.2, 0.2), wz=(-0.5, 0.5))
    return TaskConfig("tripod", PRESETS["tripod"], QUADRUPED_BARRIERS, env=EnvConfig(commands=cmd))


GALLOP_PITCH_RATE_FAST = (3.0, -1.5, 1.5)
"""(v_x^cmd [m/s], lower, upper [rad/s]) of the gallop's pitch-velocity row: the paper widens it
above 3 m/s without the numbers; ±1.5 rad/s is ASSUMED (a ±6° pitch oscillation at the 2 Hz stride
of 4.67 m/s needs about ±1.3)."""


def _gallop() -> TaskConfig:
    """Rotary gallop with the stance-time heuristic above 1.75 m/s (paper III-C, IV): f ≥ −0.3,
    joint velocity ±16 rad/s, the pitch velocity widened above 3 m/s, a forward-speed curriculum
    from 2 to 5 m/s."""
    table = tuple(
        replace(b, lower=-16.0, upper=16.0) if b.name == "joint_vel"
        else replace(b, fast=GALLOP_PITCH_RATE_FAST) if b.name == "ang_vel_y" else b
        for b in QUADRUPED_BARRIERS)
    cmd = CommandConfig(vx=(0.0, 5.0), vy=(-0.3, 0.3), wz=(-0.5, 0.5), forward_fraction=0.8, zero_fraction=0.05,
                        curriculum=SpeedCurriculum())
    return TaskConfig("gallop", PRESETS["rotary_gallop"], table, env=EnvConfig(commands=cmd))


def _biped() -> TaskConfig:
    """Biped mode (paper III-D): upright on the hind legs in the turned frame, stand mode off, the
    stance-time heuristic above 1.75 m/s, walking to running (3.6 m/s) with a speed curriculum."""
    cmd = CommandConfig(vx=(-0.3, 3.6), vy=(-0.2, 0.2), wz=(-0.5, 0.5), zero_fraction=0.0,
                        curriculum=SpeedCurriculum(start=1.0))
    return TaskConfig("biped", PRESETS["biped"], BIPED_BARRIERS, mode="biped",
                      standard=StandardRewardConfig(orientation=1.0, height_difference=0.0), env=EnvConfig(commands=cmd))


def _steps() -> TaskConfig:
    table = tuple(replace(b, lower=0.40, upper=0.80) if b.name.startswith("body_height") else b for b in QUADRUPED_BARRIERS)
    cmd = CommandConfig(vx=(0.2, 1.2), vy=(-0.2, 0.2), wz=(-0.3, 0.3), forward_fraction=0.8, zero_fraction=0.0)
    return TaskConfig("steps", PRESETS["transverse_gallop"], table, env=EnvConfig(terrain="steps", commands=cmd))


TASKS: dict[str, Callable[[], TaskConfig]] = {
    "trot": _trot, "tripod": _tripod, "gallop": _gallop, "biped": _biped, "steps": _steps,
}


class UnknownTaskError(TaskConfigError):
    pass


def get_task(name: str, *, baseline: bool = False, lifted_leg: str | None = None, **env_overrides) -> TaskConfig:
    """The validated config of task ``name``; ``lifted_leg``: the leg a tripod task holds up
    (default its gait's, LF); ``env_overrides`` replace EnvConfig fields (e.g. num_envs)."""
    if name not in TASKS:
        raise UnknownTaskError(f"unknown task {name!r}; tasks are {sorted(TASKS)}")
    task = TASKS[name]()
    if lifted_leg is not None:
        if task.gait.lifted_leg is None:
            raise TaskConfigError(f"task {name!r} holds no leg up (lifted_leg is for the tripod task)")
        task = replace(task, gait=replace(task.gait, lifted_leg=lifted_leg))
    if env_overrides:
        bad = set(env_overrides) - set(EnvConfig.__dataclass_fields__)
        if bad:
            raise TaskConfigError(f"unknown env config fields {sorted(bad)}")
        task = replace(task, env=replace(task.env, **env_overrides))
    if baseline:
        task = replace(task, baseline=True, barriers=(), standard=replace(task.standard, air_time=1.0))
    return task.validate()
