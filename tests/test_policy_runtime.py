"""Policy runtimes (torchscript, onnx, numpy, auto) and the ONNX export: every runtime reproduces
the TorchScript module, the ONNX file round-trips with its manifest, bad files are one line."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from hound_deploy import bundle
from hound_deploy.bundle import ONNX_MANIFEST_KEY, BundleError
from hound_deploy.policy_runtime import RUNTIMES, TOLERANCE
from hound_deploy.stand import stand_manifest

ROOT = Path(__file__).resolve().parent.parent
SHIPPED = sorted((ROOT / "policies").glob("*.pt"))


def _observations(size: int, seed: int = 7) -> np.ndarray:
    """A battery other than the one the runtimes were selected on: near-zero, typical and wild."""
    rng = np.random.default_rng(seed)
    return np.vstack([rng.normal(scale=s, size=(64, size)) for s in (0.01, 1.0, 20.0)]).astype(np.float32)


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.name)
@pytest.mark.parametrize("runtime", sorted(RUNTIMES))
def test_each_runtime_equals_torchscript(path, runtime):
    ref = bundle.load(path)
    b = bundle.load(path, runtime=runtime)
    assert b.selection.name == runtime and b.runtime.pure
    obs = _observations(ref.manifest.observation_size)
    np.testing.assert_allclose(b.act(obs), ref.act(obs), rtol=TOLERANCE, atol=TOLERANCE)
    one = b.act(obs[:1])  # one observation, as the loop calls it (pre-bound buffers of another shape)
    np.testing.assert_allclose(one, ref.act(obs[:1]), rtol=TOLERANCE, atol=TOLERANCE)


def test_auto_takes_the_fastest_matching_runtime():
    b = bundle.load(ROOT / "policies" / "trot.pt", runtime="auto")
    cands = b.selection.candidates
    timed = {n: c["p50_us"] for n, c in cands.items() if "p50_us" in c}
    assert set(timed) == set(RUNTIMES)  # all three reproduce the trainer's MLP
    assert b.selection.name == min(timed, key=timed.get)
    assert all(c["max_diff"] <= TOLERANCE for c in cands.values())
    assert b.selection.to_dict()["requested"] == "auto" and "auto" in b.selection.describe()


class Counter(torch.nn.Module):
    """A policy with state: exporting it, or re-implementing it, would bake one state in."""

    def __init__(self):
        super().__init__()
        self.register_buffer("calls", torch.zeros(1))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        self.calls.add_(1.0)
        return obs[:, :12] * 0.0 + self.calls * 1e-3


class Tanh(torch.nn.Module):
    """Pure, but not the trainer's MLP: ONNX can run it, numpy says why not."""

    def __init__(self, n: int):
        super().__init__()
        self.lin = torch.nn.Linear(n, 12)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self.lin(obs))


def test_a_stateful_module_runs_only_on_torchscript(tmp_path):
    path = bundle.save(Counter(), stand_manifest(), tmp_path / "counter.pt")
    b = bundle.load(path, runtime="auto")
    assert b.selection.name == "torchscript"
    assert "keeps state" in b.selection.candidates["onnx"]["reason"]
    with pytest.raises(BundleError, match="keeps state"):
        bundle.load(path, runtime="onnx")


def test_numpy_names_what_it_cannot_evaluate(tmp_path):
    torch.manual_seed(0)
    m = stand_manifest()
    path = bundle.save(Tanh(m.observation_size), m, tmp_path / "tanh.pt")
    b = bundle.load(path, runtime="auto")
    assert b.selection.name in ("torchscript", "onnx")
    assert "numpy evaluates" in b.selection.candidates["numpy"]["reason"]
    with pytest.raises(BundleError, match="numpy evaluates"):
        bundle.load(path, runtime="numpy")
    with pytest.raises(BundleError, match="unknown policy runtime 'tensorrt'"):
        bundle.load(path, runtime="tensorrt")


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.name)
def test_onnx_round_trip_keeps_manifest_and_outputs(path, tmp_path):
    import onnx

    ref = bundle.load(path)
    out = bundle.save_onnx(ref, tmp_path / f"{path.stem}.onnx")
    props = {p.key: p.value for p in onnx.load(str(out)).metadata_props}
    assert ONNX_MANIFEST_KEY in props  # what other deploy stacks read
    for runtime in ("auto", "onnx"):
        b = bundle.load(out, runtime=runtime)
        assert b.module is None and b.selection.name == "onnx"
        assert b.manifest.to_dict() == ref.manifest.to_dict()
        obs = _observations(ref.manifest.observation_size, seed=11)
        np.testing.assert_allclose(b.act(obs), ref.act(obs), rtol=TOLERANCE, atol=TOLERANCE)
    with pytest.raises(BundleError, match="runs on the onnx runtime"):
        bundle.load(out, runtime="numpy")
    again = bundle.save_onnx(bundle.load(out, runtime="onnx"), tmp_path / "again.onnx")  # ONNX -> ONNX
    assert bundle.read_manifest(again).to_dict() == ref.manifest.to_dict()


def _cli(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", "import sys; from trainer.cli import main; sys.exit(main())", *args],
                          cwd=cwd, capture_output=True, text=True, timeout=300)


def test_export_from_bundle_cli(tmp_path):
    r = _cli("export", "--from-bundle", str(ROOT / "policies" / "trot.pt"), "--onnx", "trot.onnx", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert bundle.read_manifest(tmp_path / "trot.onnx").provenance.get("tool") == "hound-train"
    bad = _cli("export", "--from-bundle", str(tmp_path / "missing.pt"), "--onnx", "x.onnx", cwd=tmp_path)
    assert bad.returncode == 2 and "no such file" in bad.stderr and "Traceback" not in bad.stderr
    assert not (tmp_path / "x.onnx").exists()


def _deploy(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    code = "import sys; from hound_deploy.cli import deploy_main; sys.exit(deploy_main())"
    return subprocess.run([sys.executable, "-c", code, "--hw", "vcan0", "--no-dashboard", *args],
                          cwd=cwd, capture_output=True, text=True, timeout=300)


@pytest.mark.parametrize("content, expect", [
    (b"\x08\x07\x12\x00garbage that is no protobuf \xff\xfe" * 50, "not a readable ONNX model"),
    (b"", "not a readable ONNX model"),
    ("tanh", "without a manifest"),
])
def test_a_malformed_onnx_file_is_one_line_and_exit_2(tmp_path, content, expect):
    path = tmp_path / "policy.onnx"
    if content == "tanh":
        from hound_deploy.policy_runtime import to_onnx

        path.write_bytes(to_onnx(torch.jit.script(Tanh(132).eval()), 132))
    else:
        path.write_bytes(content)
    r = _deploy("--policy", str(path), cwd=tmp_path)
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert expect in r.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["policy.onnx"]  # nothing written


def test_bad_runtime_name_is_refused_by_the_cli(tmp_path):
    r = _deploy("--policy-runtime", "tensorrt", cwd=tmp_path)
    assert r.returncode == 2 and "invalid choice" in r.stderr and "Traceback" not in r.stderr
