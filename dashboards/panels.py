"""The dashboard's uPlot panels and the numpy that feeds them (shared by live and replay).

Six panels, each a rolling window over telemetry rows (``FIELDS`` layout, oldest first):

- **contacts**: per leg (lanes RH, LH, RF, LF from the top) the gait clock's stance window
  (g_i ≥ −d, or every leg in stand mode) as a filled band, the estimated contact as a line
  (``contact_est``; ``contact_true`` where the estimate is NaN, e.g. no estimator), and after
  each touchdown the desirable lift-off window [t_td + lo, t_td + hi] (the clock's desirable
  stance range at the command, ``gait.desirable_stance_range``) as a bar above the lane;
- **phase & pitch**: gait phase [0, 1) and trunk pitch [deg] from the IMU quaternion;
- **velocity**: v_x, v_y, ω_z command vs. estimate (when there is an estimator) vs. truth (in
  simulation);
- **height & heading**: base height estimate vs. truth [m] with the supervisor's height range,
  and the heading (yaw) [deg];
- **joints**: one leg's q vs. q_target [rad] and joint torque [N·m];
- **timing**: compute and tick time, |period error| [ms], overrun ticks (spikes to 10 ms).

Every panel marks the supervisor's mode changes and the faults at their ticks (points on a
scale of their own at the top of the panel).

``panel_data`` is a pure function of the rows, so what a replay pushes for a window is what the
live dashboard pushed for the same rows.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import viser
import viser.uplot as up

from dashboards.rows import Rows
from hound_deploy.gait import (BOUNCE_S, GaitSpec, debounce_contact, desirable_stance_range, effective_cycle,
                               enforced_phases)
from hound_deploy.robot import JOINT_NAMES, LEG_NAMES
from hound_deploy.supervisor import SupervisorConfig
from hound_deploy.telemetry import foot_contacts
from hound_deploy.rotations import in_nominal_frame, pitch, yaw
from hound_deploy.training_contract import NOMINAL_ORIENTATION

LEVEL = NOMINAL_ORIENTATION["quadruped"]

LANE = 0.8
"""Height of a leg's contact band inside its unit lane."""
LANE_BASE = np.array([3.0, 2.0, 1.0, 0.0])
"""Lane offsets per leg (LEG_NAMES order): RH on top, LF at the bottom."""
LEG_COLORS = ("#d62728", "#1f77b4", "#ff7f0e", "#2ca02c")
AXIS_COLORS = ("#d62728", "#2ca02c", "#1f77b4")  # v_x, v_y, ω_z
JOINT_COLORS = ("#1f77b4", "#ff7f0e", "#2ca02c")  # roll, hip, knee
LIFT_OFF_LEVEL = LANE + 0.08
"""Where a lane's desirable lift-off window is drawn, above its contact band."""
MARK_LEVEL = 0.96
"""Height of the mode-change and fault marks on their own 0..1 scale."""
PITCH_RANGE_DEG = 30.0
"""Default ± range of the pitch axis [deg] (the user can change it)."""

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


def lift_off_windows(rows: Rows, gait: GaitSpec) -> np.ndarray:
    """(n, 4): per leg, ``LANE_BASE + LIFT_OFF_LEVEL`` over [t_td + lo, t_td + hi] after each
    touchdown (NaN elsewhere), (lo, hi) the clock's desirable stance range at the window's median
    command; all NaN in stand mode. A stance whose lift-off falls on its bar lasted as desired."""
    t = rows["t"][:, 0]
    out = np.full((len(t), 4), np.nan)
    if len(t) < 2 or np.nanmedian(np.nan_to_num(rows["stand"][:, 0], nan=1.0)) > 0.5:
        return out
    lo, hi = desirable_stance_range(gait, np.nan_to_num(np.nanmedian(rows["command"], axis=0)))
    c = contacts(rows)
    for leg in range(4):
        down = debounce_contact(c[:, leg], t, BOUNCE_S).astype(np.int8)  # a bounce is no touchdown
        for td in np.flatnonzero(np.diff(down) == 1) + 1:
            a, b = np.searchsorted(t, (t[td] + lo, t[td] + hi))
            out[a:b, leg] = LANE_BASE[leg] + LIFT_OFF_LEVEL
    return out


def marks(rows: Rows, fault_ticks=()) -> tuple[np.ndarray, np.ndarray]:
    """(n,) each: ``MARK_LEVEL`` at the rows where the supervisor's mode changed and at the rows
    of the faults' ticks, NaN elsewhere."""
    state = rows["state"][:, 0]
    change = np.full(len(state), np.nan)
    change[1:][np.diff(state) != 0] = MARK_LEVEL
    fault = np.full(len(state), np.nan)
    if len(fault_ticks):
        fault[np.isin(rows["tick"][:, 0], np.asarray(fault_ticks, float))] = MARK_LEVEL
    return change, fault


def panel_data(rows: Rows, gait_bound: float, t0: float, *,
               velocity: tuple[str, ...] = VELOCITY_SOURCES, gait: GaitSpec | None = None, leg: str = LEG_NAMES[0],
               height_range: tuple[float, float] = SupervisorConfig().height_range, fault_ticks=(),
               nominal_orientation=LEVEL) -> PanelData:
    """The data tuples of the panels for these rows; x is time since ``t0`` [s].
    ``velocity``: the velocity fields drawn per axis (command, estimate, truth); ``gait``: the
    policy's (lift-off windows; none without it); ``leg``: the joints panel's; ``height_range``:
    the supervisor's [m]; ``fault_ticks``: the ticks of the faults so far; ``nominal_orientation``:
    the policy's mode's (wxyz), in whose frame pitch and heading are drawn (an upright biped: 0°)."""
    x = rows["t"][:, 0] - t0
    n = len(x)
    lanes = LANE_BASE + LANE * contacts(rows)
    sched = LANE_BASE + LANE * stance_window(rows, gait_bound)
    lift = lift_off_windows(rows, gait) if gait is not None else np.full((n, 4), np.nan)
    contact = (x, *np.stack([sched, lanes, lift], axis=2).reshape(n, 12).T)  # per leg: schedule, contact, lift-off
    q_mode = in_nominal_frame(rows["quat"], nominal_orientation)
    phase = (x, rows["phase"][:, 0], np.degrees(pitch(q_mode)))
    vel = np.stack([rows[k] for k in velocity], axis=1).transpose(2, 1, 0).reshape(-1, n)  # per axis, source
    lo, hi = height_range
    height = (x, rows["height_est"][:, 0], rows["height_true"][:, 0], np.full(n, lo), np.full(n, hi),
              np.degrees(yaw(q_mode)))
    j = slice(3 * LEG_NAMES.index(leg), 3 * LEG_NAMES.index(leg) + 3)
    joints = (x, *rows["q"][:, j].T, *rows["q_target"][:, j].T, *rows["tau"][:, j].T)
    timing = (x, 1e3 * rows["t_compute"][:, 0], 1e3 * rows["t_tick"][:, 0], 1e3 * np.abs(rows["period_error"][:, 0]),
              10.0 * np.nan_to_num(rows["overrun"][:, 0]))
    change, fault = marks(rows, fault_ticks)
    out = {"contacts": contact, "phase": phase, "velocity": (x, *vel), "height": height, "joints": joints,
           "timing": timing}
    return {k: (v[0], *(drawable(y) for y in v[1:]), change, fault) for k, v in out.items()}


# --- uPlot handles ----------------------------------------------------------------------------
def _s(label: str, stroke: str, width: float = 1.5, **kw) -> up.Series:
    return up.Series(label=label, stroke=stroke, width=width, points=up.Series_Points(show=False), **kw)


def _marks() -> tuple[up.Series, up.Series]:
    """The mode-change and fault marks every panel ends with (points only, on their own scale)."""
    return tuple(up.Series(label=label, stroke=c, width=0, scale="mark", points=up.Series_Points(show=True, size=9.0,
                                                                                                  fill=c))
                 for label, c in (("mode change", "#555555"), ("fault", "#d62728")))


def _series(velocity: tuple[str, ...], leg: str) -> dict[str, tuple[up.Series, ...]]:
    x = up.Series(label="t [s]")
    contact = []
    for name, c, base in zip(LEG_NAMES, LEG_COLORS, LANE_BASE):
        contact += [_s(f"{name} schedule", "rgba(0,0,0,0)", 0, fill=c + "33", fillTo=float(base)),
                    _s(f"{name} contact", c, 2), _s(f"{name} lift-off window", c, 4, alpha=0.6)]
    vel = []
    for axis, c in zip(("vx", "vy", "wz"), AXIS_COLORS):
        style = {"command": dict(width=2), "vel_est": dict(width=1.2, dash=(5.0, 3.0)),
                 "vel_true": dict(width=1, alpha=0.5)}
        vel += [_s(f"{axis} {SOURCE_LABELS[k]}", c, **style[k]) for k in velocity]
    joints = [JOINT_NAMES[3 * LEG_NAMES.index(leg) + i] for i in range(3)]
    return {
        "contacts": (x, *contact, *_marks()),
        "phase": (x, _s("phase", "#7f7f7f", 1.5, scale="phase"), _s("pitch [deg]", "#9467bd", 2, scale="deg"),
                  *_marks()),
        "velocity": (x, *vel, *_marks()),
        "height": (x, _s("height est [m]", "#1f77b4", 1.5, dash=(5.0, 3.0)), _s("height true [m]", "#1f77b4", 1, alpha=0.5),
                   _s("height limit low", "#d62728", 1, dash=(2.0, 4.0)), _s("height limit high", "#d62728", 1, dash=(2.0, 4.0)),
                   _s("heading [deg]", "#8c564b", 1.5, scale="heading"), *_marks()),
        "joints": (x, *(_s(f"{j} q", c, 1.5) for j, c in zip(joints, JOINT_COLORS)),
                   *(_s(f"{j} q target", c, 1, dash=(4.0, 3.0)) for j, c in zip(joints, JOINT_COLORS)),
                   *(_s(f"{j} torque [N·m]", c, 1, alpha=0.5, scale="torque") for j, c in zip(joints, JOINT_COLORS)),
                   *_marks()),
        "timing": (x, _s("compute [ms]", "#1f77b4"), _s("tick [ms]", "#ff7f0e"),
                   _s("|period error| [ms]", "#2ca02c"), _s("overrun", "#d62728", 1), *_marks()),
    }


TITLES = {"contacts": "Contacts vs. gait schedule (bars: desirable lift-off)", "phase": "Gait phase, pitch",
          "velocity": "Velocity: command / estimate / truth", "height": "Height: estimate / truth, heading",
          "joints": "Joints of one leg: q / q target, torque", "timing": "Loop timing"}


def _options(pitch_range: float) -> dict[str, dict]:
    t_axis = up.Axis(label="t [s]", size=30.0)
    no_x, mark = up.Scale(time=False), up.Scale(auto=False, range=(0.0, 1.0))
    lane_axis = up.Axis(splits=tuple(float(b) + LANE / 2 for b in LANE_BASE), values=LEG_NAMES, size=40.0)
    return {
        "contacts": dict(scales={"x": no_x, "y": up.Scale(auto=False, range=(-0.1, 4.0)), "mark": mark},
                         axes=(t_axis, lane_axis), legend=up.Legend(show=False)),
        "phase": dict(scales={"x": no_x, "phase": up.Scale(auto=False, range=(0.0, 1.0)), "mark": mark,
                              "deg": up.Scale(auto=False, range=(-pitch_range, pitch_range))},
                      axes=(t_axis, up.Axis(scale="phase", label="phase", size=45.0),
                            up.Axis(scale="deg", side=1, label="pitch [deg]", size=50.0, grid=up.Axis_Grid(show=False)))),
        "velocity": dict(scales={"x": no_x, "mark": mark}, axes=(t_axis, up.Axis(label="m/s, rad/s", size=50.0))),
        "height": dict(scales={"x": no_x, "mark": mark, "heading": up.Scale(auto=False, range=(-180.0, 180.0))},
                       axes=(t_axis, up.Axis(label="height [m]", size=50.0),
                             up.Axis(scale="heading", side=1, label="heading [deg]", size=50.0,
                                     grid=up.Axis_Grid(show=False)))),
        "joints": dict(scales={"x": no_x, "mark": mark},
                       axes=(t_axis, up.Axis(label="rad", size=45.0),
                             up.Axis(scale="torque", side=1, label="N·m", size=50.0, grid=up.Axis_Grid(show=False)))),
        "timing": dict(scales={"x": no_x, "mark": mark}, axes=(t_axis, up.Axis(label="ms", size=50.0))),
    }


@dataclass
class Panels:
    """The uPlot panels on a server (or a panel tab); ``push`` sends new data."""

    handles: dict[str, viser.GuiUplotHandle]
    gait_bound: float
    velocity: tuple[str, ...]
    gait: GaitSpec | None = None
    height_range: tuple[float, float] = SupervisorConfig().height_range
    nominal_orientation: tuple[float, ...] = LEVEL
    leg: str = LEG_NAMES[0]
    last: PanelData | None = None

    @classmethod
    def create(cls, gui: viser.GuiApi, gait_bound: float, *, velocity: tuple[str, ...] = VELOCITY_SOURCES,
               gait: GaitSpec | None = None, height_range: tuple[float, float] = SupervisorConfig().height_range,
               height: int = 135, nominal_orientation=LEVEL) -> "Panels":
        series = _series(velocity, LEG_NAMES[0])
        opts = _options(PITCH_RANGE_DEG)
        for o in opts.values():
            o.setdefault("legend", up.Legend(live=False))  # labels only: there is no cursor to read values at
        handles = {}
        for name, s in series.items():
            # a placeholder that draws nothing (one point, no line): the client's chart must be
            # created with data, or later updates to it are not shown
            empty = (np.array([0.0, 1.0]), *(np.array([0.0, np.nan]) for _ in s[1:]))
            handles[name] = gui.add_uplot(empty, s, title=TITLES[name], height=height, cursor=up.Cursor(show=False),
                                          **opts[name])
        return cls(handles, gait_bound, tuple(velocity), gait, tuple(height_range), tuple(nominal_orientation))

    def set_leg(self, leg: str) -> None:
        """Show ``leg``'s joints in the joints panel."""
        self.leg = leg
        self.handles["joints"].series = _series(self.velocity, leg)["joints"]

    def set_pitch_range(self, degrees: float) -> None:
        """The pitch axis spans ±``degrees``."""
        self.handles["phase"].scales = _options(degrees)["phase"]["scales"]

    def compute(self, rows: Rows, t0: float, fault_ticks=()) -> PanelData:
        return panel_data(rows, self.gait_bound, t0, velocity=self.velocity, gait=self.gait, leg=self.leg,
                          height_range=self.height_range, fault_ticks=fault_ticks,
                          nominal_orientation=self.nominal_orientation)

    def push(self, data: PanelData) -> None:
        """Assign every panel's data (call inside ``server.atomic()``)."""
        for name, d in data.items():
            self.handles[name].data = d
        self.last = data
