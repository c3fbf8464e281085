"""The safety supervisor: robot-side state machine, independent of the policy.

    DISABLED ─start─► DAMPING ─stand─► STAND_UP ─(done)─► POLICY
        ▲                ▲                 │                 │
        └──── off ───────┴──── any fault ──┴─────────────────┘

DAMPING commands kp = 0, kd > 0 on every joint (damped, never limp). STAND_UP interpolates the
joint targets from the measured pose to the default pose over ``stand_up_time`` (smoothstep)
with the policy's gains. In POLICY the policy's targets pass through a rate limit and a
joint-limit clamp (``shape_targets``, which the trainer applies too, so that the observation's
previous target means the same in both). Any fault goes to DAMPING and stays there (latched) until ``clear()``; every
transition is recorded with its tick and reason.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

import numpy as np

from hound_deploy import robot
from hound_deploy.faults import Fault
from hound_deploy.interface import JointCommand, RobotState
from hound_deploy.rotations import gravity_in_body
from hound_deploy.training_contract import NOMINAL_ORIENTATION


class Mode(enum.IntEnum):
    DISABLED = 0
    DAMPING = 1
    STAND_UP = 2
    POLICY = 3


STAND_UP_S: dict[str, float] = {"quadruped": 2.0, "biped": 0.05}
"""[s] the stand-up per mode (``hound-deploy`` unless ``--stand-up-time``): a biped starts upright
in its posture (held there on the robot; the simulated robot starts so) and is handed to its
policy at once, since the PD pose alone does not balance it."""


@dataclass(frozen=True)
class SupervisorConfig:
    """Limits and budgets; angles in rad, times in s, heights in m."""

    damping_kd: float = 3.0
    stand_up_time: float = 2.0
    max_tilt: float = math.radians(50)  # trunk from its nominal orientation (the mode's)
    height_range: tuple[float, float] = (0.25, 0.85)  # estimated base height, quadruped
    biped_height_range: tuple[float, float] = (0.45, 1.40)  # upright on the hind legs (ASSUMED)
    joint_limit_margin: float = 0.05  # measured joint within this of a limit: fault
    target_margin: float = 0.08  # targets clamped this far inside the limits
    max_target_rate: float = 20.0  # rad/s: per-tick target change limit in POLICY
    action_bound: float = 100.0  # |action| beyond this (far past any clip) is a fault
    overrun_streak: int = 5  # consecutive overrun ticks that are a fault
    stale_motors_allowed: int = 0  # motors past their miss budget tolerated at once
    estimate_invalid_s: float = 0.5  # s the state estimate may stay invalid in POLICY (a dead estimator)
    hung_up: bool = False  # the robot hangs on a stand, feet off the ground: no height or estimate checks


def target_limits(config: SupervisorConfig) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) (12,) [rad]: the joint limits ``target_margin`` inside, where POLICY targets are clamped."""
    return robot.JOINT_LOWER + config.target_margin, robot.JOINT_UPPER - config.target_margin


def fault_limits(config: SupervisorConfig) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) (12,) [rad]: the joint limits ``joint_limit_margin`` inside, past which a measured
    joint faults in POLICY (training's joint_pos bounds end inside them too)."""
    return robot.JOINT_LOWER + config.joint_limit_margin, robot.JOINT_UPPER - config.joint_limit_margin


def near_joint_limit(q: np.ndarray, config: SupervisorConfig) -> np.ndarray:
    """(…, 12) bool: measured joints ``q`` [rad] past ``fault_limits``, the supervisor's joint-limit
    fault in POLICY (and the trainer's termination: one definition)."""
    lo, hi = fault_limits(config)
    return (q < lo) | (q > hi)


def shape_targets(target: np.ndarray, last: np.ndarray | None, lo: np.ndarray, hi: np.ndarray,
                  max_step: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The policy's joint targets (n, 12) [rad] as the drivers receive them, the one definition
    deploy and training share: each joint moved at most ``max_step`` [rad] from ``last`` (the
    previous tick's shaped target; None: no limit), then clamped to [lo, hi]. Returns the shaped
    targets and, per row, whether the rate limit and the clamp changed anything."""
    target = np.asarray(target, dtype=float)
    limited = target if last is None else np.clip(target, last - max_step, last + max_step)
    clamped = np.clip(limited, lo, hi)
    return clamped, (limited != target).any(axis=-1), (clamped != limited).any(axis=-1)


def stand_up_target(stand_from: np.ndarray, pose: np.ndarray, progress: float) -> np.ndarray:
    """The stand-up's joint targets (…, 12) [rad] at ``progress`` ∈ [0, 1]: smoothstep from the
    pose it started in to ``pose`` (unclamped)."""
    s = progress * progress * (3 - 2 * progress)
    return (1 - s) * stand_from + s * pose


def tilt_angle(quat_wxyz: np.ndarray, gravity_nominal: np.ndarray) -> np.ndarray:
    """(n,) [rad] the trunk's tilt from its nominal orientation: the angle between gravity in the
    body frame of quaternions ``quat_wxyz`` (n, 4) and ``gravity_nominal`` (3,), where it points when
    nominal (the tilt fault's measure)."""
    return np.arccos(np.clip(gravity_in_body(quat_wxyz) @ gravity_nominal, -1.0, 1.0))


@dataclass
class Transition:
    tick: int
    t: float
    src: str
    dst: str
    reason: str

    def to_dict(self) -> dict:
        return self.__dict__.copy()


@dataclass
class SafetySupervisor:
    kp: np.ndarray  # (12,) joint gains of the policy (manifest)
    kd: np.ndarray
    default_pose: np.ndarray
    config: SupervisorConfig = field(default_factory=SupervisorConfig)
    locomotion: str = "quadruped"
    """The policy's mode (its manifest's training contract): the nominal orientation the tilt is
    measured from and the height range."""

    def __post_init__(self) -> None:
        if self.locomotion not in NOMINAL_ORIENTATION:
            raise ValueError(f"unknown locomotion mode {self.locomotion!r}; modes are {sorted(NOMINAL_ORIENTATION)}")
        self.gravity_nominal = gravity_in_body(np.array([NOMINAL_ORIENTATION[self.locomotion]]))[0]
        self.height_range = self.config.biped_height_range if self.locomotion == "biped" else self.config.height_range
        """[m] the estimated base height allowed in POLICY: the mode's range."""
        self.mode = Mode.DISABLED
        self.transitions: list[Transition] = []
        self.faults: list[dict] = []
        self.latched = False
        self.put_down = False
        """Damped on request (a stop or the operator's): the robot is being put down, so its tilt is no
        fault (a biped damped falls over) until it stands up again."""
        self._stand_from: np.ndarray | None = None
        self._stand_t0 = 0.0
        self._last_target: np.ndarray | None = None
        self._overruns = 0
        self._estimate_valid_t = 0.0  # s: when the estimate was last valid in POLICY (or POLICY began)
        self.lo, self.hi = target_limits(self.config)
        self.clamped_targets = 0
        self.rate_limited = 0
        self._seen: set[str] = set()

    # --- transitions ---------------------------------------------------------------------------
    def _go(self, mode: Mode, tick: int, t: float, reason: str) -> None:
        if mode != self.mode:
            self.transitions.append(Transition(tick, t, self.mode.name, mode.name, reason))
            self.mode = mode

    def fault(self, tick: int, t: float, fault: Fault) -> None:
        """Go to DAMPING and latch. Each kind is recorded once (with the detail of its first
        occurrence) until ``clear()``; the record carries kind, motors, detail and reason."""
        if fault.kind in self._seen:
            return
        self._seen.add(fault.kind)
        self.faults.append({"tick": tick, "t": t, **fault.to_dict(), "mode": self.mode.name})
        self.latched = True
        if self.mode != Mode.DISABLED:
            self._go(Mode.DAMPING, tick, t, f"fault: {fault.reason}")

    def enable(self, tick: int, t: float) -> None:
        self._go(Mode.DAMPING, tick, t, "start: motors on, damped")

    def stand_up(self, tick: int, t: float, q_now: np.ndarray) -> bool:
        if self.latched or self.mode == Mode.DISABLED:
            return False
        self._stand_from = np.asarray(q_now, float).copy()
        self._stand_t0 = t
        self._go(Mode.STAND_UP, tick, t, "stand up to the default pose")
        self.put_down = False
        return True

    def damp(self, tick: int, t: float, reason: str) -> None:
        """DAMPING on request: the robot is put down (``put_down``)."""
        self._go(Mode.DAMPING, tick, t, reason)
        self.put_down = True

    def disable(self, tick: int, t: float, reason: str) -> None:
        self._go(Mode.DISABLED, tick, t, reason)

    def clear(self) -> None:
        self.latched = False
        self._seen.clear()


    # --- per tick ------------------------------------------------------------------------------
    def check(self, tick: int, t: float, state: RobotState, overrun: bool, estimate=None) -> None:
        """Raise faults for what the reading shows (sensors, limits, timing)."""
        found: list[Fault] = []
        q_finite = bool(np.isfinite(state.q).all())
        if not (q_finite and np.isfinite(state.dq).all()):
            found.append(Fault("non_finite_reading"))
        if state.motor_stale.sum() > self.config.stale_motors_allowed:
            names = tuple(robot.JOINT_NAMES[i] for i in np.flatnonzero(state.motor_stale))
            found.append(Fault("missing_replies", ", ".join(names), names))
        if (state.motor_error > 0).any():
            bad = np.flatnonzero(state.motor_error > 0)
            found.append(Fault("motor_error", ", ".join(f"{robot.JOINT_NAMES[i]}={int(state.motor_error[i])}" for i in bad),
                               tuple(robot.JOINT_NAMES[i] for i in bad)))
        if state.bus_error:
            found.append(Fault("bus_error"))
        if not state.imu_fresh or not np.isfinite(state.quat_wxyz).all():
            found.append(Fault("stale_imu"))
        else:
            tilt = float(tilt_angle(state.quat_wxyz[None], self.gravity_nominal)[0])
            if tilt > self.config.max_tilt and not self.put_down:
                found.append(Fault("tilt", f"beyond {math.degrees(self.config.max_tilt):.0f} deg: "
                                           f"{math.degrees(tilt):.0f} deg"))
        if self.mode == Mode.POLICY and q_finite:
            near = near_joint_limit(state.q, self.config)
            if near.any():
                names = tuple(robot.JOINT_NAMES[i] for i in np.flatnonzero(near))
                found.append(Fault("joint_limit", ", ".join(names), names))
        if estimate is not None and self.mode == Mode.POLICY and not self.config.hung_up:
            if getattr(estimate, "valid", False):
                self._estimate_valid_t = t
                lo, hi = self.height_range
                if not lo <= estimate.height <= hi:  # a valid estimate agrees with the legs' kinematics
                    kin = getattr(estimate, "height_kinematic", math.nan)
                    legs = f", the legs' kinematics {kin:.2f} m" if math.isfinite(kin) else ""
                    found.append(Fault("height", f"[{lo}, {hi}] m: the robot is at {estimate.height:.2f} m (estimate{legs})"))
            elif t - self._estimate_valid_t > self.config.estimate_invalid_s:
                found.append(Fault("estimate_lost", f"for {t - self._estimate_valid_t:.2f} s (the height check needs "
                                                    f"it): {getattr(estimate, 'reason', '') or 'no reason given'}"))
        else:
            self._estimate_valid_t = t
        self._overruns = self._overruns + 1 if overrun else 0
        if self._overruns >= self.config.overrun_streak:
            found.append(Fault("overrun_streak", f"({self.config.overrun_streak} ticks in a row)"))
        if self.mode != Mode.DISABLED:
            for f in found:
                self.fault(tick, t, f)

    def stand_progress(self, t: float) -> float:
        """Fraction of the stand-up done at time t [s]."""
        T = self.config.stand_up_time
        return 1.0 if T <= 0 else min(1.0, (t - self._stand_t0) / T)

    def command(self, tick: int, t: float, state: RobotState, action: np.ndarray | None,
                policy_targets: np.ndarray | None, dt: float) -> JointCommand:
        """The joint command for this tick in the current mode (after ``check``)."""
        if self.mode == Mode.POLICY and action is not None:
            peak = float(np.abs(action).max())  # NaN if any action is NaN
            if not math.isfinite(peak):
                self.fault(tick, t, Fault("non_finite_action"))
            elif peak > self.config.action_bound:
                self.fault(tick, t, Fault("action_range", f"|a| = {peak:.1f}"))
        if self.mode in (Mode.DISABLED, Mode.DAMPING):
            self._last_target = None
            q = state.q if np.isfinite(state.q).all() else self.default_pose
            return JointCommand.damping(self.config.damping_kd, q=q)
        if self.mode == Mode.STAND_UP:
            target = stand_up_target(self._stand_from, self.default_pose, self.stand_progress(t))
            clamped = np.clip(target, self.lo, self.hi)
            self.clamped_targets += bool((clamped != target).any())
        else:
            shaped, rate, clamp = shape_targets(policy_targets, self._last_target, self.lo, self.hi,
                                                self.config.max_target_rate * dt)
            clamped = shaped
            self.rate_limited += bool(rate)
            self.clamped_targets += bool(clamp)
        self._last_target = clamped
        return JointCommand(q=clamped, kp=self.kp.copy(), kd=self.kd.copy())

    def enter_policy(self, tick: int, t: float) -> bool:
        if self.mode == Mode.STAND_UP and self.stand_progress(t) >= 1.0 and not self.latched:
            self._go(Mode.POLICY, tick, t, "stand-up done: policy in control")
            self._estimate_valid_t = t  # the estimate's budget starts with the policy
            return True
        return False
