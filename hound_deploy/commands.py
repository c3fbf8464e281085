"""Velocity-command schedules: a constant command, or a timed step schedule from a CSV file.

Commands are (v_x, v_y, ω_z) in the body frame [m/s, m/s, rad/s]. A schedule file has a header
``t,vx,vy,wz`` and one row per change; each row holds from its time until the next row.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hound_deploy.errors import HoundInputError


class CommandError(HoundInputError):
    """A command string or schedule file is malformed (the message names the problem)."""


COMMAND_LIMIT = 10.0
"""|v_x|, |v_y| [m/s] and |ω_z| [rad/s] beyond this are not commands for this robot (a typo or an
overflow); a bundle's trained ranges clamp what lies within."""


def _plausible(values) -> bool:
    return all(math.isfinite(v) and abs(v) <= COMMAND_LIMIT for v in np.ravel(values))


def parse_command(text: str) -> tuple[float, float, float]:
    """``"VX,VY,WZ"`` -> floats; CommandError if not three finite numbers."""
    parts = text.split(",")
    try:
        values = tuple(float(p) for p in parts)
    except ValueError:
        raise CommandError(f"bad command {text!r}: expected VX,VY,WZ numbers, e.g. 0.5,0,0") from None
    if len(values) != 3 or not _plausible(values):
        raise CommandError(f"bad command {text!r}: expected three finite numbers VX,VY,WZ within ±{COMMAND_LIMIT:g}")
    return values  # type: ignore[return-value]


@dataclass(frozen=True)
class CommandSchedule:
    times: np.ndarray  # (k,) s, increasing, first 0
    values: np.ndarray  # (k, 3)

    @classmethod
    def constant(cls, command) -> "CommandSchedule":
        return cls(np.zeros(1), np.asarray(command, float).reshape(1, 3))

    @classmethod
    def from_file(cls, path: str | Path) -> "CommandSchedule":
        path = Path(path)
        try:
            rows = list(csv.DictReader(path.read_text(encoding="utf-8").splitlines()))
        except OSError as e:
            raise CommandError(f"{path}: cannot read command file ({e.strerror})") from None
        except UnicodeDecodeError:
            raise CommandError(f"{path}: not a text (UTF-8) CSV file") from None
        if not rows or set(rows[0]) != {"t", "vx", "vy", "wz"}:
            raise CommandError(f"{path}: expected a CSV header t,vx,vy,wz and at least one row")
        try:
            data = np.array([[float(r[k]) for k in ("t", "vx", "vy", "wz")] for r in rows])
        except (TypeError, ValueError):
            raise CommandError(f"{path}: every cell must be a number") from None
        if not np.all(np.isfinite(data)) or np.any(np.diff(data[:, 0]) <= 0) or data[0, 0] < 0:
            raise CommandError(f"{path}: times must be finite, start at >= 0 and increase")
        if not _plausible(data[:, 1:]):
            raise CommandError(f"{path}: commands must be finite and within ±{COMMAND_LIMIT:g}")
        if data[0, 0] > 0:
            data = np.vstack([[0, 0, 0, 0], data])
        return cls(data[:, 0], data[:, 1:])

    def at(self, t: float) -> np.ndarray:
        """Command (3,) in force at time t [s] since the start."""
        return self.values[max(0, int(np.searchsorted(self.times, t, side="right")) - 1)]
