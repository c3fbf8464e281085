"""Bus-load arithmetic for classic CAN with 11-bit identifiers.

A data frame of n bytes is 47 + 8n bits on the wire without stuffing (SOF, id, RTR, IDE, r0, DLC,
data, CRC, delimiters, ACK, EOF, 3 bits intermission); bit stuffing adds at most
⌊(34 + 8n − 1) / 4⌋ bits over the stuffed region (SOF to CRC). So an 8-byte frame is 111–135 bits.
"""

from __future__ import annotations

from dataclasses import dataclass

from hound_deploy.errors import HoundInputError


def frame_bits(n_bytes: int, worst_case_stuffing: bool = False) -> int:
    """Bits on the wire of one standard-id data frame carrying n_bytes (0..8)."""
    if not 0 <= n_bytes <= 8:
        raise HoundInputError(f"classic CAN carries 0..8 bytes, not {n_bytes}")
    bits = 47 + 8 * n_bytes
    if worst_case_stuffing:
        bits += (34 + 8 * n_bytes - 1) // 4
    return bits


@dataclass(frozen=True)
class BusLoad:
    frames_per_s: float
    percent_min: float  # no stuffing
    percent_max: float  # worst-case stuffing


def motor_bus_load(rate_hz: float, motors_per_bus: int, reply_bytes: int = 8, bitrate: float = 1e6,
                   imu_frames_per_s: float = 0.0, probe_every: int = 0) -> BusLoad:
    """Load of one bus: per tick one 8-byte command and one reply per motor, plus IMU frames;
    ``probe_every`` > 0: each motor's command twice every that many ticks (``hw.bus`` probes)."""
    exchanges = rate_hz * motors_per_bus * (1 + (1 / probe_every if probe_every else 0))  # per second
    frames = 2 * exchanges + imu_frames_per_s

    def pct(stuff: bool) -> float:
        bits = exchanges * (frame_bits(8, stuff) + frame_bits(reply_bytes, stuff))
        bits += imu_frames_per_s * frame_bits(8, stuff)
        return 100.0 * bits / bitrate

    return BusLoad(frames, pct(False), pct(True))
