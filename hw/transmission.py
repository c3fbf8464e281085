"""Joint <-> motor mapping: signs, zero offsets and the per-leg hip/knee coupling.

With the 12x12 block-diagonal map M = S · blockdiag(C_leg) (S the signs, C the per-leg coupling
of ``TransmissionConfig``), everything in JOINT_NAMES order:

    motor angle    θ_m = M q + θ_0          q   = M⁻¹ (θ_m − θ_0)
    motor rate     ω_m = M q̇                q̇  = M⁻¹ ω_m
    motor torque   τ_m = M⁻ᵀ τ              τ   = Mᵀ τ_m        (power: τ·q̇ = τ_m·ω_m)

PD gains: drivers run τ_m = k_p,m (θ*_m − θ_m) + k_d,m (ω*_m − ω_m) in motor space, so the joint
stiffness they give is Mᵀ K_m M, with off-diagonal hip/knee terms when the knee is coupled
(``joint_stiffness``). ``gains_to_motor`` sets each motor's gain from its own joint's gain
through the diagonal of M (k_m = k_j / M_ii²), which is exact on the diagonal and round-trips.
"""

from __future__ import annotations

import numpy as np

from hw.config import TransmissionConfig


class Transmission:
    """Vectorised joint <-> motor conversions for the 12 joints (JOINT_NAMES order)."""

    def __init__(self, config: TransmissionConfig | None = None) -> None:
        config = config or TransmissionConfig()
        self.coupling = np.kron(np.eye(4), np.asarray(config.coupling, dtype=float))
        """C (12, 12): the per-leg coupling without signs (unsigned motor angles C q)."""
        m = self.coupling * np.asarray(config.sign, dtype=float)[:, None]
        self.matrix = m
        """M (12, 12): motor = M @ joint (rates); see module docstring."""
        self.inverse = np.linalg.inv(m)
        self.offset = np.asarray(config.offset, dtype=float)
        self._diag2 = np.diag(m) ** 2

    def to_motor_position(self, q: np.ndarray) -> np.ndarray:
        return q @ self.matrix.T + self.offset

    def to_joint_position(self, theta: np.ndarray) -> np.ndarray:
        return (theta - self.offset) @ self.inverse.T

    def to_motor_velocity(self, dq: np.ndarray) -> np.ndarray:
        return dq @ self.matrix.T

    def to_joint_velocity(self, omega: np.ndarray) -> np.ndarray:
        return omega @ self.inverse.T

    def to_motor_torque(self, tau: np.ndarray) -> np.ndarray:
        return tau @ self.inverse  # τ_m = M⁻ᵀ τ

    def to_joint_torque(self, tau_m: np.ndarray) -> np.ndarray:
        return tau_m @ self.matrix  # τ = Mᵀ τ_m

    def gains_to_motor(self, k_joint: np.ndarray) -> np.ndarray:
        """Per-motor gains (12,) from per-joint gains (12,) (kp or kd), through diag(M)."""
        return np.asarray(k_joint, dtype=float) / self._diag2

    def gains_to_joint(self, k_motor: np.ndarray) -> np.ndarray:
        return np.asarray(k_motor, dtype=float) * self._diag2

    def command_to_motor(self, q: np.ndarray, dq: np.ndarray, kp: np.ndarray, kd: np.ndarray,
                         tau: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """A joint command's fields (12,) each → the drivers' (θ*_m, ω*_m, k_p,m, k_d,m, τ_ff,m):
        the one packing of a command, for the CAN robot and the simulators alike."""
        return (self.to_motor_position(q), self.to_motor_velocity(dq), self.gains_to_motor(kp),
                self.gains_to_motor(kd), self.to_motor_torque(tau))

    def joint_stiffness(self, k_motor: np.ndarray) -> np.ndarray:
        """Joint-space gain matrix (12, 12) Mᵀ diag(k_m) M that motor-space PD produces."""
        return self.matrix.T @ (np.asarray(k_motor, dtype=float)[:, None] * self.matrix)
