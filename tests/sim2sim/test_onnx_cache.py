"""The evaluations' ONNX twins of .pt bundles: written once, checked, keyed by content."""

import shutil

import numpy as np

from hound_deploy import bundle as bundle_mod
from hound_deploy.policy_runtime import battery
from sim2sim import episode, onnx_cache

TROT = "policies/trot.pt"


def test_a_twin_is_written_once_and_acts_as_the_bundle(tmp_path, monkeypatch):
    monkeypatch.setenv("HOUND_CACHE_DIR", str(tmp_path / "cache"))
    policy = tmp_path / "trot.pt"
    shutil.copy(TROT, policy)
    assert onnx_cache.load_twin(policy) is None
    episode._load.cache_clear()
    first = episode.load_bundle(policy)  # loads the .pt, exports, caches
    twin = onnx_cache.twin_path(policy)
    assert twin.exists() and list(twin.parent.iterdir()) == [twin]  # no partial files left
    cached = onnx_cache.load_twin(policy)
    assert cached is not None and cached.manifest.to_dict() == bundle_mod.read_manifest(policy).to_dict()
    obs = battery(cached.manifest.observation_size)
    reference = bundle_mod.load(policy).act(obs)  # TorchScript
    np.testing.assert_allclose(cached.act(obs), reference, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(first.act(obs), reference, rtol=1e-5, atol=1e-5)
    episode._load.cache_clear()


def test_an_edited_bundle_meets_no_stale_twin(tmp_path, monkeypatch):
    monkeypatch.setenv("HOUND_CACHE_DIR", str(tmp_path / "cache"))
    a, b = tmp_path / "a.pt", tmp_path / "b.pt"
    shutil.copy(TROT, a)
    shutil.copy("policies/stand.pt", b)
    onnx_cache.store_twin(bundle_mod.load(a, runtime="onnx"), a)
    assert onnx_cache.twin_path(a) != onnx_cache.twin_path(b) and onnx_cache.load_twin(b) is None
    shutil.copy("policies/stand.pt", a)  # the same path, other content
    assert onnx_cache.load_twin(a) is None


def test_an_unwritable_cache_only_costs_time(tmp_path, monkeypatch):
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    monkeypatch.setenv("HOUND_CACHE_DIR", str(blocker))
    episode._load.cache_clear()
    b = episode.load_bundle(TROT)
    assert b.manifest.observation_size > 0 and onnx_cache.load_twin(TROT) is None
    episode._load.cache_clear()


def test_the_cache_keeps_the_newest_twins(tmp_path, monkeypatch):
    monkeypatch.setenv("HOUND_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setattr(onnx_cache, "KEEP", 2)
    trot = bundle_mod.load(TROT, runtime="onnx")
    paths = []
    for k in range(3):  # three bundles of other contents (the same module, other bytes appended)
        p = tmp_path / f"b{k}.pt"
        p.write_bytes(open(TROT, "rb").read() + bytes([k]))
        onnx_cache.store_twin(trot, p)
        paths.append(onnx_cache.twin_path(p))
    assert [p.exists() for p in paths] == [False, True, True]
