"""Fidelity models for sim-to-sim evaluation, each switchable and each testable on its own.

- ``MotorRegion``: the motor operating region, a trapezoid in (ω_m, τ_m) per motor:
  |τ_m| ≤ τ_peak and −V_bus ≤ (R/K_t)·τ_m + ω_m/K_v ≤ V_bus (applied in motor space, after the
  transmission). Values are ASSUMED (HOUND's motors are not published).
- ``Delay``: a fixed delay of d steps with optional jitter (±j steps) and dropped frames (the
  previous value is held), for observations and actions.
- ``Quantiser``: the 16/12-bit fields of the CAN frames, exactly the codec's round trip
  (``hw.protocol``).
- ``ImuNoise``: white noise and a random-walk bias on gyro and accelerometer readings.
- ``ReplyFaults``: motor replies late or missing in bursts (held, not fresh; stale by the bus's rule).
- ``EstimatorLag``: the estimator's process falling behind (``LaggingEstimator``: the skipped readings
  propagated, the newest run in full).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from hound_deploy.errors import HoundInputError
from hound_deploy.estimation import Estimate, Estimator
from hound_deploy.gait import GaitState
from hound_deploy.interface import RobotState
from hw import protocol
from hw.miss_budget import MissBudget


class GyroLag:
    """The IMU's gyro output filter: first order, time constant ``tau`` [s] (for motions slower
    than 1/(2π·tau) a lag of ``tau``); stateful, sample by sample at any rate, exact for a reading
    that changes linearly between samples (so its lag is ``tau`` whatever the rate)."""

    def __init__(self, tau: float) -> None:
        self.tau = tau
        self._y: np.ndarray | None = None
        self._x: np.ndarray | None = None

    def __call__(self, x: np.ndarray, dt: float) -> np.ndarray:
        """The filter's outputs (n, 3) for gyro readings ``x`` (n, 3) spaced ``dt`` [s] apart."""
        if self.tau <= 0:
            return x
        a = math.exp(-dt / self.tau)
        c = self.tau / dt * (1.0 - a) if dt > 0 else 1.0
        b_now, b_before = 1.0 - c, c - a  # ẏ = (x − y)/τ over a ramp from the previous reading
        y = np.empty_like(x)
        prev_y, prev_x = (x[0], x[0]) if self._y is None else (self._y, self._x)
        for k in range(len(x)):
            prev_y = a * prev_y + b_now * x[k] + b_before * prev_x
            prev_x = x[k]
            y[k] = prev_y
        self._y, self._x = prev_y.copy(), prev_x.copy()
        return y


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
        self.check(steps, jitter, drop)
        self.steps, self.jitter, self.drop = steps, jitter, drop
        self._buf: deque = deque(maxlen=steps + 1)
        self._rng = np.random.default_rng(seed)
        self._held = None

    @staticmethod
    def check(steps: int, jitter: int, drop: float) -> None:
        """The settings a delay takes (``HoundInputError`` otherwise)."""
        if steps < 0 or jitter < 0 or jitter > steps or not 0 <= drop < 1:
            raise HoundInputError("delay needs steps >= jitter >= 0 and 0 <= drop < 1")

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
        """Motor-space command fields (..., n) each as the drivers parse them (bins' lower edges)."""
        x = np.stack((p, v, kp, kd, t), axis=-1)
        u = protocol.float_to_uint(x, self.lo, self.hi, protocol.FIELD_BITS)
        return tuple(np.moveaxis(protocol.uint_to_float(u, self.lo, self.hi, protocol.FIELD_BITS), -1, 0))

    def reply(self, p, v, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Motor state (..., n) each as the host decodes a reply (bins' centres)."""
        lo, hi, bits = self._reply
        u = protocol.float_to_uint(np.stack((p, v, t), axis=-1), lo, hi, bits)
        x = protocol.uint_to_float(u, lo, hi, bits, centre=True)
        return x[..., 0], x[..., 1], x[..., 2]


class RobotStreams:
    """One random generator per robot, each seeded by its own seed: a robot's draws depend on its
    seed alone, not on the robots batched beside it. The draws of numpy's ``Generator`` (``integers``,
    ``random``, ``normal``) with ``size`` (n, ...): row i from robot i's stream. Each robot's standard
    normals and uniforms are drawn ahead in blocks (``_Ahead``), one generator call per robot per
    block rather than per draw (no per-robot Python on a tick)."""

    def __init__(self, seeds) -> None:
        gens = [np.random.default_rng(int(s)) for s in seeds]
        self._normal = _Ahead([g.standard_normal for g in gens])
        self._uniform = _Ahead([g.random for g in gens])

    def integers(self, low: int, high: int, size) -> np.ndarray:
        """Integers in [low, high), uniform."""
        return low + np.floor(self._uniform.take(size) * (high - low)).astype(np.int64)

    def random(self, size) -> np.ndarray:
        """Floats in [0, 1), uniform."""
        return self._uniform.take(size)

    def normal(self, loc, scale, size) -> np.ndarray:
        return loc + scale * self._normal.take(size)


class _Ahead:
    """Values of one kind drawn ahead per robot: (n, BLOCK) at a time, taken in order."""

    BLOCK = 4096

    def __init__(self, draws: list) -> None:
        self._draws = draws
        self._buf = np.empty((len(draws), 0))
        self._at = 0

    def take(self, size) -> np.ndarray:
        """The next values of every robot, ``size`` (n, ...) with n the robots."""
        size = (int(size),) if np.ndim(size) == 0 else tuple(int(x) for x in size)
        k = math.prod(size[1:])
        if size[0] != len(self._draws):
            raise ValueError(f"draws for {size[0]} robots from the streams of {len(self._draws)}")
        if self._at + k > self._buf.shape[1]:
            block = max(self.BLOCK, k)
            self._buf = np.concatenate((self._buf[:, self._at:], np.array([d(block) for d in self._draws])), axis=1)
            self._at = 0
        out = self._buf[:, self._at:self._at + k]
        self._at += k
        return out.reshape(size)


@dataclass
class ImuNoise:
    """Gaussian noise (std) and random-walk bias (std per √s) on gyro [rad/s] and accel [m/s²], per
    IMU: readings (3,) of one, or (n, 3) of n IMUs (each its own bias, from the first ``apply``;
    ``seeds``: each its own random stream, ``RobotStreams``; else one generator from ``seed``)."""

    gyro_std: float = 0.01
    accel_std: float = 0.05
    gyro_bias_walk: float = 0.002
    accel_bias_walk: float = 0.01
    seed: int = 0
    seeds: tuple[int, ...] | None = None

    def __post_init__(self) -> None:
        self._rng = np.random.default_rng(self.seed) if self.seeds is None else RobotStreams(self.seeds)
        self.gyro_bias: np.ndarray | None = None
        self.accel_bias: np.ndarray | None = None

    def apply(self, gyro: np.ndarray, accel: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        r, shape = self._rng, np.shape(gyro)
        if self.gyro_bias is None:
            self.gyro_bias, self.accel_bias = np.zeros(shape), np.zeros(shape)
        self.gyro_bias += r.normal(0, self.gyro_bias_walk * np.sqrt(dt), shape)
        self.accel_bias += r.normal(0, self.accel_bias_walk * np.sqrt(dt), shape)
        return (gyro + self.gyro_bias + r.normal(0, self.gyro_std, shape),
                accel + self.accel_bias + r.normal(0, self.accel_std, shape))


@dataclass(frozen=True)
class ReplyFaults:
    """Motor replies that miss their window, as a loaded host or bus makes them: each reply late
    (after its exchange's deadline: dropped, the motor's last reading held) with probability
    ``late``; bursts of ``burst_ticks`` exchanges in which ``burst_motors`` motors (picked at
    random) get no reply, starting ``burst_rate`` times per second on average (never sooner than
    ``burst_ticks`` after the last one ended: bursts do not join into one). Staleness follows
    the bus's own rule (``hw.miss_budget.MissBudget``, the hardware config's budgets). The IMU's
    sample is late with probability ``imu_late``: the previous sample is read again, still fresh
    (as on the bus within the IMU's stale limit)."""

    late: float = 0.0
    burst_rate: float = 0.0  # 1/s
    burst_ticks: int = 0
    burst_motors: int = 12
    imu_late: float = 0.0

    def __post_init__(self) -> None:
        if not (0 <= self.late < 1 and self.burst_rate >= 0 and self.burst_ticks >= 0 and 1 <= self.burst_motors <= 12
                and 0 <= self.imu_late < 1):
            raise HoundInputError("reply faults need 0 <= late < 1, burst_rate >= 0, burst_ticks >= 0, "
                                  "1 <= burst_motors <= 12, 0 <= imu_late < 1")


class ReplyFaultModel:
    """``ReplyFaults`` on one robot's readings: ``apply`` once per exchange."""

    def __init__(self, faults: ReplyFaults, budget: MissBudget, period: float, seed: int = 0) -> None:
        self.faults, self.budget, self.period = faults, budget, period
        self._rng = np.random.default_rng(seed)
        self._burst_left = 0  # exchanges left in the burst; negative: the quiet ones after it
        self._burst = np.zeros(budget.consecutive.shape, dtype=bool)
        self._held: tuple[np.ndarray, ...] | None = None
        self._imu: tuple[np.ndarray, ...] | None = None
        self.missed = np.zeros(budget.consecutive.shape, dtype=np.int64)  # replies held so far, per motor
        self.imu_held = 0  # IMU samples read twice so far

    def imu(self, *sample: np.ndarray) -> tuple[np.ndarray, ...]:
        """The IMU sample (quaternion, gyro, accel) as the host reads it: the previous one if late."""
        if self._imu is not None and self._rng.random() < self.faults.imu_late:
            self.imu_held += 1
            return self._imu
        self._imu = sample
        return sample

    def apply(self, *fields: np.ndarray) -> tuple[tuple[np.ndarray, ...], np.ndarray, np.ndarray]:
        """Motor-space reply fields (n,) each → (the fields as the host holds them, fresh (n,),
        stale (n,)): a motor without a reply in time keeps its previous fields."""
        f, rng = self.faults, self._rng
        n = len(fields[0])
        missed = rng.random(n) < f.late
        if self._burst_left == -f.burst_ticks and f.burst_ticks and rng.random() < f.burst_rate * self.period:
            self._burst_left = f.burst_ticks
            self._burst[:] = False
            self._burst[rng.choice(n, f.burst_motors, replace=False)] = True
        if self._burst_left > 0:
            missed |= self._burst
        if self._burst_left > -f.burst_ticks:
            self._burst_left -= 1
        if self._held is None:  # the first exchange: every motor answered (as after start-up)
            missed[:] = False
        else:
            fields = tuple(np.where(missed, h, x) for h, x in zip(self._held, fields))
        self._held = fields
        self.missed += missed
        in_row, lossy = self.budget.update(missed, ~missed)
        return fields, ~missed, in_row | lossy


@dataclass(frozen=True)
class EstimatorLag:
    """The estimator's process falling behind on a loaded host (``ProcessEstimator``): ``rate``
    times per second on average it misses ``readings`` readings in a row (the loop keeps the last
    estimate), then runs the newest one in full; the skipped ones only propagate
    (``Estimator.propagate``), as the process does. ``propagate`` False: their dt is summed into
    the newest reading's instead (one long tick, as after a stall of the loop itself)."""

    rate: float = 0.0  # 1/s
    readings: int = 3
    propagate: bool = True

    def __post_init__(self) -> None:
        if not (self.rate >= 0 and isinstance(self.readings, int) and self.readings >= 1):
            raise HoundInputError("an estimator lag needs rate >= 0 and readings >= 1")


class LaggingEstimator(Estimator):
    """``inner`` behind ``EstimatorLag``, deterministic for a seed (lockstep's stand-in for the
    estimator's own process on a loaded host)."""

    def __init__(self, inner: Estimator, lag: EstimatorLag, seed: int = 0) -> None:
        self.inner, self.lag, self.name = inner, lag, inner.name
        self._rng = np.random.default_rng(seed)
        self._behind, self._dt = 0, 0.0
        self._skipped: list[tuple[RobotState, float]] = []
        self._last: Estimate | None = None

    def reset(self, state: RobotState | None = None) -> None:
        self._behind, self._dt, self._last = 0, 0.0, None
        self._skipped.clear()
        self.inner.reset(state)

    def update(self, state: RobotState, dt: float, gait: GaitState | None = None) -> Estimate:
        if self._last is not None:
            if not self._behind and self._rng.random() < self.lag.rate * dt:
                self._behind = self.lag.readings
            if self._behind:
                self._behind -= 1
                self._skipped.append((state, dt))  # queued, as in the process's socket
                return self._last
        for s, d in self._skipped:  # caught up: the queued readings propagate, the newest runs
            self._dt = self.inner.propagate(s, self._dt + d) if self.lag.propagate else self._dt + d
        self._skipped.clear()
        self._last = self.inner.update(state, self._dt + dt, gait)
        self._dt = 0.0
        return self._last
