"""Policy bundles: a TorchScript module plus a JSON manifest stored inside it as an extra file, or
the same policy exported as ONNX (``save_onnx``) with the manifest in the model's metadata
(``metadata_props["hound_manifest"]``, as other deploy stacks read it).

The manifest (schema ``hound-policy-bundle`` version 2) carries everything the runtime needs, so
nothing is guessed on the robot::

    schema, schema_version         "hound-policy-bundle", 2 (version 1 still loads: ``notes`` say
                                   what it does not record)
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
    training                       what training assumed about the robot (``TrainingContract``:
                                   command ranges, transmission, actuation, latency, contact,
                                   mode and nominal orientation, target shaping); null for a
                                   bundle no training made (the stand bundle)

The module maps observations (B, observation_size) float32 to actions (B, 12). ``load`` checks
the archive *before* handing it to TorchScript (which never runs Python's pickle on user code);
``torch.load`` is never used; an ONNX file is protobuf, parsed by ONNX Runtime, size-capped first.
``load(path, runtime=...)`` picks how the policy is evaluated (``hound_deploy.policy_runtime``).
Every problem raises ``BundleError`` naming it.
"""

from __future__ import annotations

import json
import math
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from hound_deploy.errors import HoundInputError
from hound_deploy import robot
from hound_deploy.gait import GaitSpec
from hound_deploy.interface import DRIVER_WATCHDOG_S, MIN_CONTROL_PERIOD_S
from hound_deploy.observation import ObsTerm
from hound_deploy.training_contract import NOMINAL_ORIENTATION, ContractError, TrainingContract
from hound_deploy.policy_runtime import (TOLERANCE, action_difference, PolicyRuntime, PolicySource, RuntimeUnavailable, Selection, battery,
                                         open_onnx, quiet_jit, select, to_onnx)

SCHEMA = "hound-policy-bundle"
SCHEMA_VERSION = 2
READABLE_VERSIONS = (1, 2)
MANIFEST_FILE = "manifest.json"
ONNX_MANIFEST_KEY = "hound_manifest"
"""The ONNX ``metadata_props`` key that carries the manifest JSON in an exported ``.onnx`` file."""
MAX_ONNX_BYTES = 64 << 20
"""Largest ``.onnx`` file read (the trainer's MLPs are under 1 MiB)."""
MAX_MANIFEST_BYTES = 1 << 20
"""Largest manifest read, checked before it is decompressed or parsed."""


class BundleError(HoundInputError):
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
    training: TrainingContract | None = None
    notes: tuple[str, ...] = ()
    """What an older schema does not record (said once at load by ``hound-deploy``)."""
    schema_version: int = SCHEMA_VERSION
    """The version this manifest was written in (kept when it is written again, e.g. to ONNX)."""

    @property
    def observation_size(self) -> int:
        return sum(t.width for t in self.observation_terms)

    @property
    def nominal_orientation(self) -> tuple[float, float, float, float]:
        """The trunk orientation (wxyz, body → world) the policy stands in: its mode's, from the
        training contract; level where the manifest records none (schema 1)."""
        return self.training.nominal_orientation if self.training is not None else NOMINAL_ORIENTATION["quadruped"]

    def joint_targets(self, action: np.ndarray) -> np.ndarray:
        """Joint targets [rad] (n, 12) from actions (n, 12), per the manifest's action semantics."""
        return self.default_pose + self.action_scale * np.clip(action, -self.action_clip, self.action_clip)

    def to_dict(self) -> dict:
        return {
            "schema": SCHEMA, "schema_version": self.schema_version, "robot": self.robot,
            "joint_names": list(self.joint_names), "default_pose": self.default_pose.tolist(),
            "action_scale": self.action_scale, "action_clip": self.action_clip,
            "kp": self.kp.tolist(), "kd": self.kd.tolist(), "control_period": self.control_period,
            "observation_terms": [t.to_dict() for t in self.observation_terms],
            "observation_size": self.observation_size, "gait": self.gait.to_dict(),
            "estimator_outputs": list(self.estimator_outputs), "normalizer": self.normalizer,
            "provenance": dict(self.provenance),
        } | ({} if self.schema_version == 1 else
             {"training": None if self.training is None else self.training.to_dict()})

    @classmethod
    def from_dict(cls, d: Any) -> "Manifest":
        """Validate a parsed manifest against the schema and this robot; BundleError if not."""
        if not isinstance(d, dict):
            raise BundleError("manifest is not a JSON object")
        if d.get("schema") != SCHEMA:
            raise BundleError(f"manifest schema is {d.get('schema')!r}, expected {SCHEMA!r}")
        version = d.get("schema_version")
        if version not in READABLE_VERSIONS:
            raise BundleError(f"unknown manifest schema_version {version!r}; this runtime reads versions "
                              f"{', '.join(map(str, READABLE_VERSIONS))}")
        notes: tuple[str, ...] = ()
        training = None
        if version == 1:
            notes = ("schema version 1: the bundle does not record what training assumed (command ranges, "
                     "transmission, actuation, latency, contact, mode): none of it is checked against the robot",)
        elif "training" not in d:
            raise BundleError("manifest lacks field 'training' (null for a bundle no training made)")
        elif d["training"] is not None:
            try:
                training = TrainingContract.from_dict(d["training"])
            except ContractError as e:
                raise BundleError(f"manifest field {e}") from None
        missing = [k for k in ("joint_names", "default_pose", "action_scale", "action_clip", "kp", "kd",
                               "control_period", "observation_terms", "gait") if k not in d]
        if missing:
            raise BundleError(f"manifest lacks fields {missing}")
        names = d["joint_names"]
        if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
            raise BundleError(f"manifest field joint_names must be a list of joint names, got {type(names).__name__}")
        for key, kind in (("provenance", dict), ("estimator_outputs", list), ("normalizer", str), ("robot", str)):
            if key in d and not isinstance(d[key], kind):
                raise BundleError(f"manifest field {key} must be a JSON {'object' if kind is dict else kind.__name__}, "
                                  f"got {type(d[key]).__name__}")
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
            provenance=dict(d.get("provenance", {})), robot=d.get("robot", "hound"), training=training, notes=notes,
            schema_version=version,
        )
        if m.robot != "hound":
            raise BundleError(f"manifest is for robot {m.robot!r}, not 'hound'")
        if "observation_size" in d and d["observation_size"] != m.observation_size:
            raise BundleError(f"manifest observation_size {d['observation_size']} != sum of term widths "
                              f"{m.observation_size}")
        if np.any(m.default_pose < robot.JOINT_LOWER) or np.any(m.default_pose > robot.JOINT_UPPER):
            raise BundleError("manifest default_pose is outside the robot's joint limits")
        if m.action_scale <= 0 or m.action_clip <= 0:
            raise BundleError("manifest action_scale and action_clip must be positive")
        if not MIN_CONTROL_PERIOD_S <= m.control_period < DRIVER_WATCHDOG_S:
            raise BundleError(f"manifest control_period {m.control_period} s: must lie in "
                              f"[{MIN_CONTROL_PERIOD_S}, {DRIVER_WATCHDOG_S}) s (the drivers go limp after "
                              f"{DRIVER_WATCHDOG_S * 1e3:.0f} ms without a frame)")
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
    """A loaded, validated policy: ``manifest`` and ``act(obs) -> action`` through a runtime
    (``hound_deploy.policy_runtime``: torchscript, onnx or numpy; ``selection`` says which and why).
    ``module`` is the TorchScript module, None for an ONNX file."""

    def __init__(self, module, manifest: Manifest, path: Path | None = None,
                 runtime: str | PolicyRuntime = "torchscript", onnx_model: bytes | None = None) -> None:
        self.module = module
        self.manifest = manifest
        self.path = path
        source = PolicySource(module, onnx_model, manifest.observation_size)
        if isinstance(runtime, PolicyRuntime):  # a policy given as code (a scripted gait, a test)
            self.selection = Selection(runtime, runtime.name, {})
        else:
            try:
                self.selection = select(source, runtime)
            except (RuntimeUnavailable, ValueError) as e:
                raise BundleError(f"{path or 'bundle'}: {e}") from None
        self.source = source
        self.runtime = self.selection.runtime
        self.pure = self.runtime.pure
        """The policy keeps no state (frozen, writes no attribute, changes no tensor in place):
        calling it more often than once per tick changes nothing (``warm``)."""
        self._last: np.ndarray | None = None  # the last observations

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Actions (n, 12) float64 from observations (n, observation_size)."""
        self._last = obs
        return self.runtime(obs)

    def reset(self) -> None:
        """The policy starts over (the loop calls it as POLICY begins): a runtime that keeps state
        forgets it; nothing for a pure one."""
        self.runtime.reset()

    def warm(self) -> None:
        """Run the policy once more on the last observation, the result thrown away, to bring
        its code and weights back into the CPU's caches shortly before the next tick needs them
        (once per 10 ms, other work evicts them: ``benchmarks/bench_coldcache.py``). Nothing for a
        policy that is not ``pure`` or before the first ``act``."""
        if self.pure and self._last is not None:
            self.runtime.warm(self._last)

    def onnx_bytes(self) -> bytes:
        """This policy as an ONNX model with the manifest in its metadata (``ONNX_MANIFEST_KEY``)."""
        meta = {ONNX_MANIFEST_KEY: json.dumps(self.manifest.to_dict())}
        try:
            if self.module is None:
                import onnx

                model = onnx.load_from_string(self.source.onnx_model)
                del model.metadata_props[:]
                for k, v in meta.items():
                    model.metadata_props.add(key=k, value=v)
                return model.SerializeToString()
            return to_onnx(self.module, self.manifest.observation_size, meta)
        except RuntimeUnavailable as e:
            raise BundleError(f"{self.path or 'bundle'}: cannot export ONNX: {e}") from None


def _checked_write(path: Path, write, check) -> Path:
    """``write(tmp)`` beside ``path``, ``check(tmp)`` (BundleError: nothing is left, an existing
    ``path`` untouched), then move it into place."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.partial{path.suffix}")
    try:
        write(tmp)
        check(tmp)
        tmp.replace(path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def save(module, manifest: Manifest, path: str | Path) -> Path:
    """Script (if needed) and write ``module`` with ``manifest`` as a bundle, once it loads (a
    refused bundle is not left behind, and does not replace an existing file)."""
    import torch

    with quiet_jit():
        scripted = module if isinstance(module, torch.jit.ScriptModule) else torch.jit.script(module)
    extra = {MANIFEST_FILE: json.dumps(manifest.to_dict(), indent=2)}

    def write(tmp: Path) -> None:
        with quiet_jit():
            torch.jit.save(scripted, str(tmp), _extra_files=extra)

    return _checked_write(Path(path), write, load)


def save_onnx(bundle: Bundle, path: str | Path) -> Path:
    """Write ``bundle`` as an ONNX model with its manifest in the metadata, once it loads and
    reproduces the bundle's actions (``policy_runtime.TOLERANCE``)."""
    def check(tmp: Path) -> None:
        exported = load(tmp, runtime="onnx")
        obs = battery(bundle.manifest.observation_size)
        diff = action_difference(exported.act(obs), bundle.act(obs))
        if not diff <= TOLERANCE:
            raise BundleError(f"{path}: the ONNX export differs from the bundle by {diff:.3g} > {TOLERANCE:g}")

    return _checked_write(Path(path), lambda tmp: tmp.write_bytes(bundle.onnx_bytes()), check)


def read_manifest(path: str | Path) -> Manifest:
    """Read and validate the manifest of a bundle (``.pt`` TorchScript or ``.onnx``) without
    running its policy."""
    path = Path(path)
    if _is_onnx(path):
        return _read_onnx(path)[0]
    _check_file(path)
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
        if z.getinfo(man[0]).file_size > MAX_MANIFEST_BYTES:
            raise BundleError(f"{path}: manifest of {z.getinfo(man[0]).file_size} bytes, more than "
                              f"{MAX_MANIFEST_BYTES}")
        return _parse_manifest(path, z.read(man[0]))


def _is_onnx(path: Path) -> bool:
    return path.suffix.lower() == ".onnx"


def _check_file(path: Path) -> None:
    if not path.is_file():
        raise BundleError(f"{path}: no such file")


def _parse_manifest(path: Path, raw: bytes | str) -> Manifest:
    try:
        data = json.loads(raw)
    except (json.JSONDecodeError, UnicodeDecodeError, RecursionError) as e:
        raise BundleError(f"{path}: manifest is not valid JSON ({str(e)[:200]})") from None
    try:
        return Manifest.from_dict(data)
    except BundleError as e:
        raise BundleError(f"{path}: {e}") from None


def _read_onnx(path: Path) -> tuple[Manifest, bytes]:
    """The manifest and the model bytes of an ``.onnx`` bundle (protobuf, parsed by ONNX Runtime:
    no code runs)."""
    _check_file(path)
    size = path.stat().st_size
    if size > MAX_ONNX_BYTES:
        raise BundleError(f"{path}: ONNX file of {size} bytes, more than {MAX_ONNX_BYTES}")
    model = path.read_bytes()
    try:
        session = open_onnx(model)
    except RuntimeUnavailable as e:
        raise BundleError(f"{path}: {e}") from None
    except Exception as e:  # onnxruntime's own exception types (InvalidProtobuf, Fail, ...)
        first = (str(e).strip().splitlines() or [type(e).__name__])[0]
        raise BundleError(f"{path}: not a readable ONNX model ({first[:200]})") from None
    meta = session.get_modelmeta().custom_metadata_map
    if ONNX_MANIFEST_KEY not in meta:
        raise BundleError(f"{path}: ONNX model without a manifest (metadata {ONNX_MANIFEST_KEY!r}); "
                          "write it with hound-train export --onnx")
    if len(meta[ONNX_MANIFEST_KEY]) > MAX_MANIFEST_BYTES:
        raise BundleError(f"{path}: manifest of more than {MAX_MANIFEST_BYTES} bytes")
    return _parse_manifest(path, meta[ONNX_MANIFEST_KEY]), model


def load(path: str | Path, runtime: str = "torchscript") -> Bundle:
    """Load and validate a bundle (``.pt`` TorchScript, or ``.onnx`` with the manifest in its
    metadata): manifest, policy, their fit, and the runtime ``runtime`` (``auto``: the fastest that
    reproduces the reference outputs; ``policy_runtime.select``)."""
    path = Path(path)
    if _is_onnx(path):
        manifest, model = _read_onnx(path)
        if runtime not in ("onnx", "auto"):
            raise BundleError(f"{path}: an ONNX bundle runs on the onnx runtime, not {runtime!r}")
        module = None
    else:
        import torch

        manifest, model = read_manifest(path), None
        try:
            with quiet_jit():
                module = torch.jit.load(str(path), map_location="cpu")
        except Exception as e:  # TorchScript raises RuntimeError/ValueError variants for bad archives
            raise BundleError(f"{path}: TorchScript could not load the module ({str(e).splitlines()[0]})") from None
        module.eval()
    probe = np.zeros((2, manifest.observation_size), dtype=np.float32)
    try:
        bundle = Bundle(module, manifest, path, runtime="onnx" if module is None else "torchscript",
                        onnx_model=model)
        out = bundle.act(probe)
    except BundleError:
        raise
    except Exception as e:
        raise BundleError(f"{path}: observation size {manifest.observation_size} does not fit the policy's input "
                          f"({str(e).strip().splitlines()[-1]})") from None
    if out.shape != (2, len(manifest.joint_names)):
        raise BundleError(f"{path}: policy outputs shape {tuple(out.shape[1:])} per observation, "
                          f"expected ({len(manifest.joint_names)},)")
    if not np.all(np.isfinite(out)):
        raise BundleError(f"{path}: policy outputs non-finite actions for a zero observation")
    if runtime != bundle.selection.requested:
        bundle = Bundle(module, manifest, path, runtime=runtime, onnx_model=model)
    return bundle
