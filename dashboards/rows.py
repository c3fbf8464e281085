"""Telemetry rows as the dashboards read them: which fields, and the window drawn (no viser here:
the loop's half of the live dashboard imports this)."""

from __future__ import annotations

import numpy as np

from hound_deploy.gait import GaitSpec, desirable_stance_range, percent_of_range, stance_durations
from hound_deploy.robot import LEG_NAMES
from hound_deploy.telemetry import foot_contacts

WINDOW_S = 10.0
"""Seconds of telemetry the panels show (the viewer may change it, up to ``MAX_WINDOW_S``)."""
MAX_WINDOW_S = 60.0

FIELDS_USED = ("t", "tick", "state", "q", "dq", "q_target", "tau", "quat", "gyro", "command", "vel_est", "vel_true", "contact_est",
               "contact_true", "gait_g", "stand", "phase", "period_error", "overrun", "t_compute", "t_tick",
               "height_est", "height_true")
"""Telemetry fields the dashboard reads (a subset of ``hound_deploy.telemetry.FIELDS``)."""

Rows = dict[str, np.ndarray]

FIGURE_LAYOUTS = ("pitch", "velocity")
"""The exported figure's lower panel: the paper's contact / pitch figures, or contacts over the
x-velocity (its trot vs. tripod figure)."""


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


def stance_line(rows: Rows, gait: GaitSpec) -> str:
    """The paper's stance report over ``rows``: each leg's mean stance time [s] (the estimated
    contacts) and where it falls in the clock's desirable range at the command, in percent."""
    t = rows["t"][:, 0]
    if not len(t) or np.nanmedian(np.nan_to_num(rows["stand"][:, 0], nan=1.0)) > 0.5:
        return "stance: stand mode (every foot down)"
    lo, hi = desirable_stance_range(gait, np.nan_to_num(np.nanmedian(rows["command"], axis=0)))
    legs = []
    for leg, d in zip(LEG_NAMES, stance_durations(foot_contacts(rows, prefer="estimate"), t)):
        legs.append(f"{leg} {d.mean():.2f} s ({percent_of_range(d.mean(), (lo, hi)):.0f} %)" if len(d) else f"{leg} —")
    return f"stance, desirable {lo:.2f}–{hi:.2f} s: " + ", ".join(legs)
