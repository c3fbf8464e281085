"""A biped bundle's lockstep run starts in the biped's nominal stance (upright on the hind legs, as
training's episodes do), so its evaluation begins where its training did."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hound_deploy import robot
from hound_deploy.training_contract import NOMINAL_ORIENTATION
from sim2sim.episode import STAND_UP_S, make_episode

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def biped_bundle() -> Path:
    """The shipped biped (``policies/README.md``)."""
    return ROOT / "policies" / "biped.pt"


def test_a_biped_episode_starts_upright_in_its_posture(biped_bundle):
    ep = make_episode(biped_bundle, 1.0)
    ph = ep.robot.physics
    free = ph.data.qpos
    np.testing.assert_allclose(free[3:7], NOMINAL_ORIENTATION["biped"], atol=1e-9)
    np.testing.assert_allclose(ph.data.qpos[robot.qpos_indices(ph.model)], robot.BIPED_POSE, atol=1e-9)
    feet = ph.data.site_xpos[[ph.model.site(s).id for s in robot.FOOT_SITES], 2] - robot.FOOT_RADIUS
    assert feet.min() == pytest.approx(0.0, abs=1e-6) and feet.max() > 0.5  # hind feet down, front ones up
    assert ep.controller.supervisor.config.stand_up_time == STAND_UP_S["biped"]
    ep.controller.run(0.03)  # DAMPING, STAND_UP: no tilt measured from the biped's nominal orientation
    assert not ep.controller.supervisor.faults


def test_a_quadruped_episode_still_starts_from_the_robot_files_key():
    ep = make_episode(ROOT / "policies" / "trot.pt", 1.0)
    np.testing.assert_allclose(ep.robot.physics.data.qpos[:19], robot.NOMINAL_QPOS, atol=1e-12)


def test_a_biped_walking_on_the_belt_reads_forward_speed_and_upright_pitch(biped_bundle):
    """Telemetry's velocities are in the policy's frame and the treadmill's pitch in the mode's:
    the shipped biped walking 0.5 m/s on the belt reads v_x near +0.5 m/s (in the plain
    body frame forward is v_z, and it read ~0) and a pitch near 0° (the body frame's is ~−90°)."""
    from sim2sim import treadmill

    r = treadmill.run(biped_bundle, [0.5], segment=6.0, seed=1)
    (seg,) = r.summary["speeds"]
    assert seg["survived"]
    assert seg["forward_speed"]["mean"] > 0.25
    assert seg["forward_speed"]["rmse"] < 0.3
    assert abs(seg["pitch_deg"]["mean"]) < 15.0
    policy = r.telemetry["state"][:, 0] == 3
    body_vz = r.telemetry["vel_true"][policy, 2]
    assert abs(np.mean(body_vz)) < 0.2  # in the mode's frame the vertical speed is the small one


@pytest.mark.parametrize("engine", ["lockstep", "batched"])
def test_the_tracking_battery_measures_a_biped_in_its_frame(biped_bundle, engine):
    """The velocity-tracking battery reads the shipped biped walking at 0.5 m/s as +v_x in the
    policy's frame, on either engine (in the body frame forward is v_z: its v_x error read as the
    whole command, 0.5 m/s)."""
    from sim2sim.lockstep import IDEAL
    from sim2sim.track import run_batch, run_episode

    command, seed, duration = (0.5, 0.0, 0.0), 1, 4.0
    if engine == "lockstep":
        r = run_episode(str(biped_bundle), command, IDEAL, seed, duration)
    else:
        (r,) = run_batch(str(biped_bundle), [command], IDEAL, [seed], duration, nthread=1)
    assert r["survived"]
    assert r["error"]["vx"] < 0.25, r["error"]
    assert r["distance_m"] > 0.25 * duration


def test_a_biped_deploys_over_can_to_the_simulated_robot(tmp_path):
    """``hound-deploy --hw sim --policy biped.pt``: the simulated robot starts upright in the biped's
    stance, held until its drivers hold a position; the 0.05 s stand-up hands it to the policy, which
    walks with the estimator in the loop; the stop puts it down without a fault (a biped damped falls)."""
    import json

    from tests.deploy.test_deploy_cli import deploy

    r = deploy("--hw", "sim", "--policy", str(ROOT / "policies" / "biped.pt"), "--command", "0.4,0,0", "--duration", "5",
               "--no-dashboard", "--report", str(tmp_path / "r.json"), timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    rep = json.loads((tmp_path / "r.json").read_text())
    assert [t["dst"] for t in rep["transitions"]] == ["DAMPING", "STAND_UP", "POLICY", "DAMPING", "DISABLED"]
    assert not rep["faults"]
    stand_up = rep["transitions"][2]["t"] - rep["transitions"][1]["t"]
    assert stand_up < 0.2  # the mode's stand-up (supervisor.STAND_UP_S), not the quadruped's 2 s
