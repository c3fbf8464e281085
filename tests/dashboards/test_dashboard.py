"""The dashboard without a browser: panel data, the 3D scene, live vs. replay, controls, CLI errors."""

from __future__ import annotations

import io
import socket
import subprocess
import time
from pathlib import Path
from types import SimpleNamespace

import mujoco
import numpy as np
import pytest

from dashboards import panels, rows as rows_mod
from dashboards.live import DashboardPortError, LiveDashboard, read_frame, start_live_dashboard
from dashboards.live_view import LiveView, open_server, stop_server
from dashboards.replay import Replay, gait_bound_of, log_rows
from dashboards.scene import RobotScene
from hound_deploy.gait import TROT
from hound_deploy.robot import LEG_NAMES, NOMINAL_POSE, NOMINAL_QPOS, qpos_indices
from hound_deploy.runlog import event_type, read_log
from hound_deploy.telemetry import FIELDS, TelemetryRing

from .conftest import DASHBOARD, DEPLOY, ROOT


class FakeController:
    """What the dashboard uses of a Controller: period, manifest.gait, truth, supervisor lists and
    the thread-safe request methods (recorded here)."""

    def __init__(self, truth: bool = True) -> None:
        self.period = 0.01
        self.manifest = SimpleNamespace(gait=TROT, training=None, default_pose=NOMINAL_POSE,
                                        nominal_orientation=(1.0, 0.0, 0.0, 0.0))  # no trained ranges or bounds
        self.truth = (lambda: {}) if truth else None
        self.supervisor = SimpleNamespace(transitions=[], faults=[], height_range=(0.25, 0.85))
        self.calls: list[tuple] = []

    def request_stop(self, reason: str) -> None:
        self.calls.append(("stop", reason))

    def request(self, action: str, source: str = "dashboard") -> None:
        self.calls.append(("request", action, source))

    def set_command(self, command) -> None:
        self.calls.append(("command", None if command is None else list(command)))


@pytest.fixture
def server():
    s = open_server("127.0.0.1", 0, "test")
    yield s
    stop_server(s)


def _rows(**over) -> dict:
    n = 5
    rows = {k: np.full((n, w), np.nan) for k, w in FIELDS.items()}
    rows["t"][:, 0] = np.arange(n) * 0.01
    rows.update(over)
    return rows


# --- numpy --------------------------------------------------------------------------------------
def test_contact_uses_the_truth_only_where_the_estimate_is_missing():
    est = np.array([[1, 0, 1, 0]] * 5, float)
    est[:2] = np.nan
    true = np.array([[0, 1, 1, 1]] * 5, float)
    c = panels.contacts(_rows(contact_est=est, contact_true=true))
    assert (c[:2] == (true[:2] > 0.5)).all() and (c[2:] == (est[2:] > 0.5)).all()


def test_stance_window_is_g_at_least_minus_d_or_stand():
    g = np.array([[0.7, 0.5, -0.7, 0.0]] * 5)
    stand = np.array([[0.0]] * 4 + [[1.0]])
    s = panels.stance_window(_rows(gait_g=g, stand=stand), gait_bound=-0.6)
    assert s[0].tolist() == [True, False, False, False] and s[4].all()


def test_panel_data_layout(synthetic_log):
    rows = log_rows(read_log(synthetic_log))
    d = panels.panel_data(rows, -0.6, rows["t"][0, 0])
    n = len(rows["t"])
    assert {k: len(v) for k, v in d.items()} == {"contacts": 15, "phase": 5, "velocity": 12, "height": 8,
                                                 "joints": 12, "timing": 7}  # each ending with the two marks
    assert all(a.shape == (n,) for v in d.values() for a in v)
    assert np.allclose(d["velocity"][1], rows["command"][:, 0]) and np.allclose(d["velocity"][9], rows["vel_true"][:, 2])
    # only what was recorded, and never a series without a finite value (it would blank the chart)
    rows["vel_est"][:] = np.nan
    d = panels.panel_data(rows, -0.6, rows["t"][0, 0], velocity=("command", "vel_est"))
    assert len(d["velocity"]) == 9 and all(np.isfinite(v).any() for v in d["velocity"][:-2])


# --- scene --------------------------------------------------------------------------------------
def test_scene_draws_every_body_geom_at_its_forward_kinematics(server):
    scene = RobotScene(server.scene)
    m = scene.model
    drawn = sorted(int(g) for grp in scene.groups for g in grp.geoms)
    assert drawn == [g for g in range(m.ngeom) if m.geom_bodyid[g] > 0] and len(drawn) == 17
    q = NOMINAL_POSE + 0.1
    th = 0.2
    quat = np.array([np.cos(th / 2), 0, 0, np.sin(th / 2)])
    scene.update(q, quat, 0.55, np.array([1, 0, 1, 0]), np.array([0.5, 0, 0]), np.array([0.4, 0.1, 0]))
    d = mujoco.MjData(m)
    d.qpos[:] = NOMINAL_QPOS
    d.qpos[2], d.qpos[3:7], d.qpos[qpos_indices(m)] = 0.55, quat, q
    mujoco.mj_kinematics(m, d)
    for grp in scene.groups:
        assert np.allclose(grp.handle.batched_positions, d.geom_xpos[grp.geoms], atol=1e-5)
        for g, wxyz in zip(grp.geoms, grp.handle.batched_wxyzs):
            mat = np.zeros(9)
            mujoco.mju_quat2Mat(mat, wxyz.astype(float))
            assert np.allclose(mat, d.geom_xmat[g], atol=1e-5)
    feet = [m.site(f"{leg}_foot").id for leg in LEG_NAMES]
    assert np.allclose(scene.markers.batched_positions, d.site_xpos[feet], atol=1e-5)
    assert (scene.markers.batched_colors[0] != scene.markers.batched_colors[1]).any()
    assert scene.cmd_arrow.visible and scene.est_arrow.visible
    tip = scene.cmd_arrow.points[0, 1] - scene.cmd_arrow.points[0, 0]  # yawed by 0.2 rad, 0.5 m per m/s
    assert np.allclose(tip[:2], 0.25 * np.array([np.cos(th), np.sin(th)]), atol=1e-5)


# --- live vs. replay ----------------------------------------------------------------------------
def _live_view(server, bound: float, **kw) -> LiveView:
    kw.setdefault("allow_control", False)
    return LiveView(server, gait_bound=bound, velocity=panels.VELOCITY_SOURCES, period=0.01,
                    act=kw.pop("act", lambda m: None), **kw)


def _live_vs_replay(path: Path, checkpoints: int = 4) -> None:
    """The live path (ring -> bridge frame -> dashboard view) and the replay draw the same."""
    log = read_log(path)
    tele = log["telemetry"]
    n = len(tele["t"])
    bound, _ = gait_bound_of(log)
    ring = TelemetryRing(capacity=n + 10)
    s1, s2 = open_server("127.0.0.1", 0, "live"), open_server("127.0.0.1", 0, "replay")
    try:
        view = _live_view(s1, bound, plot_every=1)
        c = FakeController()  # the run's faults, as the loop's supervisor had them
        c.supervisor.faults = [e for e in log.get("events") or [] if event_type(e) == "fault"]
        bridge = LiveDashboard(c, ring, lambda b: view.feed(*read_frame(io.BytesIO(b))))
        replay = Replay(s2, log, bound)
        written = 0
        for end in np.linspace(n // checkpoints, n, checkpoints).astype(int):
            for i in range(written, end):
                ring.write({k: tele[k][i] for k in FIELDS})
            written = end
            assert bridge.update()
            view.draw()
            replay.show_at(replay.x[end - 1])
            got_live, got_replay = view.view.panels.last["contacts"], replay.view.panels.last["contacts"]
            assert len(got_live) == len(got_replay) == 15
            for i, (a, b) in enumerate(zip(got_live, got_replay)):
                np.testing.assert_array_equal(a, b, err_msg=f"series {i}")
            # ... and both are the log's own contacts and schedule over the window before `end`
            t = tele["t"][:end, 0]
            w = slice(int(np.searchsorted(t, t[-1] - rows_mod.WINDOW_S)), end)
            est, true = tele["contact_est"][w], tele["contact_true"][w]
            contact = np.where(np.isnan(est), true, est) > 0.5
            sched = (tele["gait_g"][w] >= -bound) | (tele["stand"][w] > 0.5)
            lanes = np.stack(got_replay[1:13]).reshape(4, 3, -1)[:, :2]
            np.testing.assert_allclose(got_replay[0], t[w] - t[0])
            drawn = (lanes - panels.LANE_BASE[:, None, None]) / panels.LANE > 0.5  # lane base + 0.8 · state
            np.testing.assert_array_equal(drawn[:, 1], contact.T)
            np.testing.assert_array_equal(drawn[:, 0], sched.T)
    finally:
        stop_server(s1)
        stop_server(s2)


def test_replay_shows_the_live_contact_timeline_synthetic(synthetic_log):
    _live_vs_replay(synthetic_log)


def test_replay_shows_the_live_contact_timeline_of_a_deploy_log(deploy_log):
    _live_vs_replay(deploy_log)


def test_replay_slider_and_playback(server, synthetic_log):
    log = read_log(synthetic_log)
    r = Replay(server, log, -0.6)
    r.show_at(3.0)
    assert r.view.panels.last["contacts"][0][-1] == pytest.approx(3.0)
    assert "DAMPING" not in r.view.status.content and "STAND_UP" in r.view.status.content
    r.cursor = r.duration - 0.05
    r.set_playing(True)
    r.speed.value = "4"
    r.step(0.1)  # 4x: past the end, so playback stops there
    assert not r.playing and r.cursor == pytest.approx(r.duration)
    assert "POLICY" in r.view.status.content and "STAND_UP → POLICY" in r.view.status.content


# --- controls -----------------------------------------------------------------------------------
def _click(handle) -> None:
    for cb in handle._impl.update_cb:  # what viser runs on a click
        cb(SimpleNamespace(client=None, target=handle))


def test_estop_always_controls_only_with_allow_control(server):
    sent: list[dict] = []
    v = _live_view(server, -0.6, act=sent.append)
    assert set(v.controls) == {"e-stop"}
    _click(v.controls["e-stop"])
    assert sent == [{"do": "stop", "reason": "dashboard e-stop"}]
    s2 = open_server("127.0.0.1", 0, "control")
    try:
        sent.clear()
        v2 = _live_view(s2, -0.6, act=sent.append, allow_control=True)
        for name in ("stand", "walk", "damping"):
            _click(v2.controls[name])
        v2.controls["vx"].value = 0.5
        v2.controls["wz"].value = -0.3
        _click(v2.controls["send"])
        _click(v2.controls["follow"])
        _click(v2.controls["e-stop"])
    finally:
        stop_server(s2)
    # what the bridge in the loop's process makes of them: the controller's thread-safe methods only
    c = FakeController()
    bridge = LiveDashboard(c, TelemetryRing(), lambda b: None, allow_control=True)
    for msg in sent + [{"do": "request", "action": "reboot"}, {"do": "shell", "cmd": "rm"}]:
        bridge.handle(msg)
    assert c.calls == [("request", "stand", "dashboard"), ("request", "walk", "dashboard"),
                       ("request", "damping", "dashboard"), ("command", [0.5, 0.0, -0.3]), ("command", None),
                       ("stop", "dashboard e-stop")]


def test_the_loop_side_enforces_control_and_bounds_whatever_the_page_sends(capsys):
    """A page (or any websocket client) may send anything: without --allow-control only the e-stop
    is carried out; commands are clamped to the policy's ranges and non-finite ones refused."""
    c = FakeController()
    closed = LiveDashboard(c, TelemetryRing(), lambda b: None)
    for msg in ({"do": "request", "action": "walk"}, {"do": "command", "value": [1.0, 0, 0]},
                {"do": "stop", "reason": "<script>"}):
        closed.handle(msg)
    assert c.calls == [("stop", "dashboard e-stop")]
    assert capsys.readouterr().err.count("control is not enabled") == 2
    c = FakeController()
    open_ = LiveDashboard(c, TelemetryRing(), lambda b: None, allow_control=True)
    (lo, hi) = open_.limits
    for v in ([1e300, 0, 0], [-1e300, 5, -5], [float("nan"), 0, 0], ["a", 0, 0], [1, 2]):
        open_.handle({"do": "command", "value": v})
    assert c.calls == [("command", [hi[0], 0.0, 0.0]), ("command", [lo[0], hi[1], lo[2]])]
    assert capsys.readouterr().err.count("refused command") == 3


def test_bridge_sends_only_new_rows_and_status():
    frames: list = []
    ring = TelemetryRing()
    c = FakeController()
    c.supervisor.transitions.append(SimpleNamespace(src="STAND_UP", dst="POLICY", reason="done"))
    bridge = LiveDashboard(c, ring, lambda b: frames.append(read_frame(io.BytesIO(b))))
    assert not bridge.update() and not frames
    for k in range(3):
        ring.write({"t": k * 0.01, "state": 3})
    assert bridge.update() and not bridge.update()
    rows, status = frames[0]
    assert set(rows) == set(rows_mod.FIELDS_USED) and rows["t"][:, 0].tolist() == [0.0, 0.01, 0.02]
    assert status["transition"] == ["STAND_UP", "POLICY", "done"] and status["fault"] is None


def test_dashboard_process_starts_serves_and_stops():
    ring = TelemetryRing()
    d = start_live_dashboard(FakeController(), ring, host="127.0.0.1", port=0)
    try:
        import urllib.request

        assert b"<html" in urllib.request.urlopen(d.url, timeout=10).read().lower()
        ring.write({"t": 5.0, "state": 3, "q": NOMINAL_POSE, "quat": np.array([1.0, 0, 0, 0])})
        for _ in range(100):
            if d.updates:
                break
            time.sleep(0.02)
        assert d.updates == 1 and d.proc.poll() is None
    finally:
        d.stop()
    assert d.proc.returncode == 0 and not any(t.is_alive() for t in d._threads)


# --- bad input ----------------------------------------------------------------------------------
def _cli(*args, timeout=60):
    return subprocess.run([*DASHBOARD, *args], capture_output=True, text=True, timeout=timeout, cwd=ROOT)


def _one_line_error(r) -> str:
    assert r.returncode == 2, r.stdout + r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    return lines[0]


def test_a_cut_log_replays_what_it_holds(tmp_path, deploy_log):
    """A log cut short (a killed run: no footer, a record cut in two) gives back every whole row."""
    from hound_deploy.runlog import read_log

    full = read_log(deploy_log)["telemetry"]["t"]
    cut = tmp_path / "cut.mcap"
    data = deploy_log.read_bytes()
    for share in (0.999, 0.5):  # the footer gone (every row there), then half the rows
        cut.write_bytes(data[: int(len(data) * share)])
        rows = read_log(cut)["telemetry"]["t"]
        assert 0 < len(rows) <= len(full) and (rows[:, 0] == full[: len(rows), 0]).all()
        assert share > 0.9 or len(rows) < 0.9 * len(full)
    r = _cli("--log", str(cut), "--export-png", str(tmp_path / "cut.png"))
    assert r.returncode == 0 and (tmp_path / "cut.png").stat().st_size > 0, r.stderr
    cut.write_bytes(data[:20])  # nothing whole in it
    assert str(cut) in _one_line_error(_cli("--log", str(cut)))


def test_foreign_mcap_and_non_mcap_are_one_clear_error(tmp_path):
    from mcap.writer import Writer

    foreign = tmp_path / "camera.mcap"
    with open(foreign, "wb") as f:
        w = Writer(f)
        w.start()
        ch = w.register_channel(topic="/camera", message_encoding="json", schema_id=0)
        w.add_message(ch, log_time=0, publish_time=0, data=b"{}")
        w.finish()
    assert "foreign" in _one_line_error(_cli("--log", str(foreign)))
    text = tmp_path / "notes.mcap"
    text.write_text("not an mcap file\n" * 10)
    assert str(text) in _one_line_error(_cli("--log", str(text)))
    assert "no such log" in _one_line_error(_cli("--log", str(tmp_path / "missing.mcap")))


@pytest.fixture
def busy_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        yield s.getsockname()[1]


def test_busy_port_raises_an_error_naming_it(busy_port):
    with pytest.raises(DashboardPortError, match=f"port {busy_port} on 127.0.0.1"):
        start_live_dashboard(FakeController(), TelemetryRing(), host="127.0.0.1", port=busy_port)


def test_busy_port_replay_exits_2_naming_it(busy_port, synthetic_log):
    line = _one_line_error(_cli("--log", str(synthetic_log), "--port", str(busy_port)))
    assert f"port {busy_port}" in line and "with --port" in line  # its own flag


def test_replay_and_live_default_to_different_ports():
    from dashboards.cli import parser
    from dashboards.live import exposure_warning
    from hound_deploy.cli import deploy_parser

    live = deploy_parser().parse_args(["--hw", "sim"]).dashboard_port
    assert parser().parse_args(["--log", "x.mcap"]).port != live
    assert exposure_warning("127.0.0.1", True) is None
    assert "can drive the robot" in exposure_warning("0.0.0.0", True)


def test_busy_port_hound_deploy_fails_clearly(busy_port, tmp_path):
    r = subprocess.run([*DEPLOY, "--hw", "sim", "--duration", "1", "--dashboard-port", str(busy_port)],
                       capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert r.returncode == 2 and f"port {busy_port}" in r.stderr and "Traceback" not in r.stderr, r.stderr


# --- figure -------------------------------------------------------------------------------------
def test_export_png(tmp_path, synthetic_log):
    out = tmp_path / "fig.png"
    r = _cli("--log", str(synthetic_log), "--export-png", str(out), "--range", "2:9")
    assert r.returncode == 0, r.stderr
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 20_000
    import matplotlib.image

    h, w = matplotlib.image.imread(out).shape[:2]
    assert w > 1000 and h > 500


def test_export_a_comparison_of_two_logs(tmp_path, synthetic_log, deploy_log):
    """The paper's second layout (contacts over the x-velocity), two logs side by side."""
    import matplotlib.image

    out = tmp_path / "compare.png"
    r = _cli("--log", str(deploy_log), "--compare", str(synthetic_log), "--layout", "velocity", "--export-png", str(out))
    assert r.returncode == 0, r.stderr
    assert "2 logs, velocity layout" in r.stdout
    h, w = matplotlib.image.imread(out).shape[:2]
    assert w > 2000 and h > 500  # two columns
    r = _cli("--log", str(deploy_log), "--compare", str(synthetic_log))
    assert r.returncode == 2 and "go with --export-png" in r.stderr and "Traceback" not in r.stderr
    r = _cli("--log", str(deploy_log), "--compare", str(tmp_path / "missing.mcap"), "--export-png", str(out))
    assert r.returncode == 2 and "missing.mcap" in r.stderr and "Traceback" not in r.stderr


def _upgrade(port: int, origin: str | None, host: str, cookie: str | None = None) -> int:
    """The HTTP status of a websocket upgrade request with these headers (101: accepted)."""
    import base64
    import http.client

    c = http.client.HTTPConnection("127.0.0.1", port, timeout=10)
    headers = {"Host": host, "Upgrade": "websocket", "Connection": "Upgrade", "Sec-WebSocket-Version": "13",
               "Sec-WebSocket-Key": base64.b64encode(b"0123456789abcdef").decode()}
    if origin is not None:
        headers["Origin"] = origin
    if cookie is not None:
        headers["Cookie"] = cookie
    c.putrequest("GET", "/", skip_host=True, skip_accept_encoding=True)
    for k, v in headers.items():
        c.putheader(k, v)
    c.endheaders()
    status = c.getresponse().status
    c.close()
    return status


def test_a_websocket_from_another_site_is_refused(server):
    """A page elsewhere (or a DNS-rebound name) cannot open the dashboard's websocket; its own page can."""
    port = server.get_port()
    here = f"127.0.0.1:{port}"
    for origin, host in (("http://evil.example", here), ("null", here), (None, here),
                         (f"http://127.0.0.1:{port + 1}", here),
                         (f"http://rebind.example:{port}", f"rebind.example:{port}")):  # DNS rebinding
        assert _upgrade(port, origin, host) == 403, (origin, host)
    assert _upgrade(port, f"http://{here}", here) == 101  # the page it served


def test_origin_rule():
    from dashboards.origin import allowed

    assert allowed("http://127.0.0.1:8080", "127.0.0.1:8080", {"127.0.0.1"})
    assert allowed("http://localhost:8080", "localhost:8080", {"127.0.0.1"})
    assert allowed("http://robot.lan:8080", "robot.lan:8080", {"robot.lan"})  # --host robot.lan
    assert not allowed("http://robot.lan:8080", "robot.lan:8080", {"127.0.0.1"})
    assert not allowed(None, "127.0.0.1:8080", {"127.0.0.1"})
    assert not allowed("https://127.0.0.1:8080", "127.0.0.1:8080", {"127.0.0.1"})


def test_the_live_dashboards_websocket_needs_this_runs_token():
    """The page loaded with the printed URL gets the token as a cookie; a websocket without it is refused."""
    import urllib.request

    d = start_live_dashboard(FakeController(), TelemetryRing(), host="127.0.0.1", port=0)
    try:
        assert "/?token=" in d.url and len(d.token) >= 16
        here = f"127.0.0.1:{d.port}"
        assert _upgrade(d.port, f"http://{here}", here) == 403
        assert _upgrade(d.port, f"http://{here}", here, cookie="hound_dashboard=guess") == 403
        page = urllib.request.urlopen(d.url, timeout=10)
        cookie = page.headers["Set-Cookie"].split(";")[0]
        assert cookie == f"hound_dashboard={d.token}" and "SameSite=Strict" in page.headers["Set-Cookie"]
        assert "Set-Cookie" not in urllib.request.urlopen(f"http://{here}/?token=guess", timeout=10).headers
        assert _upgrade(d.port, f"http://{here}", here, cookie=cookie) == 101
        assert _upgrade(d.port, "http://evil.example", here, cookie=cookie) == 403  # the Origin still counts
    finally:
        d.stop()


@pytest.mark.parametrize("rng, message", [("5:2", "START must be before END"), ("3:3", "START must be before END"),
                                         ("500:600", "the log spans 0 to"), ("a:b", "expected START:END")])
def test_an_empty_or_inverted_range_is_an_error(tmp_path, synthetic_log, rng, message):
    out = tmp_path / "fig.png"
    assert message in _one_line_error(_cli("--log", str(synthetic_log), "--export-png", str(out), "--range", rng))
    assert not out.exists()


def test_every_fault_is_listed_with_its_tick():
    from dashboards.rows import MAX_FAULTS_SHOWN, fault_lines

    assert fault_lines([]) == ["last fault: none"]
    assert fault_lines([("stale IMU", 7)]) == ["last fault: stale IMU (tick 7)"]
    many = [(f"fault {k}", 10 + k) for k in range(MAX_FAULTS_SHOWN + 3)]
    last, every = fault_lines(many)
    assert last == f"last fault: fault {MAX_FAULTS_SHOWN + 2} (tick {MAX_FAULTS_SHOWN + 12})"
    assert every.startswith(f"all {len(many)} faults: tick 10: fault 0; tick 11: fault 1") and every.endswith("and 3 more")
    c = FakeController()
    c.supervisor.faults += [{"reason": "stale IMU", "tick": 5}, {"reason": "tilt beyond 50 deg", "tick": 9}]
    status = LiveDashboard(c, TelemetryRing(), lambda b: None).status()
    assert status["faults"] == [("stale IMU", 5), ("tilt beyond 50 deg", 9)] and status["fault"] == ("tilt beyond 50 deg", 9)


def test_the_stance_line_reports_the_papers_figures():
    """A rotary gallop at 1.26 m/s whose legs each stand 0.40 s: the line says the clock's
    desirable range [0.29, 0.43] s and 79 %, as the paper reports."""
    from hound_deploy.gait import PRESETS
    from dashboards.rows import stance_line

    dt, n = 0.01, 600
    t = np.arange(n) * dt
    rows = _rows()
    rows = {k: np.full((n, v.shape[1]), np.nan) for k, v in rows.items()}
    rows["t"][:, 0] = t
    rows["stand"][:, 0] = 0.0
    rows["command"][:] = (1.26, 0.0, 0.0)
    stance = np.arange(n) % 72 < 40  # 0.40 s stance in a 0.72 s cycle
    rows["contact_est"][:] = np.repeat(stance[:, None], 4, axis=1)
    line = stance_line(rows, PRESETS["rotary_gallop"])
    assert "desirable 0.29–0.43 s" in line and "RH 0.40 s (79 %)" in line, line
    rows["stand"][:, 0] = 1.0
    assert "stand mode" in stance_line(rows, PRESETS["rotary_gallop"])


# --- issue 21: the paper's figures and the field instrument ------------------------------------
def _gallop_rows(n: int = 600, stance_ticks: int = 40) -> dict:
    """A rotary gallop at 1.26 m/s whose legs each stand ``stance_ticks`` × 10 ms per 0.72 s cycle."""
    rows = {k: np.full((n, FIELDS[k]), np.nan) for k in rows_mod.FIELDS_USED}
    rows["t"][:, 0] = np.arange(n) * 0.01
    rows["tick"][:, 0] = np.arange(n)
    rows["state"][:, 0] = 3
    rows["stand"][:, 0] = 0.0
    rows["command"][:] = (1.26, 0.0, 0.0)
    rows["contact_est"][:] = np.repeat((np.arange(n) % 72 < stance_ticks)[:, None], 4, axis=1)
    return rows


def test_the_lift_off_window_is_the_desirable_stance_range_after_each_touchdown():
    from hound_deploy.gait import PRESETS

    rows = _gallop_rows()
    bars = panels.lift_off_windows(rows, PRESETS["rotary_gallop"])
    t = rows["t"][:, 0]
    on = np.isfinite(bars[:, 0])
    first = t[on & (t < 1.44)] - 0.72  # after the touchdown at 0.72 s: 0.29–0.43 s on, the paper's range
    assert first.min() == pytest.approx(0.29, abs=0.011) and first.max() == pytest.approx(0.43, abs=0.011)
    assert np.isfinite(bars[72 + 40, 0])  # its lift-off 0.40 s later falls on the bar: a stance as desired
    assert np.all(bars[on, 0] == panels.LANE_BASE[0] + panels.LIFT_OFF_LEVEL)
    rows["stand"][:, 0] = 1.0
    assert np.isnan(panels.lift_off_windows(rows, PRESETS["rotary_gallop"])).all()


def test_mode_changes_and_faults_are_marked_on_every_panel():
    rows = _gallop_rows(100)
    rows["state"][:50, 0] = 2
    rows["state"][80:, 0] = 1
    d = panels.panel_data(rows, -0.6, 0.0, fault_ticks=[80])
    for name, series in d.items():
        change, fault = series[-2], series[-1]
        assert np.flatnonzero(np.isfinite(change)).tolist() == [50, 80], name
        assert np.flatnonzero(np.isfinite(fault)).tolist() == [80], name


def test_height_heading_and_joint_panels(server):
    rows = _gallop_rows(50)
    rows["height_est"][:, 0], rows["height_true"][:, 0] = 0.52, 0.55
    rows["quat"][:] = (np.cos(np.pi / 8), 0.0, 0.0, np.sin(np.pi / 8))  # heading 45 deg
    rows["q"][:] = np.arange(12)
    rows["q_target"][:] = np.arange(12) + 0.5
    rows["tau"][:] = -np.arange(12)
    p = panels.Panels.create(server.gui, -0.6, height_range=(0.3, 0.9))
    d = p.compute(rows, 0.0)
    x, est, true, lo, hi, heading = d["height"][:6]
    assert (est == 0.52).all() and (true == 0.55).all() and (lo == 0.3).all() and (hi == 0.9).all()
    assert heading == pytest.approx(np.full(50, 45.0))
    assert [a[0] for a in d["joints"][1:10]] == [0, 1, 2, 0.5, 1.5, 2.5, 0, -1, -2]  # RH: q, target, torque
    p.set_leg("LF")
    assert [a[0] for a in p.compute(rows, 0.0)["joints"][1:4]] == [9, 10, 11]
    assert p.handles["joints"].series[1]["label"].startswith("LF_")
    p.set_pitch_range(60.0)
    assert tuple(p.handles["phase"].scales["deg"]["range"]) == (-60.0, 60.0)
    for name, h in p.handles.items():  # every time axis says what it is
        axis = h.axes[0]
        assert (axis["label"] if isinstance(axis, dict) else axis.label) == "t [s]", name


def test_the_space_key_and_the_telemetry_panels_button_are_e_stops(server):
    sent: list[dict] = []
    v = _live_view(server, -0.6, act=sent.append)
    button, command = v.view.estops
    _click(button)
    for cb in command._impl.trigger_cb:  # what viser runs when the page's hotkey fires
        cb(SimpleNamespace(client=None, target=command))
    assert command.hotkey == "space"
    assert sent == [{"do": "stop", "reason": "dashboard e-stop"}] * 2


def test_the_ground_moves_under_a_walking_robot(server):
    s = RobotScene(server.scene)
    s.move_ground(0.0, np.array([1.0, 0.0, 0.0]))
    for k in range(1, 31):  # 0.3 s at 1 m/s, heading 0
        s.move_ground(0.01 * k, np.array([1.0, 0.0, 0.0]))
    assert s.travel == pytest.approx([0.3, 0.0])
    assert s.ground.position[0] == pytest.approx(-0.3) and s.ground.position[1] == pytest.approx(0.0)
    s.move_ground(50.0, np.array([1.0, 0.0, 0.0]))  # a seek: no travel
    assert s.travel == pytest.approx([0.3, 0.0])


def test_a_typed_replay_time_moves_the_slider_and_1x_keeps_real_time(server, synthetic_log):
    r = Replay(server, read_log(synthetic_log), -0.6)
    r.slider.value = 2.345  # what the page's number box sends ...
    for cb in r.slider._impl.update_cb:
        cb(SimpleNamespace(client=object(), target=r.slider))  # ... from a client
    r.step(0.0)
    assert r.cursor == pytest.approx(2.345) and r.slider.value == pytest.approx(2.35, abs=0.006)
    r.set_playing(True)
    r.step(0.25)  # a frame that came 0.25 s of wall time after the last advances 0.25 s at 1x
    assert r.cursor == pytest.approx(2.595)


def test_the_window_length_is_the_viewers(server, synthetic_log):
    r = Replay(server, read_log(synthetic_log), -0.6)
    r.view.window_input.value = 2.0
    r.show_at(r.duration)
    x = r.view.panels.last["contacts"][0]
    assert x[-1] - x[0] == pytest.approx(2.0, abs=0.02)


def _standing_row(model) -> dict:
    """One telemetry row of the robot standing still in its nominal pose, in stand mode."""
    import mujoco
    from hound_deploy import robot

    d = mujoco.MjData(model.model)
    d.qpos[:] = robot.NOMINAL_QPOS
    mujoco.mj_kinematics(model.model, d)
    feet = d.site_xpos[[model.model.site(s).id for s in robot.FOOT_SITES], 2]
    height = robot.NOMINAL_QPOS[2] - (feet.min() - robot.FOOT_RADIUS)  # the feet on the ground
    return {"q": NOMINAL_POSE.copy(), "dq": np.zeros(12), "quat": np.array([1.0, 0, 0, 0]),
            "height_est": np.array([height]), "height_true": np.array([np.nan]), "contact_est": np.ones(4),
            "contact_true": np.full(4, np.nan), "phase": np.zeros(1), "gait_g": np.ones(4), "stand": np.ones(1),
            "command": np.zeros(3), "vel_est": np.zeros(3), "gyro": np.zeros(3)}


def test_barrier_margins_of_the_trained_bounds():
    from hound_deploy.bundle import read_manifest
    from dashboards.margins import MarginsModel, margins_html

    m = read_manifest(ROOT / "policies" / "gallop.pt")
    model = MarginsModel(m.training.barriers, m.gait, m.default_pose)
    row = _standing_row(model)
    got = {g.name: g for g in model.margins(row)}
    assert set(got) == {b.name for b in m.training.barriers}
    assert not [g.name for g in got.values() if g.violated]  # standing in the nominal pose keeps every bound
    tripod = read_manifest(ROOT / "policies" / "tripod.pt")  # ... but not the tripod's: LF must stay up
    bad = [g for g in MarginsModel(tripod.training.barriers, tripod.gait, tripod.default_pose).margins(row) if g.violated]
    assert {(g.name, g.element) for g in bad} == {("gait", "LF"), ("foot_clearance", "LF")}
    assert got["body_height_front"].value == pytest.approx(got["body_height_hind"].value, abs=0.05)
    row["dq"] = np.zeros(12)
    row["dq"][5] = 17.0  # LH_knee beyond the gallop's trained ±16 rad/s
    row["command"] = np.array([0.5, 0.0, 0.0])  # 0.5 m/s asked, standing: a velocity error
    got = {g.name: g for g in model.margins(row)}
    assert got["joint_vel"].violated and got["joint_vel"].element == "LH_knee" and got["joint_vel"].value == 17.0
    assert got["vel_error_x"].violated and got["vel_error_x"].value == pytest.approx(0.5)
    text = margins_html(list(got.values()))
    assert "2 violated" in text and "LH_knee" in text and "#d62728" in text
    assert "records no trained constraint bounds" in margins_html([])


def test_live_and_replay_show_the_margins_or_say_the_bundle_has_none(server, deploy_log):
    from dashboards.live_view import margins_model
    from hound_deploy.bundle import read_manifest

    m = read_manifest(ROOT / "policies" / "tripod.pt")
    model = margins_model([b.to_dict() for b in m.training.barriers], m.gait, m.default_pose.tolist())
    v = _live_view(server, -0.6, margins=model)
    rows = log_rows(read_log(deploy_log))
    v.feed({k: a[:300] for k, a in rows.items()}, {})
    v.draw()
    assert "Barrier margins" in v.view.margins_view.content and "in [" in v.view.margins_view.content
    assert margins_model(None, m.gait, m.default_pose.tolist()) is None  # trot.pt, stand.pt: none recorded
    r = Replay(open_server("127.0.0.1", 0, "r"), read_log(deploy_log), -0.6)  # the stand bundle: no bounds
    r.show_at(r.duration)
    assert "records no trained constraint bounds" in r.view.margins_view.content


def test_the_panels_draw_pitch_and_heading_in_the_policys_mode():
    """An upright biped (its manifest's nominal orientation) reads pitch 0 in the phase panel, and
    its heading the way it faces; a quadruped's rows the same as before."""
    from dashboards.panels import panel_data
    from hound_deploy.rotations import quat_mul
    from hound_deploy.telemetry import FIELDS
    from hound_deploy.training_contract import NOMINAL_ORIENTATION

    n = 5
    rows = {k: np.zeros((n, w)) for k, w in FIELDS.items()}
    rows["t"][:, 0] = np.arange(n) * 0.01
    turned = np.array([np.cos(0.25), 0.0, 0.0, np.sin(0.25)])  # 0.5 rad of heading
    rows["quat"][:] = quat_mul(turned, np.array(NOMINAL_ORIENTATION["biped"]))
    biped = panel_data(rows, 0.3, 0.0, nominal_orientation=NOMINAL_ORIENTATION["biped"])
    np.testing.assert_allclose(biped["phase"][2], 0.0, atol=1e-9)  # upright: level in its frame
    np.testing.assert_allclose(biped["height"][5], np.degrees(0.5), atol=1e-9)
    level = panel_data(rows, 0.3, 0.0)
    np.testing.assert_allclose(level["phase"][2], -90.0, atol=1e-6)  # the body frame's pitch, nose up
