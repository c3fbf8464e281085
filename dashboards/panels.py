"""The dashboard's uPlot panels and the numpy that feeds them (shared by live and replay).

Four panels, each a rolling window over telemetry rows (``FIELDS`` layout, oldest first):

- **contacts**: per leg (lanes RH, LH, RF, LF from the top) the gait clock's stance window
  (g_i ≥ −d, or every leg in stand mode) as a filled band and the estimated contact as a line
  (``contact_est``; ``contact_true`` where the estimate is NaN, e.g. no estimator);
- **phase & pitch**: gait phase [0, 1) and trunk pitch [deg] from the IMU quaternion;
- **velocity**: v_x, v_y, ω_z command vs. estimate (when there is an estimator) vs. truth (in
  simulation);
- **timing**: compute and tick time, |period error| [ms], overrun ticks (spikes to 10 ms).

``panel_data`` is a pure function of the rows, so what a replay pushes for a window is what the
live dashboard pushed for the same rows.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import viser
import viser.uplot as up

from dashboards.rows import Rows
from hound_deploy.gait import effective_cycle, enforced_phases
from hound_deploy.robot import LEG_NAMES
from hound_deploy.telemetry import foot_contacts
from hound_deploy.rotations import pitch

"""Rolling window of every panel [s]."""
LANE = 0.8
"""Height of a leg's contact band inside its unit lane."""
LANE_BASE = np.array([3.0, 2.0, 1.0, 0.0])
"""Lane offsets per leg (LEG_NAMES order): RH on top, LF at the bottom."""
LEG_COLORS = ("#d62728", "#1f77b4", "#ff7f0e", "#2ca02c")
AXIS_COLORS = ("#d62728", "#2ca02c", "#1f77b4")  # v_x, v_y, ω_z

PanelData = dict[str, tuple[np.ndarray, ...]]


# --- numpy: telemetry rows -> what is drawn ---------------------------------------------------
def contacts(rows: Rows) -> np.ndarray:
    """(n, 4) bool: the estimator's contacts (as the paper's figures), the truth where not logged."""
    return foot_contacts(rows, prefer="estimate")


def stance_window(rows: Rows, gait_bound: float) -> np.ndarray:
    """(n, 4) bool: where the gait clock requires stance (g_i ≥ −d; every leg in stand mode)."""
    stand = np.nan_to_num(rows["stand"][:, 0], nan=1.0) > 0.5
    return enforced_phases(effective_cycle(np.nan_to_num(rows["gait_g"], nan=1.0), stand), gait_bound)[0]


VELOCITY_SOURCES = ("command", "vel_est", "vel_true")
SOURCE_LABELS = {"command": "cmd", "vel_est": "est", "vel_true": "true"}


def drawable(y: np.ndarray) -> np.ndarray:
    """uPlot bridges NaN gaps, but a series with no finite value at all blanks its whole chart:
    give such a series one harmless point (a single point draws no line)."""
    if len(y) and not np.isfinite(y).any():
        y = y.copy()
        y[0] = 0.0
    return y


def panel_data(rows: Rows, gait_bound: float, t0: float, *,
               velocity: tuple[str, ...] = VELOCITY_SOURCES) -> PanelData:
    """The data tuples of the four panels for these rows; x is time since ``t0`` [s].
    ``velocity``: the velocity fields drawn per axis (command, estimate, truth)."""
    x = rows["t"][:, 0] - t0
    lanes = LANE_BASE + LANE * contacts(rows)
    sched = LANE_BASE + LANE * stance_window(rows, gait_bound)
    contact = (x, *np.stack([sched, lanes], axis=2).reshape(len(x), 8).T)  # per leg: schedule, contact
    phase = (x, rows["phase"][:, 0], np.degrees(pitch(rows["quat"])))
    vel = np.stack([rows[k] for k in velocity], axis=1).transpose(2, 1, 0).reshape(-1, len(x))  # per axis, source
    vel_data = (x, *vel)
    timing = (x, 1e3 * rows["t_compute"][:, 0], 1e3 * rows["t_tick"][:, 0], 1e3 * np.abs(rows["period_error"][:, 0]),
              10.0 * np.nan_to_num(rows["overrun"][:, 0]))
    out = {"contacts": contact, "phase": phase, "velocity": vel_data, "timing": timing}
    return {k: (v[0], *(drawable(y) for y in v[1:])) for k, v in out.items()}


# --- uPlot handles ----------------------------------------------------------------------------
def _s(label: str, stroke: str, width: float = 1.5, **kw) -> up.Series:
    return up.Series(label=label, stroke=stroke, width=width, points=up.Series_Points(show=False), **kw)


def _series(velocity: tuple[str, ...]) -> dict[str, tuple[up.Series, ...]]:
    x = up.Series(label="t [s]")
    contact = []
    for leg, c, base in zip(LEG_NAMES, LEG_COLORS, LANE_BASE):
        contact += [_s(f"{leg} schedule", "rgba(0,0,0,0)", 0, fill=c + "33", fillTo=float(base)),
                    _s(f"{leg} contact", c, 2)]
    vel = []
    for axis, c in zip(("vx", "vy", "wz"), AXIS_COLORS):
        style = {"command": dict(width=2), "vel_est": dict(width=1.2, dash=(5.0, 3.0)),
                 "vel_true": dict(width=1, alpha=0.5)}
        vel += [_s(f"{axis} {SOURCE_LABELS[k]}", c, **style[k]) for k in velocity]
    return {
        "contacts": (x, *contact),
        "phase": (x, _s("phase", "#7f7f7f", 1.5, scale="phase"), _s("pitch [deg]", "#9467bd", 2, scale="deg")),
        "velocity": (x, *vel),
        "timing": (x, _s("compute [ms]", "#1f77b4"), _s("tick [ms]", "#ff7f0e"),
                   _s("|period error| [ms]", "#2ca02c"), _s("overrun", "#d62728", 1)),
    }


TITLES = {"contacts": "Contacts vs. gait schedule", "phase": "Gait phase, pitch",
          "velocity": "Velocity: command / estimate / truth", "timing": "Loop timing"}


@dataclass
class Panels:
    """The four uPlot panels on a server (or a panel tab); ``push`` sends new data."""

    handles: dict[str, viser.GuiUplotHandle]
    gait_bound: float
    velocity: tuple[str, ...]
    last: PanelData | None = None

    @classmethod
    def create(cls, gui: viser.GuiApi, gait_bound: float, *, velocity: tuple[str, ...] = VELOCITY_SOURCES,
               height: int = 135) -> "Panels":
        series = _series(velocity)
        no_x = up.Scale(time=False)
        lane_axis = up.Axis(splits=tuple(float(b) + LANE / 2 for b in LANE_BASE), values=LEG_NAMES, size=40.0)
        opts = {
            "contacts": dict(scales={"x": no_x, "y": up.Scale(auto=False, range=(-0.1, 4.0))},
                             axes=(up.Axis(), lane_axis), legend=up.Legend(show=False)),
            "phase": dict(scales={"x": no_x, "phase": up.Scale(auto=False, range=(0.0, 1.0)), "deg": up.Scale(auto=False, range=(-30.0, 30.0))},
                          axes=(up.Axis(), up.Axis(scale="phase", label="phase", size=45.0),
                                up.Axis(scale="deg", side=1, label="pitch [deg]", size=50.0,
                                        grid=up.Axis_Grid(show=False)))),
            "velocity": dict(scales={"x": no_x}, axes=(up.Axis(), up.Axis(label="m/s, rad/s", size=50.0))),
            "timing": dict(scales={"x": no_x}, axes=(up.Axis(), up.Axis(label="ms", size=50.0))),
        }
        for o in opts.values():
            o.setdefault("legend", up.Legend(live=False))  # labels only: there is no cursor to read values at
        handles = {}
        for name, s in series.items():
            # a placeholder that draws nothing (one point, no line): the client's chart must be
            # created with data, or later updates to it are not shown
            empty = (np.array([0.0, 1.0]), *(np.array([0.0, np.nan]) for _ in s[1:]))
            handles[name] = gui.add_uplot(empty, s, title=TITLES[name], height=height, cursor=up.Cursor(show=False),
                                          **opts[name])
        return cls(handles, gait_bound, tuple(velocity))

    def compute(self, rows: Rows, t0: float) -> PanelData:
        return panel_data(rows, self.gait_bound, t0, velocity=self.velocity)

    def push(self, data: PanelData) -> None:
        """Assign every panel's data (call inside ``server.atomic()``)."""
        for name, d in data.items():
            self.handles[name].data = d
        self.last = data
