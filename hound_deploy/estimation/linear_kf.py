"""The MIT Cheetah linear Kalman filter, on filterpy's ``KalmanFilter``.

State x (21, column): base position p (0:3), base velocity v (3:6), foot positions p_f,i
(6:18, LEG_NAMES order), all in the world frame of the IMU's orientation, and the
accelerometer bias b (18:21, body frame; a random walk, ``KalmanConfig.process_accel_bias``).

Process (dt per tick; a = R·(accel − b) − (0, 0, g), the IMU's world-frame acceleration; R is
the measured orientation, so the model stays linear in x with a time-varying F)::

    p ← p + v dt + ½ a dt²,   v ← v + a dt,   p_f,i ← p_f,i + ṙ_i dt,   b ← b

i.e. u = [R·accel − (0, 0, g), ṙ_1..4] (15) through B, and the columns F[0:3, b] = −½ R dt²,
F[3:6, b] = −R dt. ṙ_i is the foot-sphere centre's velocity over the ground while its contact
point is still (``LegMeasurement.rolling_world``): a round foot rolls ≈ 2 cm over a stance, and a
foot state held still would pull the base back through the base − foot measurement (−0.01 m/s of
forward velocity at 1 m/s). Without the bias state a constant accelerometer bias (or the IMU filter's
tilt error, which looks the same: g·δθ) is integrated into the velocity and only pulled back by
the leg measurements: a standing robot's velocity is off by ≈ b·dt/K (K the velocity gain).

Measurements z (28, column), from one Pinocchio pass rotated by the IMU orientation R
(``LegOdometry``), r_i the foot-sphere centre relative to the trunk (body frame)::

    z[3i:3i+3]     = p − p_f,i = −R r_i                      (every leg)
    z[12+3i:15+3i] = v = −R (J_i q̇ + ω × (r_i + c) + ω_f,i × c)
                                                             (stance legs; blended to v̂ by trust)
    z[24+i]        = p_f,i,z = ground + foot radius          (stance legs; blended by trust)

with c = −ρ Rᵀ e_z the contact point below the foot centre and ω_f,i the shank's angular
velocity relative to the trunk: a rolling round foot's contact point, not its centre, stands
still; ω the gyro aligned with the joint readings.

Each leg's trust t ∈ [0, 1] (contact confidence × the touchdown / lift-off ramp × the slip gate:
a leg whose velocity disagrees with the IMU-propagated one by more than ``slip_gate`` is weighted
down) inflates its foot process noise and its velocity and height measurement noise by
1 + (1 − t)·100 and blends its velocity / height measurement towards the prediction, as in the
Cheetah code. The vertical component of the leg velocity gets ``sensor_velocity_vertical_scale``
times the noise (foot / ground compliance). Noise values: ``KalmanConfig``.

Bad input (``check_inputs``): IMU unusable → predict at constant velocity with extra process
noise, no measurement update; motors unusable → predict with the IMU, no update; either way
the estimate is invalid with the reason, and the filter recovers when readings are good again.
"""

from __future__ import annotations

import math

import numpy as np
from filterpy.kalman import KalmanFilter

from hound_deploy.gait import GaitState
from hound_deploy.interface import RobotState
from hound_deploy.kinematics import Kinematics
from hound_deploy.estimation.base import N_LEGS, Estimate, Estimator, LegOdometry, check_inputs
from hound_deploy.rotations import quat_to_rot
from hound_deploy.estimation.config import EstimatorConfig
from hound_deploy.estimation.contact import ContactEstimator, leg_trust
from hound_deploy.estimation.kernels import KF_PARAMS, kf_measurement_tick

DIM_X, DIM_Z, DIM_U = 21, 28, 15
REACQUIRE_CONTACT = 1.5
"""Legs in contact (summed contact probabilities) for a filter that lost track to start again
from the legs' kinematics (``LinearKalmanEstimator._reacquire``)."""
STATE_LAYOUT = {"position": slice(0, 3), "velocity": slice(3, 6), "feet": slice(6, 18),
                "accel_bias": slice(18, 21)}
"""Where each quantity sits in the KF state (and in ``Estimate.covariance``)."""


def _measurement_matrix() -> np.ndarray:
    h = np.zeros((DIM_Z, DIM_X))
    for i in range(N_LEGS):
        h[3 * i:3 * i + 3, 0:3] = np.eye(3)
        h[3 * i:3 * i + 3, 6 + 3 * i:9 + 3 * i] = -np.eye(3)
        h[12 + 3 * i:15 + 3 * i, 3:6] = np.eye(3)
        h[24 + i, 6 + 3 * i + 2] = 1.0
    return h


class LinearKalmanEstimator(Estimator):
    """MIT Cheetah linear KF + contact fusion behind the ``Estimator`` interface."""

    name = "linear_kf"

    def __init__(self, config: EstimatorConfig | None = None, kinematics: Kinematics | None = None) -> None:
        self.config = config or EstimatorConfig()
        self.kin = kinematics or Kinematics()
        k = self.config.kalman
        self.legs = LegOdometry(self.kin, self.config.foot_radius, self.config.input.gyro_delay)
        self.contact = ContactEstimator(self.config.contact, k.default_stance_time)
        self.kf = KalmanFilter(dim_x=DIM_X, dim_z=DIM_Z, dim_u=DIM_U)
        self.kf.H = self._H = _measurement_matrix()
        self.kf.Q = np.zeros((DIM_X, DIM_X))
        self.kf.R = np.diag(np.full(DIM_Z, k.sensor_position))
        # preallocated inputs and diagonal views written in place (kf_measurement_tick writes Q's feet and R)
        q = self.kf.Q.reshape(-1)[::DIM_X + 1]  # diagonal views
        self._q_pos, self._q_vel, self._q_feet, self._q_bias = q[0:3], q[3:6], q[6:18].reshape(N_LEGS, 3), q[18:21]
        self._r_vel_axes = k.sensor_velocity * np.array([1.0, 1.0, k.sensor_velocity_vertical_scale])
        self._params = np.zeros(KF_PARAMS)  # kf_measurement_tick's (dt and q_foot set with dt)
        self._params[1:3] = k.slip_gate, k.untrusted_scale
        self._params[4:7] = k.sensor_position if k.inflate_position_noise else -1.0, k.sensor_foot_height, \
            k.ground_height + self.config.foot_radius
        self._u = np.zeros((DIM_U, 1))  # [world acceleration (3), foot-centre rolling velocities (12)]
        self._u_accel, self._u_roll = self._u[0:3, 0], self._u[3:15, 0].reshape(N_LEGS, 3)
        self._gravity = np.array([0.0, 0.0, k.gravity])
        self._foot_ground = k.ground_height + self.config.foot_radius  # foot-centre height in stance
        self._dt = None
        self.reset()

    # --- lifecycle ----------------------------------------------------------------------------
    def reset(self, state: RobotState | None = None) -> None:
        self.initialised = False
        self.kf.x = np.zeros((DIM_X, 1))
        self.kf.P = np.eye(DIM_X)
        self.contact.reset()
        self.legs.reset()
        self._rot = np.eye(3)
        self._ground = self.config.kalman.ground_height
        self._trust = np.zeros(N_LEGS)
        self._height_kin = math.nan
        self._last: Estimate | None = None
        if state is not None and check_inputs(state, self.config.input).ok:
            self._initialise(state)

    def _initialise(self, state: RobotState) -> None:
        """Zero velocity, base xy at the origin, every foot on the ground."""
        k = self.config.kalman
        m = self.legs.measure(state)
        x = np.zeros((DIM_X, 1))
        x[2, 0] = self._foot_ground - m.foot_rel_world[:, 2].mean()
        x[6:18, 0] = (x[0:3, 0] + m.foot_rel_world).reshape(-1)
        self.kf.x = x
        self.kf.P = np.diag(self._initial_variances())
        self._rot = m.rot
        self._ground = k.ground_height
        self.contact.reset()
        self.initialised = True

    def _initial_variances(self) -> np.ndarray:
        """(21,) the state's variances at a reset, STATE_LAYOUT order."""
        k = self.config.kalman
        return np.r_[np.full(3, k.initial_position_var), np.full(3, k.initial_velocity_var),
                     np.full(12, k.initial_position_var), np.full(3, k.initial_accel_bias_var)]

    def _set_dt(self, dt: float) -> None:
        """The parts of F, B and Q that depend on dt only (the bias columns of F are set per tick).
        The accelerometer reading is integrated over its own span s = min(dt, accel_span), the
        newest part of the tick; the rest (dt − s) adds unknown acceleration to Q_v."""
        k, kf = self.config.kalman, self.kf
        span = min(dt, k.accel_span)
        kf.F = np.eye(DIM_X)
        kf.F[0:3, 3:6] = dt * np.eye(3)
        self._f_bias = kf.F[0:6, 18:21].reshape(2, 3, 3)  # view: −½ R s² (position), −R s (velocity)
        self._f_bias_dt = np.array([-0.5 * span * span, -span]).reshape(2, 1, 1)
        kf.B = np.zeros((DIM_X, DIM_U))
        kf.B[0:3, 0:3] = 0.5 * span * span * np.eye(3)
        kf.B[3:6, 0:3] = span * np.eye(3)
        kf.B[6:18, 3:15] = dt * np.eye(12)
        self._q_pos[:] = dt / 20.0 * k.process_position
        q_vel = dt * 9.8 / 20.0 * k.process_velocity
        self._q_vel[:] = self._q_vel_nominal = q_vel + (k.outage_accel_std * (dt - span)) ** 2
        self._imu_outage = False
        self._q_vel_outage = q_vel + (k.outage_accel_std * dt) ** 2
        self._q_foot = dt * k.process_foot
        self._params[0], self._params[3] = dt, self._q_foot
        self._q_bias[:] = dt * k.process_accel_bias
        self._dt = dt

    # --- one tick -----------------------------------------------------------------------------
    def update(self, state: RobotState, dt: float, gait: GaitState | None = None) -> Estimate:
        cfg, k = self.config, self.config.kalman
        chk = check_inputs(state, cfg.input)
        reasons = list(chk.reasons)
        stamp = float(getattr(state, "stamp", np.nan))
        try:
            dt = float(dt)
        except (TypeError, ValueError):
            dt = float("nan")
        if not (dt > 0 and math.isfinite(dt)):
            return self._held(stamp, reasons + [f"bad dt {dt!r}: nothing done"])
        if not self.initialised:
            if not chk.ok:
                return self._held(stamp, ["not initialised (waiting for a usable reading)"] + reasons)
            self._initialise(state)  # then this reading's update as usual (consistent with it)
        kf = self.kf
        if dt != self._dt:
            self._set_dt(dt)

        # process input: u = R·accel − g and the bias columns of F, or constant velocity
        if chk.imu_ok:
            if chk.motors_ok:
                m = self.legs.measure(state, dt)
                rot = m.rot
            else:
                m, rot = None, quat_to_rot(state.quat_wxyz)
            self._imu_input(rot, state.accel)
        else:  # the accelerometer (and its bias) is not used
            m, rot = None, self._rot
            self._q_vel[:] = self._q_vel_outage
            self._imu_outage = True
            self._u_accel[:] = 0.0
            self._f_bias[:] = 0.0

        # leg trust (contact confidence × stance ramp × slip gate), predict, update: kernels.kf_measurement_tick
        if m is not None:
            self._u_roll[:] = m.rolling_world
            contact = self.contact.update(m.jacobians, state.tau, rot, m.foot_height, gait, dt)
            trust = leg_trust(contact, k.trust_probability_low, k.trust_probability_high, k.trust_ramp)
            if not chk.all_fresh:
                trust *= chk.leg_fresh
            try:
                kf.x, kf.P, trust, _ = kf_measurement_tick(kf.x, kf.P, kf.F, kf.B, self._u, kf.Q, self._H, kf.R,
                                                           trust, m.foot_rel_world, m.velocity_world,
                                                           self._r_vel_axes, self._params)
            except np.linalg.LinAlgError:  # S not positive definite: a corrupt covariance, reset below
                kf.x = np.full((DIM_X, 1), np.nan)
        else:  # no leg measurement: the prediction alone, every foot untrusted
            self._u_roll[:] = 0.0
            self.contact.hold(dt)
            self.legs.reset()
            trust = np.zeros(N_LEGS)
            self._q_feet[:] = (1.0 + k.untrusted_scale) * self._q_foot
            kf.predict(u=self._u)
        self._rot, self._trust = rot, trust
        ts = trust.tolist()

        x = kf.x
        if x.shape != (DIM_X, 1) or not math.isfinite(float(x.sum()) + float(kf.P.sum())):
            reasons.append(f"filter reset: {'non-finite' if x.shape == (DIM_X, 1) else 'mis-shaped'} state")
            if chk.ok:
                self._initialise(state)
            else:
                self.initialised = False
        if dt > cfg.input.max_dt:
            reasons.append(f"tick of {dt * 1e3:.0f} ms exceeds {cfg.input.max_dt * 1e3:.0f} ms")
        s = sum(ts)
        if s > 0.5:  # the ground under the trusted feet
            self._ground = sum(t * z for t, z in zip(ts, kf.x[8:18:3, 0].tolist())) / s - cfg.foot_radius
        self._height_kin = math.nan if m is None else self._kinematic_height(m.foot_rel_world[:, 2].tolist(), ts, s)
        if m is not None and self.initialised and abs(float(kf.x[2, 0]) - self._ground - self._height_kin) \
                > k.height_consistency:
            self._reacquire(m, reasons)
        return self._estimate(stamp, reasons)

    def _reacquire(self, m, reasons: list[str]) -> None:
        """The filter lost track (its height and the legs' kinematics disagree by more than
        ``height_consistency``): where the contact estimator has the robot on its feet (its contact
        probabilities sum to ``REACQUIRE_CONTACT`` legs or more), the vertical position, the feet and
        the velocity start again from the legs: the base at the contact-weighted kinematic height
        over the ground, every foot where the kinematics put it, the velocity the contact-weighted
        legs' velocity; their covariance as at a reset. This tick's estimate is invalid with the
        reason; a robot off the ground (lifted, falling) is left invalid, not re-anchored."""
        kf = self.kf
        w = self.contact.probability
        total = float(w.sum())
        if total < REACQUIRE_CONTACT:
            return
        before = float(kf.x[2, 0]) - self._ground
        height = self.config.foot_radius - float(w @ m.foot_rel_world[:, 2]) / total
        x = kf.x.copy()
        x[2, 0] = self._ground + height
        x[3:6, 0] = w @ m.velocity_world / total
        x[6:18, 0] = (x[0:3, 0] + m.foot_rel_world).reshape(-1)
        kf.x = x
        p = kf.P.copy()  # the accelerometer bias keeps what it learned
        p[:18, :] = 0.0
        p[:, :18] = 0.0
        p[:18, :18] = np.diag(self._initial_variances()[:18])
        kf.P = p
        self._height_kin = height
        reasons.append(f"the filter lost track (height {before:.2f} m, the legs' kinematics {height:.2f} m): "
                       "position, feet and velocity re-acquired from the legs")

    def _kinematic_height(self, feet_z: list[float], trust: list[float], total: float) -> float:
        """Base height [m] over the trusted feet (the lowest foot when fewer than half a leg is
        trusted) from the leg kinematics alone; ``feet_z`` (4,) foot centre − base, world z."""
        if total > 0.5:
            return self.config.foot_radius - sum(t * z for t, z in zip(trust, feet_z)) / total
        return self.config.foot_radius - min(feet_z)

    def _imu_input(self, rot: np.ndarray, accel: np.ndarray) -> None:
        """u's world acceleration R·accel − g and F's bias columns from one IMU reading."""
        if self._imu_outage:
            self._q_vel[:] = self._q_vel_nominal
            self._imu_outage = False
        np.subtract(rot @ accel, self._gravity, out=self._u_accel)
        np.multiply(rot, self._f_bias_dt, out=self._f_bias)

    def propagate(self, state: RobotState, dt: float) -> float:
        """The KF prediction with this reading's IMU (no leg measurement; the feet held, their
        process noise as last trusted): a skipped reading's acceleration is integrated, not lost.
        A reading without a usable IMU, or before the filter started, leaves its dt to the next call."""
        try:
            dt = float(dt)
        except (TypeError, ValueError):
            return 0.0
        if not (self.initialised and dt > 0 and math.isfinite(dt)) or not check_inputs(state, self.config.input).imu_ok:
            return dt if math.isfinite(dt) and dt > 0 else 0.0
        if dt != self._dt:
            self._set_dt(dt)
        self._imu_input(quat_to_rot(state.quat_wxyz), state.accel)
        self._u_roll[:] = 0.0
        self.kf.predict(u=self._u)
        return 0.0

    # --- outputs ------------------------------------------------------------------------------
    @property
    def accel_bias(self) -> np.ndarray:
        """(3,) estimated accelerometer bias [m/s²], body frame (what the reading adds)."""
        return self.kf.x[18:21, 0].copy()

    @property
    def foot_positions(self) -> np.ndarray:
        """(4, 3) foot-centre positions in the state [m], world frame."""
        return self.kf.x[6:18, 0].reshape(N_LEGS, 3).copy()

    def _estimate(self, stamp: float, reasons: list[str]) -> Estimate:
        x, p = self.kf.x[:, 0], self.kf.P  # filterpy makes new x, P arrays each step: no copy needed
        vcov = p[3:6, 3:6].copy()
        std = math.sqrt(max(vcov[0, 0], vcov[1, 1], 0.0))  # horizontal: KalmanConfig.max_velocity_std
        reasons = list(reasons)
        k = self.config.kalman
        if self.initialised and std > k.max_velocity_std:
            reasons.append(f"horizontal velocity std {std:.2f} m/s exceeds {k.max_velocity_std} m/s")
        height, h_kin = float(x[2] - self._ground), self._height_kin
        if self.initialised and abs(height - h_kin) > k.height_consistency:  # NaN: no joint readings, no check
            reasons.append(f"height estimate {height:.2f} m disagrees with the legs' kinematics ({h_kin:.2f} m) "
                           f"by more than {k.height_consistency} m: the filter lost track")
        pv = x[0:6].copy()
        v = pv[3:6]
        c = self.contact
        # the contact estimator's and the trust arrays are new every tick and never changed after
        self._last = Estimate(
            stamp=stamp, valid=self.initialised and not reasons, reason="; ".join(reasons),
            velocity_body=self._rot.T @ v, velocity_world=v, position=pv[0:3],
            height=height, contact_probability=c.probability,
            contact=c.contact.copy(), covariance=p, velocity_covariance=vcov,
            foot_force_z=c.force_z, trust=self._trust, height_kinematic=h_kin, source=self.name)
        return self._last

    def _held(self, stamp: float, reasons: list[str]) -> Estimate:
        """Nothing changes this tick: the last values, marked invalid."""
        if self._last is None or not self.initialised:
            z3 = np.zeros(3)
            c = self.contact
            return Estimate(stamp, False, "; ".join(reasons), z3, z3.copy(), z3.copy(), float("nan"),
                            c.probability.copy(), c.contact.copy(), self.kf.P.copy(), self.kf.P[3:6, 3:6].copy(),
                            source=self.name)
        e = self._estimate(stamp, reasons)
        return e
