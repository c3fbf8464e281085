"""Identification end to end: a simulated robot plays hidden actuator figures, ``hound-deploy
--excite`` records a hung-up run of it through the real loop and CAN link, ``hound-eval sysid``
finds the figures back from the logs alone; and each bad input is one line."""

import json
import subprocess
import sys

import numpy as np
import pytest

from hound_deploy import robot
from sim2sim.actuator_params import ActuatorParams, load_params
from tests.deploy.test_deploy_cli import deploy

EVAL = [sys.executable, "-c", "import sys; from sim2sim.cli import main; sys.exit(main())"]
HIDDEN = """
[kind.roll]
damping = 1.5
friction = 2.0
[kind.hip]
armature = 0.112   # 2 x the robot file's
damping = 2.0
friction = 3.0
kp_scale = 0.8     # the drivers' effective PD: softer than commanded
[kind.knee]
armature = 0.112
damping = 2.0
friction = 3.0
kd_scale = 1.3
[joint.LF_knee]    # one motor differs
friction = 4.0
[joint.LH_knee]    # a weaker motor: walking asks it for more
torque_limit = 90.0
[drivers]
reply_latency = 0.0015
[imu]
gyro_lag = 0.004
"""
EXCITE = "multisine,joints=all,amp=0.25,band=0.3-3,duration=16"
TOLERANCE = 0.15
"""The acceptance: each identified figure within 15 % of the hidden one (latency within 1 ms)."""


def hound_eval(*args, timeout=300):
    return subprocess.run([*EVAL, *args], capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def hung_run(tmp_path_factory):
    """One excitation run of the hidden robot on a stand: (folder, hidden params, report)."""
    d = tmp_path_factory.mktemp("sysid")
    (d / "hidden.toml").write_text(HIDDEN)
    r = deploy("--hw", "sim", "--sim-fixed-base", "--sim-params", str(d / "hidden.toml"), "--excite", EXCITE,
               "--no-dashboard", "--log", str(d / "run.mcap"), "--report", str(d / "r.json"), timeout=300)
    rep = json.loads((d / "r.json").read_text())
    assert rep["hung_up"] and rep["excitation"].startswith("multisine on RH_roll+"), rep
    assert "POLICY" in [t["dst"] for t in rep["transitions"]], (r.stdout, r.stderr)
    return d, load_params(d / "hidden.toml"), rep


@pytest.fixture(scope="module")
def walked(hung_run):
    """A walking run of the same hidden robot (trot.pt at 0.5 m/s): its MCAP log."""
    d, _, _ = hung_run
    r = deploy("--hw", "sim", "--sim-params", str(d / "hidden.toml"), "--policy", "policies/trot.pt",
               "--command", "0.5,0,0", "--duration", "12", "--no-dashboard", "--log", str(d / "walk.mcap"))
    assert r.returncode in (0, 3), r.stderr
    return d / "walk.mcap"


@pytest.fixture(scope="module")
def identified(hung_run, walked):
    """``hound-eval sysid`` on the hung-up run and the walk: (its completed process, the output folder)."""
    d, _, _ = hung_run
    return hound_eval("sysid", str(d / "run.mcap"), str(walked), "--out", str(d / "out")), d / "out"


def test_sysid_finds_the_hidden_figures(hung_run, identified):
    d, hidden, _ = hung_run
    r, _ = identified
    assert r.returncode == 0, r.stdout + r.stderr
    found = load_params(d / "out" / "fidelity.toml")
    report = json.loads((d / "out" / "sysid.json").read_text())
    assert (d / "out" / "fit.png").stat().st_size > 10_000
    assert abs(found.reply_latency - hidden.reply_latency) <= 0.001, report["latency"]
    assert any("the trunk moved" in x for x in report["not_identified"])  # the walk told the drivers only
    assert report["gyro_lag_s"]["identified"] and abs(found.gyro_lag - hidden.gyro_lag) <= 0.001, report["gyro_lag_s"]
    assert any(x.startswith("encoder offsets: ") for x in report["not_identified"])  # said, with the reason
    identified = 0
    for i, joint in enumerate(robot.JOINT_NAMES):
        for f in ("armature", "damping", "friction"):
            fig = report["joints"][joint][f]
            if fig["identified"]:
                identified += 1
                truth = getattr(hidden, f)[i]
                assert abs(fig["value"] - truth) <= TOLERANCE * truth, (joint, f, fig, truth)
                assert getattr(found, f)[i] == pytest.approx(fig["value"], rel=1e-5)
            else:  # said, with the reason, and the robot file's value kept
                assert any(line.startswith(f"{joint} {f}:") for line in report["not_identified"])
                assert getattr(found, f)[i] == getattr(ActuatorParams.defaults(), f)[i]
    assert identified >= 30, report["not_identified"]  # nearly every figure, from one 16 s run
    for i, joint in enumerate(robot.JOINT_NAMES):  # the drivers' own figures, from the replies' torque
        for f in ("kp_scale", "kd_scale"):
            fig = report["joints"][joint][f]
            assert fig["identified"] and abs(fig["value"] - getattr(hidden, f)[i]) <= TOLERANCE * getattr(hidden, f)[i]
            assert getattr(found, f)[i] == pytest.approx(fig["value"], rel=1e-5)
        limit = report["joints"][joint]["torque_limit"]
        if joint == "LH_knee":  # the one the walk saturated
            assert limit["identified"] and abs(limit["value"] - 90.0) <= TOLERANCE * 90.0, limit
            assert found.torque_limit[i] == pytest.approx(limit["value"], rel=1e-5)
            ts = report["torque_speed"].get(joint)  # told where its clamped replies spanned the speeds
            assert ts is None or abs(ts["slope_nm_per_rad_s"]) <= max(ts["half_width"], 0.1), ts  # the sim has none
        else:  # never clamped: said, and the CAN range kept
            assert not limit["identified"] and limit["value"] is None and found.torque_limit[i] == np.inf
    assert any(x.startswith("torque_limit kept at the CAN range for 11 motors") for x in report["not_identified"])
    assert "not identified" in r.stdout and "latency" in r.stdout


def test_the_excitation_starts_with_policy_faded_in(hung_run):
    """The signal plays from the start of POLICY (the stand-up's policy calls do not use it up):
    targets at the default pose as POLICY begins, the full amplitude later."""
    from hound_deploy.runlog import read_log
    from hound_deploy.supervisor import Mode

    d, _, _ = hung_run
    tele = read_log(d / "run.mcap")["telemetry"]
    policy = tele["state"][:, 0] == Mode.POLICY
    away = np.abs(tele["q_target"][policy] - robot.NOMINAL_POSE).max(1)
    # (the first POLICY row holds the stand-up's last target: the transition is logged with it)
    assert away[1:6].max() < 0.01 and away.max() > 0.2, (away[:6], away.max())


def test_a_run_on_the_ground_tells_latency_and_the_drivers_but_not_the_joints(tmp_path):
    r = deploy("--hw", "sim", "--duration", "6", "--no-dashboard", "--log", str(tmp_path / "run.mcap"))
    assert r.returncode in (0, 3), r.stderr
    e = hound_eval("sysid", str(tmp_path / "run.mcap"), "--out", str(tmp_path / "out"))
    assert e.returncode == 0, e.stderr
    report = json.loads((tmp_path / "out" / "sysid.json").read_text())
    assert report["latency"]["median_ms"] > 0
    assert any("the trunk moved" in x or "no log with the trunk held still" in x for x in report["not_identified"])
    joints = report["joints"].values()
    assert not any(f in figs for figs in joints for f in ("armature", "damping", "friction"))  # not fitted
    # the drivers' law holds whatever the feet do: a standing run tells their gains (as commanded here)
    assert all(figs[f]["identified"] and abs(figs[f]["value"] - 1.0) < 0.05 for figs in joints
               for f in ("kp_scale", "kd_scale"))


@pytest.mark.parametrize("make, message", [
    (lambda d: d / "none.mcap", "no such log"),
    (lambda d: (d / "x.mcap").write_text("not a log") and d / "x.mcap", "x.mcap: "),
])
def test_bad_logs_are_one_line_and_write_nothing(tmp_path, make, message):
    path = make(tmp_path)
    r = hound_eval("sysid", str(path), "--out", str(tmp_path / "out"))
    assert r.returncode == 2 and message in r.stderr and "Traceback" not in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "out" / "fidelity.toml").exists()


def test_a_can_log_of_other_ids_is_refused(hung_run, tmp_path):
    d, _, _ = hung_run
    from hw.config import DEFAULT_CONFIG_PATH

    shipped = DEFAULT_CONFIG_PATH.read_text()
    other = shipped.replace("motor_ids = [1, 2, 3]", "motor_ids = [41, 42, 43]")
    assert other != shipped
    (tmp_path / "other.toml").write_text(other)
    r = hound_eval("sysid", str(d / "run.mcap"), "--config", str(tmp_path / "other.toml"), "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and "another robot or config" in r.stderr, r.stderr
    assert not (tmp_path / "o" / "fidelity.toml").exists()


def test_too_short_a_run_is_refused(tmp_path):
    deploy("--hw", "sim", "--duration", "2.5", "--no-dashboard", "--log", str(tmp_path / "run.mcap"))
    r = hound_eval("sysid", str(tmp_path / "run.mcap"), "--out", str(tmp_path / "out"))
    assert r.returncode == 2 and "too short a run" in r.stderr, r.stderr


def test_excitation_spec_signal_is_bounded_and_faded():
    from hound_deploy.excitation import ExcitationBundle, ExcitationSpec

    spec = ExcitationSpec.parse("chirp,joints=knee+LF_hip,amp=0.3,band=0.5-4,duration=10")
    b = ExcitationBundle(spec)
    obs = np.zeros((1, b.manifest.observation_size))
    targets = np.array([b.manifest.joint_targets(b.act(obs))[0] for _ in range(1100)]) - b.manifest.default_pose
    moved = np.abs(targets).max(0) > 0.25
    assert [j for j, m in zip(robot.JOINT_NAMES, moved) if m] == ["RH_knee", "LH_knee", "RF_knee", "LF_hip", "LF_knee"]
    assert np.abs(targets).max() <= 0.3 + 1e-6
    assert np.abs(targets[0]).max() < 0.01 and np.abs(targets[1000:]).max() == 0  # faded in; zero after it
    assert not b.pure  # a stateful runtime: never warmed


def test_replay_gaps_shrink_with_the_identified_figures(tmp_path, hung_run, identified):
    """A walking log of the hidden robot against the simulator: the joint-tracking and velocity
    gaps with the identified figures are at most half those with the robot file's."""
    d, _, _ = hung_run
    _, out = identified
    walk = tmp_path / "walk.mcap"
    r = deploy("--hw", "sim", "--sim-params", str(d / "hidden.toml"), "--policy", "policies/trot.pt",
               "--command", "0.5,0,0", "--duration", "12", "--no-dashboard", "--log", str(walk))
    assert r.returncode in (0, 3), r.stderr
    fid = str(out / "fidelity.toml")
    e = hound_eval("replay", str(walk), "--policy", "policies/trot.pt", "--fidelity", fid, "--out", str(tmp_path / "rp"))
    assert e.returncode == 0, e.stdout + e.stderr
    rep = json.loads((tmp_path / "rp" / "replay.json").read_text())
    default, found = rep["gaps"]["defaults"], rep["gaps"][fid]
    k = "joint_tracking_rms_rad"
    for kind in ("all", "knee"):  # (the roll joints' tracking hardly depends on these figures)
        assert abs(found[k][kind]) <= 0.5 * abs(default[k][kind]), (kind, default[k], found[k])
    assert abs(found["forward_speed_rmse"]) <= 0.5 * abs(default["forward_speed_rmse"]), rep["gaps"]
    assert (tmp_path / "rp" / "index.html").read_text().count("<tr>") >= 10
    assert (tmp_path / "rp" / "overlay.png").stat().st_size > 10_000  # robot and simulator on one time axis
    assert "gap (replay - log)" in e.stdout


def test_the_identified_file_gives_the_hidden_robots_transfer_ratio(tmp_path, hung_run, identified):
    """``hound-eval treadmill --fidelity``: trot.pt's transfer ratio (faithful / ideal speed error)
    with the identified figures is nearer the hidden robot's than with the robot file's."""
    d, _, _ = hung_run
    _, out = identified

    def ratio(*extra):
        o = tmp_path / f"tm{len(list(tmp_path.iterdir()))}"
        r = hound_eval("treadmill", "--policy", "policies/trot.pt", "--speeds", "1.0", "--segment", "6",
                       *extra, "--out", str(o))
        assert r.returncode == 0, r.stderr
        return json.loads((o / "treadmill.json").read_text())["transfer"][0]["speed_rmse_ratio"]

    hidden, default = ratio("--fidelity", str(d / "hidden.toml")), ratio()
    found = ratio("--fidelity", str(out / "fidelity.toml"))
    assert abs(found - hidden) <= 0.5 * abs(default - hidden), (default, found, hidden)


def test_a_fit_that_does_not_converge_is_one_line_and_writes_nothing(hung_run, tmp_path):
    d, _, _ = hung_run
    r = hound_eval("sysid", str(d / "run.mcap"), "--max-evaluations", "1", "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and "did not converge within 1 evaluations" in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr
    assert not (tmp_path / "o" / "fidelity.toml").exists()
