"""Excitation runs for identification (``hound-deploy --excite SPEC``): chosen joints driven
through a chirp or a multi-sine around the default pose, as a policy bundle of its own (``ExcitationBundle``), so that
the run goes through the same loop, supervisor (rate limit, joint-limit clamp and faults), logs
and reports as any policy.

A spec is comma-separated ``key=value`` after the signal's name::

    chirp,joints=knee,amp=0.3,band=0.3-3,duration=20
    multisine,joints=LF_hip+LF_knee,amp=0.2,band=0.5-4,duration=30

- ``joints``: joint kinds (roll, hip, knee), joint names or ``all``, joined by ``+``;
- ``amp`` [rad]: the amplitude of each joint's target about the default pose;
- ``band`` [Hz]: ``F0-F1``, the chirp's sweep (linear in frequency) or the multi-sine's range
  (``MULTISINE_TONES`` tones, Schroeder phases: a low crest factor);
- ``duration`` [s]: the signal's length from the start of POLICY, faded in and out over
  ``FADE_S``; the default pose is held after it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hound_deploy import robot
from hound_deploy.bundle import Bundle
from hound_deploy.errors import HoundInputError
from hound_deploy.policy_runtime import PolicyRuntime
from hound_deploy.stand import stand_manifest

SIGNALS = ("chirp", "multisine")
MULTISINE_TONES = 12
FADE_S = 1.0
"""s: the signal's amplitude ramps over this at its start and end (no step in target velocity)."""
MAX_AMPLITUDE = 0.6
"""rad: the largest amplitude a spec may ask (the supervisor clamps targets near the limits too)."""
MAX_FREQUENCY = 10.0
"""Hz: the highest frequency a spec may ask (5 control periods a cycle at 100 Hz)."""


class ExcitationError(HoundInputError):
    """A spec that cannot be run (the message says which part and why)."""


@dataclass(frozen=True)
class ExcitationSpec:
    signal: str
    joints: tuple[str, ...]
    amplitude: float  # rad
    band: tuple[float, float]  # Hz
    duration: float  # s

    @classmethod
    def parse(cls, text: str) -> "ExcitationSpec":
        signal, *pairs = [p.strip() for p in text.split(",")]
        if signal not in SIGNALS:
            raise ExcitationError(f"excitation {text!r}: the signal must come first, one of {', '.join(SIGNALS)}")
        values = {"amp": "0.2", "band": "0.3-3", "duration": "20"}
        for pair in pairs:
            key, eq, value = pair.partition("=")
            if not eq or key not in ("joints", "amp", "band", "duration"):
                raise ExcitationError(f"excitation {text!r}: {pair!r} is not joints=, amp=, band= or duration=")
            values[key] = value
        if "joints" not in values:
            raise ExcitationError(f"excitation {text!r}: say which joints, e.g. joints=knee or joints=LF_hip+LF_knee")
        try:
            amplitude, duration = float(values["amp"]), float(values["duration"])
            f0, f1 = (float(x) for x in values["band"].split("-"))
        except ValueError:
            raise ExcitationError(f"excitation {text!r}: amp and duration are numbers, band is F0-F1 in Hz") from None
        spec = cls(signal, _joints(values["joints"], text), amplitude, (f0, f1), duration)
        spec.check(text)
        return spec

    def check(self, text: str) -> None:
        f0, f1 = self.band
        if not 0 < self.amplitude <= MAX_AMPLITUDE:
            raise ExcitationError(f"excitation {text!r}: amp must lie in (0, {MAX_AMPLITUDE}] rad")
        if not (0 < f0 < f1 <= MAX_FREQUENCY):
            raise ExcitationError(f"excitation {text!r}: band F0-F1 needs 0 < F0 < F1 <= {MAX_FREQUENCY:g} Hz")
        if not (2 * FADE_S < self.duration <= 600 and math.isfinite(self.duration)):
            raise ExcitationError(f"excitation {text!r}: duration must lie in ({2 * FADE_S:g}, 600] s")

    def describe(self) -> str:
        return (f"{self.signal} on {'+'.join(self.joints)}, ±{self.amplitude:g} rad, "
                f"{self.band[0]:g}-{self.band[1]:g} Hz, {self.duration:g} s")

    def signal_at(self, t: np.ndarray) -> np.ndarray:
        """The unit signal (n,) at times ``t`` (n,) [s from the start], faded, zero outside [0, duration]."""
        t = np.asarray(t, dtype=float)
        f0, f1 = self.band
        if self.signal == "chirp":
            s = np.sin(2 * np.pi * (f0 * t + (f1 - f0) * t ** 2 / (2 * self.duration)))
        else:
            k = np.arange(1, MULTISINE_TONES + 1)
            freqs = np.linspace(f0, f1, MULTISINE_TONES)
            phases = -np.pi * k * (k - 1) / MULTISINE_TONES  # Schroeder
            s = np.sin(2 * np.pi * freqs * t[..., None] + phases).sum(-1) / math.sqrt(MULTISINE_TONES / 2) / 2
        fade = np.clip(np.minimum(t, self.duration - t) / FADE_S, 0.0, 1.0)
        return np.clip(s, -1.0, 1.0) * fade


def _joints(text: str, spec: str) -> tuple[str, ...]:
    out: list[str] = []
    for name in text.split("+"):
        if name == "all":
            out += robot.JOINT_NAMES
        elif name in robot.JOINT_KINDS:
            out += [j for j, of_kind in zip(robot.JOINT_NAMES, robot.KIND_MASKS[name]) if of_kind]
        elif name in robot.JOINT_NAMES:
            out.append(name)
        else:
            raise ExcitationError(f"excitation {spec!r}: {name!r} is not a joint, a joint kind "
                                  f"({', '.join(robot.JOINT_KINDS)}) or 'all'")
    return tuple(j for j in robot.JOINT_NAMES if j in out)


class ExcitationRuntime(PolicyRuntime):
    """The spec's actions (n, 12), one sample per call (a control period each, from the last
    ``reset``: the start of POLICY), then zero: it keeps state, so it is never warmed."""

    name = "excitation"
    pure = False

    def __init__(self, actions: np.ndarray) -> None:
        self.actions = actions  # (T, 12) per control period
        self.calls = 0

    def reset(self) -> None:
        self.calls = 0

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        k, self.calls = self.calls, self.calls + 1
        row = self.actions[k] if k < len(self.actions) else np.zeros(self.actions.shape[1])
        return np.repeat(row[None], len(obs), axis=0)


class ExcitationBundle(Bundle):
    """The spec as a policy bundle: the stand bundle's manifest (gains, pose, observation), the
    spec in its provenance, played by ``ExcitationRuntime``."""

    def __init__(self, spec: ExcitationSpec) -> None:
        m = stand_manifest(provenance={"tool": "hound_deploy.excitation", "excitation": spec.describe()})
        t = np.arange(0.0, spec.duration, m.control_period)
        mask = np.array([j in spec.joints for j in robot.JOINT_NAMES], dtype=float)
        actions = spec.amplitude * spec.signal_at(t)[:, None] * mask / m.action_scale
        super().__init__(None, m, Path(f"excitation[{spec.signal}]"), runtime=ExcitationRuntime(actions))
        self.spec = spec
