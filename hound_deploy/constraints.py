"""The paper's constraints (Table I) by name, and the bounds a policy was trained to keep.

The trainer's barrier reward (``trainer.rewards``) and the dashboard's live margins
(``dashboards.margins``) read the same names and the same bound arithmetic from here; a bundle
carries the bounds its training used in the manifest (``TrainingContract.barriers``), so the
robot's margins are judged against what the policy learned, not against today's task config.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from hound_deploy.errors import HoundInputError

CONSTRAINTS: dict[str, str] = {
    "gait": "f_i (n, 4): gait constraint variable from GaitClock.constraints",
    "foot_clearance": "l_i (n, 4) [m]: foot clearance from GaitClock.constraints",
    "joint_pos": "q - q_nom (n, 12) [rad], bounds per (roll, hip, knee) repeated per leg",
    "body_height_front": "h_F (n, 1) [m]: mean height of the front roll joints above the terrain",
    "body_height_hind": "h_H (n, 1) [m]: mean height of the hind roll joints above the terrain",
    "vel_error_x": "v_x^cmd - v_x (n, 1) [m/s], body frame",
    "vel_error_y": "v_y^cmd - v_y (n, 1) [m/s], body frame",
    "yaw_rate_error": "w_z^cmd - w_z (n, 1) [rad/s], body frame",
    "ang_vel_x": "w_x (n, 1) [rad/s], body frame",
    "ang_vel_y": "w_y (n, 1) [rad/s], body frame",
    "lin_vel_z": "v_z (n, 1) [m/s], body frame",
    "joint_vel": "dq (n, 12) [rad/s]",
}
"""Constraint variables, by the names barrier tables use (shapes for a batch of n)."""


class ConstraintBoundsError(HoundInputError):
    """A manifest's constraint bounds are malformed (the message names the row)."""


def element_bounds(lower, upper, fast: tuple[float, float, float] | None, width: int,
                   speed: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(lower, upper) (width,) of a row's bounds tiled over its variable's elements (per joint
    kind bounds repeat per leg), or (n, width) where the row has ``fast`` bounds (v_x^cmd
    threshold [m/s], lower, upper) and forward commands ``speed`` (n,) are given."""
    lo = np.atleast_1d(np.asarray(lower, dtype=float))
    hi = np.atleast_1d(np.asarray(upper, dtype=float))
    if width % len(lo) or width % len(hi):
        raise HoundInputError(f"{len(lo)} bounds do not divide the variable's {width} elements")
    lo, hi = np.tile(lo, width // len(lo)), np.tile(hi, width // len(hi))
    if fast is not None and speed is not None:
        threshold, fast_lo, fast_hi = fast
        quick = (np.asarray(speed) > threshold)[:, None]
        lo, hi = np.where(quick, fast_lo, lo), np.where(quick, fast_hi, hi)
    return lo, hi


def _floats(v: Any, what: str) -> tuple[float, ...]:
    v = v if isinstance(v, (list, tuple)) else [v]
    if not (v and all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in v)):
        raise ConstraintBoundsError(f"training.barriers: {what} must be finite numbers, got {v!r}")
    return tuple(float(x) for x in v)


@dataclass(frozen=True)
class ConstraintBounds:
    """One trained constraint: ``lower`` ≤ C ≤ ``upper`` (per element, or per joint kind),
    wider above a forward command (``fast``)."""

    name: str
    lower: tuple[float, ...]
    upper: tuple[float, ...]
    fast: tuple[float, float, float] | None = None

    def to_dict(self) -> dict:
        return {"name": self.name, "lower": list(self.lower), "upper": list(self.upper),
                "fast": None if self.fast is None else list(self.fast)}

    @classmethod
    def from_dict(cls, d: Any) -> "ConstraintBounds":
        if not isinstance(d, dict) or d.get("name") not in CONSTRAINTS:
            raise ConstraintBoundsError(f"training.barriers: each row needs a known constraint name "
                                        f"({sorted(CONSTRAINTS)}), got {d!r}"[:300])
        name = d["name"]
        lo, hi = _floats(d.get("lower"), f"{name}.lower"), _floats(d.get("upper"), f"{name}.upper")
        fast = d.get("fast")
        if fast is not None:
            fast = _floats(fast, f"{name}.fast")
            if len(fast) != 3 or fast[1] >= fast[2]:
                raise ConstraintBoundsError(f"training.barriers: {name}.fast must be [speed, lower, upper], "
                                            f"lower < upper; got {list(fast)}")
        if len(lo) != len(hi) or not all(a < b for a, b in zip(lo, hi)):
            raise ConstraintBoundsError(f"training.barriers: {name}: lower must be < upper, got {list(lo)}, {list(hi)}")
        return cls(name, lo, hi, fast)
