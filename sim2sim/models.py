"""Fidelity models for sim-to-sim evaluation, each switchable and each testable on its own.

- ``MotorRegion``: the motor operating region, a trapezoid in (ω_m, τ_m) per motor:
  |τ_m| ≤ τ_peak and −V_bus ≤ (R/K_t)·τ_m + ω_m/K_v ≤ V_bus (applied in motor space, after the
  transmission). Values are ASSUMED (HOUND's motors are not published).
- ``Delay``: a fixed delay of d steps with optional jitter (±j steps) and dropped frames (the
  previous value is held), for observations and actions.
- ``Quantiser``: the 16/12-bit fields of the CAN frames, exactly the codec's round trip
  (``hw.protocol``).
- ``ImuNoise``: white noise and a random-walk bias on gyro and accelerometer readings.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from hound_deploy.errors import HoundInputError
from hw import protocol


@dataclass(frozen=True)
class MotorRegion:
    """Per-kind motor figures (roll, hip, knee); SI units. ASSUMED values."""

    tau_peak: tuple[float, float, float] = (200.0, 200.0, 300.0)  # N·m at the motor (after its gearbox)
    v_bus: float = 48.0  # V
    resistance: tuple[float, float, float] = (0.15, 0.15, 0.15)  # Ω (phase, effective)
    k_t: tuple[float, float, float] = (0.9, 0.9, 1.2)  # N·m/A at the output
    k_v: tuple[float, float, float] = (1.8, 1.8, 1.4)  # rad/s per V at the output

    def __post_init__(self) -> None:
        # per-motor (12,) figures, computed once: bounds() runs at every physics step
        peak, r, kt, kv = (np.tile(np.asarray(x, float), 4) for x in (self.tau_peak, self.resistance, self.k_t, self.k_v))
        object.__setattr__(self, "_peak", peak)
        object.__setattr__(self, "_kt_r", kt / r)
        object.__setattr__(self, "_inv_kv", 1.0 / kv)

    def bounds(self, omega: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Allowed motor torque interval (lo, hi) (12,) at motor speeds ω (12,) [rad/s]."""
        peak, emf = self._peak, omega * self._inv_kv
        lo = np.minimum(np.maximum((-self.v_bus - emf) * self._kt_r, -peak), peak)
        hi = np.minimum(np.maximum((self.v_bus - emf) * self._kt_r, -peak), peak)
        return lo, np.maximum(hi, lo)  # beyond the no-load speed only the current limit is left

    def contains(self, tau: np.ndarray, omega: np.ndarray, tol: float = 1e-9) -> bool:
        """Every motor torque τ (..., 12) lies in the region at its speed ω (..., 12)."""
        lo, hi = self.bounds(omega)
        return bool(((tau >= lo - tol) & (tau <= hi + tol)).all())

    def limit(self, tau: np.ndarray, omega: np.ndarray) -> np.ndarray:
        lo, hi = self.bounds(omega)
        return np.clip(tau, lo, hi)

    def saturation(self, tau: np.ndarray, omega: np.ndarray, tol: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
        """Where motor torques τ (..., 12) at speeds ω are at (or past) the region's edge, as bool
        arrays: (at the current limit |τ| = τ_peak, at the voltage limit, i.e. speed-limited by back-EMF)."""
        lo, hi = self.bounds(omega)
        peak = self._peak
        up, down = tau >= hi - tol, tau <= lo + tol
        current = (up & (hi >= peak - tol)) | (down & (lo <= -peak + tol))
        voltage = (up & (hi < peak - tol)) | (down & (lo > -peak + tol))
        return current, voltage


class Delay:
    """Delay a stream by ``steps`` (± ``jitter``) samples; with probability ``drop`` a sample is
    lost and the last delivered one is held. ``push(x)`` then ``get()`` once per step."""

    def __init__(self, steps: int = 0, jitter: int = 0, drop: float = 0.0, seed: int = 0) -> None:
        if steps < 0 or jitter < 0 or jitter > steps or not 0 <= drop < 1:
            raise HoundInputError("delay needs steps >= jitter >= 0 and 0 <= drop < 1")
        self.steps, self.jitter, self.drop = steps, jitter, drop
        self._buf: deque = deque(maxlen=steps + 1)
        self._rng = np.random.default_rng(seed)
        self._held = None

    def push(self, x) -> None:
        self._buf.append(x)

    def get(self):
        d = self.steps
        if self.jitter:
            d = int(self._rng.integers(self.steps - self.jitter, self.steps + 1))
        idx = max(0, len(self._buf) - 1 - d)
        if self._held is None or self._rng.random() >= self.drop:
            self._held = self._buf[idx]
        return self._held


class Quantiser:
    """The 16/12-bit fields of the CAN frames, through the codec's own mapping (``hw.protocol``
    ``float_to_uint`` then ``uint_to_float``: the frames' bit packing is lossless, so this is the
    frames' round trip without building them), for n motors' ranges."""

    def __init__(self, ranges: protocol.RangeTable) -> None:
        self.lo, self.hi = ranges.lo, ranges.hi  # (n, 5)
        cols = protocol.REPLY_FIELDS
        self._reply = self.lo[:, cols], self.hi[:, cols], protocol.FIELD_BITS[cols]

    def command(self, p, v, kp, kd, t) -> tuple[np.ndarray, ...]:
        """Motor-space command fields (n,) each as the drivers parse them (bins' lower edges)."""
        x = np.stack((p, v, kp, kd, t), axis=1)
        u = protocol.float_to_uint(x, self.lo, self.hi, protocol.FIELD_BITS)
        return tuple(protocol.uint_to_float(u, self.lo, self.hi, protocol.FIELD_BITS).T)

    def reply(self, p, v, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Motor state (n,) each as the host decodes a reply (bins' centres)."""
        lo, hi, bits = self._reply
        u = protocol.float_to_uint(np.stack((p, v, t), axis=1), lo, hi, bits)
        x = protocol.uint_to_float(u, lo, hi, bits, centre=True)
        return x[:, 0], x[:, 1], x[:, 2]


@dataclass
class ImuNoise:
    """Gaussian noise (std) and random-walk bias (std per √s) on gyro [rad/s] and accel [m/s²]."""

    gyro_std: float = 0.01
    accel_std: float = 0.05
    gyro_bias_walk: float = 0.002
    accel_bias_walk: float = 0.01
    seed: int = 0

    def __post_init__(self) -> None:
        self._rng = np.random.default_rng(self.seed)
        self.gyro_bias = np.zeros(3)
        self.accel_bias = np.zeros(3)

    def apply(self, gyro: np.ndarray, accel: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        r = self._rng
        self.gyro_bias += r.normal(0, self.gyro_bias_walk * np.sqrt(dt), 3)
        self.accel_bias += r.normal(0, self.accel_bias_walk * np.sqrt(dt), 3)
        return (gyro + self.gyro_bias + r.normal(0, self.gyro_std, 3),
                accel + self.accel_bias + r.normal(0, self.accel_std, 3))
