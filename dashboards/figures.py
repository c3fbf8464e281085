"""Paper-style contact / pitch figure of a run log (PNG, matplotlib).

Top: one lane per leg (RH, LH, RF, LF) with the gait clock's stance window (g_i ≥ −d, or the
whole lane in stand mode) as a light band and the estimated contact as solid bars; bottom: the
trunk pitch [deg]. As in the paper's gait-adjustment figure, the eye compares the bars with the
schedule.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dashboards.panels import LEG_COLORS, Rows, contacts, stance_window
from hound_deploy.robot import LEG_NAMES
from hound_deploy.rotations import pitch


def intervals(t: np.ndarray, on: np.ndarray) -> list[tuple[float, float]]:
    """(start, width) pairs of the runs where ``on`` is true; each sample lasts until the next."""
    if not len(t):
        return []
    edge = np.diff(np.concatenate([[0], on.astype(np.int8), [0]]))
    start, end = np.flatnonzero(edge == 1), np.flatnonzero(edge == -1)
    tt = np.append(t, t[-1] + (t[-1] - t[-2] if len(t) > 1 else 0.01))
    return list(zip(tt[start], tt[end] - tt[start]))


def contact_pitch_figure(rows: Rows, gait_bound: float, out: str | Path, *, t_range: tuple[float, float] | None = None,
                         title: str | None = None) -> Path:
    """Write the figure for ``rows`` (time from the first row [s], optionally cut to t_range)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = rows["t"][:, 0] - rows["t"][0, 0]
    keep = slice(None) if t_range is None else (t >= t_range[0]) & (t <= t_range[1])
    t = t[keep]
    c, s, p = contacts(rows)[keep], stance_window(rows, gait_bound)[keep], np.degrees(pitch(rows["quat"]))[keep]
    with plt.rc_context({"font.family": "serif", "font.size": 9, "axes.spines.top": False,
                         "axes.spines.right": False}):
        fig, (ax, axp) = plt.subplots(2, 1, figsize=(7.0, 3.6), sharex=True, height_ratios=(2.2, 1.0),
                                      constrained_layout=True)
        for i, (leg, color) in enumerate(zip(LEG_NAMES, LEG_COLORS)):
            y = len(LEG_NAMES) - 1 - i
            ax.broken_barh(intervals(t, s[:, i]), (y - 0.4, 0.8), facecolors="0.88", edgecolors="none")
            ax.broken_barh(intervals(t, c[:, i]), (y - 0.22, 0.44), facecolors=color, edgecolors="none")
        ax.set_yticks(range(len(LEG_NAMES)), LEG_NAMES[::-1])
        ax.set_ylim(-0.6, len(LEG_NAMES) - 0.4)
        ax.set_ylabel("contact")
        ax.legend(handles=[plt.Rectangle((0, 0), 1, 1, fc="0.88"), plt.Rectangle((0, 0), 1, 1, fc="0.3")],
                  labels=[f"stance window (g ≥ {-gait_bound:.2g})", "estimated contact"], loc="upper right",
                  ncols=2, frameon=False, fontsize=8, bbox_to_anchor=(1.0, 1.18))
        axp.plot(t, p, color="k", lw=1.0)
        axp.set_ylabel("pitch [deg]")
        axp.set_xlabel("time [s]")
        axp.grid(alpha=0.3, lw=0.5)
        if len(t):
            axp.set_xlim(t[0], t[-1])
        if title:
            fig.suptitle(title, fontsize=9)
        out = Path(out)
        out.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(out, dpi=200)
        plt.close(fig)
    return out
