"""What training assumed, checked where it deploys: the transmission against the robot's config,
the commands against the trained ranges, the training-like simulator's latency, old bundles."""

import json
from dataclasses import replace

import numpy as np
import pytest

from hound_deploy import bundle
from hound_deploy.bundle import BundleError, Manifest
from hound_deploy.stand import StandPolicy, stand_manifest
from hound_deploy.training_contract import TrainingContract
from tests.deploy.test_deploy_cli import deploy

ROOT = __import__("pathlib").Path(__file__).resolve().parents[2]
CONFIG_COUPLING = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 1.0, 1.5))  # hw/config/hound.toml
CONFIG_SIGN = (1.0, 1.0, 1.0, -1.0, 1.0, 1.0, 1.0, 1.0, 1.0, -1.0, 1.0, 1.0)  # the left legs' roll motors mirrored


def contract(**over) -> TrainingContract:
    fields = dict(command_ranges={"vx": (0.0, 0.5), "vy": (-0.2, 0.2), "wz": (-0.3, 0.3)},
                  coupling=CONFIG_COUPLING, sign=CONFIG_SIGN, action_latency_s=(0.005, 0.01),
                  max_target_rate=20.0, target_margin=0.08)
    fields.update(over)
    return TrainingContract(**fields)


def _bundle(tmp_path, name: str, training: TrainingContract):
    m = stand_manifest(training=training)
    return bundle.save(StandPolicy(m.observation_size), m, tmp_path / name)


def test_the_shipped_config_is_what_the_test_contract_assumes():
    from hw.config import load_config

    tr = load_config().transmission
    assert tuple(tuple(map(float, r)) for r in tr.coupling) == CONFIG_COUPLING
    assert tuple(map(float, tr.sign)) == CONFIG_SIGN


def test_each_transmission_difference_is_named_with_both_values():
    from hw.config import load_config
    from hw.contract import mismatches

    tr = load_config().transmission
    assert mismatches(contract(), tr) == []
    flipped = list(CONFIG_SIGN)
    flipped[2] = -1.0
    (line,) = mismatches(contract(sign=tuple(flipped)), tr)
    assert "sign of RH_knee" in line and "[-1.0]" in line and "[1.0]" in line
    both = mismatches(contract(sign=tuple(flipped), coupling=((1, 0, 0), (0, 1, 0), (0, 0, 1))), tr)
    assert len(both) == 2 and "coupling" in both[0]


def test_manifest_v2_round_trip_and_v1_still_loads_with_a_note(tmp_path):
    path = _bundle(tmp_path, "v2.pt", contract())
    m = bundle.read_manifest(path)
    assert m.schema_version == 2 and m.training == contract() and not m.notes
    old = bundle.read_manifest(ROOT / "policies" / "trot.pt")  # written before schema 2
    assert old.schema_version == 1 and old.training is None
    assert "does not record what training assumed" in old.notes[0]
    assert "training" not in old.to_dict()  # written again (ONNX), it stays what it was


@pytest.mark.parametrize("edit, message", [
    (lambda t: t.pop("mode"), "training lacks field 'mode'"),
    (lambda t: t.update(mode="hexapod"), "training.mode 'hexapod'"),
    (lambda t: t["command_ranges"].update(vx=[1.0, 0.0]), "training.command_ranges.vx"),
    (lambda t: t["transmission"].update(sign=[1] * 11), "training.transmission.sign must be 12"),
    (lambda t: t["contact"].update(definition="geometric"), "training.contact.definition 'geometric'"),
    (lambda t: t.update(action_latency_s=[0.0, float("nan")]), "training.action_latency_s"),
])
def test_a_malformed_training_section_is_named(edit, message):
    d = stand_manifest(training=contract()).to_dict()
    edit(d["training"])
    with pytest.raises(BundleError, match=message.replace("(", r"\(").replace("[", r"\[")):
        Manifest.from_dict(json.loads(json.dumps(d)))


def test_another_coupling_is_refused_unless_accepted(tmp_path):
    path = _bundle(tmp_path, "coupled2.pt", contract(coupling=((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 1.0, 2.0))))
    r = deploy("--hw", "sim", "--policy", str(path), "--duration", "2", "--no-dashboard",
               "--report", str(tmp_path / "refused.json"))
    assert r.returncode == 2 and "Traceback" not in r.stderr
    line = r.stderr.strip().splitlines()[-1]
    assert "coupling" in line and "2.0" in line and "1.5" in line and "--accept-mismatch" in line
    assert not (tmp_path / "refused.json").exists()
    r = deploy("--hw", "sim", "--policy", str(path), "--duration", "2", "--no-dashboard", "--accept-mismatch",
               "--report", str(tmp_path / "r.json"))
    rep = json.loads((tmp_path / "r.json").read_text())
    assert r.returncode in (0, 3), r.stderr  # 3: a timing fault on a loaded machine
    assert any("coupling" in w for w in rep["contract"]["warnings"])
    assert "warning: transmission coupling" in r.stderr


def test_commands_outside_the_trained_range_are_clamped_and_reported_once(tmp_path):
    path = _bundle(tmp_path, "slow.pt", contract())
    r = deploy("--hw", "sim", "--policy", str(path), "--duration", "4", "--no-dashboard", "--stand-up-time", "0.5",
               "--command", "2,0,0.1", "--report", str(tmp_path / "r.json"))
    rep = json.loads((tmp_path / "r.json").read_text())
    assert r.returncode in (0, 3), r.stderr
    c = rep["contract"]
    assert c["trained_command_ranges"]["vx"] == [0.0, 0.5]
    assert r.stderr.count("clamped") == 1 and "vx to [0.0, 0.5]" in r.stderr and "wz" not in r.stderr
    # every tick of the run was clamped (the shutdown's damping ticks after it take no command)
    assert 0 < c["commands_clamped_ticks"] <= rep["ticks"] and c["first_clamped_command"]["tick"] == 0
    assert c["first_clamped_command"]["requested"] == [2.0, 0.0, 0.1]
    assert c["first_clamped_command"]["applied"] == [0.5, 0.0, 0.1]


def test_the_controller_feeds_the_policy_the_clamped_command():
    """The observation's command term is the clamped command (what the policy was trained on)."""
    from hound_deploy.clock import SimClock
    from hound_deploy.commands import CommandSchedule
    from hound_deploy.controller import Controller
    from sim2sim.lockstep import LockstepRobot

    m = stand_manifest(training=contract())
    seen = []

    class Spy(bundle.Bundle):
        def act(self, obs):
            seen.append(np.array(obs))
            return super().act(obs)

    import torch

    b = Spy(torch.jit.script(StandPolicy(m.observation_size)).eval(), m)
    clock = SimClock()
    c = Controller(LockstepRobot(clock, m.control_period), b, clock)
    seen.clear()
    c.run(3.0, CommandSchedule.constant((2.0, 0.0, 0.0)))
    start = sum(t.width for t in m.observation_terms[:[t.name for t in m.observation_terms].index("command")])
    scale = next(t.scale for t in m.observation_terms if t.name == "command")
    commands = np.array([o[0, start:start + 3] for o in seen]) / scale
    assert commands[:, 0].max() == pytest.approx(0.5)  # never the requested 2 m/s
    assert np.allclose(commands[np.argmax(commands[:, 0])], [0.5, 0.0, 0.0]) and c.commands_clamped > 0


def test_the_training_like_simulator_takes_the_trained_latency():
    from sim2sim.lockstep import IDEAL, training_like

    assert training_like(stand_manifest(training=contract()), 0.001).action_delay == 7  # middle of 5-10 ms
    fast = stand_manifest(training=contract(action_latency_s=(0.002, 0.004)))
    assert training_like(fast, 0.001) == replace(IDEAL, action_delay=3)
    assert training_like(stand_manifest(), 0.001) is IDEAL  # nothing recorded: the default


def test_dashboard_sliders_take_the_trained_ranges():
    from dashboards.live import DEFAULT_COMMAND_LIMITS, command_limits

    assert command_limits(stand_manifest(training=contract())) == ((0.0, -0.2, -0.3), (0.5, 0.2, 0.3))
    assert command_limits(stand_manifest()) == DEFAULT_COMMAND_LIMITS
