"""Scenarios end to end: treadmill, push, log analysis, and the hound-eval CLI's bad input."""

import json

import numpy as np
import pytest

from hound_deploy import bundle
from hound_deploy.clock import SimClock
from hound_deploy.controller import Controller
from hound_deploy.runlog import RunLog
from hound_deploy.supervisor import SupervisorConfig
from hound_deploy.telemetry import TelemetryRing
from sim2sim.cli import main as hound_eval
from sim2sim.lockstep import LockstepRobot
from hound_deploy.gait import stance_durations
from sim2sim.metrics import schedule_agreement
from sim2sim.push import run_cell


def test_treadmill_cli_writes_json_and_pngs(tmp_path):
    assert hound_eval(["treadmill", "--speeds", "0", "--segment", "3", "--out", str(tmp_path)]) == 0
    rep = json.loads((tmp_path / "treadmill.json").read_text())
    for name in ("ideal", "faithful"):
        run = rep["runs"][name]
        assert run["survived"] and run["speeds"][0]["survived"]
        assert run["speeds"][0]["forward_speed"]["rmse"] < 0.05  # standing on a still belt
        assert (tmp_path / f"treadmill_{name}.png").stat().st_size > 10_000
    lo, hi = rep["runs"]["ideal"]["speeds"][0]["desirable_stance_range_s"]
    assert (round(lo, 2), round(hi, 2)) == (0.21, 0.51)  # trot, f >= -0.6, from stance_time_range


def test_treadmill_with_the_estimator_draws_each_speed_as_the_paper_does(tmp_path):
    """``--estimator``: the deploy loop's estimator in the loop, its contacts in the figures; per
    speed a 2 s window of its own (the paper's treadmill figures)."""
    assert hound_eval(["treadmill", "--policy", "policies/trot.pt", "--speeds", "0.5", "--segment", "4.5",
                       "--estimator", "--out", str(tmp_path)]) == 0
    rep = json.loads((tmp_path / "treadmill.json").read_text())
    for name in ("ideal", "faithful"):
        assert (tmp_path / f"treadmill_{name}_0.5.png").stat().st_size > 10_000
        assert (tmp_path / f"treadmill_{name}_motors.png").stat().st_size > 10_000  # torque against speed
        motors = rep["runs"][name]["speeds"][0]["motors"]
        assert set(motors) == {"roll", "hip", "knee"}
        assert all(0 < m["speed_use"] < 1 and 0 < m["torque_use"] < 1 for m in motors.values()), motors
    from sim2sim import treadmill

    r = treadmill.run("policies/trot.pt", [0.5], segment=4.5, estimator=True)
    policy = r.telemetry["state"][:, 0] == 3
    assert np.isfinite(r.telemetry["contact_est"][policy]).all()  # logged: the figures draw these


def test_belt_carries_a_standing_robot():
    """The belt is real: a robot that does not walk is carried backwards, at rest on the belt."""
    clock = SimClock()
    b = bundle.load("policies/stand.pt")
    r = LockstepRobot(clock, b.manifest.control_period, belt_length=20.0)
    c = Controller(r, b, clock, truth=r.truth, supervisor_config=SupervisorConfig(stand_up_time=1.0))
    x0, rel = [], []

    def belt():
        t = clock.now() - c.t0
        if t >= 1.5 and not x0:
            r.physics.set_belt_speed(0.3)
            x0.append(r.physics.data.qpos[0])
        if t >= 2.5:
            rel.append(r.truth()["velocity_body"][0])

    c.run(3.5, should_stop=lambda: belt())
    assert r.physics.belt_speed == pytest.approx(0.3, abs=1e-3)
    assert r.physics.data.qpos[0] - x0[0] == pytest.approx(-0.3 * 2.5, abs=0.1)  # 2 s + 0.5 s of damping
    assert abs(np.mean(rel)) < 0.03  # at rest on the belt surface (it rocks after the speed step)


def test_stance_measures_on_a_scripted_schedule():
    t = np.arange(0, 4, 0.01)
    c = np.stack([(np.sin(2 * np.pi * t / 0.72 + k * np.pi) > 0) for k in (0, 1, 0, 1)], axis=1)
    durations = stance_durations(c, t)
    assert all(abs(d.mean() - 0.36) < 0.011 for d in durations)
    g = np.stack([np.sin(2 * np.pi * t / 0.72 + k * np.pi) for k in (0, 1, 0, 1)], axis=1)
    assert schedule_agreement(c, g, -0.6) == 1.0
    assert schedule_agreement(~c, g, -0.6) == 0.0


def test_larger_impulse_never_raises_survival():
    survived = [run_cell("policies/stand.pt", i, 0.0, 0.0, after=2.0)["survived"] for i in (0, 40, 80, 160)]
    assert survived[0] and not survived[-1]
    assert all(a >= b for a, b in zip(survived, survived[1:])), survived


def test_push_cli(tmp_path):
    assert hound_eval(["push", "--impulses", "10", "--directions", "0", "--phases", "0", "--workers", "1",
                       "--out", str(tmp_path)]) == 0
    rep = json.loads((tmp_path / "push.json").read_text())
    assert rep["runs"]["ideal"]["survival"] == 1.0 and (tmp_path / "push_ideal.png").exists()


def test_analyze_a_run_log(tmp_path):
    clock = SimClock()
    b = bundle.load("policies/stand.pt")
    r = LockstepRobot(clock, b.manifest.control_period)
    ring = TelemetryRing()
    log = RunLog(tmp_path / "run.mcap", ring).start()
    Controller(r, b, clock, truth=r.truth, telemetry=ring, supervisor_config=SupervisorConfig(stand_up_time=1.0)).run(3.0)
    log.close({"ticks": ring.written})
    assert hound_eval(["analyze", str(tmp_path / "run.mcap"), "--policy", "policies/stand.pt",
                       "--out", str(tmp_path)]) == 0
    res = json.loads((tmp_path / "analysis.json").read_text())
    assert res["schedule_agreement"] == 1.0  # stand mode: all feet down, as asked
    assert (tmp_path / "analysis.png").exists()


@pytest.mark.parametrize("argv, code", [
    (["fly"], 2),
    (["treadmill", "--speeds", "fast"], 2),
    (["treadmill", "--speeds", "-1"], 2),
    (["treadmill", "--policy", "README.md"], 2),
    (["push", "--phases", "1.5"], 2),
    (["analyze", "README.md", "--policy", "policies/stand.pt"], 2),
    (["track", "--episodes", "0"], 2),
    (["track", "--vx", "1,0"], 2),
    (["track", "--wz", "0.5"], 2),
    (["track", "--terrain", "lava"], 2),
    (["track", "--payload", "-3"], 2),
    (["track", "--policy", "README.md"], 2),
    (["steps", "--heights", "-0.1"], 2),
    (["steps", "--speeds", "0"], 2),
    (["steps", "--trials", "0"], 2),
    (["sweep", "--policy", "policies/stand.pt", "--fidelity", "perfect"], 2),
    (["sweep", "--policy", "policies/stand.pt", "--policy", "nope.pt"], 2),
    (["scorecard", "--gates", "README.md"], 2),
    (["scorecard", "--policy", "policies/none.pt"], 2),
    (["push", "--workers", "0"], 2),
    (["treadmill", "--out", "README.md"], 2),  # a file, not a folder
    (["treadmill", "--fidelity", "missing.toml"], 2),
    (["treadmill", "--fidelity", "README.md"], 2),
    (["sysid", "README.md"], 2),
    (["sysid", "missing.mcap"], 2),
    (["sysid", "missing.mcap", "--max-evaluations", "0"], 2),
    (["replay", "README.md", "--policy", "policies/stand.pt"], 2),
    (["replay", "missing.mcap", "--policy", "policies/stand.pt"], 2),
    (["replay", "missing.mcap", "--policy", "policies/none.pt"], 2),
    (["replay", "missing.mcap", "--policy", "policies/stand.pt", "--fidelity", "README.md"], 2),
])
def test_bad_input(argv, code, capsys):
    try:
        rc = hound_eval(argv)
    except SystemExit as e:  # argparse: unknown scenario
        rc = e.code
    assert rc == code
    assert capsys.readouterr().err.strip()


def test_track_cli_writes_json_and_png(tmp_path):
    assert hound_eval(["track", "--episodes", "1", "--duration", "1.5", "--vx", "0.2,0.2", "--workers", "1",
                       "--out", str(tmp_path)]) == 0
    rep = json.loads((tmp_path / "track.json").read_text())
    for name in ("ideal", "faithful"):
        run = rep["runs"][name]
        assert run["survival"] == 1.0 and run["runs"][0]["command"][0] == 0.2
        assert run["error"]["vx"]["mean"] == pytest.approx(0.2, abs=0.02)  # the stand policy stands
    assert rep["transfer"]["error"]["vx"] == pytest.approx(1.0, abs=0.1)
    assert (tmp_path / "track.png").stat().st_size > 10_000


@pytest.mark.parametrize("scenario", ["track", "steps", "scorecard", "push"])
def test_a_bundle_that_does_not_fit_is_one_error_line(tmp_path, scenario, capsys):
    import torch

    from hound_deploy.stand import StandPolicy, stand_manifest

    d = stand_manifest().to_dict()
    d["joint_names"] = d["joint_names"][::-1]
    p = tmp_path / "mismatch.pt"
    torch.jit.save(torch.jit.script(StandPolicy(d["observation_size"])), str(p),
                   _extra_files={"manifest.json": json.dumps(d)})
    assert hound_eval([scenario, "--policy", str(p), "--out", str(tmp_path)]) == 2
    lines = [x for x in capsys.readouterr().err.splitlines() if x.strip()]
    assert len(lines) == 1 and "joint_names differ" in lines[0]


def test_sweep_cli_one_row_per_condition(tmp_path):
    assert hound_eval(["sweep", "--policy", "policies/stand.pt", "--fidelity", "ideal", "--terrain", "flat,slope:5",
                       "--payload", "0,5", "--episodes", "1", "--duration", "1.5", "--workers", "1",
                       "--out", str(tmp_path)]) == 0
    rows = (tmp_path / "sweep.csv").read_text().splitlines()
    assert rows[0].startswith("policy,fidelity,fidelity_file,terrain,payload_kg,seed,survival")
    assert [r.split(",")[3:5] for r in rows[1:]] == [["flat", "0.0"], ["flat", "5.0"], ["slope:5", "0.0"],
                                                      ["slope:5", "5.0"]]
    rep = json.loads((tmp_path / "sweep.json").read_text())
    assert all(c["survival"] == 1.0 and len(c["runs"]) == 1 for c in rep["conditions"])
    assert {c["engine"] for c in rep["conditions"]} == {"batched (64 robots a run)"} and rows[1].endswith(",batched (64 robots a run)")


WEAK = "[kind.roll]\ntorque_limit = 4\n[kind.hip]\ntorque_limit = 4\n[kind.knee]\ntorque_limit = 4\n"
"""A fidelity file whose motors cannot hold the robot up (4 N·m each)."""


def test_a_fidelity_file_reaches_the_faithful_robot_of_every_battery(tmp_path):
    """``--fidelity FILE`` (track, and a sweep's FILE.toml entry): the faithful robot, in the
    battery's worker processes, has the file's figures; the ideal one stays training-like."""
    (tmp_path / "weak.toml").write_text(WEAK)
    common = ["--policy", "policies/stand.pt", "--episodes", "1", "--duration", "2", "--workers", "1"]
    assert hound_eval(["track", *common, "--fidelity", str(tmp_path / "weak.toml"), "--out", str(tmp_path / "t")]) == 0
    report = json.loads((tmp_path / "t" / "track.json").read_text())
    assert report["runs"]["ideal"]["survival"] == 1.0 and report["runs"]["faithful"]["survival"] == 0.0
    assert report["fidelity_file"] == str(tmp_path / "weak.toml")
    assert hound_eval(["sweep", *common, "--fidelity", f"faithful,{tmp_path / 'weak.toml'}",
                       "--out", str(tmp_path / "s")]) == 0
    rows = json.loads((tmp_path / "s" / "sweep.json").read_text())["conditions"]
    assert [(r["fidelity"], r["fidelity_file"], r["survival"]) for r in rows] == [
        ("faithful", None, 1.0), ("faithful", str(tmp_path / "weak.toml"), 0.0)]


def test_the_treadmill_operator_keeps_the_robot_along_the_belt():
    """The treadmill's heading hold: each tick's yaw-rate command is −HEADING_GAIN × the heading the
    robot had a tick before (the operator acts on what was seen), within the trained range; without
    it the command is the schedule's alone."""
    from hound_deploy.rotations import yaw
    from sim2sim import treadmill

    r = treadmill.run("policies/trot.pt", [1.0], segment=4.0)
    tele = r.telemetry
    policy = np.flatnonzero(tele["state"][:, 0] == 3)
    wz, heading = tele["command"][policy[1:], 2], yaw(tele["quat"][policy[:-1]])
    assert np.abs(heading).max() > 1e-3  # it did turn a little
    np.testing.assert_allclose(wz, -treadmill.HEADING_GAIN * heading, atol=0.02)
    plain = treadmill.run("policies/trot.pt", [1.0], segment=4.0, steer=False)
    assert np.all(plain.telemetry["command"][:, 2] == 0) and not plain.summary["steered"]
