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
