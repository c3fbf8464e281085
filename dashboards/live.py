"""The live dashboard of a running loop: ``start_live_dashboard(controller, ring, ...)``.

Two halves, so that neither the browser nor viser can hold the loop process's GIL:

- in the loop's process, a **bridge** thread polls the telemetry ring at ≤ 30 Hz with its own
  ``TelemetryReader`` (no lock shared with the loop; the loop never waits for it) and writes the
  new rows, a few hundred bytes, to the dashboard process's stdin; a second thread reads the
  operator's actions from the dashboard's stdout and calls only the controller's thread-safe
  methods: ``request_stop`` (e-stop), ``request('stand'|'walk'|'damping', 'dashboard')`` and
  ``set_command`` — every action goes through the supervisor at the next tick and is recorded
  as a transition (or in the telemetry);
- the **dashboard process** (``python -m dashboards.live_view``, ``dashboards/live_view.py``) serves viser: the 3D robot, the four
  panels and the status text (``LiveView``), redrawn inside ``server.atomic()``, the E-STOP
  button always, the control panel only with ``allow_control``.

If the dashboard process dies the loop carries on (the bridge says so once on stderr). This
module is the loop's half only: it imports neither viser nor MuJoCo (the robot's computer runs
``hound-deploy --hw can0`` with a dashboard without loading a simulator).
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import secrets
import socket
import struct
import subprocess
import sys
import threading
import time
from collections import deque
from typing import IO, Callable

import numpy as np

from dashboards.rows import FIELDS_USED, Rows
from hound_deploy.child import START_TIMEOUT_S
from hound_deploy.errors import HoundInitError
from hound_deploy.realtime import normal_priority
from hound_deploy.supervisor import Mode
from hound_deploy.telemetry import FIELDS, TelemetryRing

MAX_RATE_HZ = 30.0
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

    def __init__(self, host: str, port: int, detail: str, flag: str = "--dashboard-port") -> None:
        super().__init__(f"dashboard port {port} on {host} is not available ({detail}); "
                         f"pick another with {flag} or stop what holds it")
        self.host, self.port = host, port


REPLAY_PORT = 8081
"""``hound-dashboard``'s default port: beside a live run on ``hound-deploy``'s 8080."""
LOOPBACK = ("127.0.0.1", "::1", "localhost")


def exposure_warning(host: str, allow_control: bool) -> str | None:
    """The warning for a dashboard bound beyond this machine, or None on loopback."""
    if host in LOOPBACK:
        return None
    return (f"the dashboard listens on {host}: anyone who can reach it and has the printed URL"
            + (" can drive the robot (--allow-control)" if allow_control else " sees the robot") + "; "
            "the default, 127.0.0.1, keeps it on this machine")


# --- the server (both halves' errors start here) ----------------------------------------------
def check_port(host: str, port: int, flag: str = "--dashboard-port") -> None:
    """Raise ``DashboardPortError`` (naming ``flag``, the option that sets the port) unless
    ``host:port`` can be bound right now."""
    try:
        fam, typ, proto, _, addr = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)[0]
    except socket.gaierror as e:
        raise DashboardError(f"dashboard host {host!r}: {e}") from None
    with socket.socket(fam, typ, proto) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as asyncio's server does
        try:
            s.bind(addr)
        except OSError as e:
            raise DashboardPortError(host, port, e.strerror or str(e), flag) from None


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


# --- the loop process's side --------------------------------------------------------------------
class LiveDashboard:
    """The bridge in the loop's process. ``update()`` polls the ring and sends what is new;
    ``handle(msg)`` carries out one operator action. ``start()`` runs both on threads."""

    def __init__(self, controller, ring: TelemetryRing, send: Callable[[bytes], None], *,
                 actions: IO[str] | None = None, rate_hz: float = MAX_RATE_HZ, allow_control: bool = False) -> None:
        """``allow_control``: whether operator requests and commands are carried out (checked here,
        in the loop's process, whatever the page sends); the e-stop always is."""
        self.controller = controller
        self.allow_control = allow_control
        self.limits = np.array(command_limits(controller.manifest), dtype=float)  # (2, 3) low, high
        self.reader = ring.reader(FIELDS_USED)  # copies only what the dashboard draws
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
        self.token = ""
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []

    @property
    def url(self) -> str:
        """The page to open: with this run's token (the websocket needs it)."""
        return f"http://{self.host}:{self.port}/?token={self.token}"

    def status(self) -> dict:
        sup = self.controller.supervisor
        tr = sup.transitions[-1] if sup.transitions else None  # list reads: atomic under the GIL
        faults = list(sup.faults)  # a copy: the loop appends
        return {"transition": (tr.src, tr.dst, tr.reason) if tr else None,
                "fault": (faults[-1]["reason"], faults[-1]["tick"]) if faults else None,
                "faults": [(f["reason"], f["tick"]) for f in faults], "lost": self.reader.lost}

    def update(self) -> bool:
        """Poll the ring and send the new rows; False when there was nothing new."""
        w0, c0 = time.perf_counter(), time.thread_time()
        new = self.reader.poll()
        if not len(new["t"]):
            return False
        self.send(encode_frame(new, self.status()))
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
            c.request_stop("dashboard e-stop")
            what = "e-stop"
        elif do in ("request", "command") and not self.allow_control:
            what = f"refused {do}: control is not enabled (--allow-control)"
        elif do == "request" and msg.get("action") in ("stand", "walk", "damping"):
            c.request(msg["action"], "dashboard")
            what = f"{msg['action']} requested"
        elif do == "command":
            v = msg.get("value")
            if v is None:
                c.set_command(None)
                what = "follow the command schedule"
            else:
                cmd = self._bounded(v)
                if cmd is None:
                    what = f"refused command {v!r}: not three finite numbers"
                else:
                    c.set_command(cmd)
                    what = f"command {cmd.tolist()}"
        else:
            what = f"ignored unknown action {str(msg)[:200]}"
        print(f"dashboard: {what}", file=sys.stderr, flush=True)

    def _bounded(self, value) -> np.ndarray | None:
        """A command (3,) clamped to the policy's trained ranges, or None if not three finite numbers."""
        try:
            cmd = np.asarray(value, dtype=float).reshape(3)
        except (TypeError, ValueError):
            return None
        if not np.isfinite(cmd).all():
            return None
        return np.clip(cmd, np.minimum(self.limits[0], 0.0), np.maximum(self.limits[1], 0.0))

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


def barrier_rows(manifest) -> list[dict] | None:
    """The constraint bounds the policy was trained to keep, as JSON rows (None: not recorded)."""
    t = manifest.training
    return None if t is None or t.barriers is None else [b.to_dict() for b in t.barriers]


def start_live_dashboard(controller, ring: TelemetryRing, *, host: str = "127.0.0.1", port: int = 8080,
                         allow_control: bool = False, rate_hz: float = MAX_RATE_HZ,
                         start_timeout: float = START_TIMEOUT_S) -> LiveDashboard:
    """Start the dashboard process on ``host:port`` and the bridge threads; ``.stop()`` ends all.
    ``start_timeout`` [s]: how long its process may take to serve its page.

    Raises ``DashboardPortError`` (a ``DashboardError``, itself a ``RuntimeError``) naming the
    port when it is taken, ``DashboardError`` when the dashboard process cannot start.
    """
    if port:
        check_port(host, port)
    cfg = {"host": host, "port": port, "gait_bound": controller.manifest.gait.gait_bound,
           "gait": controller.manifest.gait.to_dict(),
           "velocity": ["command"] + (["vel_est"] if getattr(controller, "estimator", None) is not None else [])
           + (["vel_true"] if controller.truth is not None else []),
           "period": controller.period, "allow_control": allow_control,
           "height_range": list(controller.supervisor.height_range),
           "barriers": barrier_rows(controller.manifest), "default_pose": controller.manifest.default_pose.tolist(),
           "command_limits": command_limits(controller.manifest),
           "nominal_orientation": list(controller.manifest.nominal_orientation),
           "rate_hz": rate_hz, "avoid_cpus": loop_cpus(),
           "token": secrets.token_urlsafe(16)}  # per run: the page's URL carries it, the websocket needs it
    proc = _spawn([sys.executable, "-m", "dashboards.live_view", json.dumps(cfg)], cfg["avoid_cpus"])
    first = _first_line(proc, start_timeout)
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
                         rate_hz=rate_hz, allow_control=allow_control)
    dash.proc, dash.host, dash.port, dash.token = proc, host, int(first["port"]), cfg["token"]
    if (warning := exposure_warning(host, allow_control)) is not None:
        print(f"dashboard: warning: {warning}", file=sys.stderr, flush=True)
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


def _first_line(proc: subprocess.Popen, timeout: float) -> dict:
    """The dashboard process's first message (ready or error), within ``timeout`` [s]."""
    box: list[bytes] = []
    t = threading.Thread(target=lambda: box.append(proc.stdout.readline()), daemon=True)
    t.start()
    t.join(timeout)
    if not box:
        return {"error": f"no answer within {timeout:g} s (a slow or loaded machine: give it longer with "
                         "--start-timeout S, or run without it: --no-dashboard)"}
    if not box[0]:
        return {"error": f"exited with status {proc.poll()}"}
    try:
        return json.loads(box[0])
    except ValueError:
        return {"error": f"unexpected output {box[0][:200]!r}"}


