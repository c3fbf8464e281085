"""Contact estimation without foot sensors, for the four legs at once.

Three cues per foot, each an evidence value in [−1, 1] (``ContactConfig`` has the numbers):

- **force**: the ground reaction from joint torques, quasi-static: τ = −Jᵀ f for the force f the
  ground exerts on the foot, so f = −(Jᵀ)⁺ τ (damped pseudo-inverse of the leg's 3×3 Jacobian,
  body frame), rotated to the world and its vertical component used; hysteresis: a foot out of
  contact needs ≈ ``force_on`` (90 N), a foot in contact keeps it down to ≈ ``force_off`` (20 N);
- **height**: the foot's height above the lowest foot (kinematics rotated by the IMU);
- **prior**: the gait clock: g_i ≥ 0 → stance expected (stand mode: every foot; no gait: none).

Fusion: logit = Σ wₖ eₖ + bias, probability = sigmoid(logit); the boolean switches on at
``probability_on`` and off at ``probability_off``. The force solve (one 3×3 per leg) and the
fusion are compiled (``kernels.contact_fusion``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hound_deploy.gait import GaitState, clock_stance_remaining
from hound_deploy.estimation.base import as_floats
from hound_deploy.estimation.config import ContactConfig
from hound_deploy.estimation import kernels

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
    g = as_floats(g)
    remaining = clock_stance_remaining(np.ravel(gait.phase)[0], as_floats(offsets), np.ravel(gait.stance_fraction)[0])
    # none where the clock says swing (g < 0): a cyclic leg's swing half, a held-up leg at every phase
    remaining = [0.0 if gi < 0.0 else r for gi, r in zip(g, remaining)]
    return g, remaining, float(np.ravel(gait.stance_time)[0])


class ContactEstimator:
    """Per-foot contact probability and boolean; ``update`` once per tick, ``hold`` without data."""

    def __init__(self, config: ContactConfig | None = None, default_stance_time: float = 0.36) -> None:
        self.config = config or ContactConfig()
        self.default_stance_time = default_stance_time
        c = self.config
        self._damping = c.jacobian_damping ** 2
        self._fusion = np.array([c.force_on, c.force_off, 1.0 / c.force_width, c.force_weight,
                                 0.5 * (c.height_stance + c.height_swing), -2.0 / (c.height_swing - c.height_stance),
                                 c.height_weight, 1.0 / c.prior_saturation, c.prior_weight, c.bias,
                                 c.probability_on, c.probability_off])  # kernels.FUSION_PARAMS order
        self.reset()

    def reset(self, contact: bool | np.ndarray = True) -> None:
        """Start with every foot in contact (a robot is started standing) unless told otherwise."""
        self.contact = np.broadcast_to(np.asarray(contact, dtype=bool), (N_LEGS,)).copy()
        self.probability = np.where(self.contact, 1.0, 0.0)
        self.time_in_contact = np.where(self.contact, 1e3, 0.0)  # long in contact: fully trusted
        self.force_z = np.zeros(N_LEGS)
        self._last: ContactEstimate | None = None

    def update(self, jacobians: np.ndarray, tau: np.ndarray, rot: np.ndarray, foot_height: np.ndarray,
               gait: GaitState | None, dt: float) -> ContactEstimate:
        """jacobians (4, 3, 12) body frame; tau (12,) [N·m]; rot (3, 3) body -> world;
        foot_height (4,) [m] above the ground (or the lowest foot); dt [s]. The ground reaction on
        each foot is f = −(Jᵀ)⁺ τ with the damped pseudo-inverse (Jᵀ)⁺ ≈ (J Jᵀ + λ² I)⁻¹ J (foot i
        moves with leg i's joints only: one 3×3 solve per leg)."""
        g, remaining, clock_stance_time = gait_prior(gait)
        values, flags = kernels.contact_fusion(jacobians, np.asarray(tau, dtype=float), rot[2], foot_height, np.array(g),
                                               self.contact, self.time_in_contact, float(dt), self._fusion, self._damping)
        # the rows of new arrays each tick, never changed afterwards
        self.probability, self.time_in_contact, self.force_z = values
        self.contact, touchdown, liftoff = flags
        stance_time = clock_stance_time if clock_stance_time is not None else self.default_stance_time
        self._last = ContactEstimate(self.probability, self.contact, self.force_z, touchdown, liftoff,
                                     self.time_in_contact, np.array(remaining), stance_time)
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
    return kernels.leg_trust(contact.probability, contact.contact, contact.time_in_contact, contact.stance_remaining,
                             p_low, p_high, 1.0 / (ramp * contact.expected_stance_time), 1.0 / ramp)
