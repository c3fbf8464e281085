"""The live dashboard of a running loop: ``start_live_dashboard(controller, ring, ...)``.

Two halves, so that neither the browser nor viser can hold the loop process's GIL:

- in the loop's process, a **bridge** thread polls the telemetry ring at ≤ 30 Hz with its own
  ``TelemetryReader`` (no lock shared with the loop; the loop never waits for it) and writes the
  new rows, a few hundred bytes, to the dashboard process's stdin; a second thread reads the
  operator's actions from the dashboard's stdout and calls only the controller's thread-safe
  methods: ``request_stop`` (e-stop), ``request('stand'|'walk'|'damping', 'dashboard')`` and
  ``set_command`` — every action goes through the supervisor at the next tick and is recorded
  as a transition (or in the telemetry);
- the **dashboard process** (``python -m dashboards.live``) serves viser: the 3D robot, the four
  panels and the status text (``LiveView``), redrawn inside ``server.atomic()``, the E-STOP
  button always, the control panel only with ``allow_control``.

If the dashboard process dies the loop carries on (the bridge says so once on stderr).
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import signal
import socket
import struct
import subprocess
import sys
import threading
import time
from collections import deque
from dataclasses import dataclass
from typing import IO, Callable

import numpy as np
import viser

from hound_deploy.errors import HoundInitError
from dashboards.panels import FIELDS_USED, Panels, Rows, window
from dashboards.scene import RobotScene
from hound_deploy.realtime import normal_priority
from hound_deploy.supervisor import Mode
from hound_deploy.telemetry import FIELDS, TelemetryRing

MAX_RATE_HZ = 30.0
START_TIMEOUT = 30.0  # s for the dashboard process to serve its page
DEFAULT_COMMAND_LIMITS = ((-2.0, -1.0, -2.0), (2.0, 1.0, 2.0))
"""Slider ranges (v_x, v_y [m/s], ω_z [rad/s]) for a bundle that records no trained command ranges."""
SLIDER_STEP = 0.05


def command_limits(manifest) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """The sliders' (low, high) per command axis: the manifest's trained ranges where recorded."""
    limits = manifest.training.command_limits() if manifest.training is not None else None
    return limits or DEFAULT_COMMAND_LIMITS


ACTIONS = ("stop", "request", "command")


class DashboardError(HoundInitError):
    """The dashboard could not start."""


class DashboardPortError(DashboardError):
    """The dashboard's port is taken (or cannot be bound) on the requested host."""

    def __init__(self, host: str, port: int, detail: str) -> None:
        super().__init__(f"dashboard port {port} on {host} is not available ({detail}); "
                         f"pick another with --dashboard-port or stop what holds it")
        self.host, self.port = host, port


# --- the server (both halves' errors start here) ----------------------------------------------
def check_port(host: str, port: int) -> None:
    """Raise ``DashboardPortError`` unless ``host:port`` can be bound right now."""
    try:
        fam, typ, proto, _, addr = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)[0]
    except socket.gaierror as e:
        raise DashboardError(f"dashboard host {host!r}: {e}") from None
    with socket.socket(fam, typ, proto) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as asyncio's server does
        try:
            s.bind(addr)
        except OSError as e:
            raise DashboardPortError(host, port, e.strerror or str(e)) from None


def open_server(host: str, port: int, label: str) -> viser.ViserServer:
    """A viser server on exactly ``host:port`` (port 0: any free port).

    viser itself moves on to the next free port when one is taken; a dashboard whose address
    silently changes is worse than a clear error, so the port is checked first and again after.
    """
    if port:
        check_port(host, port)
    with contextlib.redirect_stdout(io.StringIO()):  # viser prints a banner; callers print one line
        server = viser.ViserServer(host=host, port=port, label=label, verbose=False)
    if port and server.get_port() != port:
        stop_server(server)
        raise DashboardPortError(host, port, "taken while starting")
    server.gui.configure_theme(show_share_button=False)
    return server


def stop_server(server: viser.ViserServer) -> None:
    with contextlib.redirect_stdout(io.StringIO()):
        server.stop()


def loop_cpus() -> list[int]:
    """The CPUs the calling (loop) thread is pinned to, if it is pinned to fewer than all."""
    mine = os.sched_getaffinity(0)
    return sorted(mine) if len(mine) < (os.cpu_count() or 1) else []


def leave_the_loop_alone(avoid: list[int]) -> None:
    """Run the calling thread (or new process) at normal priority and off the loop's CPUs: both
    are inherited from the loop thread, which may be SCHED_FIFO and pinned (hound-deploy --rt --cpu)."""
    normal_priority()
    others = set(range(os.cpu_count() or 1)) - set(avoid)
    if avoid and others:
        with contextlib.suppress(OSError):
            os.sched_setaffinity(0, others)


def mode_name(state: float) -> str:
    return Mode(int(state)).name if np.isfinite(state) else "—"


@dataclass
class View:
    """Everything drawn: status text, the four panels (docked right) and the 3D scene."""

    server: viser.ViserServer
    status: viser.GuiMarkdownHandle
    panels: Panels
    scene: RobotScene
    _status_text: str = ""

    @classmethod
    def create(cls, server: viser.ViserServer, gait_bound: float, *, velocity: tuple[str, ...]) -> "View":
        status = server.gui.add_markdown("**waiting for telemetry**", order=0)
        panel = server.gui.add_panel()
        with panel.add_tab("Telemetry", viser.Icon.CHART_LINE):
            panels = Panels.create(server.gui, gait_bound, velocity=velocity)
        panel.dock_right()
        panel.set_width(560)
        server.initial_camera.position = (1.6, -2.0, 1.1)
        server.initial_camera.look_at = (0.0, 0.0, 0.35)
        return cls(server, status, panels, RobotScene(server.scene))

    def show(self, rows: Rows, t0: float, status: str | None) -> None:
        """Pose the robot from the last row; with ``status``, also the panels and the text."""
        last = {k: v[-1] for k, v in rows.items()}
        est = last["contact_est"]
        contact = np.where(np.isnan(est), last["contact_true"], est) > 0.5
        vel = last["vel_est"] if np.all(np.isfinite(last["vel_est"])) else last["vel_true"]
        height = last["height_true"][0] if np.isfinite(last["height_true"][0]) else last["height_est"][0]
        data = self.panels.compute(rows, t0) if status is not None else None
        with self.server.atomic():
            self.scene.update(last["q"], last["quat"], height, contact, last["command"], vel)
            if data is not None:
                self.panels.push(data)
            if status is not None and status != self._status_text:
                self.status.content = self._status_text = status


# --- frames: loop process -> dashboard process ------------------------------------------------
_WIDTHS = [FIELDS[k] for k in FIELDS_USED]
_SPLITS = np.cumsum(_WIDTHS)[:-1]
_HEAD = struct.Struct("<II")  # rows, status bytes


def encode_frame(rows: Rows, status: dict) -> bytes:
    """New rows (FIELDS_USED) as one float64 block, plus the status as JSON."""
    block = np.concatenate([rows[k] for k in FIELDS_USED], axis=1)
    st = json.dumps(status).encode()
    return _HEAD.pack(len(block), len(st)) + st + block.tobytes()


def read_frame(f: IO[bytes]) -> tuple[Rows, dict] | None:
    """The next frame from a stream, or None at its end."""
    head = f.read(_HEAD.size)
    if len(head) < _HEAD.size:
        return None
    n, ns = _HEAD.unpack(head)
    body = f.read(ns + 8 * n * sum(_WIDTHS))
    if len(body) < ns + 8 * n * sum(_WIDTHS):
        return None
    block = np.frombuffer(body, dtype=np.float64, offset=ns).reshape(n, -1)
    return dict(zip(FIELDS_USED, np.split(block, _SPLITS, axis=1))), json.loads(body[:ns])


# --- the dashboard process's side ---------------------------------------------------------------
class LiveView:
    """The drawing half: keeps the last window of rows fed to it and draws them."""

    def __init__(self, server: viser.ViserServer, *, gait_bound: float, velocity: tuple[str, ...], period: float,
                 allow_control: bool, act: Callable[[dict], None], window_s: float = 10.0, plot_every: int = 3,
                 command_limits: tuple[tuple[float, ...], tuple[float, ...]] = DEFAULT_COMMAND_LIMITS) -> None:
        self.server = server
        self.view = View.create(server, gait_bound, velocity=velocity)
        self.window_s = window_s
        self.plot_every = max(1, plot_every)
        self.capacity = int(window_s / period) + 2
        self.rows: Rows = {k: np.empty((0, FIELDS[k])) for k in FIELDS_USED}
        self.status: dict = {}
        self.t0: float | None = None
        self.overruns = 0
        self.frames = 0
        self.draws = 0
        self.draw_times: deque[float] = deque(maxlen=10_000)
        self._act = act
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
        tr, fault = s.get("transition"), s.get("fault")
        return "  \n".join([
            f"**{mode_name(r['state'][-1, 0])}** · t {r['t'][-1, 0] - self.t0:.1f} s · overruns {self.overruns}"
            + (f" · lost rows {s['lost']}" if s.get("lost") else ""),
            f"command ({cmd[0]:.2f}, {cmd[1]:.2f}, {cmd[2]:.2f})",
            f"last transition: {tr[0]} → {tr[1]} ({tr[2]})" if tr else "last transition: —",
            f"last fault: {fault[0]} (tick {fault[1]})" if fault else "last fault: none"])

    def draw(self) -> None:
        """One refresh: the robot always, panels and text every ``plot_every``-th time."""
        if self.t0 is None:
            return
        t = time.perf_counter()
        plots = self.draws % self.plot_every == 0
        rows = window(self.rows, len(self.rows["t"]), self.window_s) if plots else self.rows
        self.view.show(rows, self.t0, self.status_text() if plots else None)
        self.draws += 1
        self.draw_times.append(time.perf_counter() - t)

    def _add_controls(self, allow_control: bool, limits: tuple[tuple[float, ...], tuple[float, ...]]) -> None:
        gui, act = self.server.gui, self._act
        c = self.controls
        c["e-stop"] = gui.add_button("E-STOP", color="red", icon=viser.Icon.HAND_STOP, order=1,
                                     hint="damp every joint now (latched until Stand)")
        c["e-stop"].on_click(lambda _: act({"do": "stop", "reason": "dashboard e-stop"}))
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
        server = open_server(cfg["host"], cfg["port"], "HOUND live")
    except DashboardPortError as e:
        send({"error": str(e), "port_busy": True})
        return 2
    except Exception as e:
        send({"error": f"{type(e).__name__}: {e}"})
        return 2
    live = LiveView(server, gait_bound=cfg["gait_bound"], velocity=tuple(cfg["velocity"]), period=cfg["period"],
                    allow_control=cfg["allow_control"], act=send, command_limits=cfg["command_limits"])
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


# --- the loop process's side --------------------------------------------------------------------
class LiveDashboard:
    """The bridge in the loop's process. ``update()`` polls the ring and sends what is new;
    ``handle(msg)`` carries out one operator action. ``start()`` runs both on threads."""

    def __init__(self, controller, ring: TelemetryRing, send: Callable[[bytes], None], *,
                 actions: IO[str] | None = None, rate_hz: float = MAX_RATE_HZ) -> None:
        self.controller = controller
        self.reader = ring.reader()
        self.send = send
        self.actions = actions
        self.rate_hz = min(rate_hz, MAX_RATE_HZ)
        self.updates = 0
        self.update_times: deque[tuple[float, float]] = deque(maxlen=100_000)
        """(wall, thread CPU) seconds of each ``update()`` that sent rows."""
        self.child_stats: dict = {}
        self.avoid_cpus = loop_cpus()  # created on the loop's thread: its pinning, if any
        self.proc: subprocess.Popen | None = None
        self.port: int | None = None
        self.host = "127.0.0.1"
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []

    @property
    def url(self) -> str:
        return f"http://{self.host}:{self.port}"

    def status(self) -> dict:
        sup = self.controller.supervisor
        tr = sup.transitions[-1] if sup.transitions else None  # list reads: atomic under the GIL
        fault = sup.faults[-1] if sup.faults else None
        return {"transition": (tr.src, tr.dst, tr.reason) if tr else None,
                "fault": (fault["reason"], fault["tick"]) if fault else None, "lost": self.reader.lost}

    def update(self) -> bool:
        """Poll the ring and send the new rows; False when there was nothing new."""
        w0, c0 = time.perf_counter(), time.thread_time()
        new = self.reader.poll()
        if not len(new["t"]):
            return False
        self.send(encode_frame({k: new[k] for k in FIELDS_USED}, self.status()))
        self.updates += 1
        self.update_times.append((time.perf_counter() - w0, time.thread_time() - c0))
        return True

    def thread_cpu(self) -> float:
        """CPU seconds the bridge's threads have used in the loop's process so far (while running)."""
        total = 0.0
        for t in self._threads:
            if t.is_alive() and t.ident is not None:
                with contextlib.suppress(OSError):
                    total += time.clock_gettime(time.pthread_getcpuclockid(t.ident))
        return total

    def handle(self, msg: dict) -> None:
        """One operator action from the dashboard: only the controller's thread-safe methods."""
        c, do = self.controller, msg.get("do")
        if "stats" in msg:  # the dashboard process's own draw timings, sent as it ends
            self.child_stats = msg["stats"]
            return
        if do == "stop":
            c.request_stop(str(msg.get("reason", "dashboard e-stop")))
            what = "e-stop"
        elif do == "request" and msg.get("action") in ("stand", "walk", "damping"):
            c.request(msg["action"], "dashboard")
            what = f"{msg['action']} requested"
        elif do == "command":
            v = msg.get("value")
            c.set_command(None if v is None else np.asarray(v, float).reshape(3))
            what = "follow the command schedule" if v is None else f"command {v}"
        else:
            what = f"ignored unknown action {msg!r}"
        print(f"dashboard: {what}", file=sys.stderr, flush=True)

    def _bridge(self) -> None:
        leave_the_loop_alone(self.avoid_cpus)
        period = 1.0 / self.rate_hz
        while not self._stop.wait(period):
            try:
                self.update()
            except (BrokenPipeError, ValueError, OSError):
                if not self._stop.is_set():
                    print("dashboard: the dashboard process has ended; the loop carries on without it",
                          file=sys.stderr, flush=True)
                return

    def _listen(self, lines: IO[str]) -> None:
        leave_the_loop_alone(self.avoid_cpus)
        for line in lines:
            try:
                self.handle(json.loads(line))
            except (ValueError, TypeError) as e:
                print(f"dashboard: bad message {line.strip()!r}: {e}", file=sys.stderr, flush=True)

    def start(self) -> "LiveDashboard":
        self._threads = [threading.Thread(target=self._bridge, name="dashboard-bridge", daemon=True)]
        if self.actions is not None:
            self._threads.append(threading.Thread(target=self._listen, args=(self.actions,),
                                                  name="dashboard-actions", daemon=True))
        for t in self._threads:
            t.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        for t in self._threads[:1]:
            t.join(timeout=2.0)
        if self.proc is not None:
            with contextlib.suppress(OSError):
                self.proc.stdin.close()  # the dashboard process ends at end of input
            try:
                self.proc.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        for t in self._threads[1:]:
            t.join(timeout=2.0)


def start_live_dashboard(controller, ring: TelemetryRing, *, host: str = "127.0.0.1", port: int = 8080,
                         allow_control: bool = False, rate_hz: float = MAX_RATE_HZ) -> LiveDashboard:
    """Start the dashboard process on ``host:port`` and the bridge threads; ``.stop()`` ends all.

    Raises ``DashboardPortError`` (a ``DashboardError``, itself a ``RuntimeError``) naming the
    port when it is taken, ``DashboardError`` when the dashboard process cannot start.
    """
    if port:
        check_port(host, port)
    cfg = {"host": host, "port": port, "gait_bound": controller.manifest.gait.gait_bound,
           "velocity": ["command"] + (["vel_est"] if getattr(controller, "estimator", None) is not None else [])
           + (["vel_true"] if controller.truth is not None else []),
           "period": controller.period, "allow_control": allow_control,
           "command_limits": command_limits(controller.manifest),
           "rate_hz": rate_hz, "avoid_cpus": loop_cpus()}
    proc = _spawn([sys.executable, "-m", "dashboards.live", json.dumps(cfg)], cfg["avoid_cpus"])
    first = _first_line(proc)
    if not first.get("ready"):
        proc.kill()
        proc.wait()
        if first.get("port_busy"):
            raise DashboardPortError(host, port, "taken while starting")
        raise DashboardError(f"dashboard did not start: {first.get('error', 'no answer')}")
    stdin = proc.stdin

    def send(frame: bytes) -> None:
        stdin.write(frame)
        stdin.flush()

    dash = LiveDashboard(controller, ring, send, actions=io.TextIOWrapper(proc.stdout, encoding="utf-8"),
                         rate_hz=rate_hz)
    dash.proc, dash.host, dash.port = proc, host, int(first["port"])
    print(f"dashboard: {dash.url}" + (" (control enabled)" if allow_control else ""), file=sys.stderr, flush=True)
    return dash.start()


def _spawn(cmd: list[str], avoid_cpus: list[int]) -> subprocess.Popen:
    """Start the dashboard process from a helper thread at normal priority, off the loop's CPUs:
    a child inherits its parent thread's scheduling, and the caller may be the SCHED_FIFO loop."""
    box: list = []

    def go() -> None:
        leave_the_loop_alone(avoid_cpus)
        try:
            box.append(subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE))
        except OSError as e:
            box.append(e)

    t = threading.Thread(target=go, name="dashboard-spawn")
    t.start()
    t.join()
    if isinstance(box[0], OSError):
        raise DashboardError(f"dashboard process did not start: {box[0]}")
    return box[0]


def _first_line(proc: subprocess.Popen) -> dict:
    """The dashboard process's first message (ready or error), within START_TIMEOUT."""
    box: list[bytes] = []
    t = threading.Thread(target=lambda: box.append(proc.stdout.readline()), daemon=True)
    t.start()
    t.join(START_TIMEOUT)
    if not box or not box[0]:
        return {"error": "no answer" if not box else f"exited with status {proc.poll()}"}
    try:
        return json.loads(box[0])
    except ValueError:
        return {"error": f"unexpected output {box[0][:200]!r}"}


if __name__ == "__main__":
    sys.exit(_child_main(sys.argv[1:]))
