"""Telemetry rows as the dashboards read them: which fields, and the window drawn (no viser here:
the loop's half of the live dashboard imports this)."""

from __future__ import annotations

import numpy as np

WINDOW_S = 10.0
"""Seconds of telemetry the panels show."""

FIELDS_USED = ("t", "state", "q", "quat", "command", "vel_est", "vel_true", "contact_est", "contact_true",
               "gait_g", "stand", "phase", "period_error", "overrun", "t_compute", "t_tick",
               "height_est", "height_true")
"""Telemetry fields the dashboard reads (a subset of ``hound_deploy.telemetry.FIELDS``)."""

Rows = dict[str, np.ndarray]


def window(rows: Rows, end: int, seconds: float = WINDOW_S) -> Rows:
    """The rows in the ``seconds`` before row ``end`` (exclusive)."""
    t = rows["t"][:end, 0]
    start = int(np.searchsorted(t, t[end - 1] - seconds, side="left")) if end else 0
    return {k: v[start:end] for k, v in rows.items()}


MAX_FAULTS_SHOWN = 8


def fault_lines(faults: list[tuple[str, int]]) -> list[str]:
    """The status lines for every fault so far, (reason, tick) each, the first first (the one that
    damped the robot) and at most ``MAX_FAULTS_SHOWN`` of them."""
    if not faults:
        return ["last fault: none"]
    reason, tick = faults[-1]
    lines = [f"last fault: {reason} (tick {tick})"]
    if len(faults) > 1:
        shown = faults[:MAX_FAULTS_SHOWN]
        lines.append(f"all {len(faults)} faults: " + "; ".join(f"tick {k}: {r}" for r, k in shown)
                     + (f"; and {len(faults) - len(shown)} more" if len(faults) > len(shown) else ""))
    return lines
