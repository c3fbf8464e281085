"""MIT Mini Cheetah style motor-driver CAN frames, vectorised over motors.

The layout is the one of Ben Katz' open ``motorcontrol`` firmware (also the
"MIT mode" of T-motor / CubeMars AK drivers).  Classic CAN, 11-bit standard ids.
All values here are in MOTOR space (after any gear/sign mapping, which is not
this module's business).

Units
-----
p   position            rad       16 bit
v   velocity            rad/s     12 bit
kp  position gain       N·m/rad   12 bit
kd  damping gain        N·m·s/rad 12 bit
t   feed-forward torque N·m       12 bit   (reply: measured torque, N·m)

Command, host -> motor, arbitration id = motor id, 8 bytes::

    b0 p[15:8]
    b1 p[7:0]
    b2 v[11:4]
    b3 v[3:0]<<4 | kp[11:8]
    b4 kp[7:0]
    b5 kd[11:4]
    b6 kd[3:0]<<4 | t[11:8]
    b7 t[7:0]

Reply, motor -> host, arbitration id = master id (default 0), 6, 7 or 8 bytes::

    b0 motor id (demultiplex on it: all motors answer on one id)
    b1 p[15:8]
    b2 p[7:0]
    b3 v[11:4]
    b4 v[3:0]<<4 | t[11:8]
    b5 t[7:0]
    b6 temperature, °C, uint8        (newer drivers; optional)
    b7 error code, uint8             (newer drivers; optional)

Mapping (per field, range [lo, hi], n bits)::

    u = int((x - lo) * (2**n - 1) / (hi - lo))     # truncation, as the firmware
    x = u * (hi - lo) / (2**n - 1) + lo

so a round trip loses less than one quantisation step ``(hi - lo) / (2**n - 1)``
(see :func:`quantisation_step`).  Ranges are per motor (:class:`MotorRange`,
:class:`RangeTable`); host and driver must agree on them.

Gotchas (handled here)
----------------------
* The firmware mapping truncates and does NOT clamp: an out-of-range value
  spills into the neighbouring field.  :func:`encode_commands` clamps every
  field to its range and COUNTS each clamp per motor and field in a
  :class:`ClampCounter` (``counter.last`` is the (n, 5) mask of this call).
* A (near) all-maximum command packs to ``FF FF FF FF FF FF FF FC/FD/FE`` and
  would alias enter-motor-mode / exit-motor-mode / set-zero.
  :func:`encode_commands` refuses with :class:`ProtocolError` every command
  whose first 7 bytes are ``FF`` (p, v, kp, kd at their maxima and t in the
  top 1/16 of its range): the three special frames, the all-maximum frame
  ``FF .. FF`` and vendor extras on that prefix.  Non-finite values are
  refused too.
* The reply may carry the previous state and replies can be lost (no
  retransmission, one shared id): callers must tolerate missing replies.
* The driver answers every frame on its id, the three special frames
  included, with the state it held when the frame arrived: the public
  motor-controller firmware (Ben Katz's ``motorcontrol``, ``onMsgReceived``)
  handles enter / exit motor mode, set-zero (``spi.ZeroPosition()``) or a
  command, then always ``pack_reply`` (θ, ω, i_q·K_t of its last control
  cycle) and ``can.write``. So a set-zero reply still reads the old position;
  the next one reads the new zero. Its watchdog (~25 ms without a frame)
  zeroes kp, kd and t (the joint goes limp, not damped).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Mapping, Sequence, Union

import numpy as np

from hound_deploy.errors import HoundInputError

__all__ = [
    "ProtocolError",
    "ENTER_MOTOR_MODE",
    "EXIT_MOTOR_MODE",
    "SET_ZERO",
    "SPECIAL_FRAMES",
    "is_special_frame",
    "FIELDS",
    "BITS",
    "MotorRange",
    "RangeTable",
    "ClampCounter",
    "float_to_uint",
    "uint_to_float",
    "quantisation_step",
    "encode_commands",
    "encode_command",
    "decode_commands",
    "decode_command",
    "encode_replies",
    "encode_reply",
    "Reply",
    "ReplyBatch",
    "decode_reply",
    "decode_replies",
]


class ProtocolError(HoundInputError):
    """A refused command (non-finite, special-frame alias) or a malformed frame."""


#: Special frames of the driver firmware.
ENTER_MOTOR_MODE: bytes = bytes([0xFF] * 7 + [0xFC])
EXIT_MOTOR_MODE: bytes = bytes([0xFF] * 7 + [0xFD])
SET_ZERO: bytes = bytes([0xFF] * 7 + [0xFE])
SPECIAL_FRAMES: dict[bytes, str] = {
    ENTER_MOTOR_MODE: "enter-motor-mode",
    EXIT_MOTOR_MODE: "exit-motor-mode",
    SET_ZERO: "set-zero",
}


def is_special_frame(data: bytes | bytearray | memoryview | np.ndarray) -> bool:
    """True if ``data`` is exactly one of the 8-byte special frames."""
    raw = data.astype(np.uint8).tobytes() if isinstance(data, np.ndarray) else bytes(data)
    return raw in SPECIAL_FRAMES


#: Command field names, in packing order, and their widths in bits.
FIELDS: tuple[str, ...] = ("p", "v", "kp", "kd", "t")
BITS: dict[str, int] = {"p": 16, "v": 12, "kp": 12, "kd": 12, "t": 12}
_FIELD_INDEX = {f: i for i, f in enumerate(FIELDS)}


@dataclass(frozen=True)
class MotorRange:
    """Per-motor field ranges (motor space): p rad, v rad/s, kp N·m/rad, kd N·m·s/rad, t N·m."""

    p_min: float = -12.5
    p_max: float = 12.5
    v_min: float = -65.0
    v_max: float = 65.0
    kp_min: float = 0.0
    kp_max: float = 500.0
    kd_min: float = 0.0
    kd_max: float = 5.0
    t_min: float = -18.0
    t_max: float = 18.0

    def __post_init__(self) -> None:
        for f in fields(self):
            val = getattr(self, f.name)
            if not isinstance(val, (int, float, np.floating, np.integer)) or not math.isfinite(val):
                raise ProtocolError(f"MotorRange.{f.name} must be a finite number, got {val!r}")
        for name in FIELDS:
            lo, hi = self.bounds(name)
            if not lo < hi:
                raise ProtocolError(f"MotorRange: {name}_min ({lo}) must be < {name}_max ({hi})")

    def bounds(self, field: str) -> tuple[float, float]:
        """(lo, hi) of ``field`` in {'p','v','kp','kd','t'}."""
        return float(getattr(self, f"{field}_min")), float(getattr(self, f"{field}_max"))


class RangeTable:
    """Ranges of n motors as numpy arrays: ``lo`` and ``hi`` of shape (n, 5), columns FIELDS.

    Also carries a default :class:`ClampCounter` (``table.clamps``) used by
    :func:`encode_commands` when no counter is passed.
    """

    def __init__(self, ranges: Sequence[MotorRange]):
        ranges = tuple(ranges)
        if not ranges:
            raise ProtocolError("RangeTable needs at least one MotorRange")
        for i, r in enumerate(ranges):
            if not isinstance(r, MotorRange):
                raise ProtocolError(f"RangeTable: entry {i} is {type(r).__name__}, not MotorRange")
        self.ranges: tuple[MotorRange, ...] = ranges
        self.lo = np.array([[r.bounds(f)[0] for f in FIELDS] for r in ranges], dtype=np.float64)
        self.hi = np.array([[r.bounds(f)[1] for f in FIELDS] for r in ranges], dtype=np.float64)
        self.lo.flags.writeable = False
        self.hi.flags.writeable = False
        self.clamps = ClampCounter(len(ranges))

    @classmethod
    def uniform(cls, n: int, rng: MotorRange | None = None) -> "RangeTable":
        """n motors sharing one range (default MotorRange())."""
        return cls([rng or MotorRange()] * n)

    def __len__(self) -> int:
        return len(self.ranges)

    def __getitem__(self, i: int) -> MotorRange:
        return self.ranges[i]

    def field_lo(self, field: str) -> np.ndarray:
        """(n,) lower bounds of ``field``."""
        return self.lo[:, _FIELD_INDEX[field]]

    def field_hi(self, field: str) -> np.ndarray:
        """(n,) upper bounds of ``field``."""
        return self.hi[:, _FIELD_INDEX[field]]

    def __getattr__(self, name: str) -> np.ndarray:
        # p_min, p_max, ..., t_max as (n,) arrays
        if name.endswith("_min") and name[:-4] in _FIELD_INDEX:
            return self.lo[:, _FIELD_INDEX[name[:-4]]]
        if name.endswith("_max") and name[:-4] in _FIELD_INDEX:
            return self.hi[:, _FIELD_INDEX[name[:-4]]]
        raise AttributeError(name)

    def __repr__(self) -> str:
        return f"RangeTable(n={len(self)})"


RangesLike = Union[RangeTable, Sequence[MotorRange], MotorRange]


def _as_table(ranges: RangesLike, n: int) -> RangeTable:
    if isinstance(ranges, RangeTable):
        table = ranges
    elif isinstance(ranges, MotorRange):
        table = RangeTable.uniform(n, ranges)
    else:
        table = RangeTable(ranges)
    if len(table) != n:
        raise ProtocolError(f"{n} motors given but ranges describe {len(table)}")
    return table


class ClampCounter:
    """Counts clamps per motor and field.

    ``counts``: int64 array (n, 5), columns :data:`FIELDS` (p, v, kp, kd, t).
    ``last``: bool array (n, 5), which fields were clamped by the latest update.
    """

    fields: tuple[str, ...] = FIELDS

    def __init__(self, n: int):
        self.counts = np.zeros((n, len(FIELDS)), dtype=np.int64)
        self.last = np.zeros((n, len(FIELDS)), dtype=bool)

    @property
    def n(self) -> int:
        return self.counts.shape[0]

    def update(self, mask: np.ndarray) -> None:
        """Add a (n, 5) bool mask of clamps."""
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != self.counts.shape:
            raise ProtocolError(f"clamp mask shape {mask.shape} != counter shape {self.counts.shape}")
        self.last = mask.copy()
        self.counts += mask

    def count(self, motor: int, field: str) -> int:
        """Clamps so far of ``field`` on motor index ``motor``."""
        return int(self.counts[motor, _FIELD_INDEX[field]])

    @property
    def total(self) -> int:
        return int(self.counts.sum())

    def reset(self) -> None:
        self.counts[:] = 0
        self.last[:] = False

    def as_dict(self) -> dict[str, np.ndarray]:
        """Field name -> (n,) counts."""
        return {f: self.counts[:, i].copy() for i, f in enumerate(FIELDS)}

    def __repr__(self) -> str:
        return f"ClampCounter(n={self.n}, total={self.total})"


# --------------------------------------------------------------------------- mapping


def float_to_uint(x, lo, hi, bits):
    """Clamp x to [lo, hi] and map to an n-bit unsigned integer (truncating, as the firmware).

    Broadcasts; returns an int64 array (a Python int for scalar inputs).  Raw
    primitive: it clamps silently; :func:`encode_commands` counts clamps.
    """
    x = np.asarray(x, dtype=np.float64)
    lo = np.asarray(lo, dtype=np.float64)
    hi = np.asarray(hi, dtype=np.float64)
    bits = np.asarray(bits, dtype=np.int64)
    full = (np.int64(1) << bits) - 1
    xc = np.clip(x, lo, hi)
    u = np.floor((xc - lo) * full / (hi - lo)).astype(np.int64)
    u = np.clip(u, 0, full)
    return int(u) if u.ndim == 0 else u


def uint_to_float(u, lo, hi, bits, centre: bool = False):
    """Map an n-bit unsigned integer back to [lo, hi]: x = u·(hi−lo)/(2ⁿ−1) + lo (the bin's lower
    edge, as the firmware decodes commands), or with ``centre`` the middle of the bin that a
    truncating encoder filled, x = (u + ½)·(hi−lo)/(2ⁿ−1) + lo clipped to [lo, hi] — unbiased for
    replies, whose firmware truncates (the lower edge reads half a step low, e.g. −0.016 rad/s).

    Broadcasts; returns a float64 array (a Python float for scalar inputs).
    """
    u = np.asarray(u, dtype=np.float64)
    lo = np.asarray(lo, dtype=np.float64)
    hi = np.asarray(hi, dtype=np.float64)
    full = (np.int64(1) << np.asarray(bits, dtype=np.int64)).astype(np.float64) - 1.0
    x = (u + (0.5 if centre else 0.0)) * (hi - lo) / full + lo
    if centre:
        x = np.minimum(x, hi)
    return float(x) if x.ndim == 0 else x


def quantisation_step(rng: MotorRange | RangeTable) -> dict[str, float | np.ndarray]:
    """Step (hi−lo)/(2ⁿ−1) per field, in the field's unit (floats, or (n,) arrays for a table)."""
    if isinstance(rng, RangeTable):
        return {f: (rng.hi[:, i] - rng.lo[:, i]) / ((1 << BITS[f]) - 1) for i, f in enumerate(FIELDS)}
    out: dict[str, float | np.ndarray] = {}
    for f in FIELDS:
        lo, hi = rng.bounds(f)
        out[f] = (hi - lo) / ((1 << BITS[f]) - 1)
    return out


# --------------------------------------------------------------------------- commands

_BITS_ROW = np.array([BITS[f] for f in FIELDS], dtype=np.int64)
FIELD_BITS = _BITS_ROW
"""Bits of each command field, FIELDS order (p, v, kp, kd, t)."""
REPLY_FIELDS = _REPLY_COLS = np.array([0, 1, 4])
"""The FIELDS columns a reply carries (p, v, t)."""


def _stack_inputs(values: Sequence, names: Sequence[str]) -> np.ndarray:
    arrs = [np.atleast_1d(np.asarray(v, dtype=np.float64)) for v in values]
    n = arrs[0].shape[0]
    for a, name in zip(arrs, names):
        if a.ndim != 1 or a.shape[0] != n:
            raise ProtocolError(f"field {name}: expected shape ({n},), got {a.shape}")
    x = np.stack(arrs, axis=1)
    bad = ~np.isfinite(x)
    if bad.any():
        m, j = np.argwhere(bad)[0]
        raise ProtocolError(
            f"motor {int(m)} field {names[j]}: non-finite value {x[m, j]!r} refused"
            f" ({int(bad.sum())} non-finite in total)"
        )
    return x


def _special_alias_check(frames: np.ndarray) -> None:
    # Refuse the whole reserved prefix FF x7 (p, v, kp, kd at max, t >= 0xF00):
    # it holds the three special frames, the all-maximum frame FF..FF and the
    # vendor extras some drivers add (e.g. ..FB clear-fault).
    alias = (frames[:, :7] == 0xFF).all(axis=1)
    if alias.any():
        m = int(np.flatnonzero(alias)[0])
        raw = frames[m].tobytes()
        name = SPECIAL_FRAMES.get(raw, "the reserved special-frame prefix FF FF FF FF FF FF FF (all-maximum)")
        raise ProtocolError(
            f"motor {m}: command packs to {raw.hex(' ').upper()}, would alias {name}; refused"
        )


def encode_commands(p, v, kp, kd, t, ranges: RangesLike, clamps: ClampCounter | None = None) -> np.ndarray:
    """Pack n motor commands (motor space; arrays shape (n,)) into an (n, 8) uint8 array.

    Every field is clamped to its range; clamps are added to ``clamps`` (or, if
    None, to the RangeTable's own ``ranges.clamps``); ``counter.last`` holds
    this call's (n, 5) mask.  Raises :class:`ProtocolError` for non-finite
    values (naming motor index and field) and for commands aliasing a special
    frame; nothing is counted when the call raises.
    """
    x = _stack_inputs((p, v, kp, kd, t), FIELDS)
    n = x.shape[0]
    table = _as_table(ranges, n)
    counter = clamps if clamps is not None else table.clamps
    if counter.n != n:
        raise ProtocolError(f"ClampCounter is for {counter.n} motors, command has {n}")
    mask = (x < table.lo) | (x > table.hi)
    u = float_to_uint(x, table.lo, table.hi, _BITS_ROW)
    up, uv, ukp, ukd, ut = (u[:, i] for i in range(5))
    frames = np.empty((n, 8), dtype=np.uint8)
    frames[:, 0] = up >> 8
    frames[:, 1] = up & 0xFF
    frames[:, 2] = uv >> 4
    frames[:, 3] = ((uv & 0xF) << 4) | (ukp >> 8)
    frames[:, 4] = ukp & 0xFF
    frames[:, 5] = ukd >> 4
    frames[:, 6] = ((ukd & 0xF) << 4) | (ut >> 8)
    frames[:, 7] = ut & 0xFF
    _special_alias_check(frames)
    counter.update(mask)
    return frames


def encode_command(p: float, v: float, kp: float, kd: float, t: float, rng: MotorRange,
                   clamps: ClampCounter | None = None) -> bytes:
    """Single-motor :func:`encode_commands`; returns 8 bytes.  Pass a ClampCounter(1) to count clamps."""
    table = RangeTable([rng])
    return encode_commands([p], [v], [kp], [kd], [t], table, clamps).tobytes()


def _as_frames(frames, min_len: int, what: str) -> np.ndarray:
    f = np.asarray(frames)
    if f.ndim != 2 or f.shape[1] < min_len:
        raise ProtocolError(f"{what}: expected frames of shape (n, {min_len}+), got {f.shape}")
    if f.dtype != np.uint8:
        if not np.issubdtype(f.dtype, np.integer) or f.min(initial=0) < 0 or f.max(initial=0) > 255:
            raise ProtocolError(f"{what}: frames must be bytes (uint8)")
        f = f.astype(np.uint8)
    return f


def decode_commands(frames, ranges: RangesLike) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Driver side: (n, 8) uint8 command frames -> (p, v, kp, kd, t), each (n,) float64.

    Special frames are not commands: raises :class:`ProtocolError` if any row is one.
    """
    f = _as_frames(frames, 8, "decode_commands")
    if f.shape[1] != 8:
        raise ProtocolError(f"decode_commands: command frames are 8 bytes, got {f.shape[1]}")
    n = f.shape[0]
    table = _as_table(ranges, n)
    head = (f[:, :7] == 0xFF).all(axis=1)
    special = head & (f[:, 7] >= 0xFC) & (f[:, 7] <= 0xFE)
    if special.any():
        m = int(np.flatnonzero(special)[0])
        raise ProtocolError(f"row {m} is the special frame {SPECIAL_FRAMES[f[m].tobytes()]}, not a command")
    b = f.astype(np.int64)
    u = np.empty((n, 5), dtype=np.int64)
    u[:, 0] = (b[:, 0] << 8) | b[:, 1]
    u[:, 1] = (b[:, 2] << 4) | (b[:, 3] >> 4)
    u[:, 2] = ((b[:, 3] & 0xF) << 8) | b[:, 4]
    u[:, 3] = (b[:, 5] << 4) | (b[:, 6] >> 4)
    u[:, 4] = ((b[:, 6] & 0xF) << 8) | b[:, 7]
    x = uint_to_float(u, table.lo, table.hi, _BITS_ROW)
    return tuple(x[:, i].copy() for i in range(5))  # type: ignore[return-value]


def _u2f(u: int, lo: float, hi: float, bits: int) -> float:
    return u * (hi - lo) / ((1 << bits) - 1) + lo


def _f2u(x: float, lo: float, hi: float, bits: int) -> int:
    full = (1 << bits) - 1
    return min(full, max(0, math.floor((min(max(x, lo), hi) - lo) * full / (hi - lo))))


def decode_command(data: bytes, rng: MotorRange) -> tuple[float, float, float, float, float]:
    """Driver side, one 8-byte command -> (p, v, kp, kd, t) floats (scalar fast path)."""
    b = bytes(data)
    if len(b) != 8:
        raise ProtocolError(f"command frame must be 8 bytes, got {len(b)}")
    if b in SPECIAL_FRAMES:
        raise ProtocolError(f"frame is the special frame {SPECIAL_FRAMES[b]}, not a command")
    r = rng
    return (_u2f((b[0] << 8) | b[1], r.p_min, r.p_max, 16),
            _u2f((b[2] << 4) | (b[3] >> 4), r.v_min, r.v_max, 12),
            _u2f(((b[3] & 0xF) << 8) | b[4], r.kp_min, r.kp_max, 12),
            _u2f((b[5] << 4) | (b[6] >> 4), r.kd_min, r.kd_max, 12),
            _u2f(((b[6] & 0xF) << 8) | b[7], r.t_min, r.t_max, 12))


# --------------------------------------------------------------------------- replies

_REPLY_BITS = _BITS_ROW[_REPLY_COLS]


def encode_replies(motor_ids, p, v, t, ranges: RangesLike, temperature=None, error=None,
                   clamps: ClampCounter | None = None) -> np.ndarray:
    """Driver side: pack n replies -> (n, 6) uint8, or (n, 8) when temperature or error is given.

    motor_ids: (n,) ints 0..255; p rad, v rad/s, t N·m (clamped to range,
    counted in ``clamps`` columns p, v, t if a counter is given); temperature
    °C (rounded, clamped to 0..255; 0 if only error given); error uint8 code
    (0 if only temperature given).
    """
    x = _stack_inputs((p, v, t), ("p", "v", "t"))
    n = x.shape[0]
    table = _as_table(ranges, n)
    ids = np.atleast_1d(np.asarray(motor_ids))
    if ids.shape != (n,) or not np.issubdtype(ids.dtype, np.integer):
        raise ProtocolError(f"motor_ids: expected ({n},) integers, got {ids.shape} {ids.dtype}")
    if ((ids < 0) | (ids > 255)).any():
        raise ProtocolError(f"motor_ids must be 0..255, got {ids[(ids < 0) | (ids > 255)][0]}")
    lo = table.lo[:, _REPLY_COLS]
    hi = table.hi[:, _REPLY_COLS]
    bits = _BITS_ROW[_REPLY_COLS]
    if clamps is not None:
        mask = np.zeros((n, 5), dtype=bool)
        mask[:, _REPLY_COLS] = (x < lo) | (x > hi)
        clamps.update(mask)
    u = float_to_uint(x, lo, hi, bits)
    up, uv, ut = u[:, 0], u[:, 1], u[:, 2]
    extended = temperature is not None or error is not None
    frames = np.zeros((n, 8 if extended else 6), dtype=np.uint8)
    frames[:, 0] = ids
    frames[:, 1] = up >> 8
    frames[:, 2] = up & 0xFF
    frames[:, 3] = uv >> 4
    frames[:, 4] = ((uv & 0xF) << 4) | (ut >> 8)
    frames[:, 5] = ut & 0xFF
    if extended:
        if temperature is not None:
            temp = np.broadcast_to(np.asarray(temperature, dtype=np.float64), (n,))
            if not np.isfinite(temp).all():
                m = int(np.flatnonzero(~np.isfinite(temp))[0])
                raise ProtocolError(f"motor {m} field temperature: non-finite value refused")
            frames[:, 6] = np.clip(np.rint(temp), 0, 255).astype(np.uint8)
        if error is not None:
            err = np.broadcast_to(np.asarray(error), (n,))
            if not np.issubdtype(err.dtype, np.integer) or ((err < 0) | (err > 255)).any():
                raise ProtocolError("error codes must be integers 0..255")
            frames[:, 7] = err.astype(np.uint8)
    return frames


def encode_reply(motor_id: int, p: float, v: float, t: float, rng: MotorRange,
                 temperature: float | None = None, error: int | None = None) -> bytes:
    """Driver side, one reply: 6 bytes, or 8 when temperature or error is given (scalar fast path)."""
    for name, x in (("p", p), ("v", v), ("t", t)):
        if not math.isfinite(x):
            raise ProtocolError(f"reply of motor {motor_id} field {name}: non-finite value {x!r} refused")
    if not 0 <= int(motor_id) <= 255:
        raise ProtocolError(f"motor_ids must be 0..255, got {motor_id}")
    up = _f2u(p, rng.p_min, rng.p_max, 16)
    uv = _f2u(v, rng.v_min, rng.v_max, 12)
    ut = _f2u(t, rng.t_min, rng.t_max, 12)
    out = bytes((int(motor_id), up >> 8, up & 0xFF, uv >> 4, ((uv & 0xF) << 4) | (ut >> 8), ut & 0xFF))
    if temperature is None and error is None:
        return out
    if temperature is not None and not math.isfinite(temperature):
        raise ProtocolError(f"motor {motor_id} field temperature: non-finite value refused")
    if error is not None and not (isinstance(error, (int, np.integer)) and 0 <= error <= 255):
        raise ProtocolError("error codes must be integers 0..255")
    temp = 0 if temperature is None else min(255, max(0, round(temperature)))
    return out + bytes((temp, 0 if error is None else int(error)))


@dataclass
class Reply:
    """Decoded motor reply: position rad, velocity rad/s, torque N·m, temperature °C, error code."""

    motor_id: int
    position: float
    velocity: float
    torque: float
    temperature: float | None = None
    error: int | None = None


@dataclass
class ReplyBatch:
    """Vectorised replies, arrays (n,): temperature NaN and error -1 where the frame lacked them."""

    motor_id: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    torque: np.ndarray
    temperature: np.ndarray
    error: np.ndarray


class ReplyRanges:
    """Per-motor-id ranges of p, v, t for decoding replies, built once: (256,) ``known`` mask and
    (256, 3) ``lo`` / ``hi``, indexed by motor id."""

    def __init__(self, ranges_by_id: Mapping[int, MotorRange]) -> None:
        self.known = np.zeros(256, dtype=bool)
        self.lo = np.zeros((256, 3))
        self.hi = np.ones((256, 3))
        for mid, r in ranges_by_id.items():
            if not 0 <= int(mid) <= 255:
                raise ProtocolError(f"motor id {mid} outside 0..255")
            self.known[mid] = True
            self.lo[mid] = [r.p_min, r.v_min, r.t_min]
            self.hi[mid] = [r.p_max, r.v_max, r.t_max]


def decode_replies(frames, lengths, ranges_by_id: Mapping[int, MotorRange] | ReplyRanges) -> ReplyBatch:
    """Host side, vectorised: (n, 8) uint8 frames (bytes past each length ignored), (n,) lengths;
    ranges by motor id (a ``ReplyRanges`` when called per tick).

    Raises :class:`ProtocolError` for a length not in {6, 7, 8} or an unknown motor id.
    """
    f = _as_frames(frames, 6, "decode_replies")
    n = f.shape[0]
    lengths = np.broadcast_to(np.asarray(lengths, dtype=np.int64), (n,))
    bad = (lengths < 6) | (lengths > 8) | (lengths > f.shape[1])
    if bad.any():
        m = int(np.flatnonzero(bad)[0])
        raise ProtocolError(f"row {m}: reply must be 6, 7 or 8 bytes, got {int(lengths[m])}")
    table = ranges_by_id if isinstance(ranges_by_id, ReplyRanges) else ReplyRanges(ranges_by_id)
    b = f.astype(np.int64)
    ids = b[:, 0]
    if not table.known[ids].all():
        m = int(np.flatnonzero(~table.known[ids])[0])
        raise ProtocolError(f"row {m}: reply from unknown motor id {int(ids[m])}")
    u = np.empty((n, 3), dtype=np.float64)
    u[:, 0] = (b[:, 1] << 8) | b[:, 2]
    u[:, 1] = (b[:, 3] << 4) | (b[:, 4] >> 4)
    u[:, 2] = ((b[:, 4] & 0xF) << 8) | b[:, 5]
    x = uint_to_float(u, table.lo[ids], table.hi[ids], _REPLY_BITS, centre=True)
    if f.shape[1] >= 7:
        temp = np.where(lengths >= 7, b[:, 6], np.nan).astype(np.float64)
    else:
        temp = np.full(n, np.nan)
    err = np.where(lengths >= 8, b[:, 7], -1) if f.shape[1] >= 8 else np.full(n, -1, dtype=np.int64)
    return ReplyBatch(ids, x[:, 0].copy(), x[:, 1].copy(), x[:, 2].copy(), temp, err)


def decode_reply(data: bytes, ranges_by_id: Mapping[int, MotorRange]) -> Reply:
    """Host side, one reply of 6, 7 (temperature) or 8 (temperature, error) bytes -> :class:`Reply`."""
    data = bytes(data)
    if len(data) not in (6, 7, 8):
        raise ProtocolError(f"reply must be 6, 7 or 8 bytes, got {len(data)}")
    mid = data[0]
    rng = ranges_by_id.get(mid)
    if rng is None:
        raise ProtocolError(f"reply from unknown motor id {mid}")
    b = data
    up = (b[1] << 8) | b[2]
    uv = (b[3] << 4) | (b[4] >> 4)
    ut = ((b[4] & 0xF) << 8) | b[5]
    return Reply(
        motor_id=mid,
        position=uint_to_float(up, rng.p_min, rng.p_max, 16, centre=True),
        velocity=uint_to_float(uv, rng.v_min, rng.v_max, 12, centre=True),
        torque=uint_to_float(ut, rng.t_min, rng.t_max, 12, centre=True),
        temperature=float(b[6]) if len(b) >= 7 else None,
        error=int(b[7]) if len(b) >= 8 else None,
    )
