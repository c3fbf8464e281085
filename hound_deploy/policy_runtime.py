"""Policy runtimes: how a bundle's policy is evaluated, chosen by name (as python-can chooses a bus).

A runtime maps observations (n, O) float32 to actions (n, 12) float64. Three are registered:

    torchscript   the bundle's TorchScript module, frozen (the reference: what training exported)
    onnx          ONNX Runtime on one thread over an ONNX graph (exported in memory from a pure
                  TorchScript module, or read from a ``.onnx`` file), pre-bound input/output buffers
    numpy         a fused numpy evaluation of the trainer's MLP bundles (``ExportedPolicy``) and the
                  stand bundle (``StandPolicy``): weights read from the loaded module, no code run

``select(source, name)`` builds the runtime ``name``; ``auto`` builds every available one, keeps
those whose outputs equal the reference's to ``TOLERANCE`` on a fixed battery of observations,
and takes the fastest single-observation call measured here and now. The choice and its figures are
in ``Selection``, named in the start line and report of ``hound-deploy``.
"""

from __future__ import annotations

import io
import time
import warnings
from abc import ABC, abstractmethod
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from hound_deploy.errors import HoundInitError, HoundInputError

TOLERANCE = 1e-5
"""Largest ``action_difference`` from the reference a runtime may show on the battery to be used."""


def action_difference(actions: np.ndarray, reference: np.ndarray) -> float:
    """max |a − a_ref| / (1 + |a_ref|) over the elements: absolute for small actions, relative for
    large ones (float32 engines differ by a few units in the last place of each output; a clipped
    action of 4 has ulps 8× those of one below 0.5)."""
    ref = np.asarray(reference, float)
    return float(np.max(np.abs(np.asarray(actions, float) - ref) / (1.0 + np.abs(ref))))
BATTERY_SIZE = 256
"""Observations in the equality battery (a fixed seed; standard normal, scaled by BATTERY_SCALE)."""
BATTERY_SCALE = 3.0
TIMING_CALLS = 200
"""Single-observation calls timed per runtime by ``auto`` (after as many warm-up calls / 4)."""
ONNX_OPSET = 17
ONNX_INPUT, ONNX_OUTPUT = "obs", "actions"


class RuntimeUnavailable(HoundInitError):
    """A runtime cannot evaluate this policy (its reason is the message)."""


@contextmanager
def quiet_jit():
    """TorchScript is the bundle format by design (DESIGN.md); silence its deprecation notice."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=r".*torch\.jit.*deprecated", category=DeprecationWarning)
        yield


@dataclass
class PolicySource:
    """What a runtime is built from: a TorchScript module and/or a serialised ONNX model."""

    module: Any = None
    onnx_model: bytes | None = None
    observation_size: int = 0


class PolicyRuntime(ABC):
    """One way to evaluate a policy. ``pure``: the output depends on the input alone, so an extra
    call (``warm``) changes nothing."""

    name: ClassVar[str]
    pure: bool = True

    @abstractmethod
    def __call__(self, obs: np.ndarray) -> np.ndarray:
        """Actions (n, 12) float64 from observations (n, O)."""

    def warm(self, obs: np.ndarray) -> None:
        """Run once more on ``obs``, the result thrown away (brings code and weights into cache)."""
        if self.pure:
            self(obs)

    def reset(self) -> None:
        """Start over: the loop calls it as POLICY begins (a runtime that keeps state forgets it)."""


RUNTIMES: dict[str, type[PolicyRuntime]] = {}


def register(cls: type[PolicyRuntime]) -> type[PolicyRuntime]:
    RUNTIMES[cls.name] = cls
    return cls


# --- torchscript -------------------------------------------------------------------------------
@register
class TorchScriptRuntime(PolicyRuntime):
    name = "torchscript"

    def __init__(self, source: PolicySource) -> None:
        if source.module is None:
            raise RuntimeUnavailable("no TorchScript module (an ONNX file)")
        import torch

        self._torch = torch
        self.forward = _frozen(source.module)
        self.pure = _pure(self.forward)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        torch = self._torch
        x = torch.from_numpy(np.ascontiguousarray(obs, dtype=np.float32))
        with torch.inference_mode():
            return self.forward(x).numpy().astype(float)


def _frozen(module):
    """``module``'s forward frozen for inference (attributes inlined as constants: the same
    actions, ~10 % cheaper per call once per period, ``benchmarks/bench_coldcache.py``), or the
    module itself where TorchScript cannot freeze it (a plain ``nn.Module``, training mode)."""
    import torch

    if not isinstance(module, torch.jit.ScriptModule) or module.training:
        return module
    try:
        with quiet_jit():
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


# --- onnx --------------------------------------------------------------------------------------
def to_onnx(module, observation_size: int, metadata: dict[str, str] | None = None) -> bytes:
    """A pure TorchScript policy as a serialised ONNX model (dynamic batch, opset ``ONNX_OPSET``),
    with ``metadata`` as the model's ``metadata_props``. RuntimeUnavailable if it cannot be."""
    import torch

    if not _pure(_frozen(module)):
        raise RuntimeUnavailable("the module keeps state (not pure): ONNX would bake one state in")
    buf = io.BytesIO()
    try:
        with quiet_jit(), warnings.catch_warnings():
            warnings.simplefilter("ignore")
            torch.onnx.export(module, (torch.zeros(1, observation_size),), buf, dynamo=False,
                              input_names=[ONNX_INPUT], output_names=[ONNX_OUTPUT], opset_version=ONNX_OPSET,
                              dynamic_axes={ONNX_INPUT: {0: "batch"}, ONNX_OUTPUT: {0: "batch"}})
    except Exception as e:  # the exporter raises many kinds for graphs it cannot translate
        raise RuntimeUnavailable(f"ONNX export failed ({str(e).strip().splitlines()[0]})") from None
    if not metadata:
        return buf.getvalue()
    import onnx

    model = onnx.load_from_string(buf.getvalue())
    for k, v in metadata.items():
        model.metadata_props.add(key=k, value=v)
    return model.SerializeToString()


@register
class OnnxRuntime(PolicyRuntime):
    """ONNX Runtime, CPU provider, one thread, no spinning; one pre-bound buffer pair per batch size."""

    name = "onnx"

    def __init__(self, source: PolicySource) -> None:
        try:
            import onnxruntime as ort
        except ImportError:
            raise RuntimeUnavailable("onnxruntime is not installed") from None
        model = source.onnx_model
        if model is None:
            if source.module is None:
                raise RuntimeUnavailable("neither an ONNX model nor a TorchScript module")
            model = source.onnx_model = to_onnx(source.module, source.observation_size)
        self._ort = ort
        self.session = open_onnx(model)
        self._bound: dict[int, tuple[Any, np.ndarray, np.ndarray]] = {}

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs)
        n = obs.shape[0]
        bound = self._bound.get(n)
        if bound is None or obs.shape[1:] != bound[1].shape[1:]:
            bound = self._bind(n, obs.shape[1:])
        binding, x, y = bound
        x[...] = obs
        self.session.run_with_iobinding(binding)
        return y.astype(float)

    def _bind(self, n: int, tail: tuple[int, ...]):
        ort = self._ort
        x = np.zeros((n, *tail), np.float32)
        y = np.zeros((n, 12), np.float32)
        binding = self.session.io_binding()
        binding.bind_ortvalue_input(ONNX_INPUT, ort.OrtValue.ortvalue_from_numpy(x))
        binding.bind_ortvalue_output(ONNX_OUTPUT, ort.OrtValue.ortvalue_from_numpy(y))
        self._bound[n] = (binding, x, y)
        return self._bound[n]


def open_onnx(model: bytes):
    """An ONNX Runtime session for a serialised model: one thread, sequential, no spin-waiting."""
    import onnxruntime as ort

    so = ort.SessionOptions()
    so.intra_op_num_threads = so.inter_op_num_threads = 1
    so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    so.add_session_config_entry("session.intra_op.allow_spinning", "0")
    so.log_severity_level = 3  # errors only: a refused model is reported by the caller, in one line
    session = ort.InferenceSession(model, so, providers=["CPUExecutionProvider"])
    names = ([i.name for i in session.get_inputs()], [o.name for o in session.get_outputs()])
    if names != ([ONNX_INPUT], [ONNX_OUTPUT]):
        raise RuntimeUnavailable(f"ONNX model has inputs/outputs {names}, expected ([{ONNX_INPUT!r}], "
                                 f"[{ONNX_OUTPUT!r}])")
    return session


# --- numpy -------------------------------------------------------------------------------------
@dataclass(frozen=True)
class MlpPolicy:
    """The trainer's deployment MLP (``trainer.actor_critic.ExportedPolicy``) as arrays.

    o = clip((obs − mean) / std, ±obs_clip);  e = estimator(o);  a = clip(actor([o, e]), ±action_clip)
    with ELU between layers; layers are (W (in, out), b (out,)) float32.
    """

    mean: np.ndarray
    std: np.ndarray
    obs_clip: float
    action_clip: float
    estimator: tuple[tuple[np.ndarray, np.ndarray], ...]
    actor: tuple[tuple[np.ndarray, np.ndarray], ...]
    zero: bool = field(default=False)
    """True for the stand bundle's module: zero actions whatever the input."""


def mlp_policy(module) -> MlpPolicy:
    """Read the arrays of a loaded ``ExportedPolicy`` or ``StandPolicy`` TorchScript module."""
    kind = getattr(module, "original_name", type(module).__name__)
    if kind == "StandPolicy":
        n, a = int(module.obs_size), int(module.num_actions)
        return MlpPolicy(np.zeros(n, np.float32), np.ones(n, np.float32), np.inf, np.inf, (),
                         ((np.zeros((n, a), np.float32), np.zeros(a, np.float32)),), zero=True)
    if kind != "ExportedPolicy":
        raise RuntimeUnavailable(f"numpy evaluates the trainer's MLP and stand modules, not {kind!r}")

    def layers(seq) -> tuple:
        out = []
        for child in seq.children():
            name = getattr(child, "original_name", type(child).__name__)
            if name == "Linear":
                out.append((child.weight.detach().numpy().T.astype(np.float32).copy(),
                            child.bias.detach().numpy().astype(np.float32).copy()))
            elif name != "ELU":
                raise RuntimeUnavailable(f"numpy evaluates Linear/ELU stacks, found {name!r}")
        return tuple(out)

    return MlpPolicy(module.mean.numpy().astype(np.float32).copy(), module.std.numpy().astype(np.float32).copy(),
                     float(module.clip_obs), float(module.action_clip), layers(module.estimator),
                     layers(module.actor))


def _elu(h: np.ndarray) -> np.ndarray:
    """ELU (α = 1) in place: h for h > 0, exp(h) − 1 otherwise."""
    t = np.minimum(h, 0.0)
    np.expm1(t, out=t)
    np.maximum(h, 0.0, out=h)
    h += t
    return h


@register
class NumpyRuntime(PolicyRuntime):
    """``MlpPolicy`` in float32 numpy; the actor's first layer split at the estimate (no concat)."""

    name = "numpy"

    def __init__(self, source: PolicySource) -> None:
        if source.module is None:
            raise RuntimeUnavailable("no TorchScript module to read the weights from")
        p = self.policy = mlp_policy(source.module)
        (w0, b0), rest = p.actor[0], p.actor[1:]
        n = p.mean.shape[0]
        self._first = (np.ascontiguousarray(w0[:n]), np.ascontiguousarray(w0[n:]), b0)
        self._rest = rest

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        p = self.policy
        o = np.asarray(obs, dtype=np.float32)
        if o.ndim != 2 or o.shape[1] != p.mean.shape[0]:
            raise HoundInputError(f"expected observations (B, {p.mean.shape[0]}), got {list(o.shape)}")
        if p.zero:
            return np.zeros((o.shape[0], p.actor[0][1].shape[0]))
        o = (o - p.mean) / p.std
        np.clip(o, -p.obs_clip, p.obs_clip, out=o)
        e = o
        for i, (w, b) in enumerate(p.estimator):
            e = e @ w
            e += b
            if i < len(p.estimator) - 1:
                _elu(e)
        w_o, w_e, b0 = self._first
        h = o @ w_o
        if p.estimator:
            h += e @ w_e
        h += b0
        for w, b in self._rest:
            _elu(h)
            h = h @ w
            h += b
        np.clip(h, -p.action_clip, p.action_clip, out=h)
        return h.astype(float)


# --- selection ---------------------------------------------------------------------------------
@dataclass
class Selection:
    """The runtime in use and what ``select`` found for each (``candidates[name]``: ``reason`` when
    unavailable or refused; ``max_diff`` (``action_difference``) and ``p50_us``/``p99_us`` of one-observation calls)."""

    runtime: PolicyRuntime
    requested: str
    candidates: dict[str, dict[str, Any]]

    @property
    def name(self) -> str:
        return self.runtime.name

    def describe(self) -> str:
        c = self.candidates.get(self.name, {})
        timing = f", {c['p50_us']:.0f} us p50 per call" if "p50_us" in c else ""
        return f"{self.name} ({'auto' if self.requested == 'auto' else 'requested'}{timing})"

    def to_dict(self) -> dict:
        return {"runtime": self.name, "requested": self.requested, "candidates": self.candidates}


def battery(observation_size: int) -> np.ndarray:
    """(BATTERY_SIZE + 1, O) float32: zeros, then a fixed-seed standard normal × BATTERY_SCALE."""
    rng = np.random.default_rng(0)
    x = rng.standard_normal((BATTERY_SIZE, observation_size)) * BATTERY_SCALE
    return np.vstack([np.zeros((1, observation_size)), x]).astype(np.float32)


def _time_calls(runtime: PolicyRuntime, obs: np.ndarray, calls: int) -> tuple[float, float]:
    for _ in range(calls // 4):
        runtime(obs)
    t = np.empty(calls)
    for i in range(calls):
        t0 = time.perf_counter()
        runtime(obs)
        t[i] = time.perf_counter() - t0
    return float(np.percentile(t, 50) * 1e6), float(np.percentile(t, 99) * 1e6)


def select(source: PolicySource, name: str = "torchscript", timing_calls: int = TIMING_CALLS) -> Selection:
    """The runtime ``name`` (or, for ``auto``, the fastest that matches the reference) for ``source``.

    The reference is the TorchScript module where there is one, else the ONNX model. Raises
    RuntimeUnavailable for an unknown or unavailable ``name`` (its reason) and ValueError for a
    runtime that disagrees with the reference beyond TOLERANCE.
    """
    if name != "auto" and name not in RUNTIMES:
        raise RuntimeUnavailable(f"unknown policy runtime {name!r}; known: auto, {', '.join(RUNTIMES)}")
    reference_name = "torchscript" if source.module is not None else "onnx"
    names = list(RUNTIMES) if name == "auto" else list(dict.fromkeys([reference_name, name]))
    built: dict[str, PolicyRuntime] = {}
    candidates: dict[str, dict[str, Any]] = {}
    for n in names:
        try:
            built[n] = RUNTIMES[n](source)
        except RuntimeUnavailable as e:
            candidates[n] = {"reason": str(e)}
    if reference_name not in built:
        raise RuntimeUnavailable(f"the reference runtime {reference_name}: {candidates[reference_name]['reason']}")
    if name != "auto" and name not in built:
        raise RuntimeUnavailable(f"policy runtime {name}: {candidates[name]['reason']}")
    reference = built[reference_name]
    candidates[reference_name] = {"max_diff": 0.0}
    others = [n for n in built if n != reference_name]
    if not reference.pure:  # a stateful module: only itself reproduces its outputs over time
        for n in others:
            del built[n]
            candidates[n] = {"reason": f"the {reference_name} module keeps state; only it reproduces it"}
        if name not in (reference_name, "auto"):
            raise HoundInputError(f"policy runtime {name}: {candidates[name]['reason']}")
        others = []
    obs = battery(source.observation_size)
    ref = reference(obs) if others else None
    for n in others:
        diff = action_difference(built[n](obs), ref)
        candidates[n] = {"max_diff": diff}
        if not diff <= TOLERANCE:
            del built[n]
            candidates[n]["reason"] = f"differs from {reference_name} by {diff:.3g} > {TOLERANCE:g}"
            if n == name:
                raise HoundInputError(f"policy runtime {name} {candidates[n]['reason']}")
    if name != "auto":
        return Selection(built[name], name, candidates)
    one = obs[1:2]
    for n, rt in built.items():
        candidates[n]["p50_us"], candidates[n]["p99_us"] = _time_calls(rt, one, timing_calls)
    best = min(built, key=lambda n: candidates[n]["p50_us"])
    return Selection(built[best], name, candidates)
