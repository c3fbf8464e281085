"""Policy bundles: round trip, and every malformed or mismatched input named in its error."""

import json
import pickle
import zipfile

import numpy as np
import pytest
import torch

from hound_deploy import bundle
from hound_deploy.bundle import BundleError
from hound_deploy.stand import StandPolicy, stand_manifest, write_stand_bundle


class Mlp(torch.nn.Module):
    def __init__(self, n_in: int):
        super().__init__()
        self.net = torch.nn.Sequential(torch.nn.Linear(n_in, 32), torch.nn.ELU(), torch.nn.Linear(32, 12))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.net(obs)


def _write_raw(path, manifest_dict, module=None):
    """Write a TorchScript file with an arbitrary manifest dict (bypassing validation)."""
    module = torch.jit.script(module or StandPolicy(132))
    text = manifest_dict if isinstance(manifest_dict, str) else json.dumps(manifest_dict)  # str: as written
    torch.jit.save(module, str(path), _extra_files={"manifest.json": text})
    return path


def test_round_trip_same_outputs(tmp_path):
    torch.manual_seed(0)
    m = stand_manifest()
    net = Mlp(m.observation_size)
    b = bundle.load(bundle.save(net, m, tmp_path / "mlp.pt"))
    obs = np.random.default_rng(0).normal(size=(7, m.observation_size)).astype(np.float32)
    with torch.no_grad():
        expect = net(torch.from_numpy(obs)).numpy()
    np.testing.assert_allclose(b.act(obs), expect, rtol=1e-6, atol=1e-6)
    assert b.manifest.to_dict() == m.to_dict()
    np.testing.assert_allclose(b.manifest.joint_targets(np.zeros((1, 12))), m.default_pose[None])


class Counter(torch.nn.Module):
    """A policy with state: its output depends on how often it was called."""

    def __init__(self, n_in: int):
        super().__init__()
        self.n_in = n_in
        self.register_buffer("calls", torch.zeros(1))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        self.calls.add_(1.0)
        return self.calls.expand(obs.size(0), 12) * 0.0 + obs[:, :12] * 0.0 + self.calls * 1e-3


class Recurrent(torch.nn.Module):
    """A policy that keeps a hidden state as an attribute."""

    def __init__(self, n_in: int):
        super().__init__()
        self.h = torch.zeros(1, 12)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        self.h = 0.5 * self.h + 1e-3 * obs[:, :12]
        return self.h


def test_warm_calls_change_nothing(tmp_path):
    m = stand_manifest()
    obs = np.random.default_rng(1).normal(size=(1, m.observation_size)).astype(np.float32)
    pure = bundle.load(bundle.save(Mlp(m.observation_size), m, tmp_path / "mlp.pt"))
    assert pure.pure
    pure.warm()  # before any act: nothing to run
    first = pure.act(obs)
    for _ in range(3):
        pure.warm()
    np.testing.assert_array_equal(pure.act(obs), first)
    for name, net in (("counter", Counter), ("recurrent", Recurrent)):
        b = bundle.load(bundle.save(net(m.observation_size), m, tmp_path / f"{name}.pt"))
        assert not b.pure, name  # warm would advance its state: it runs nothing
        b.act(obs)
        expect = bundle.load(b.path)
        expect.act(obs)
        b.warm()
        np.testing.assert_array_equal(b.act(obs), expect.act(obs))


def test_shipped_stand_bundle(tmp_path):
    b = bundle.load("policies/stand.pt")
    assert b.manifest.observation_size == 132
    np.testing.assert_array_equal(b.act(np.ones((3, 132))), 0.0)
    assert bundle.load(write_stand_bundle(tmp_path / "s.pt")).manifest.to_dict() == b.manifest.to_dict()


def test_not_torchscript(tmp_path):
    p = tmp_path / "junk.pt"
    p.write_bytes(b"hello, not a model")
    with pytest.raises(BundleError, match="not a zip"):
        bundle.load(p)
    with pytest.raises(BundleError, match="no such file"):
        bundle.load(tmp_path / "missing.pt")


def test_pickle_is_refused_unloaded(tmp_path):
    marker = tmp_path / "pwned"

    class Evil:
        def __reduce__(self):
            return (open, (str(marker), "w"))

    p = tmp_path / "evil.pkl"
    p.write_bytes(pickle.dumps(Evil()))
    with pytest.raises(BundleError, match="pickle"):
        bundle.load(p)
    p2 = tmp_path / "state.pt"
    torch.save({"w": torch.zeros(3)}, p2)  # a torch.save zip archive
    with pytest.raises(BundleError, match="pickle"):
        bundle.load(p2)
    assert not marker.exists()


def test_no_manifest(tmp_path):
    p = tmp_path / "bare.pt"
    torch.jit.save(torch.jit.script(StandPolicy(132)), str(p))
    with pytest.raises(BundleError, match="without a manifest"):
        bundle.load(p)


def test_unknown_schema_version(tmp_path):
    d = stand_manifest().to_dict() | {"schema_version": 99}
    with pytest.raises(BundleError, match="schema_version 99"):
        bundle.load(_write_raw(tmp_path / "v99.pt", d))


def test_joint_names_differ(tmp_path):
    d = stand_manifest().to_dict()
    d["joint_names"] = [n.replace("RH_", "RR_") for n in d["joint_names"]]
    with pytest.raises(BundleError, match="joint_names differ.*RR_hip"):
        bundle.load(_write_raw(tmp_path / "names.pt", d))
    d = stand_manifest().to_dict()
    d["joint_names"] = d["joint_names"][3:] + d["joint_names"][:3]
    with pytest.raises(BundleError, match="another order"):
        bundle.load(_write_raw(tmp_path / "order.pt", d))


def test_observation_size_mismatch(tmp_path):
    d = stand_manifest().to_dict()
    with pytest.raises(BundleError, match="observation size 132 does not fit"):
        bundle.load(_write_raw(tmp_path / "size.pt", d, module=Mlp(100)))


def test_non_finite_default_pose(tmp_path):
    d = stand_manifest().to_dict()
    d["default_pose"][4] = float("nan")
    with pytest.raises(BundleError, match="default_pose has non-finite"):
        bundle.load(_write_raw(tmp_path / "nan.pt", d))


def test_other_field_errors(tmp_path):
    base = stand_manifest().to_dict()
    cases = {
        "kp": (base | {"kp": [1.0] * 11}, "kp has shape"),
        "period": (base | {"control_period": "fast"}, "control_period must be a finite number"),
        "slow": (base | {"control_period": 0.03}, r"control_period 0.03 s: must lie in \[0.001, 0.025\) s"),
        "absurd": (base | {"control_period": 1e-6}, "the drivers go limp after 25 ms"),
        "terms": (base | {"observation_terms": [{"name": "bogus", "size": 1}]}, "unknown observation term"),
        "size": (base | {"observation_size": 7}, "observation_size 7"),
        "missing": ({k: v for k, v in base.items() if k != "gait"}, r"lacks fields \['gait'\]"),
        "null_names": (base | {"joint_names": None}, "joint_names must be a list of joint names"),
        "int_names": (base | {"joint_names": 5}, "joint_names must be a list"),
        "provenance": (base | {"provenance": [1]}, "provenance must be a JSON object"),
        "deep": ("[" * 100000 + "]" * 100000, "not valid JSON"),  # RecursionError inside, one line out
    }
    for name, (d, msg) in cases.items():
        with pytest.raises(BundleError, match=msg):
            bundle.load(_write_raw(tmp_path / f"{name}.pt", d))
    p = tmp_path / "badjson.pt"
    torch.jit.save(torch.jit.script(StandPolicy(132)), str(p), _extra_files={"manifest.json": "{not json"})
    with pytest.raises(BundleError, match="not valid JSON"):
        bundle.load(p)


def test_module_emitting_nan_is_refused(tmp_path):
    class NanPolicy(torch.nn.Module):
        def forward(self, obs: torch.Tensor) -> torch.Tensor:
            return torch.full((obs.size(0), 12), float("nan"))

    with pytest.raises(BundleError, match="non-finite actions"):
        bundle.load(_write_raw(tmp_path / "nanpol.pt", stand_manifest().to_dict(), module=NanPolicy()))


def test_manifest_readable_by_standard_tools():
    with zipfile.ZipFile("policies/stand.pt") as z:
        name = next(n for n in z.namelist() if n.endswith("extra/manifest.json"))
        d = json.loads(z.read(name))
    assert d["schema"] == "hound-policy-bundle" and d["schema_version"] == 2 and d["training"] is None


def test_a_refused_bundle_is_neither_left_nor_written_over_a_good_one(tmp_path):
    class NanPolicy(torch.nn.Module):
        def forward(self, obs: torch.Tensor) -> torch.Tensor:
            return torch.full((obs.size(0), 12), float("nan"))

    good = bundle.save(StandPolicy(132), stand_manifest(), tmp_path / "p.pt")
    before = good.read_bytes()
    with pytest.raises(BundleError, match="non-finite actions"):
        bundle.save(NanPolicy(), stand_manifest(), good)
    assert good.read_bytes() == before and sorted(p.name for p in tmp_path.iterdir()) == ["p.pt"]
    with pytest.raises(BundleError, match="non-finite actions"):
        bundle.save(NanPolicy(), stand_manifest(), tmp_path / "new.pt")
    assert not (tmp_path / "new.pt").exists()
