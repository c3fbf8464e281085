"""Scorecard gates: named pass/fail thresholds, a typed dataclass read from TOML.

The shipped defaults are ``sim2sim/gates.toml`` (the one place they are written); a user file
overrides any subset of its keys. ``check(gates, measures)`` judges measures (None: not measured,
which fails) against every gate: ``*_min`` gates pass at or above, ``*_max`` at or below.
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

    @classmethod
    def load(cls, path: str | Path | None = None) -> "Gates":
        """The shipped defaults, overridden by the ``[gates]`` table of ``path`` if given."""
        values = _read(DEFAULTS)
        if path is not None:
            values |= _read(Path(path))
        missing = sorted({f.name for f in dataclasses.fields(cls)} - set(values))
        if missing:
            raise GatesError(f"{DEFAULTS}: gates {missing} have no default")
        return cls(**values)


def _read(path: Path) -> dict[str, float]:
    doc = read_toml(path, GatesError, "gates file")
    table = doc.get("gates")
    if not isinstance(table, dict) or set(doc) - {"gates"}:
        raise GatesError(f"{path}: expected one [gates] table")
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
        value = measures.get(f.name)
        ok = value is not None and (value >= threshold if f.name.endswith("_min") else value <= threshold)
        rows.append({"gate": f.name, "value": value, "threshold": threshold, "passed": bool(ok)})
    return rows
