"""Paper-style figures of run logs (PNG, matplotlib), one column per log, side by side.

Top: one lane per leg (RH, LH, RF, LF) with the gait clock's stance window (g_i ≥ −d, or the
whole lane in stand mode) as a light band, the estimated contact as solid bars and, after each
touchdown, the desirable lift-off window (the clock's desirable stance range at the command) as
a thin bar above the lane; bottom: the trunk pitch [deg] (``layout="pitch"``, the paper's gait
figures) or the x-velocity, command / estimate / truth [m/s] (``layout="velocity"``, its trot vs.
tripod figure). Mode changes (grey) and faults (red) are marked on every time axis. As in the
paper, the eye compares the bars with the schedule.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dashboards.panels import LEG_COLORS, Rows, contacts, lift_off_windows, stance_window
from dashboards.rows import FIGURE_LAYOUTS
from hound_deploy.gait import GaitSpec
from hound_deploy.robot import LEG_NAMES
from hound_deploy.rotations import in_nominal_frame, pitch
from dashboards.panels import LEVEL

@dataclass
class FigureRun:
    """One log's column: its rows, the gait bound d and gait of its policy, the ticks of its
    faults, a title and its policy's mode's orientation (pitch drawn in its frame)."""

    rows: Rows
    gait_bound: float
    gait: GaitSpec | None = None
    fault_ticks: tuple[int, ...] = ()
    title: str = ""
    nominal_orientation: tuple[float, ...] = LEVEL


def intervals(t: np.ndarray, on: np.ndarray) -> list[tuple[float, float]]:
    """(start, width) pairs of the runs where ``on`` is true; each sample lasts until the next."""
    if not len(t):
        return []
    edge = np.diff(np.concatenate([[0], on.astype(np.int8), [0]]))
    start, end = np.flatnonzero(edge == 1), np.flatnonzero(edge == -1)
    tt = np.append(t, t[-1] + (t[-1] - t[-2] if len(t) > 1 else 0.01))
    return list(zip(tt[start], tt[end] - tt[start]))


def _mark_events(axes, t: np.ndarray, rows: Rows, keep, fault_ticks) -> None:
    state = rows["state"][keep, 0]
    changes = t[1:][np.diff(state) != 0]
    faults = t[np.isin(rows["tick"][keep, 0], np.asarray(fault_ticks, float))] if len(fault_ticks) else []
    for ax in axes:
        for x in changes:
            ax.axvline(x, color="0.45", lw=0.7, ls="--", zorder=0)
        for x in faults:
            ax.axvline(x, color="#d62728", lw=1.0, zorder=3)


def _column(ax, axb, run: FigureRun, layout: str, t_range) -> None:
    rows = run.rows
    t = rows["t"][:, 0] - rows["t"][0, 0]
    keep = np.ones(len(t), bool) if t_range is None else (t >= t_range[0]) & (t <= t_range[1])
    t = t[keep]
    c, s = contacts(rows)[keep], stance_window(rows, run.gait_bound)[keep]
    lift = lift_off_windows({k: v[keep] for k, v in rows.items()}, run.gait) if run.gait is not None else None
    for i, (leg, color) in enumerate(zip(LEG_NAMES, LEG_COLORS)):
        y = len(LEG_NAMES) - 1 - i
        ax.broken_barh(intervals(t, s[:, i]), (y - 0.4, 0.8), facecolors="0.88", edgecolors="none")
        ax.broken_barh(intervals(t, c[:, i]), (y - 0.22, 0.44), facecolors=color, edgecolors="none")
        if lift is not None:
            ax.broken_barh(intervals(t, np.isfinite(lift[:, i])), (y + 0.3, 0.08), facecolors="k", edgecolors="none")
    ax.set_yticks(range(len(LEG_NAMES)), LEG_NAMES[::-1])
    ax.set_ylim(-0.6, len(LEG_NAMES) - 0.4)
    if layout == "pitch":
        axb.plot(t, np.degrees(pitch(in_nominal_frame(rows["quat"][keep], run.nominal_orientation))), color="k", lw=1.0)
        axb.set_ylabel("pitch [deg]")
    else:
        for key, style, label in (("command", dict(color="k", lw=1.4), "command"),
                                  ("vel_est", dict(color="#1f77b4", lw=1.0, ls="--"), "estimate"),
                                  ("vel_true", dict(color="#1f77b4", lw=0.8, alpha=0.5), "truth")):
            if np.isfinite(rows[key][keep, 0]).any():
                axb.plot(t, rows[key][keep, 0], label=label, **style)
        axb.set_ylabel("$v_x$ [m/s]")
        axb.legend(frameon=False, fontsize=7, loc="lower right", ncols=3)
    axb.set_xlabel("t [s]")
    axb.grid(alpha=0.3, lw=0.5)
    if len(t):
        axb.set_xlim(t[0], t[-1])
    _mark_events((ax, axb), t, rows, keep, run.fault_ticks)
    if run.title:
        ax.set_title(run.title, fontsize=9)


def paper_figure(runs: list[FigureRun], out: str | Path, *, layout: str = "pitch",
                 t_range: tuple[float, float] | None = None, title: str | None = None) -> Path:
    """Write the figure of ``runs`` side by side (time from each log's first row [s], optionally
    cut to ``t_range``) to ``out``."""
    if layout not in FIGURE_LAYOUTS:
        raise ValueError(f"layout must be one of {FIGURE_LAYOUTS}, got {layout!r}")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with plt.rc_context({"font.family": "serif", "font.size": 9, "axes.spines.top": False,
                         "axes.spines.right": False}):
        fig, axes = plt.subplots(2, len(runs), figsize=(7.0 * len(runs) ** 0.8, 3.8), sharex="col",
                                 height_ratios=(2.2, 1.0), constrained_layout=True, squeeze=False)
        for k, run in enumerate(runs):
            _column(axes[0, k], axes[1, k], run, layout, t_range)
        axes[0, 0].set_ylabel("contact")
        d = runs[0].gait_bound
        handles = [plt.Rectangle((0, 0), 1, 1, fc="0.88"), plt.Rectangle((0, 0), 1, 1, fc="0.3"),
                   plt.Rectangle((0, 0), 1, 1, fc="k"), plt.Line2D([], [], color="0.45", ls="--", lw=0.7),
                   plt.Line2D([], [], color="#d62728", lw=1.0)]
        labels = [f"stance window (g ≥ {-d:.2g})", "estimated contact", "desirable lift-off", "mode change", "fault"]
        fig.legend(handles=handles, labels=labels, loc="outside upper center", ncols=5, frameon=False, fontsize=7)
        if title:
            fig.suptitle(title, fontsize=9)
        out = Path(out)
        out.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(out, dpi=200)
        plt.close(fig)
    return out


def contact_pitch_figure(rows: Rows, gait_bound: float, out: str | Path, *, t_range: tuple[float, float] | None = None,
                         title: str | None = None) -> Path:
    """One log's contact / pitch figure (``paper_figure`` with one column, no gait)."""
    return paper_figure([FigureRun(rows, gait_bound)], out, t_range=t_range, title=title)
