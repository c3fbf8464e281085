"""Scorecard gates: named pass/fail thresholds, a typed dataclass read from TOML.

The shipped defaults are ``sim2sim/gates.toml`` (the one place they are written): its ``[gates]``
for every policy, and per shipped policy (by bundle file name: ``[policy.gallop]`` for
``gallop.pt``) its own treadmill speeds and the gates of its acceptance over them; a user file
overrides any subset of the keys. ``check(gates, measures)`` judges measures (None: not measured,
which fails) against every gate set (a gate left None is not one): ``*_min`` gates pass at or
above, ``*_max`` at or below.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

from hound_deploy.errors import HoundInputError
from hound_deploy.userfiles import finite_number, read_toml

DEFAULTS = Path(__file__).with_name("gates.toml")


class GatesError(HoundInputError):
    """A gates file is unreadable or names an unknown gate or a non-number."""


@dataclass(frozen=True)
class Gates:
    treadmill_survival_min: float
    treadmill_speed_rmse_max: float
    push_survival_min: float
    track_survival_min: float
    track_vx_error_max: float
    track_vy_error_max: float
    track_wz_error_max: float
    track_transfer_ratio_max: float
    torque_limit_time_max: float
    steps_max_height_min: float
    treadmill_mean_speed_error_max: float | None = None  # m/s, |mean speed − command|, worst speed
    treadmill_tilt_max_deg: float | None = None  # deg, the trunk from its mode's upright, worst tick
    lifted_leg_contact_max: float | None = None  # share of treadmill ticks the gait's lifted leg is down

    @classmethod
    def load(cls, path: str | Path | None = None, policy: str | Path | None = None) -> "Gates":
        """The shipped defaults, then the shipped ones of ``policy`` (its bundle file name's
        ``[policy.NAME.gates]``), then the ``[gates]`` table of ``path`` if given."""
        values = _read(DEFAULTS)
        if policy is not None:
            values |= _table(DEFAULTS, _policy_table(policy).get("gates", {}))
        if path is not None:
            values |= _read(Path(path))
        required = {f.name for f in dataclasses.fields(cls) if f.default is dataclasses.MISSING}
        if missing := sorted(required - set(values)):
            raise GatesError(f"{DEFAULTS}: gates {missing} have no default")
        return cls(**values)


SETTINGS = {"treadmill_speeds": "m/s", "treadmill_segment": "s"}
"""What a ``[policy.NAME]`` table may set besides its gates (``ScorecardConfig`` fields)."""


def policy_settings(policy: str | Path) -> dict:
    """The shipped scorecard settings of ``policy`` (``[policy.NAME]`` without its gates)."""
    return {k: v for k, v in _policy_table(policy).items() if k != "gates"}


def _policy_table(policy: str | Path) -> dict:
    doc = read_toml(DEFAULTS, GatesError, "gates file")
    table = doc.get("policy", {}).get(Path(policy).stem, {})
    if unknown := set(table) - set(SETTINGS) - {"gates"}:
        raise GatesError(f"{DEFAULTS}: [policy.{Path(policy).stem}] has unknown keys {sorted(unknown)}")
    return table


def _read(path: Path) -> dict[str, float]:
    doc = read_toml(path, GatesError, "gates file")
    table = doc.get("gates")
    if not isinstance(table, dict) or set(doc) - {"gates", "policy"} or (path != DEFAULTS and "policy" in doc):
        raise GatesError(f"{path}: expected one [gates] table")
    return _table(path, table)


def _table(path: Path, table: dict) -> dict[str, float]:
    known = {f.name for f in dataclasses.fields(Gates)}
    for k, v in table.items():
        if k not in known:
            raise GatesError(f"{path}: unknown gate {k!r}; known: {sorted(known)}")
    return {k: finite_number(v, f"{path}: gate {k!r}", GatesError) for k, v in table.items()}


def check(gates: Gates, measures: dict[str, float | None]) -> list[dict]:
    """One row per gate: name, measured value, threshold, passed. ``measures`` is keyed by gate name."""
    rows = []
    for f in dataclasses.fields(gates):
        threshold = getattr(gates, f.name)
        if threshold is None:
            continue
        value = measures.get(f.name)
        ok = value is not None and (value >= threshold if f.name.endswith("_min") else value <= threshold)
        rows.append({"gate": f.name, "value": value, "threshold": threshold, "passed": bool(ok)})
    return rows
