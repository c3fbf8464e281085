"""Replay of a run log (``hound_deploy.runlog``) in the live dashboard's views.

A time slider picks the instant shown (the robot at that tick, the panels over the window
ending there; it opens at the end of the first window); Play advances it at the chosen speed on
the replay's own thread (≤ 30 Hz).
The panels get their data from the same ``panel_data`` as live, so a replayed window is what
the live dashboard drew for the same rows.
"""

from __future__ import annotations

import sys
import threading
import time
from pathlib import Path

import numpy as np
import viser

from hound_deploy.errors import HoundInputError
from dashboards.live import MAX_RATE_HZ, barrier_rows, mode_name
from dashboards.live_view import View, margins_model
from dashboards.panels import LEVEL, VELOCITY_SOURCES
from hound_deploy.runlog import event_type
from dashboards.rows import FIELDS_USED, WINDOW_S, Rows, fault_lines, stance_line, window
from hound_deploy.gait import PRESETS, GaitSpec
from hound_deploy.supervisor import SupervisorConfig

SPEEDS = ("0.25", "0.5", "1", "2", "4")
TIME_SLIDER_STEP = 0.01
"""[s] the time slider's step."""
MAX_FRAME_STEP = 0.5
"""[s] the most wall time one replay frame advances by (a stalled process does not jump ahead)."""


def log_rows(log: dict) -> Rows:
    """The dashboard's fields of a ``read_log`` result, rows without a time dropped."""
    tele = log["telemetry"]
    ok = np.isfinite(tele["t"][:, 0])
    return {k: tele[k][ok] for k in FIELDS_USED}


def _logged_manifest(log: dict):
    """The manifest of the policy named in the log's summary, or None where it cannot be read."""
    policy = (log.get("summary") or {}).get("policy")
    if policy:
        try:
            from hound_deploy.bundle import read_manifest

            return read_manifest(policy)
        except Exception:  # the bundle moved or is unreadable: the caller falls back and says so
            pass
    return None


def logged_gait(log: dict) -> tuple[GaitSpec, str]:
    """The gait of the policy named in the log's summary (its manifest), and where it came from;
    the trot preset's where the bundle cannot be read."""
    m = _logged_manifest(log)
    if m is not None:
        return m.gait, f"manifest of {Path(log['summary']['policy']).name}"
    return PRESETS["trot"], "default (policy bundle not found)"


def logged_height_range(log: dict) -> tuple[float, float]:
    """The supervisor's height range [m] for the logged policy's mode (quadruped when unknown)."""
    m = _logged_manifest(log)
    mode = m.training.mode if m is not None and m.training is not None else "quadruped"
    cfg = SupervisorConfig()
    return cfg.biped_height_range if mode == "biped" else cfg.height_range


def logged_orientation(log: dict) -> tuple[float, ...]:
    """The logged policy's mode's nominal orientation (wxyz; level when unknown)."""
    m = _logged_manifest(log)
    return LEVEL if m is None else m.nominal_orientation


def gait_bound_of(log: dict, override: float | None = None) -> tuple[float, str]:
    """The gait bound d for the stance window, and where it came from: the override, the
    manifest of the policy named in the log's summary, else the GaitSpec default."""
    if override is not None:
        return override, "--gait-bound"
    gait, source = logged_gait(log)
    return gait.gait_bound, source


class Replay:
    """One log on one server; ``show_at(t)`` draws the instant t [s from the first row]."""

    def __init__(self, server: viser.ViserServer, log: dict, gait_bound: float, *,
                 rate_hz: float = MAX_RATE_HZ, plot_every: int = 3, window_s: float = WINDOW_S) -> None:
        self.server = server
        self.rows = log_rows(log)
        self.gait = logged_gait(log)[0]  # its desirable stance range in the status
        if not len(self.rows["t"]):
            raise HoundInputError("the log has no telemetry rows with a time")
        self.t0 = float(self.rows["t"][0, 0])
        self.x = self.rows["t"][:, 0] - self.t0
        self.duration = float(self.x[-1])
        self.rate_hz = min(rate_hz, MAX_RATE_HZ)
        self.plot_every = max(1, plot_every)
        ev = log.get("events") or []
        self.transitions = [e for e in ev if event_type(e) == "transition"]
        self.faults = [e for e in ev if event_type(e) == "fault"]
        velocity = tuple(k for k in VELOCITY_SOURCES if np.isfinite(self.rows[k]).any())  # what was recorded
        self.fault_ticks = [e["tick"] for e in self.faults if e.get("tick") is not None]
        m = _logged_manifest(log)
        self.view = View.create(server, gait_bound, velocity=velocity or ("command",), gait=self.gait,
                                height_range=logged_height_range(log),
                                margins=None if m is None else margins_model(barrier_rows(m), self.gait, m.default_pose,
                                                                             m.nominal_orientation),
                                nominal_orientation=logged_orientation(log))
        self.view.window_input.value = window_s
        gui = server.gui
        with gui.add_folder("Replay", order=1):
            self.cursor = min(self.duration, window_s)  # open on a full first window
            self.slider = gui.add_slider("time [s]", 0.0, max(np.ceil(self.duration * 100) / 100, TIME_SLIDER_STEP),
                                         TIME_SLIDER_STEP, round(self.cursor, 2))
            self.play = gui.add_button("Play", icon=viser.Icon.PLAYER_PLAY)
            self.speed = gui.add_dropdown("speed", SPEEDS, initial_value="1")
        self.playing = False
        self._dirty = True
        self._echo = False
        self._frames = 0

        @self.slider.on_update
        def _(event) -> None:
            if event.client is not None:  # a user moved it or typed a time (our assignments come with client None)
                self.cursor = min(max(float(self.slider.value), 0.0), self.duration)
                self._dirty = True
                self._echo = True  # send the value back: a typed time moves the slider's knob too

        @self.play.on_click
        def _(_) -> None:
            self.set_playing(not self.playing)

        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="replay", daemon=True)

    def set_playing(self, playing: bool) -> None:
        if playing and self.cursor >= self.duration:
            self.cursor = 0.0
        self.playing = playing
        self._dirty = True  # draw the instant it stopped at: the panels then say the slider's time
        self.play.label = "Pause" if playing else "Play"
        self.play.icon = viser.Icon.PLAYER_PAUSE if playing else viser.Icon.PLAYER_PLAY

    def status_text(self, end: int) -> str:
        t = self.rows["t"][end - 1, 0]
        tr = next((e for e in reversed(self.transitions) if (e.get("t") or -np.inf) <= t), None)
        faults = [(e["reason"], e["tick"]) for e in self.faults if (e.get("t") or -np.inf) <= t]
        cmd = self.rows["command"][end - 1]
        return "  \n".join([
            f"**{mode_name(self.rows['state'][end - 1, 0])}** · replay t {self.x[end - 1]:.2f} / {self.duration:.2f} s",
            f"command ({cmd[0]:.2f}, {cmd[1]:.2f}, {cmd[2]:.2f})",
            f"last transition: {tr['src']} → {tr['dst']} ({tr['reason']})" if tr else "last transition: —",
            stance_line(window(self.rows, end, self.view.window_s), self.gait),
            *fault_lines(faults)])

    def show_at(self, t: float, *, plots: bool = True) -> int:
        """Draw the instant ``t`` [s]; returns the number of rows up to it."""
        end = max(1, int(np.searchsorted(self.x, t, side="right")))
        rows = window(self.rows, end, self.view.window_s) if plots else {k: v[end - 1:end] for k, v in self.rows.items()}
        self.view.show(rows, self.t0, self.status_text(end) if plots else None, self.fault_ticks)
        return end

    def step(self, dt: float) -> None:
        """One frame of the replay thread: advance by ``dt`` [s of wall time] × the speed when
        playing, redraw when needed."""
        if self._echo:  # the page's box shows what the server last sent, not what was typed: send it
            self._echo = False
            value = round(self.cursor, 2)
            self.slider.value = value + TIME_SLIDER_STEP  # viser sends a value only when it changes ...
            self.slider.value = value  # ... so the typed one is sent back after a nudge
        if self.playing:
            self.cursor = min(self.duration, self.cursor + dt * float(self.speed.value))
            self.slider.value = round(self.cursor, 2)
            if self.cursor >= self.duration:
                self.set_playing(False)
                self._dirty = True
        if self.playing or self._dirty:
            plots = self._dirty or self._frames % self.plot_every == 0
            self._dirty = False
            self.show_at(self.cursor, plots=plots)
            self._frames += 1

    def _run(self) -> None:
        """Frames at ``rate_hz``, each advancing by the wall time since the last (a slow frame
        does not slow the replay: 1× keeps real time)."""
        period = 1.0 / self.rate_hz
        last = time.monotonic()
        while not self._stop.wait(period):
            now = time.monotonic()
            try:
                self.step(min(now - last, MAX_FRAME_STEP))
            except Exception as e:
                print(f"hound-dashboard: replay frame failed: {type(e).__name__}: {e}", file=sys.stderr, flush=True)
                self._stop.wait(1.0)
            last = now

    def start(self) -> "Replay":
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)
