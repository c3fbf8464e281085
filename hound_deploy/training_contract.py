"""What training assumed about the robot, carried in the bundle's manifest (``training``).

A policy transfers only if the robot does what training simulated. The trainer writes these
assumptions into the manifest; ``hound-deploy`` compares them with the robot's config (a
different transmission is refused unless accepted: ``hw.contract``), clamps commands to the
trained ranges, and sim2sim's training-like fidelity takes its latency from here::

    command_ranges        {"vx": [lo, hi] m/s, "vy": [lo, hi] m/s, "wz": [lo, hi] rad/s} (None: any)
    transmission          {"coupling": 3x3 per leg [roll, hip, knee], "sign": (12,)}: joint → motor
    actuation             "motor_pd": the drivers' PD in motor space through the transmission
    action_latency_s      [lo, hi]: the command-to-servo latency range training randomised
    joint_reading_age_s   [lo, hi]: how old the joint readings the policy observed were (the deploy
                          loop's are about one control period old); absent: fresh (bundles before it)
    contact               {"definition": "cfrc_ext", "force_n": 1.0}: ``robot.in_contact``
    mode                  "quadruped" | "biped"
    nominal_orientation   (4,) wxyz: the trunk orientation the policy stands in
    target_shaping        {"max_target_rate": rad/s, "target_margin": rad}: ``supervisor.shape_targets``
    barriers              [{"name", "lower", "upper", "fast"}, ...]: the constraint bounds training kept
                          (``constraints.ConstraintBounds``; absent in bundles exported before it)
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from hound_deploy.constraints import ConstraintBounds, ConstraintBoundsError
from hound_deploy.errors import HoundInputError

COMMAND_AXES = ("vx", "vy", "wz")
ACTUATIONS = ("motor_pd",)
NOMINAL_ORIENTATION = {"quadruped": (1.0, 0.0, 0.0, 0.0),
                       "biped": (math.sqrt(0.5), 0.0, -math.sqrt(0.5), 0.0)}
"""Trunk orientation (wxyz) a policy of each mode stands in: level; the biped pitched 90° nose up."""
MODES = tuple(NOMINAL_ORIENTATION)
CONTACT_DEFINITION = "cfrc_ext"


class ContractError(HoundInputError):
    """A manifest's ``training`` section is malformed (its message names the field)."""


def _pair(v: Any, what: str) -> tuple[float, float]:
    if not (isinstance(v, (list, tuple)) and len(v) == 2 and all(
            isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in v) and v[0] <= v[1]):
        raise ContractError(f"training.{what} must be [low, high] finite numbers, low <= high; got {v!r}")
    return float(v[0]), float(v[1])


def _numbers(v: Any, n: int, what: str) -> tuple[float, ...]:
    if not (isinstance(v, (list, tuple)) and len(v) == n and all(
            isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in v)):
        raise ContractError(f"training.{what} must be {n} finite numbers, got {v!r}")
    return tuple(float(x) for x in v)


def _barriers(v: Any) -> tuple[ConstraintBounds, ...] | None:
    if v is None:
        return None
    if not isinstance(v, list):
        raise ContractError(f"training.barriers must be a list of rows, got {type(v).__name__}")
    try:
        return tuple(ConstraintBounds.from_dict(r) for r in v)
    except ConstraintBoundsError as e:
        raise ContractError(str(e)) from None


@dataclass(frozen=True)
class TrainingContract:
    """See the module docstring; ranges are (low, high) tuples."""

    command_ranges: dict[str, tuple[float, float]] | None
    coupling: tuple[tuple[float, float, float], ...]
    sign: tuple[float, ...]
    action_latency_s: tuple[float, float]
    max_target_rate: float
    target_margin: float
    actuation: str = "motor_pd"
    contact_force_n: float = 1.0
    mode: str = "quadruped"
    nominal_orientation: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    barriers: tuple[ConstraintBounds, ...] | None = None
    joint_reading_age_s: tuple[float, float] = (0.0, 0.0)

    def command_limits(self) -> tuple[tuple[float, ...], tuple[float, ...]] | None:
        """(low (3,), high (3,)) of (vx, vy, wz), or None when no range was recorded."""
        if self.command_ranges is None:
            return None
        return tuple(self.command_ranges[a][0] for a in COMMAND_AXES), tuple(self.command_ranges[a][1] for a in COMMAND_AXES)

    def to_dict(self) -> dict:
        d = {
            "command_ranges": None if self.command_ranges is None else {k: list(v) for k, v in self.command_ranges.items()},
            "transmission": {"coupling": [list(r) for r in self.coupling], "sign": list(self.sign)},
            "actuation": self.actuation, "action_latency_s": list(self.action_latency_s),
            "joint_reading_age_s": list(self.joint_reading_age_s),
            "contact": {"definition": CONTACT_DEFINITION, "force_n": self.contact_force_n},
            "mode": self.mode, "nominal_orientation": list(self.nominal_orientation),
            "target_shaping": {"max_target_rate": self.max_target_rate, "target_margin": self.target_margin},
        }
        if self.barriers is not None:
            d["barriers"] = [b.to_dict() for b in self.barriers]
        return d

    @classmethod
    def from_dict(cls, d: Any) -> "TrainingContract":
        if not isinstance(d, dict):
            raise ContractError("training must be a JSON object")
        try:
            ranges = d["command_ranges"]
            if ranges is not None:
                if not isinstance(ranges, dict) or sorted(ranges) != sorted(COMMAND_AXES):
                    raise ContractError(f"training.command_ranges must name {list(COMMAND_AXES)}, got {ranges!r}")
                ranges = {a: _pair(ranges[a], f"command_ranges.{a}") for a in COMMAND_AXES}
            tr, contact, shaping = d["transmission"], d["contact"], d["target_shaping"]
            if not all(isinstance(x, dict) for x in (tr, contact, shaping)):
                raise ContractError("training.transmission, .contact and .target_shaping must be JSON objects")
            rows = tr["coupling"]
            if not (isinstance(rows, list) and len(rows) == 3):
                raise ContractError(f"training.transmission.coupling must be 3 rows of 3, got {rows!r}")
            coupling = tuple(_numbers(r, 3, "transmission.coupling row") for r in rows)
            if contact.get("definition") != CONTACT_DEFINITION:
                raise ContractError(f"training.contact.definition {contact.get('definition')!r} is not "
                                    f"{CONTACT_DEFINITION!r}, the one this runtime and its simulators use")
            c = cls(command_ranges=ranges, coupling=coupling, sign=_numbers(tr["sign"], 12, "transmission.sign"),
                    action_latency_s=_pair(d["action_latency_s"], "action_latency_s"),
                    max_target_rate=_numbers([shaping["max_target_rate"]], 1, "target_shaping.max_target_rate")[0],
                    target_margin=_numbers([shaping["target_margin"]], 1, "target_shaping.target_margin")[0],
                    actuation=d["actuation"], contact_force_n=_numbers([contact["force_n"]], 1, "contact.force_n")[0],
                    mode=d["mode"],
                    nominal_orientation=_numbers(d["nominal_orientation"], 4, "nominal_orientation"),
                    barriers=_barriers(d.get("barriers")),
                    joint_reading_age_s=_pair(d.get("joint_reading_age_s", [0.0, 0.0]), "joint_reading_age_s"))
        except KeyError as e:
            raise ContractError(f"training lacks field {e.args[0]!r}") from None
        if c.actuation not in ACTUATIONS:
            raise ContractError(f"training.actuation {c.actuation!r} is not one of {list(ACTUATIONS)}")
        if c.mode not in MODES:
            raise ContractError(f"training.mode {c.mode!r} is not one of {list(MODES)}")
        if c.max_target_rate <= 0 or c.target_margin < 0 or c.contact_force_n <= 0 or c.action_latency_s[0] < 0 \
                or c.joint_reading_age_s[0] < 0:
            raise ContractError("training: max_target_rate and contact.force_n must be positive, target_margin, "
                                "action_latency_s and joint_reading_age_s non-negative")
        return c
