"""HOUND IMU frames on the CAN bus (our own layout, described in hw/dbc/hound.dbc too).

Classic CAN, 11-bit standard ids, 8 data bytes each, all multi-byte values
big-endian (network order, same as the motor frames), signed values two's
complement int16, symmetric range ±32767 (-32768 is never sent).  Default
base id 0x700 (configurable: ``base_id`` .. ``base_id + 2`` must be ≤ 0x7FF).

==========  =========  =====  ==================================================
frame       id         bytes  content
==========  =========  =====  ==================================================
A  QUAT     base + 0   0-1    w   int16, scale 1/32767 (unitless, ±1)
                       2-3    x   int16, scale 1/32767
                       4-5    y   int16, scale 1/32767
                       6-7    z   int16, scale 1/32767
B  GYRO     base + 1   0-1    ωx  int16, LSB = GYRO_RANGE/32767 rad/s
                       2-3    ωy  (GYRO_RANGE = 2000 °/s = 34.9066 rad/s,
                       4-5    ωz   LSB ≈ 1.0653e-3 rad/s)
                       6      seq uint8 sample counter (wraps 255 -> 0)
                       7      status uint8 (bits below)
C  ACCEL    base + 2   0-1    ax  int16, LSB = ACCEL_RANGE/32767 m/s²
                       2-3    ay  (ACCEL_RANGE = 16 g = 156.9064 m/s²,
                       4-5    az   LSB ≈ 4.7886e-3 m/s²)
                       6      seq uint8, same value as in B
                       7      status uint8
==========  =========  =====  ==================================================

Quaternion order is w, x, y, z (scalar first), body -> world, unit norm;
gyro is body-frame angular velocity, accel the body-frame specific force
(gravity included, +9.81 on z at rest, z up).

Status bits (B and C; the decoded sample's status is the OR of both):
bit0 VALID (the IMU's estimate is valid), bit1 SATURATED (a value in that frame
hit its scale limit; set by :func:`encode_imu` when it clips), bit2 STALE (no
new sensor data since the previous sample), bit3 SELFTEST_FAIL; bits 4-7
reserved (0).

Frame A has no room for a counter: the IMU sends A, B, C back to back in that
order (A has the lowest id, so priority order equals sending order), and A
belongs to the B/C pair that follows it.  :class:`ImuDecoder` returns a sample
when A then B and C with equal ``seq`` arrived.  Anything else (wrong length,
foreign id, B/C sequence mismatch, B/C without A, duplicated frame, a new A
while a cycle is incomplete) raises :class:`~hw.protocol.ProtocolError` — the
subclass :class:`ImuSampleLost` where a frame of the cycle is missing, as a lost
frame on the bus leaves it; the decoder has then already dropped the broken
cycle (keeping a new A as the start of the next one), so the bus layer catches,
counts and carries on feeding.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hw.protocol import ProtocolError

__all__ = [
    "DEFAULT_BASE_ID",
    "QUAT_SCALE",
    "GYRO_RANGE",
    "GYRO_LSB",
    "ACCEL_RANGE",
    "ACCEL_LSB",
    "STATUS_VALID",
    "STATUS_SATURATED",
    "STATUS_STALE",
    "STATUS_SELFTEST_FAIL",
    "ImuSample",
    "ImuSampleLost",
    "imu_ids",
    "imu_steps",
    "encode_imu",
    "ImuDecoder",
]

DEFAULT_BASE_ID = 0x700
INT16_FULL = 32767
QUAT_SCALE = 1.0 / INT16_FULL  #: quaternion component per LSB
GYRO_RANGE = 2000.0 * math.pi / 180.0  #: rad/s, ±2000 °/s
GYRO_LSB = GYRO_RANGE / INT16_FULL  #: rad/s per LSB
STANDARD_GRAVITY = 9.80665
ACCEL_RANGE = 16.0 * STANDARD_GRAVITY  #: m/s², ±16 g
ACCEL_LSB = ACCEL_RANGE / INT16_FULL  #: m/s² per LSB

STATUS_VALID = 0x01
STATUS_SATURATED = 0x02
STATUS_STALE = 0x04
STATUS_SELFTEST_FAIL = 0x08

_BE_I16 = np.dtype(">i2")


class ImuSampleLost(ProtocolError):
    """Frames that cannot make a sample because another frame of the cycle is missing (an
    orphan, a duplicate, a sequence mismatch): what a lost frame on the bus looks like, as
    opposed to a frame that is malformed in itself."""


@dataclass(eq=False)
class ImuSample:
    """One IMU sample: quat_wxyz (4,) unit, gyro (3,) rad/s, accel (3,) m/s², seq 0..255, status bits."""

    quat_wxyz: np.ndarray
    gyro: np.ndarray
    accel: np.ndarray
    seq: int = 0
    status: int = STATUS_VALID

    def __post_init__(self) -> None:
        self.quat_wxyz = np.asarray(self.quat_wxyz, dtype=np.float64).reshape(-1)
        self.gyro = np.asarray(self.gyro, dtype=np.float64).reshape(-1)
        self.accel = np.asarray(self.accel, dtype=np.float64).reshape(-1)
        for name, arr, n in (("quat_wxyz", self.quat_wxyz, 4), ("gyro", self.gyro, 3), ("accel", self.accel, 3)):
            if arr.shape != (n,):
                raise ProtocolError(f"ImuSample.{name}: expected shape ({n},), got {arr.shape}")
        if not 0 <= int(self.seq) <= 255:
            raise ProtocolError(f"ImuSample.seq must be 0..255, got {self.seq}")
        if not 0 <= int(self.status) <= 255:
            raise ProtocolError(f"ImuSample.status must be 0..255, got {self.status}")
        self.seq = int(self.seq)
        self.status = int(self.status)


def imu_ids(base_id: int = DEFAULT_BASE_ID) -> tuple[int, int, int]:
    """Arbitration ids (quat, gyro, accel) for ``base_id``."""
    if not 0 <= base_id <= 0x7FF - 2:
        raise ProtocolError(f"IMU base id 0x{base_id:X} leaves no room for 3 standard ids (max 0x7FD)")
    return base_id, base_id + 1, base_id + 2


def imu_steps() -> dict[str, float]:
    """Quantisation step per quantity: quat (unitless), gyro rad/s, accel m/s²."""
    return {"quat": QUAT_SCALE, "gyro": GYRO_LSB, "accel": ACCEL_LSB}


_LSB = np.array([QUAT_SCALE] * 4 + [GYRO_LSB] * 3 + [ACCEL_LSB] * 3)  # quat, gyro, accel per LSB


def encode_imu(sample: ImuSample, base_id: int = DEFAULT_BASE_ID) -> list[tuple[int, bytes]]:
    """Sample -> [(id_A, 8 bytes), (id_B, 8 bytes), (id_C, 8 bytes)] in sending order.

    The quaternion is normalised before packing (zero/non-finite refused);
    gyro/accel saturate at ±32767 LSB and then set STATUS_SATURATED in their frame.
    """
    id_a, id_b, id_c = imu_ids(base_id)
    x = np.concatenate((sample.quat_wxyz, sample.gyro, sample.accel))
    if not np.isfinite(x).all():
        name, v = next((n, v) for n, v in (("quat_wxyz", sample.quat_wxyz), ("gyro", sample.gyro),
                                            ("accel", sample.accel)) if not np.isfinite(v).all())
        raise ProtocolError(f"IMU {name}: non-finite value {v.tolist()} refused")
    norm = float(np.linalg.norm(x[:4]))
    if norm < 1e-6:
        raise ProtocolError(f"IMU quat_wxyz: norm {norm:g} too small to normalise")
    x[:4] /= norm
    raw = np.rint(x / _LSB)
    saturated = np.abs(raw) > INT16_FULL
    data = np.clip(raw, -INT16_FULL, INT16_FULL).astype(_BE_I16).tobytes()
    st_b = sample.status | (STATUS_SATURATED if saturated[4:7].any() else 0)
    st_c = sample.status | (STATUS_SATURATED if saturated[7:].any() else 0)
    return [
        (id_a, data[:8]),
        (id_b, data[8:14] + bytes([sample.seq, st_b])),
        (id_c, data[14:20] + bytes([sample.seq, st_c])),
    ]


class ImuDecoder:
    """Reassembles :class:`ImuSample` from frames fed one by one (see module docstring).

    ``feed`` returns a sample on the frame completing a cycle, else None, and
    raises :class:`ProtocolError` for broken frames/cycles (state already
    recovered: keep feeding).  ``samples`` counts decoded samples and
    ``missed`` the sequence numbers skipped between consecutive samples.
    """

    def __init__(self, base_id: int = DEFAULT_BASE_ID):
        self.base_id = base_id
        self.ids = imu_ids(base_id)
        self.samples = 0
        self.missed = 0
        self.last_seq: int | None = None
        self._reset()

    def _reset(self) -> None:
        self._quat: np.ndarray | None = None
        self._gyro: tuple[int, np.ndarray, int] | None = None
        self._accel: tuple[int, np.ndarray, int] | None = None

    def accepts(self, arbitration_id: int) -> bool:
        """True for this IMU's three ids."""
        return arbitration_id in self.ids

    @property
    def pending(self) -> bool:
        """True while a cycle is partially received."""
        return self._quat is not None or self._gyro is not None or self._accel is not None

    def feed(self, arbitration_id: int, data: bytes) -> ImuSample | None:
        """Feed one frame; returns the sample it completes, or None."""
        if arbitration_id not in self.ids:
            raise ProtocolError(f"IMU decoder: id 0x{arbitration_id:X} is not an IMU frame {self.ids}")
        data = bytes(data)
        if len(data) != 8:
            raise ProtocolError(f"IMU frame 0x{arbitration_id:X}: expected 8 bytes, got {len(data)}")
        kind = self.ids.index(arbitration_id)
        if kind == 0:
            q = np.frombuffer(data, dtype=_BE_I16).astype(np.float64) * QUAT_SCALE
            norm = float(np.linalg.norm(q))
            was_pending = self.pending
            self._reset()
            if norm < 1e-6:
                raise ProtocolError("IMU quaternion frame: zero quaternion")
            self._quat = q / norm
            if was_pending:
                raise ImuSampleLost("IMU: incomplete sample dropped (new quaternion frame before gyro+accel)")
            return None

        vals = np.frombuffer(data[:6], dtype=_BE_I16).astype(np.float64)
        seq, status = data[6], data[7]
        name = "gyro" if kind == 1 else "accel"
        if self._quat is None:
            self._reset()
            raise ImuSampleLost(f"IMU {name} frame seq {seq}: no quaternion frame before it; dropped")
        mine = self._gyro if kind == 1 else self._accel
        other = self._accel if kind == 1 else self._gyro
        if mine is not None:
            self._reset()
            raise ImuSampleLost(f"IMU {name} frame seq {seq}: duplicate within one sample; sample dropped")
        if other is not None and other[0] != seq:
            self._reset()
            raise ImuSampleLost(f"IMU sequence mismatch: {name} seq {seq} vs {other[0]}; sample dropped")
        entry = (seq, vals * (GYRO_LSB if kind == 1 else ACCEL_LSB), status)
        if kind == 1:
            self._gyro = entry
        else:
            self._accel = entry
        if self._gyro is None or self._accel is None:
            return None
        sample = ImuSample(self._quat, self._gyro[1], self._accel[1], seq=seq,
                           status=self._gyro[2] | self._accel[2])
        self._reset()
        if self.last_seq is not None:
            self.missed += (seq - self.last_seq - 1) % 256
        self.last_seq = seq
        self.samples += 1
        return sample
