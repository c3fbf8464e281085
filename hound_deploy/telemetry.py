"""Telemetry: a fixed-size ring of per-tick records, written by the loop, read by other threads.

The loop writes one row per tick into preallocated numpy arrays and then publishes it by
incrementing ``written`` (an int store, atomic under the GIL). Readers keep their own cursor
and copy the rows they have not seen; a reader that falls more than ``capacity`` rows behind
skips ahead (and counts what it lost). The loop never waits for a reader.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

FIELDS: dict[str, int] = {
    # name: width (columns); units in docs/ARCHITECTURE.md § telemetry
    "t": 1, "tick": 1, "state": 1, "period_error": 1, "overrun": 1,
    "t_read": 1, "t_estimate": 1, "t_policy": 1, "t_supervise": 1, "t_write": 1, "t_compute": 1, "t_tick": 1,
    "q": 12, "dq": 12, "tau": 12, "q_target": 12, "quat": 4, "gyro": 3, "command": 3,
    "vel_est": 3, "height_est": 1, "est_valid": 1, "contact_prob": 4, "contact_est": 4,
    "phase": 1, "gait_g": 4, "stand": 1, "vel_true": 3, "height_true": 1, "contact_true": 4,
    "motor_fresh": 12,
}
"""Per-tick record layout: times in s, joints in JOINT_NAMES order; ``gyro`` in the body frame,
``vel_est``/``vel_true`` in the policy's frame (the command's: the body frame for a quadruped, the
biped's turned frame, ``rotations.nominal_frame``); ``quat`` the IMU's body → world."""


CONTACT_SOURCES = {"estimate": "contact_est", "truth": "contact_true"}


def foot_contacts(rows: dict[str, np.ndarray], prefer: str) -> np.ndarray:
    """(n, 4) bool foot contacts from telemetry rows: the ``prefer`` source ('estimate': what the
    robot's estimator decided, as the paper's figures show; 'truth': the simulator's
    ``robot.in_contact``), the other where the preferred one was not logged (NaN), else False."""
    first, second = (rows[CONTACT_SOURCES[k]] for k in
                     (prefer, next(s for s in CONTACT_SOURCES if s != prefer)))
    c = np.where(np.isnan(first), second, first)
    return np.nan_to_num(c, nan=0.0) > 0.5


@dataclass
class TelemetryRing:
    capacity: int = 6000  # 60 s at 100 Hz

    def __post_init__(self) -> None:
        self.data = {k: np.full((self.capacity, w), np.nan) for k, w in FIELDS.items()}
        self.written = 0

    def write(self, row: dict[str, object]) -> None:
        """Store one tick (missing fields are NaN) and publish it."""
        i = self.written % self.capacity
        for k, arr in self.data.items():
            v = row.get(k)
            if v is None:
                arr[i] = np.nan
            else:
                arr[i] = v
        self.written += 1

    def reader(self, fields: tuple[str, ...] | None = None) -> "TelemetryReader":
        """A cursor over the ring; ``fields``: the only fields its polls copy (default all)."""
        return TelemetryReader(self, fields)

    def latest(self, n: int) -> dict[str, np.ndarray]:
        """Copy of the last n rows (oldest first)."""
        end = self.written
        start = max(0, end - min(n, self.capacity - 1))
        return _copy(self, start, end)


def _copy(ring: TelemetryRing, start: int, end: int, fields: tuple[str, ...] | None = None) -> dict[str, np.ndarray]:
    idx = np.arange(start, end) % ring.capacity
    data = ring.data
    return {k: data[k][idx] for k in (data if fields is None else fields)}


class TelemetryReader:
    """A cursor over a ring: ``poll()`` returns the rows written since the last poll."""

    def __init__(self, ring: TelemetryRing, fields: tuple[str, ...] | None = None) -> None:
        self.ring, self.fields = ring, fields
        self.cursor = ring.written
        self.lost = 0

    def poll(self) -> dict[str, np.ndarray]:
        end = self.ring.written
        if end - self.cursor > self.ring.capacity - 1:  # overwritten before we read: skip ahead
            self.lost += end - self.cursor - (self.ring.capacity - 1)
            self.cursor = end - (self.ring.capacity - 1)
        # at most capacity - 1 rows: the row the loop may be writing right now is never among them
        rows = _copy(self.ring, self.cursor, end, self.fields)
        self.cursor = end
        return rows
