"""The dashboard process's half of the live dashboard (``python -m dashboards.live_view CONFIG``):
viser serving the 3D robot, the panels and the status text, fed frames on stdin by the loop's
bridge (``dashboards.live``), the operator's actions sent back as JSON lines on stdout."""

from __future__ import annotations

import contextlib
import io
import json
import os
import signal
import sys
import threading
import time
from collections import deque
from dataclasses import dataclass
from typing import Callable

import numpy as np
import viser

from dashboards.live import (DEFAULT_COMMAND_LIMITS, MAX_RATE_HZ, SLIDER_STEP, DashboardPortError, check_port,
                             leave_the_loop_alone, mode_name, read_frame)
from dashboards.origin import guard_origins
from dashboards.panels import LEVEL, Panels
from dashboards.margins import MarginsModel, margins_html
from dashboards.panels import PITCH_RANGE_DEG
from dashboards.rows import FIELDS_USED, MAX_WINDOW_S, WINDOW_S, Rows, fault_lines, stance_line, window
from dashboards.scene import RobotScene
from hound_deploy.constraints import ConstraintBounds
from hound_deploy.gait import PRESETS, GaitSpec
from hound_deploy.robot import LEG_NAMES
from hound_deploy.supervisor import SupervisorConfig
from hound_deploy.telemetry import FIELDS


def open_server(host: str, port: int, label: str, token: str | None = None,
                port_flag: str = "--dashboard-port") -> viser.ViserServer:
    """A viser server on exactly ``host:port`` (port 0: any free port).

    viser itself moves on to the next free port when one is taken; a dashboard whose address
    silently changes is worse than a clear error, so the port is checked first and again after.
    """
    if port:
        check_port(host, port, port_flag)
    guard_origins(host, token)  # only the page this server serves (with this run's token) may open its websocket
    with contextlib.redirect_stdout(io.StringIO()):  # viser prints a banner; callers print one line
        server = viser.ViserServer(host=host, port=port, label=label, verbose=False)
    if port and server.get_port() != port:
        stop_server(server)
        raise DashboardPortError(host, port, "taken while starting", port_flag)
    server.gui.configure_theme(show_share_button=False)
    return server


def stop_server(server: viser.ViserServer) -> None:
    with contextlib.redirect_stdout(io.StringIO()):
        server.stop()


@dataclass
class View:
    """Everything drawn: status text, the four panels (docked right) and the 3D scene."""

    server: viser.ViserServer
    status: viser.GuiMarkdownHandle
    panels: Panels
    scene: RobotScene
    window_input: viser.GuiNumberHandle
    estops: tuple = ()
    """The telemetry panel's E-STOP button and the space key's command (live only)."""
    margins: MarginsModel | None = None
    margins_view: viser.GuiHtmlHandle | None = None
    _status_text: str = ""

    @classmethod
    def create(cls, server: viser.ViserServer, gait_bound: float, *, velocity: tuple[str, ...],
               gait: GaitSpec | None = None, height_range: tuple[float, float] = SupervisorConfig().height_range,
               estop: Callable[[], None] | None = None, margins: MarginsModel | None = None,
               nominal_orientation=LEVEL) -> "View":
        """``estop``: an E-STOP button in the telemetry panel too (it stays visible with the
        main panel collapsed), and the space key, both calling it; ``margins``: the policy's
        trained constraint bounds, drawn as live margins (none: the panel says so)."""
        status = server.gui.add_markdown("**waiting for telemetry**", order=0)
        panel = server.gui.add_panel()
        with panel.add_tab("Telemetry", viser.Icon.CHART_LINE):
            estops: list = []
            if estop is not None:
                estops.append(server.gui.add_button("E-STOP ", color="red", icon=viser.Icon.HAND_STOP,
                                                    hint="damp every joint now (latched until Stand); key: space"))
                estops[0].on_click(lambda _: estop())
            margins_html_handle = server.gui.add_html(margins_html([]) if margins is None else "")
            panels = Panels.create(server.gui, gait_bound, velocity=velocity, gait=gait, height_range=height_range,
                                   nominal_orientation=nominal_orientation)
            window_input = cls._add_view_controls(server.gui, panels)
        panel.dock_right()
        panel.set_width(560)
        server.initial_camera.position = (1.6, -2.0, 1.1)
        server.initial_camera.look_at = (0.0, 0.0, 0.35)
        if estop is not None:
            estops.append(server.gui.add_command("E-STOP", description="damp every joint now", hotkey="space",
                                                 icon=viser.Icon.HAND_STOP))
            estops[1].on_trigger(lambda _: estop())
        return cls(server, status, panels, RobotScene(server.scene), window_input, tuple(estops), margins,
                   margins_html_handle)

    @staticmethod
    def _add_view_controls(gui: viser.GuiApi, panels: Panels) -> viser.GuiNumberHandle:
        """Which leg's joints, the window length and the pitch scale: the viewer's choice."""
        with gui.add_folder("View", expand_by_default=False):
            leg = gui.add_dropdown("joints of leg", LEG_NAMES, initial_value=panels.leg)
            window_input = gui.add_number("window [s]", WINDOW_S, min=1.0, max=MAX_WINDOW_S, step=1.0)
            pitch = gui.add_number("pitch ± [deg]", PITCH_RANGE_DEG, min=5.0, max=90.0, step=5.0)
        leg.on_update(lambda _: panels.set_leg(str(leg.value)))
        pitch.on_update(lambda _: panels.set_pitch_range(float(pitch.value)))
        return window_input

    @property
    def window_s(self) -> float:
        """The panels' window [s], as the viewer set it (1 s .. ``MAX_WINDOW_S``)."""
        try:
            return min(max(float(self.window_input.value), 1.0), MAX_WINDOW_S)
        except (TypeError, ValueError):
            return WINDOW_S

    def show(self, rows: Rows, t0: float, status: str | None, fault_ticks=()) -> None:
        """Pose the robot from the last row; with ``status``, also the panels and the text."""
        last = {k: v[-1] for k, v in rows.items()}
        est = last["contact_est"]
        contact = np.where(np.isnan(est), last["contact_true"], est) > 0.5
        vel = last["vel_est"] if np.all(np.isfinite(last["vel_est"])) else last["vel_true"]
        height = last["height_true"][0] if np.isfinite(last["height_true"][0]) else last["height_est"][0]
        data = self.panels.compute(rows, t0, fault_ticks) if status is not None else None
        bars = margins_html(self.margins.margins(last)) if data is not None and self.margins is not None else None
        with self.server.atomic():
            self.scene.update(last["q"], last["quat"], height, contact, last["command"], vel, float(last["t"][0]))
            if data is not None:
                self.panels.push(data)
            if bars is not None and bars != self.margins_view.content:
                self.margins_view.content = bars
            if status is not None and status != self._status_text:
                self.status.content = self._status_text = status


class LiveView:
    """The drawing half: keeps the last window of rows fed to it and draws them."""

    def __init__(self, server: viser.ViserServer, *, gait_bound: float, velocity: tuple[str, ...], period: float,
                 allow_control: bool, act: Callable[[dict], None], plot_every: int = 3,
                 command_limits: tuple[tuple[float, ...], tuple[float, ...]] = DEFAULT_COMMAND_LIMITS,
                 gait: GaitSpec = PRESETS["trot"], height_range: tuple[float, float] = SupervisorConfig().height_range,
                 margins: MarginsModel | None = None, nominal_orientation=LEVEL) -> None:
        """``gait``: the policy's (its manifest's), for the stance line's desirable range;
        ``height_range``: the supervisor's [m]; ``margins``: the live barrier margins;
        ``nominal_orientation``: the policy's mode's (pitch and heading drawn in its frame)."""
        self.server = server
        self.gait = gait
        self._act = act
        self.view = View.create(server, gait_bound, velocity=velocity, gait=gait, height_range=height_range,
                                estop=self._estop, margins=margins, nominal_orientation=nominal_orientation)
        self.plot_every = max(1, plot_every)
        self.capacity = int(MAX_WINDOW_S / period) + 2
        self.rows: Rows = {k: np.empty((0, FIELDS[k])) for k in FIELDS_USED}
        self.status: dict = {}
        self.t0: float | None = None
        self.overruns = 0
        self.frames = 0
        self.draws = 0
        self.draw_times: deque[float] = deque(maxlen=10_000)
        self.controls: dict[str, viser.GuiButtonHandle | viser.GuiSliderHandle] = {}
        self._add_controls(allow_control, command_limits)

    def feed(self, rows: Rows, status: dict) -> None:
        if not len(rows["t"]):
            return
        if self.t0 is None:
            self.t0 = float(rows["t"][0, 0])
        self.overruns += int(np.nansum(rows["overrun"]))
        self.rows = {k: np.concatenate([v, rows[k]])[-self.capacity:] for k, v in self.rows.items()}
        self.status = status
        self.frames += 1

    def status_text(self) -> str:
        r, s = self.rows, self.status
        cmd = r["command"][-1]
        tr = s.get("transition")
        return "  \n".join([
            f"**{mode_name(r['state'][-1, 0])}** · t {r['t'][-1, 0] - self.t0:.1f} s · overruns {self.overruns}"
            + (f" · lost rows {s['lost']}" if s.get("lost") else ""),
            f"command ({cmd[0]:.2f}, {cmd[1]:.2f}, {cmd[2]:.2f})",
            f"last transition: {tr[0]} → {tr[1]} ({tr[2]})" if tr else "last transition: —",
            stance_line(r, self.gait),
            *fault_lines([tuple(f) for f in s.get("faults", [])])])

    def draw(self) -> None:
        """One refresh: the robot always, panels and text every ``plot_every``-th time."""
        if self.t0 is None:
            return
        t = time.perf_counter()
        plots = self.draws % self.plot_every == 0
        rows = window(self.rows, len(self.rows["t"]), self.view.window_s) if plots else \
            {k: v[-1:] for k, v in self.rows.items()}
        self.view.show(rows, self.t0, self.status_text() if plots else None,
                       [tick for _, tick in self.status.get("faults", [])])
        self.draws += 1
        self.draw_times.append(time.perf_counter() - t)

    def _estop(self) -> None:
        self._act({"do": "stop", "reason": "dashboard e-stop"})

    def _add_controls(self, allow_control: bool, limits: tuple[tuple[float, ...], tuple[float, ...]]) -> None:
        gui, act = self.server.gui, self._act
        c = self.controls
        c["e-stop"] = gui.add_button("E-STOP", color="red", icon=viser.Icon.HAND_STOP, order=1,
                                     hint="damp every joint now (latched until Stand)")
        c["e-stop"].on_click(lambda _: self._estop())
        if not allow_control:
            return
        with gui.add_folder("Control", order=2):
            for label, action in (("Stand", "stand"), ("Walk", "walk"), ("Damping", "damping")):
                c[action] = gui.add_button(label)
                c[action].on_click(lambda _, a=action: act({"do": "request", "action": a}))
            lo, hi = limits  # the ranges the policy was trained on (manifest), 0 included
            for i, (key, label) in enumerate((("vx", "v_x [m/s]"), ("vy", "v_y [m/s]"), ("wz", "ω_z [rad/s]"))):
                c[key] = gui.add_slider(label, min(lo[i], 0.0), max(hi[i], 0.0), SLIDER_STEP, 0.0)
            c["send"] = gui.add_button("Send command")
            c["follow"] = gui.add_button("Follow schedule")
        c["send"].on_click(lambda _: act({"do": "command", "value": [float(c[k].value) for k in ("vx", "vy", "wz")]}))
        c["follow"].on_click(lambda _: act({"do": "command", "value": None}))


def margins_model(barriers: list | None, gait: GaitSpec, default_pose, nominal_orientation=LEVEL) -> MarginsModel | None:
    """The live margins for a policy's recorded bounds (``TrainingContract.barriers`` rows as
    dicts), or None where the bundle records none."""
    if not barriers or default_pose is None:
        return None
    return MarginsModel(tuple(ConstraintBounds.from_dict(b) for b in barriers), gait, np.asarray(default_pose, float),
                        nominal_orientation)


def _child_main(argv: list[str]) -> int:
    """``python -m dashboards.live CONFIG_JSON``: frames on stdin, one JSON line per event on stdout."""
    cfg = json.loads(argv[0])
    leave_the_loop_alone(cfg.get("avoid_cpus", []))
    with contextlib.suppress(OSError):
        os.nice(10)  # drawing can wait; the loop's process (nice 0) comes first
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is for the loop; we end when our input does
    proto = os.fdopen(os.dup(1), "w", buffering=1)
    os.dup2(2, 1)  # nothing but the protocol on the parent's pipe
    sys.stdout = sys.stderr
    lock = threading.Lock()

    def send(msg: dict) -> None:
        with lock:
            proto.write(json.dumps(msg) + "\n")

    try:
        server = open_server(cfg["host"], cfg["port"], "HOUND live", token=cfg["token"])
    except DashboardPortError as e:
        send({"error": str(e), "port_busy": True})
        return 2
    except Exception as e:
        send({"error": f"{type(e).__name__}: {e}"})
        return 2
    live = LiveView(server, gait_bound=cfg["gait_bound"], velocity=tuple(cfg["velocity"]), period=cfg["period"],
                    allow_control=cfg["allow_control"], act=send, command_limits=cfg["command_limits"],
                    gait=GaitSpec.from_dict(cfg["gait"]), height_range=tuple(cfg["height_range"]),
                    margins=margins_model(cfg.get("barriers"), GaitSpec.from_dict(cfg["gait"]), cfg.get("default_pose"),
                                          tuple(cfg.get("nominal_orientation", LEVEL))),
                    nominal_orientation=tuple(cfg.get("nominal_orientation", LEVEL)))
    send({"ready": True, "port": server.get_port()})
    fresh = threading.Event()
    done = threading.Event()
    data_lock = threading.Lock()

    def reader() -> None:
        src = sys.stdin.buffer
        while (frame := read_frame(src)) is not None:
            with data_lock:
                live.feed(*frame)
            fresh.set()
        done.set()
        fresh.set()

    threading.Thread(target=reader, name="frames", daemon=True).start()
    period = 1.0 / min(float(cfg.get("rate_hz", MAX_RATE_HZ)), MAX_RATE_HZ)
    while not done.is_set():
        fresh.wait()
        fresh.clear()
        if not server.get_clients():
            continue  # nobody is watching: keep the rows, skip the drawing (a new page gets the next draw)
        with data_lock:
            try:
                live.draw()
            except Exception as e:  # keep serving; say what failed
                print(f"dashboard: draw failed: {type(e).__name__}: {e}", file=sys.stderr, flush=True)
        time.sleep(period)
    d = np.array(live.draw_times) * 1e3
    if len(d):
        send({"stats": {"draws": len(d), "draw_ms_p50": float(np.percentile(d, 50)),
                        "draw_ms_p99": float(np.percentile(d, 99)), "draw_ms_mean": float(d.mean())}})
    stop_server(server)
    return 0


if __name__ == "__main__":
    sys.exit(_child_main(sys.argv[1:]))
