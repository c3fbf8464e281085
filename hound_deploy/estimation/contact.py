"""Contact estimation without foot sensors, for the four legs at once.

Three cues per foot, each an evidence value in [−1, 1] (``ContactConfig`` has the numbers):

- **force**: the ground reaction from joint torques, quasi-static: τ = −Jᵀ f for the force f the
  ground exerts on the foot, so f = −(Jᵀ)⁺ τ (damped pseudo-inverse of the leg's 3×3 Jacobian,
  body frame), rotated to the world and its vertical component used; hysteresis: a foot out of
  contact needs ≈ ``force_on`` (90 N), a foot in contact keeps it down to ≈ ``force_off`` (20 N);
- **height**: the foot's height above the lowest foot (kinematics rotated by the IMU);
- **prior**: the gait clock: g_i ≥ 0 → stance expected (stand mode: every foot; no gait: none).

Fusion: logit = Σ wₖ eₖ + bias, probability = sigmoid(logit); the boolean switches on at
``probability_on`` and off at ``probability_off``. The force solve is one 12×12 system for all
legs; the per-leg fusion runs on Python scalars (cheaper than numpy calls on 4-vectors).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg.lapack import dgesv as _gesv

from hound_deploy.gait import GaitState, clock_stance_remaining
from hound_deploy.estimation.base import as_floats
from hound_deploy.estimation.config import ContactConfig

N_LEGS = 4


@dataclass(slots=True)
class ContactEstimate:
    probability: np.ndarray  # (4,)
    contact: np.ndarray  # (4,) bool
    force_z: np.ndarray  # (4,) [N] vertical ground reaction (world z)
    touchdown: np.ndarray  # (4,) bool: contact switched on this tick
    liftoff: np.ndarray  # (4,) bool: contact switched off this tick
    time_in_contact: np.ndarray  # (4,) [s] since touchdown (0 out of contact)
    stance_remaining: np.ndarray  # (4,) fraction of the clock's stance left (1 without a cyclic gait)
    expected_stance_time: float  # [s] the clock's T_st, or the config default without a cyclic gait


def gait_prior(gait: GaitState | None) -> tuple[list[float], list[float], float | None]:
    """(g (4 floats) with +1 in stand mode and 0 without a gait, stance_remaining (4 floats),
    the clock's stance time T_st [s] or None) of the first (usually only) clock in ``gait``.

    stance_remaining: the fraction of the clock's stance (g ≥ 0) still to come; 0 where the clock
    says swing (a foot in contact there is about to lift or off schedule: not trusted).
    """
    if gait is None:
        return [0.0] * N_LEGS, [1.0] * N_LEGS, None
    stand = gait.stand
    if bool(stand[0] if getattr(stand, "ndim", 0) else stand):
        return [1.0] * N_LEGS, [1.0] * N_LEGS, None
    g = gait.g[0] if getattr(gait.g, "ndim", 1) == 2 else gait.g
    offsets = gait.offsets[0] if getattr(gait.offsets, "ndim", 1) == 2 else gait.offsets
    remaining = clock_stance_remaining(np.ravel(gait.phase)[0], as_floats(offsets), np.ravel(gait.stance_fraction)[0])
    return as_floats(g), remaining, float(np.ravel(gait.stance_time)[0])


class ContactEstimator:
    """Per-foot contact probability and boolean; ``update`` once per tick, ``hold`` without data."""

    def __init__(self, config: ContactConfig | None = None, default_stance_time: float = 0.36) -> None:
        self.config = config or ContactConfig()
        self.default_stance_time = default_stance_time
        c = self.config
        self._damping = np.eye(3 * N_LEGS) * c.jacobian_damping ** 2
        # per cue: thresholds, evidence gain, weight; then bias; then the boolean's hysteresis
        self._fusion = ((c.force_on, c.force_off, 1.0 / c.force_width, c.force_weight),
                        (0.5 * (c.height_stance + c.height_swing), -2.0 / (c.height_swing - c.height_stance),
                         c.height_weight),
                        (1.0 / c.prior_saturation, c.prior_weight), c.bias, (c.probability_on, c.probability_off))
        self.reset()

    def reset(self, contact: bool | np.ndarray = True) -> None:
        """Start with every foot in contact (a robot is started standing) unless told otherwise."""
        self.contact = np.broadcast_to(np.asarray(contact, dtype=bool), (N_LEGS,)).copy()
        self.probability = np.where(self.contact, 1.0, 0.0)
        self.time_in_contact = np.where(self.contact, 1e3, 0.0)  # long in contact: fully trusted
        self.force_z = np.zeros(N_LEGS)
        self._last: ContactEstimate | None = None

    def foot_forces_body(self, jacobians: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """Ground reaction on each foot (4, 3) [N], body frame: f = −(Jᵀ)⁺ τ per leg, with the
        damped pseudo-inverse (Jᵀ)⁺ ≈ (J Jᵀ + λ² I)⁻¹ J. The feet's Jacobians (4, 3, 12) stacked
        are a block-diagonal 12×12 (foot i moves with leg i's joints only): one 12×12 solve."""
        jac = np.reshape(jacobians, (3 * N_LEGS, 3 * N_LEGS))
        a = jac @ jac.T
        a += self._damping
        _, _, f, info = _gesv(a, jac @ tau)
        if info:  # not reachable with λ > 0; numpy raises a clear error if it were
            f = np.linalg.solve(a, jac @ tau)
        return np.negative(f.reshape(N_LEGS, 3), out=f.reshape(N_LEGS, 3))

    def update(self, jacobians: np.ndarray, tau: np.ndarray, rot: np.ndarray, foot_height: np.ndarray,
               gait: GaitState | None, dt: float) -> ContactEstimate:
        """jacobians (4, 3, 12) body frame; tau (12,) [N·m]; rot (3, 3) body -> world;
        foot_height (4,) [m] above the ground (or the lowest foot); dt [s]."""
        fz = self.foot_forces_body(jacobians, tau) @ rot[2]  # world vertical component
        g, remaining, clock_stance_time = gait_prior(gait)
        (f_on, f_off, k_f, w_f), (h_mid, k_h, w_h), (k_p, w_p), bias, (p_on, p_off) = self._fusion
        prob, new, tic, td, lo = [], [], [], [], []
        exp = math.exp
        # four legs: Python scalars cost less than a dozen numpy calls on 4-vectors (and conditional
        # expressions less than min / max calls)
        for f, h, gi, was, t in zip(fz.tolist(), foot_height.tolist(), g, self.contact.tolist(),
                                    self.time_in_contact.tolist()):
            # evidence per cue (force, height, prior), clipped to [−1, 1] in the logit
            e_f, e_h, e_p = (f - (f_off if was else f_on)) * k_f, (h - h_mid) * k_h, gi * k_p
            logit = (w_f * (-1.0 if e_f < -1.0 else 1.0 if e_f > 1.0 else e_f)
                     + w_h * (-1.0 if e_h < -1.0 else 1.0 if e_h > 1.0 else e_h)
                     + w_p * (-1.0 if e_p < -1.0 else 1.0 if e_p > 1.0 else e_p) + bias)
            p = 1.0 / (1.0 + exp(-logit))  # |logit| ≤ Σw + |bias|: no overflow
            on = p > p_off if was else p >= p_on
            prob.append(p)
            new.append(on)
            tic.append(t + dt if on and was else 0.0)  # 0 at touchdown and in swing
            td.append(on and not was)
            lo.append(was and not on)
        # one array per dtype, its rows the outputs (new every tick, never changed afterwards)
        self.contact, touchdown, liftoff = np.array((new, td, lo), dtype=bool)
        self.probability, self.time_in_contact, remaining_share = np.array((prob, tic, remaining))
        self.force_z = fz
        stance_time = clock_stance_time if clock_stance_time is not None else self.default_stance_time
        self._last = ContactEstimate(self.probability, self.contact, fz, touchdown, liftoff, self.time_in_contact,
                                     remaining_share, stance_time)
        return self._last

    def hold(self, dt: float) -> ContactEstimate:
        """No usable reading: keep the last contact state (timers advance)."""
        self.time_in_contact = np.where(self.contact, self.time_in_contact + dt, 0.0)
        z = np.zeros(N_LEGS, dtype=bool)
        last = self._last
        return ContactEstimate(self.probability.copy(), self.contact.copy(), self.force_z.copy(), z, z.copy(),
                               self.time_in_contact.copy(),
                               last.stance_remaining if last is not None else np.ones(N_LEGS),
                               last.expected_stance_time if last is not None else self.default_stance_time)


def leg_trust(contact: ContactEstimate, p_low: float, p_high: float, ramp: float) -> np.ndarray:
    """Trust (4,) in each leg's kinematics: contact confidence times the stance ramp.

    Confidence ramps from 0 at ``p_low`` to 1 at ``p_high`` (0 out of contact); the ramp rises over
    the first ``ramp`` fraction of the expected stance time after touchdown and falls over the
    last ``ramp`` fraction of the gait clock's stance (MIT Cheetah's 20 % windows).
    """
    k = 1.0 / (p_high - p_low)
    k_time, k_left = 1.0 / (ramp * contact.expected_stance_time), 1.0 / ramp
    trust = []
    # four legs: Python scalars and conditional expressions cost less than numpy calls on 4-vectors
    # (or min / max calls)
    for p, c, t, r in zip(contact.probability.tolist(), contact.contact.tolist(), contact.time_in_contact.tolist(),
                          contact.stance_remaining.tolist()):
        if c:
            confidence, rise, fall = (p - p_low) * k, t * k_time, r * k_left
            edge = rise if rise < fall else fall  # the nearer of touchdown and expected lift-off
            v = (confidence if confidence < 1.0 else 1.0) * (edge if edge < 1.0 else 1.0)
            trust.append(v if v > 0.0 else 0.0)
        else:
            trust.append(0.0)
    return np.array(trust)
