"""Policy bundles: a TorchScript module plus a JSON manifest stored inside it as an extra file.

The manifest (schema ``hound-policy-bundle`` version 1) carries everything the runtime needs, so
nothing is guessed on the robot::

    schema, schema_version         "hound-policy-bundle", 1
    robot, joint_names             "hound", the 12 joints in action order (must equal the robot's)
    default_pose                   (12,) [rad] joint targets for a zero action
    action_scale, action_clip      target = default_pose + action_scale * clip(a, ±action_clip)
    kp, kd                         (12,) joint PD gains [N·m/rad, N·m·s/rad]
    control_period                 [s] (0.01: 100 Hz)
    observation_terms              ordered ObsTerm dicts (name, size, scale, clip, history,
                                   history_order); observation_size = sum of widths
    gait                           GaitSpec dict
    estimator_outputs              [{name, size}] the module's estimate() outputs ([] if none)
    normalizer                     "baked" (the module normalises its own input) or "none"
    provenance                     {git_commit, config_hash, seed, created, tool}

The module maps observations (B, observation_size) float32 to actions (B, 12). ``load`` checks
the archive *before* handing it to TorchScript (which never runs Python's pickle on user code);
``torch.load`` is never used. Every problem raises ``BundleError`` naming it.
"""

from __future__ import annotations

import json
import math
import warnings
import zipfile
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from hound_deploy import robot
from hound_deploy.gait import GaitSpec
from hound_deploy.observation import ObsTerm

SCHEMA = "hound-policy-bundle"
SCHEMA_VERSION = 1
MANIFEST_FILE = "manifest.json"


@contextmanager
def _quiet_jit():
    """TorchScript is the bundle format by design (DESIGN.md); silence its deprecation notice."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=r".*torch\.jit.*deprecated", category=DeprecationWarning)
        yield


class BundleError(ValueError):
    """A policy bundle is unreadable, malformed, or does not fit this robot."""


@dataclass(frozen=True)
class Manifest:
    """The contract between a trained policy and the runtime (see module docstring)."""

    joint_names: tuple[str, ...]
    default_pose: np.ndarray
    action_scale: float
    action_clip: float
    kp: np.ndarray
    kd: np.ndarray
    control_period: float
    observation_terms: tuple[ObsTerm, ...]
    gait: GaitSpec
    estimator_outputs: tuple[dict, ...] = ()
    normalizer: str = "baked"
    provenance: dict[str, Any] = field(default_factory=dict)
    robot: str = "hound"

    @property
    def observation_size(self) -> int:
        return sum(t.width for t in self.observation_terms)

    def joint_targets(self, action: np.ndarray) -> np.ndarray:
        """Joint targets [rad] (n, 12) from actions (n, 12), per the manifest's action semantics."""
        return self.default_pose + self.action_scale * np.clip(action, -self.action_clip, self.action_clip)

    def to_dict(self) -> dict:
        return {
            "schema": SCHEMA, "schema_version": SCHEMA_VERSION, "robot": self.robot,
            "joint_names": list(self.joint_names), "default_pose": self.default_pose.tolist(),
            "action_scale": self.action_scale, "action_clip": self.action_clip,
            "kp": self.kp.tolist(), "kd": self.kd.tolist(), "control_period": self.control_period,
            "observation_terms": [t.to_dict() for t in self.observation_terms],
            "observation_size": self.observation_size, "gait": self.gait.to_dict(),
            "estimator_outputs": list(self.estimator_outputs), "normalizer": self.normalizer,
            "provenance": dict(self.provenance),
        }

    @classmethod
    def from_dict(cls, d: Any) -> "Manifest":
        """Validate a parsed manifest against the schema and this robot; BundleError if not."""
        if not isinstance(d, dict):
            raise BundleError("manifest is not a JSON object")
        if d.get("schema") != SCHEMA:
            raise BundleError(f"manifest schema is {d.get('schema')!r}, expected {SCHEMA!r}")
        if d.get("schema_version") != SCHEMA_VERSION:
            raise BundleError(f"unknown manifest schema_version {d.get('schema_version')!r}; "
                              f"this runtime reads version {SCHEMA_VERSION}")
        missing = [k for k in ("joint_names", "default_pose", "action_scale", "action_clip", "kp", "kd",
                               "control_period", "observation_terms", "gait") if k not in d]
        if missing:
            raise BundleError(f"manifest lacks fields {missing}")
        names = d["joint_names"]
        if list(names) != list(robot.JOINT_NAMES):
            extra = sorted(set(names) - set(robot.JOINT_NAMES))
            absent = sorted(set(robot.JOINT_NAMES) - set(names))
            raise BundleError(f"manifest joint_names differ from the robot's: unknown {extra}, missing {absent}"
                              + ("" if extra or absent else ", same names in another order"))
        try:
            terms = tuple(ObsTerm.from_dict(t) for t in d["observation_terms"])
            gait = GaitSpec.from_dict(d["gait"])
        except (TypeError, ValueError, KeyError) as e:
            raise BundleError(f"manifest field observation_terms/gait: {e}") from None
        m = cls(
            joint_names=tuple(names), default_pose=_vector(d, "default_pose"),
            action_scale=_number(d, "action_scale"), action_clip=_number(d, "action_clip"),
            kp=_vector(d, "kp"), kd=_vector(d, "kd"), control_period=_number(d, "control_period"),
            observation_terms=terms, gait=gait,
            estimator_outputs=tuple(d.get("estimator_outputs", ())), normalizer=d.get("normalizer", "baked"),
            provenance=dict(d.get("provenance", {})), robot=d.get("robot", "hound"),
        )
        if m.robot != "hound":
            raise BundleError(f"manifest is for robot {m.robot!r}, not 'hound'")
        if "observation_size" in d and d["observation_size"] != m.observation_size:
            raise BundleError(f"manifest observation_size {d['observation_size']} != sum of term widths "
                              f"{m.observation_size}")
        if np.any(m.default_pose < robot.JOINT_LOWER) or np.any(m.default_pose > robot.JOINT_UPPER):
            raise BundleError("manifest default_pose is outside the robot's joint limits")
        if m.control_period <= 0 or m.action_scale <= 0 or m.action_clip <= 0:
            raise BundleError("manifest control_period, action_scale and action_clip must be positive")
        if np.any(m.kp < 0) or np.any(m.kd < 0):
            raise BundleError("manifest kp/kd must be non-negative")
        return m


def _number(d: dict, key: str) -> float:
    v = d[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise BundleError(f"manifest field {key} must be a finite number, got {v!r}")
    return float(v)


def _vector(d: dict, key: str) -> np.ndarray:
    try:
        v = np.asarray(d[key], dtype=float)
    except (TypeError, ValueError):
        raise BundleError(f"manifest field {key} must be a list of 12 numbers") from None
    if v.shape != (len(robot.JOINT_NAMES),):
        raise BundleError(f"manifest field {key} has shape {v.shape}, expected (12,)")
    if not np.all(np.isfinite(v)):
        raise BundleError(f"manifest field {key} has non-finite values")
    v.setflags(write=False)
    return v


class Bundle:
    """A loaded, validated policy: ``manifest`` and ``act(obs) -> action``."""

    def __init__(self, module, manifest: Manifest, path: Path | None = None) -> None:
        self.module = module
        self.manifest = manifest
        self.path = path
        self._forward = _frozen(module)
        self.pure = _pure(self._forward)
        """The forward keeps no state (frozen, writes no attribute, changes no tensor in place):
        calling it more often than once per tick changes nothing (``warm``)."""
        self._last = None  # the last observation tensor

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Actions (n, 12) float64 from observations (n, observation_size)."""
        import torch

        x = self._last = torch.from_numpy(np.asarray(obs, dtype=np.float32))
        with torch.inference_mode():
            return self._forward(x).numpy().astype(float)

    def warm(self) -> None:
        """Run the forward once more on the last observation, the result thrown away, to bring
        its code and weights back into the CPU's caches shortly before the next tick needs them
        (once per 10 ms, other work evicts them: ``benchmarks/bench_coldcache.py``). Nothing for a
        module that is not ``pure`` or before the first ``act``."""
        if self.pure and self._last is not None:
            import torch

            with torch.inference_mode():
                self._forward(self._last)


def _frozen(module):
    """``module``'s forward frozen for inference (attributes inlined as constants: the same
    actions, ~10 % cheaper per call once per period, ``benchmarks/bench_coldcache.py``), or the
    module itself where TorchScript cannot freeze it (a plain ``nn.Module``, training mode)."""
    import torch

    if not isinstance(module, torch.jit.ScriptModule) or module.training:
        return module
    try:
        with _quiet_jit():
            return torch.jit.freeze(module)
    except Exception:  # TorchScript refuses some modules (e.g. attributes changed by forward)
        return module


def _pure(forward) -> bool:
    """True for a frozen TorchScript forward whose graph sets no attribute and calls no in-place
    operator (``aten::add_`` and the like): its output depends on its input alone."""
    import torch

    if not isinstance(forward, torch.jit.ScriptModule):
        return False

    def nodes(block):
        for n in block.nodes():
            yield n
            for b in n.blocks():
                yield from nodes(b)

    if any(True for _ in forward.named_buffers()) or any(True for _ in forward.named_parameters()):
        return False  # not frozen: state it could change
    for n in nodes(forward.graph):
        kind = n.kind()
        if kind in ("prim::SetAttr", "prim::CallMethod", "prim::CallFunction") or kind.endswith("_"):
            return False
    return True


def save(module, manifest: Manifest, path: str | Path) -> Path:
    """Script (if needed) and write ``module`` with ``manifest`` as a bundle; check it loads."""
    import torch

    with _quiet_jit():
        scripted = module if isinstance(module, torch.jit.ScriptModule) else torch.jit.script(module)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    extra = {MANIFEST_FILE: json.dumps(manifest.to_dict(), indent=2)}
    with _quiet_jit():
        torch.jit.save(scripted, str(path), _extra_files=extra)
    load(path)
    return path


def read_manifest(path: str | Path) -> Manifest:
    """Read and validate the manifest of a bundle without loading its module."""
    path = Path(path)
    if not path.is_file():
        raise BundleError(f"{path}: no such file")
    with open(path, "rb") as f:
        head = f.read(4)
    if head[:1] == b"\x80":
        raise BundleError(f"{path}: this is a Python pickle, not a TorchScript bundle; pickles are never loaded")
    if not zipfile.is_zipfile(path):
        raise BundleError(f"{path}: not a TorchScript bundle (not a zip archive)")
    with zipfile.ZipFile(path) as z:
        names = z.namelist()
        if not any(n.endswith("/constants.pkl") or "/code/" in n for n in names):
            kind = "a torch.save pickle archive" if any(n.endswith("data.pkl") for n in names) else "not TorchScript"
            raise BundleError(f"{path}: {kind}; bundles must be TorchScript (torch.jit.save), "
                              "pickles are never loaded")
        man = [n for n in names if n.endswith(f"/extra/{MANIFEST_FILE}")]
        if not man:
            raise BundleError(f"{path}: TorchScript file without a manifest (extra/{MANIFEST_FILE}); "
                              "write bundles with hound_deploy.bundle.save")
        try:
            data = json.loads(z.read(man[0]))
        except (json.JSONDecodeError, UnicodeDecodeError) as e:
            raise BundleError(f"{path}: manifest is not valid JSON ({e})") from None
    try:
        return Manifest.from_dict(data)
    except BundleError as e:
        raise BundleError(f"{path}: {e}") from None


def load(path: str | Path) -> Bundle:
    """Load and validate a bundle: manifest, TorchScript module, and their fit."""
    import torch

    path = Path(path)
    manifest = read_manifest(path)
    try:
        with _quiet_jit():
            module = torch.jit.load(str(path), map_location="cpu")
    except Exception as e:  # TorchScript raises RuntimeError/ValueError variants for bad archives
        raise BundleError(f"{path}: TorchScript could not load the module ({str(e).splitlines()[0]})") from None
    module.eval()
    bundle = Bundle(module, manifest, path)
    probe = np.zeros((2, manifest.observation_size), dtype=np.float32)
    try:
        out = bundle.act(probe)
    except Exception as e:
        raise BundleError(f"{path}: observation size {manifest.observation_size} does not fit the module's input "
                          f"({str(e).strip().splitlines()[-1]})") from None
    if out.shape != (2, len(manifest.joint_names)):
        raise BundleError(f"{path}: module outputs shape {tuple(out.shape[1:])} per observation, "
                          f"expected ({len(manifest.joint_names)},)")
    if not np.all(np.isfinite(out)):
        raise BundleError(f"{path}: module outputs non-finite actions for a zero observation")
    return bundle
