"""The evaluation harness: the deploy Controller in lockstep, metrics, JSON, plot, the policy-bundle
path and the scripted trot as a bundle."""

import json
from pathlib import Path

import numpy as np
import pytest

import sim2sim.estimator_eval as ev
from hound_deploy.controller import Controller
from hound_deploy.gait import GaitClock
from sim2sim.estimator_eval import ScriptedTrot, SensorNoise, evaluate, plot, to_json

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def trot():
    return evaluate(ScriptedTrot(sweep=0.2), duration=3.0, command=(0.5, 0.0, 0.0), seed=0)


def test_report_fields_and_json(trot, tmp_path):
    out = to_json(trot, tmp_path / "r.json")
    back = json.loads((tmp_path / "r.json").read_text())
    assert back == json.loads(json.dumps(out)) and "trace" not in back
    for name in ("linear_kf", "naive"):
        e = back["estimators"][name]
        assert len(e["velocity_rmse_axis"]) == 3 and e["velocity_rmse"] > 0
        for key in ("height_rmse", "contact", "touchdown_latency_ms", "drift_m", "drift_percent", "update_us",
                    "velocity_nees", "invalid_fraction"):
            assert key in e, key
    assert back["truth"]["distance_m"] > 0.3  # the scripted trot walks
    assert back["ticks"] == 200 and back["control_dt"] == pytest.approx(0.01)


def test_kf_beats_the_naive_baseline_walking(trot):
    kf, naive = trot["estimators"]["linear_kf"], trot["estimators"]["naive"]
    assert kf["velocity_rmse"] < 0.5 * naive["velocity_rmse"], (kf["velocity_rmse"], naive["velocity_rmse"])
    assert kf["velocity_rmse"] < 0.05  # issue 5's bound, here on the scripted trot


def test_plot_writes_a_png(trot, tmp_path):
    path = plot(trot, tmp_path / "est.png")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and path.stat().st_size > 20_000


def test_deterministic_and_noise_switch():
    a = evaluate(ScriptedTrot(), duration=1.5, seed=4)
    b = evaluate(ScriptedTrot(), duration=1.5, seed=4)
    np.testing.assert_array_equal(a["trace"]["linear_kf/vel_body"], b["trace"]["linear_kf/vel_body"])
    c = evaluate(ScriptedTrot(), duration=1.5, seed=4, imu_noise=False, noise=SensorNoise.none())
    assert not np.array_equal(a["trace"]["linear_kf/vel_body"], c["trace"]["linear_kf/vel_body"])
    assert c["noise"]["gyro_std"] == 0.0


def test_policy_bundle_path():
    """Any bundle: the stand bundle (zero action) through observation builder and policy."""
    r = evaluate(ROOT / "policies" / "stand.pt", duration=1.5, command=(1.0, 0.0, 0.0), seed=0, settle=0.5)
    assert not r["fell"] and r["policy"].endswith("stand.pt")
    for e in r["estimators"].values():
        assert e["velocity_rmse"] < 0.05 and e["contact"]["f1"] == 1.0


def test_runs_the_deploy_controller(monkeypatch):
    """The loop is hound_deploy's Controller (no private loop): every tick goes through it, and
    the estimate its supervisor sees is the primary (first) estimator's."""
    seen = []

    class Counting(Controller):
        def tick(self, command, t_deadline):
            state = super().tick(command, t_deadline)
            seen.append(self.telemetry.latest(1)["vel_est"][0].copy())
            return state

    monkeypatch.setattr(ev, "Controller", Counting)
    r = evaluate(ScriptedTrot(), duration=1.0, command=(0.0, 0.0, 0.0), seed=1, settle=0.6)
    assert not hasattr(ev, "_Controller")
    assert len(seen) == 100 and r["final_mode"] == "DISABLED" and r["faults"] == []
    np.testing.assert_array_equal(np.array(seen), r["trace"]["linear_kf/vel_body"])


def test_imu_average_is_the_lockstep_robots():
    with pytest.raises(ValueError, match="imu_average"):
        evaluate(ScriptedTrot(), duration=0.5, imu_average=False)


def test_scripted_trot_as_a_bundle():
    """The bundle's action reproduces the script's targets from the observation's gait phase."""
    script = ScriptedTrot(sweep=0.2)
    b = script.bundle()
    m = b.manifest
    assert m.gait == script.gait and np.array_equal(m.kp, script.kp)
    sl = b.runtime._phase
    clock = GaitClock(script.gait)
    for _ in range(17):
        g = clock.step(0.013, np.array([[0.5, 0.0, 0.0]]))
        obs = np.zeros((1, m.observation_size), np.float32)
        obs[0, sl] = g.cyclic[0]
        np.testing.assert_allclose(m.joint_targets(b.act(obs))[0], script.targets(g), atol=1e-5)
    assert np.array_equal(b.act(np.zeros((1, m.observation_size))), np.zeros((1, 12)))  # stand: default pose
