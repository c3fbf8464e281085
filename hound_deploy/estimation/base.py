"""The estimator interface, its output, and the input checks and leg measurements all share.

An ``Estimator`` turns one ``RobotState`` per tick into an ``Estimate``::

    est = LinearKalmanEstimator()            # or NaiveEstimator(), or any other Estimator
    est.reset(state)                         # optional: initialise from a first reading
    e = est.update(state, dt, gait)          # gait: GaitState of the gait clock, or None
    if not e.valid: supervisor.flag(e.reason)

Frames: world is the frame of the IMU's orientation (z up); body is the trunk frame. The IMU
quaternion is body -> world, wxyz (RobotState). ``update`` never raises on bad sensor values: a
reading with non-finite or implausible values, a stale IMU or stale motors is not used for the
measurement update; the estimate of that tick is marked invalid with the reason and the
estimator recovers by itself when good readings return.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field

import numpy as np

from hound_deploy.gait import GaitState
from hound_deploy.interface import RobotState
from hound_deploy.rotations import quat_to_rot
from hound_deploy.estimation.config import EstimatorConfig, InputConfig

N_LEGS = 4


@dataclass
class Estimate:
    """One tick's estimate. Its arrays are never changed by the estimator afterwards (safe to keep)."""

    stamp: float
    """The reading's stamp [s]."""
    valid: bool
    """False: do not act on the values (they are held or predicted); ``reason`` says why."""
    reason: str
    """Why the estimate is invalid ('' when valid); several reasons are joined by '; '."""
    velocity_body: np.ndarray
    """(3,) base linear velocity [m/s] in the body frame."""
    velocity_world: np.ndarray
    """(3,) base linear velocity [m/s] in the world frame."""
    position: np.ndarray
    """(3,) base position [m], world frame (x, y drift: dead reckoning)."""
    height: float
    """Base height [m] above the estimated ground plane."""
    contact_probability: np.ndarray
    """(4,) P(foot in contact), LEG_NAMES order."""
    contact: np.ndarray
    """(4,) bool, contact with hysteresis."""
    covariance: np.ndarray | None
    """The estimator's own state covariance (the KF: (21, 21), state layout ``STATE_LAYOUT`` of
    linear_kf), or None when it has none."""
    velocity_covariance: np.ndarray
    """(3, 3) covariance of ``velocity_world`` [(m/s)²]; every estimator provides it."""
    foot_force_z: np.ndarray = field(default_factory=lambda: np.full(N_LEGS, np.nan))
    """(4,) vertical ground reaction force [N] from joint torques (quasi-static)."""
    trust: np.ndarray = field(default_factory=lambda: np.zeros(N_LEGS))
    """(4,) how much each leg's kinematics was trusted this tick (0..1)."""
    height_kinematic: float = float("nan")
    """Base height [m] over the trusted stance feet by this reading's leg kinematics alone (over
    the lowest foot when no leg is trusted); NaN without usable joint readings. A cross-check of
    ``height`` that no filter state can drift."""
    source: str = ""
    """Name of the estimator that produced it."""

    @property
    def velocity_std(self) -> np.ndarray:
        """(3,) standard deviation of the world velocity per axis [m/s]."""
        return np.sqrt(np.maximum(np.diag(self.velocity_covariance), 0.0))


class Estimator(ABC):
    """Proprioceptive base-state estimator: ``reset`` then ``update`` once per tick."""

    name: str = "estimator"

    @abstractmethod
    def reset(self, state: RobotState | None = None) -> None:
        """Forget everything; with a usable ``state``, initialise from it (zero velocity, base
        xy at the origin, height and feet from kinematics), else at the first usable update."""

    @abstractmethod
    def update(self, state: RobotState, dt: float, gait: GaitState | None = None) -> Estimate:
        """Advance by ``dt`` [s] (time since the previous update) with one reading. ``gait``
        (the gait clock's state for this tick; batch of 1) gives the contact prior."""

    def propagate(self, state: RobotState, dt: float) -> float:
        """A reading there is no time to run in full (an estimator process that fell behind runs
        only the newest): advance by ``dt`` [s] with what is cheap of it (the KF: its IMU
        prediction), so the next ``update`` integrates every accelerometer reading. Returns the
        part of ``dt`` not used, which the caller adds to the next call's. Default: none of it."""
        return dt

    def ready(self) -> "Estimator":
        """Wait until it can take readings (an estimator process: until its child answered);
        an in-process estimator is ready at once. Returns itself."""
        return self

    def close(self) -> None:
        """Release what it holds (a process, shared memory); nothing for an in-process estimator."""


# --- input checks ----------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class InputCheck:
    """What of one reading is usable."""

    imu_ok: bool
    motors_ok: bool
    leg_fresh: np.ndarray  # (4,) every motor of the leg answered the last exchange (read-only)
    reasons: tuple[str, ...]
    all_fresh: bool  # leg_fresh.all()

    @property
    def ok(self) -> bool:
        return self.imu_ok and self.motors_ok


def _finite(a, n: int) -> bool:
    try:
        a = np.asarray(a, dtype=float)
    except (TypeError, ValueError):
        return False
    return a.shape == (n,) and bool(np.isfinite(a).all())


_BIG = 1e9
_ALL_FRESH = np.ones(N_LEGS, dtype=bool)
_ALL_FRESH.setflags(write=False)
_ALL_OK = InputCheck(True, True, _ALL_FRESH, (), True)
"""The common case, shared (immutable)."""


def _limits(cfg: InputConfig) -> np.ndarray:
    """Per-value bound on |x| of the packed reading [q, dq, tau, quat, gyro, accel] (46,)."""
    return np.r_[np.full(12, _BIG), np.full(12, cfg.max_joint_velocity), np.full(12, cfg.max_joint_torque),
                 np.full(4, _BIG), np.full(3, cfg.max_gyro), np.full(3, cfg.max_accel)]


_LIMITS_CACHE: dict[int, tuple[InputConfig, np.ndarray]] = {}


def check_inputs(state: RobotState, cfg: InputConfig) -> InputCheck:
    """Validate a reading: finite, plausible, fresh. Never raises on bad values.

    The common case (everything fine) takes one packed comparison; any problem falls through
    to the detailed check that names it.
    """
    cached = _LIMITS_CACHE.get(id(cfg))
    if cached is None or cached[0] is not cfg:
        cached = _LIMITS_CACHE[id(cfg)] = (cfg, _limits(cfg))
    try:
        buf = np.concatenate((state.q, state.dq, state.tau, state.quat_wxyz, state.gyro, state.accel))
        fresh = state.motor_fresh
        if bool(state.imu_fresh) and buf.shape == (46,) and len(state.q) == 12 and len(state.dq) == 12 \
                and len(state.quat_wxyz) == 4 and fresh.shape == (12,) and not np.count_nonzero(state.motor_stale):
            np.abs(buf, out=buf)
            if np.count_nonzero(buf <= cached[1]) == 46:  # NaN compares False
                qv = buf[36:40]
                if abs(float(qv @ qv) - 1.0) <= 2.0 * cfg.max_quat_norm_error:
                    if np.count_nonzero(fresh) == 12:
                        return _ALL_OK
                    leg_fresh = fresh.reshape(N_LEGS, 3).all(axis=1)
                    if cfg.use_unfresh_motors:
                        return InputCheck(True, True, leg_fresh, (), False)
    except (AttributeError, TypeError, ValueError):
        pass
    return _check_inputs_detailed(state, cfg)


def _check_inputs_detailed(state: RobotState, cfg: InputConfig) -> InputCheck:
    reasons: list[str] = []
    imu_ok = True
    if not getattr(state, "imu_fresh", False):
        imu_ok = False
        reasons.append("imu: no fresh sample")
    else:
        bad = [n for n, k in (("quat_wxyz", 4), ("gyro", 3), ("accel", 3)) if not _finite(getattr(state, n, None), k)]
        if bad:
            imu_ok = False
            reasons.append(f"imu: non-finite or missing {', '.join(bad)}")
        else:
            qn = float(np.linalg.norm(state.quat_wxyz))
            if abs(qn - 1.0) > cfg.max_quat_norm_error:
                imu_ok = False
                reasons.append(f"imu: quaternion norm {qn:.3f}")
            if np.abs(state.gyro).max() > cfg.max_gyro or np.abs(state.accel).max() > cfg.max_accel:
                imu_ok = False
                reasons.append("imu: gyro or accel beyond its range")
    motors_ok = True
    bad = [n for n in ("q", "dq", "tau") if not _finite(getattr(state, n, None), 12)]
    if bad:
        motors_ok = False
        reasons.append(f"motors: non-finite or missing {', '.join(bad)}")
    else:
        if np.abs(state.dq).max() > cfg.max_joint_velocity or np.abs(state.tau).max() > cfg.max_joint_torque:
            motors_ok = False
            reasons.append("motors: joint velocity or torque beyond its range")
    try:
        stale = np.asarray(getattr(state, "motor_stale", np.zeros(12, bool)), dtype=bool).reshape(-1)
        fresh = np.asarray(getattr(state, "motor_fresh", np.ones(12, bool)), dtype=bool).reshape(-1)
    except (TypeError, ValueError):
        stale = fresh = np.zeros(0, bool)
    if stale.shape != (12,) or fresh.shape != (12,):
        motors_ok = False
        reasons.append("motors: motor_fresh / motor_stale not (12,)")
        fresh = np.zeros(12, bool)
    elif stale.any():
        motors_ok = False
        reasons.append(f"motors: {int(stale.sum())} stale")
    leg_fresh = fresh.reshape(N_LEGS, 3).all(axis=1)
    if not cfg.use_unfresh_motors and not leg_fresh.all():
        motors_ok = False
        reasons.append("motors: missed replies")
    return InputCheck(imu_ok, motors_ok, leg_fresh, tuple(reasons), bool(leg_fresh.all()))


# --- shared geometry -------------------------------------------------------------------------
def as_floats(a) -> list[float]:
    """A 1-D sequence as Python floats (``tolist`` for a float64 array: no numpy scalars)."""
    return a.tolist() if isinstance(a, np.ndarray) and a.dtype == np.float64 else [float(v) for v in a]


@dataclass(slots=True)
class LegMeasurement:
    """Leg kinematics of one reading (feet in LEG_NAMES order)."""

    rot: np.ndarray  # (3, 3) body -> world (IMU)
    foot_body: np.ndarray  # (4, 3) foot centres relative to the trunk, body frame
    foot_rel_world: np.ndarray  # (4, 3) R · foot_body (foot centre − base, world axes)
    jacobians: np.ndarray  # (4, 3, 12) foot-centre Jacobians, body frame
    velocity_world: np.ndarray  # (4, 3) base velocity implied by each leg if its contact point is still
    rolling_world: np.ndarray  # (4, 3) velocity of each foot centre over the ground then (rolling), world
    foot_height: np.ndarray  # (4,) foot height above the lowest foot [m] (world z)


class LegOdometry:
    """Leg kinematics of each reading (one Pinocchio pass) rotated by the IMU: per leg the base
    velocity that a still contact point implies,

        v_i = −R (J_i q̇ + ω × (r_i + c) + (J_ω,i q̇) × c),   c = −ρ Rᵀ e_z,

    with r_i the foot-sphere centre and J_i, J_ω,i its linear and shank angular Jacobians (body
    frame), ρ the foot radius. A round foot rolls over the ground in stance: its centre moves at
    ω_foot × ρ e_z (≈ 0.07 m/s at 1 m/s) while the material point touching the ground (c below
    the centre) stands still, so that point, not the centre, carries the no-slip constraint;
    the centre itself then moves at −R((J_ω,i q̇ + ω) × c) (``rolling_world``).

    ω is the gyro aligned in time with the joint readings: an IMU whose output lags by
    ``gyro_delay`` (a mean over the control period: half of it) is extrapolated linearly over
    its last two readings, ω ≈ ω_k + (delay / dt)(ω_k − ω_{k−1}); ``reset`` forgets ω_{k−1}.
    """

    def __init__(self, kinematics, foot_radius: float, gyro_delay: float = 0.0) -> None:
        from hound_deploy.estimation import kernels  # numba (and scipy) only where an estimator runs

        self._kernels = kernels
        self.kin = kinematics
        self.foot_radius = float(foot_radius)
        self.gyro_delay = float(gyro_delay)
        self._prev_gyro: list[float] | None = None

    def reset(self) -> None:
        """Forget the previous gyro reading (after a gap in usable readings)."""
        self._prev_gyro = None

    def aligned_gyro(self, gyro: np.ndarray, dt: float | None) -> list[float]:
        """ω [rad/s] (3 floats) at the joints' sampling instant from this and the previous gyro
        reading."""
        g = as_floats(gyro)
        prev, self._prev_gyro = self._prev_gyro, g
        if prev is None or not dt or not self.gyro_delay:
            return g
        k = min(self.gyro_delay / dt, 1.0)
        return [a + k * (a - b) for a, b in zip(g, prev)]

    def measure(self, state: RobotState, dt: float | None = None) -> LegMeasurement:
        """One reading's leg measurement; ``dt`` [s] since the previous one (None: no gyro
        extrapolation).

        Computed in world axes (R (a × b) = R a × R b, and R c = −ρ e_z): with Ω_i = R (J_ω,i q̇ + ω)
        the foot centre rolls at ρ Ω_i × e_z and the base moves at that − R J_i q̇ − (R ω) × (R r_i)."""
        pos, jac = self.kin.foot_frame_kinematics_body(state.q)
        rot = quat_to_rot(state.quat_wxyz)
        w = np.array(self.aligned_gyro(state.gyro, dt))
        legs = self._kernels.leg_odometry(pos, jac, np.asarray(state.dq, dtype=float), rot, w, self.foot_radius)
        return LegMeasurement(rot, pos, legs[:, 0:3], jac[:, :3], legs[:, 3:6], legs[:, 6:9], legs[:, 9])


# --- the baseline ----------------------------------------------------------------------------
class NaiveEstimator(Estimator):
    """The baseline: the mean of the stance legs' velocities (``LegOdometry``), no filter.

    Same inputs, leg odometry, contact estimator and input checks as the KF. Height: mean over stance feet of
    the base height above each foot (plus the foot radius); position: the velocity integrated.
    No stance leg (flight, all feet lifted): the last velocity is held and the estimate is invalid.
    """

    name = "naive"

    def __init__(self, config: EstimatorConfig | None = None, kinematics=None) -> None:
        from hound_deploy.estimation.contact import ContactEstimator
        from hound_deploy.kinematics import Kinematics

        self.config = config or EstimatorConfig()
        self.kin = kinematics or Kinematics()
        self.legs = LegOdometry(self.kin, self.config.foot_radius, self.config.input.gyro_delay)
        self.contact = ContactEstimator(self.config.contact, self.config.kalman.default_stance_time)
        self._sensor_cov = np.eye(3) * self.config.kalman.sensor_velocity
        self.reset()

    def reset(self, state: RobotState | None = None) -> None:
        self.contact.reset()
        self.legs.reset()
        self.velocity = np.zeros(3)
        self.position = np.zeros(3)
        self.height = float("nan")
        self.vcov = np.eye(3) * self.config.kalman.initial_velocity_var
        self._rot = np.eye(3)
        self._stance = np.zeros(N_LEGS)

    def update(self, state: RobotState, dt: float, gait: GaitState | None = None) -> Estimate:
        cfg = self.config
        chk = check_inputs(state, cfg.input)
        reasons = list(chk.reasons)
        try:
            dt = float(dt)
        except (TypeError, ValueError):
            dt = float("nan")
        dt_ok = bool(np.isfinite(dt) and dt > 0)
        if not dt_ok:
            reasons.append(f"bad dt {dt!r}: nothing done")
        elif dt > cfg.input.max_dt:
            reasons.append(f"tick of {dt * 1e3:.0f} ms exceeds {cfg.input.max_dt * 1e3:.0f} ms")
        if chk.ok and dt_ok:
            m = self.legs.measure(state, dt)
            self._rot = m.rot
            c = self.contact.update(m.jacobians, state.tau, m.rot, m.foot_height, gait, dt)
            stance = c.contact & chk.leg_fresh
            self._stance = stance.astype(float)
            n = int(stance.sum())
            if n:
                vs = m.velocity_world[stance]
                self.velocity = vs.mean(axis=0)
                dev = vs - self.velocity
                self.vcov = (dev.T @ dev / n + self._sensor_cov) / n  # (spread of the legs + sensor noise) / n
                self.height = float(cfg.foot_radius - m.foot_rel_world[stance, 2].mean())
            else:
                reasons.append("no stance leg: velocity held")
            self.position = self.position + self.velocity * dt
            if np.isfinite(self.height):
                self.position[2] = cfg.kalman.ground_height + self.height
        elif dt_ok:
            self.contact.hold(dt)
            self.legs.reset()
            if chk.imu_ok:
                self._rot = quat_to_rot(state.quat_wxyz)
            self._stance = np.zeros(N_LEGS)
        c = self.contact
        return Estimate(
            stamp=float(getattr(state, "stamp", np.nan)), valid=bool(not reasons and np.isfinite(self.height)),
            reason="; ".join(reasons) if reasons or np.isfinite(self.height) else "not initialised",
            velocity_body=self._rot.T @ self.velocity, velocity_world=self.velocity.copy(),
            position=self.position.copy(), height=self.height, contact_probability=c.probability.copy(),
            contact=c.contact.copy(), covariance=self.vcov.copy(), velocity_covariance=self.vcov.copy(),
            foot_force_z=c.force_z.copy(), trust=self._stance.copy(), source=self.name)
