"""Every noise value and threshold of the state estimators, in one typed config (TOML-loadable).

Sections: ``[kalman]`` (the MIT Cheetah linear KF), ``[contact]`` (contact fusion), ``[input]``
(what counts as a usable sensor reading). Values without a public source are marked *assumed*
in their docstrings; the KF noise values are the MIT Cheetah ones (``../shared/REFERENCE.md`` §5).

    cfg = EstimatorConfig()                          # defaults
    cfg = EstimatorConfig.from_toml("est.toml")      # any subset of the entries
    text = cfg.to_toml()                             # every entry, loadable again

A bad entry raises ``EstimatorConfigError`` naming it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

from hound_deploy.errors import HoundInputError
from hound_deploy.robot import FOOT_RADIUS
from hound_deploy.userfiles import read_toml


class EstimatorConfigError(HoundInputError):
    """An estimator configuration entry is unknown, of the wrong type or out of range."""


@dataclass(frozen=True)
class KalmanConfig:
    """The linear KF (state: base position, base velocity, 4 foot positions, all world frame,
    and the accelerometer bias, body frame).

    Process noise is scaled by dt as in the MIT Cheetah code: Q_p = dt/20 · process_position,
    Q_v = dt·9.8/20 · process_velocity, Q_foot = dt · process_foot; the bias is a random walk,
    Q_b = dt · process_accel_bias. Sensor noise is per sample
    (not dt-scaled), as there. Legs with trust t ∈ [0, 1] get Q_foot, R_velocity and R_height
    multiplied by 1 + (1 − t)·untrusted_scale.
    """

    process_position: float = 0.02
    """MIT Cheetah process_noise_pimu."""
    process_velocity: float = 0.02
    """MIT Cheetah process_noise_vimu."""
    process_foot: float = 0.002
    """MIT Cheetah process_noise_pfoot."""
    process_accel_bias: float = 1e-4
    """Random walk of the accelerometer bias [(m/s²)²/s] (*assumed*). The bias state also takes
    up the IMU orientation filter's slowly varying tilt error (g·δθ looks like a bias)."""
    sensor_position: float = 0.001
    """MIT Cheetah sensor_noise_pimu_rel_foot: base − foot position [m²]."""
    sensor_velocity: float = 0.1
    """MIT Cheetah sensor_noise_vimu_rel_foot: stance-leg base velocity [(m/s)²]."""
    sensor_velocity_vertical_scale: float = 10.0
    """Factor on sensor_velocity for the world-vertical component of the stance-leg velocity
    (*assumed*, measured in simulation): foot and ground compliance make a stance foot's vertical
    velocity the least reliable part (a rebound of up to 0.2 m/s for ~0.1 s after touchdown, the
    foot rising as it unloads), while on flat ground the foot heights and base − foot positions
    observe the vertical well. 1: isotropic, as the Cheetah code; 10 cut the body-z RMSE of a
    trot at 1 m/s from 0.020 to 0.005 m/s."""
    sensor_foot_height: float = 0.001
    """MIT Cheetah sensor_noise_zfoot: foot height on flat ground [m²]."""
    untrusted_scale: float = 100.0
    """MIT Cheetah high_suspect_number: noise inflation of an untrusted leg is 1 + (1 − trust)·this."""
    inflate_position_noise: bool = False
    """Also inflate the base − foot position noise of untrusted legs (the Cheetah code does not)."""
    trust_ramp: float = 0.2
    """Fraction of the expected stance time over which trust ramps up after touchdown and down
    before the gait clock's lift-off (MIT Cheetah: 20 %)."""
    slip_gate: float = 0.1
    """[m/s] slip gate: a stance leg whose velocity differs from the predicted base velocity by
    |ν| > g has its trust scaled by (g/|ν|)², g² = slip_gate² + 9 σ²_v (*assumed*: 3–5× the
    leg-velocity noise of a foot that stands still, ≈ 0.03 m/s in simulation); 0 turns it off."""
    trust_probability_low: float = 0.5
    """Contact probability at and below which a leg gets no trust (*assumed*)."""
    trust_probability_high: float = 0.9
    """Contact probability at and above which a leg gets full trust (*assumed*)."""
    default_stance_time: float = 0.36
    """Expected stance time [s] without a cyclic gait (stand mode, no gait given): sets the
    touchdown ramp length (*assumed*: half the trot period)."""
    ground_height: float = 0.0
    """World z [m] of the flat ground that the foot-height measurement assumes."""
    gravity: float = 9.81
    """[m/s²]; world acceleration = R·accel − (0, 0, gravity)."""
    initial_position_var: float = 1e-4
    """Initial variance [m²] of base and foot positions (taken from kinematics at reset)."""
    initial_velocity_var: float = 0.01
    """Initial variance [(m/s)²] of the base velocity (reset assumes zero velocity)."""
    initial_accel_bias_var: float = 0.1
    """Initial variance [(m/s²)²] of the accelerometer bias (reset assumes zero bias) (*assumed*:
    ≈ 0.3 m/s² std, a few times a MEMS bias plus g × 0.005 rad of tilt error: a wide prior makes
    the bias converge within ~1 s of standing; 0.02 took ~4 s and left stand RMSE above naive)."""
    outage_accel_std: float = 3.0
    """Acceleration std [m/s²] assumed while the IMU is missing (predict at constant velocity with
    this much extra process noise) (*assumed*)."""
    max_velocity_std: float = 0.25
    """Estimates whose horizontal velocity std [m/s] (the larger of world x, y) exceeds this are
    marked invalid. The vertical velocity is left out: only the base − foot positions observe it,
    so after a stall it takes ~0.5 s to settle while the height (checked on its own against the
    legs' kinematics, ``height_consistency``) is already right again."""
    accel_span: float = 0.01
    """[s] how long one accelerometer reading stands for (its output filter's span: the control
    period). A longer tick (a late reading, an estimator that fell behind and runs the newest
    reading with the summed dt) integrates the reading over this span only and the rest of the
    tick as unknown acceleration of std ``outage_accel_std``: one impact sample held over 40 ms
    would otherwise put ~1 m/s into the velocity, the slip gate would then reject every leg and
    the height would run away."""
    height_consistency: float = 0.15
    """[m] the estimate is invalid (with the reason) while its height differs from the trunk's
    height over the trusted stance feet by leg kinematics alone by more than this, so the
    supervisor's height check judges the robot, not a filter that lost track (*assumed*: well
    above the foot-height noise, below the height range's margins)."""

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if f.type == "bool":
                continue
            if not math.isfinite(v):
                raise EstimatorConfigError(f"kalman.{f.name} must be finite, got {v}")
        for name in ("process_position", "process_velocity", "process_foot", "sensor_position",
                     "sensor_velocity", "sensor_velocity_vertical_scale", "sensor_foot_height", "initial_position_var",
                     "initial_velocity_var", "initial_accel_bias_var", "default_stance_time", "gravity",
                     "max_velocity_std", "accel_span", "height_consistency"):
            if getattr(self, name) <= 0:
                raise EstimatorConfigError(f"kalman.{name} must be > 0, got {getattr(self, name)}")
        if self.untrusted_scale < 0 or self.outage_accel_std < 0:
            raise EstimatorConfigError("kalman.untrusted_scale and kalman.outage_accel_std must be >= 0")
        if self.process_accel_bias < 0 or self.slip_gate < 0:
            raise EstimatorConfigError("kalman.process_accel_bias and kalman.slip_gate must be >= 0")
        if not 0 < self.trust_ramp <= 0.5:
            raise EstimatorConfigError(f"kalman.trust_ramp must be in (0, 0.5], got {self.trust_ramp}")
        if not 0 <= self.trust_probability_low < self.trust_probability_high <= 1:
            raise EstimatorConfigError("kalman.trust_probability_low < trust_probability_high, both in [0, 1]")


@dataclass(frozen=True)
class ContactConfig:
    """Contact fusion: per foot, logit = w_f·e_force + w_h·e_height + w_p·e_prior + bias, each
    evidence e ∈ [−1, 1]; probability = sigmoid(logit); boolean with hysteresis on the probability.

    - force: vertical ground reaction from joint torques (f = −(Jᵀ)⁺ τ, world z); hysteresis: a
      foot out of contact needs ≈ force_on, a foot in contact keeps it down to ≈ force_off;
      e_force = clip((f_z − threshold)/force_width, −1, 1);
    - height: foot-bottom height above the lowest foot (world z); e = +1 below height_stance,
      −1 above height_swing, linear between;
    - prior: gait clock, e = clip(g / prior_saturation, −1, 1); stand mode +1; no gait 0.
    """

    force_on: float = 60.0
    """[N] vertical force for touchdown (*assumed*: ANYmal-C, 50 kg, uses 90 N; 60 N detects a
    touchdown one tick earlier in half the cases, the height and gait cues keep swing feet out:
    scripted-trot F1 0.949 → 0.955 with precision 1.0)."""
    force_off: float = 20.0
    """[N] vertical force below which a foot in contact lifts off."""
    force_width: float = 20.0
    """[N] force above/below its threshold at which the force evidence saturates (*assumed*)."""
    force_weight: float = 4.0
    """w_f (*assumed*): force dominates, so a wrong gait prior cannot flip a loaded foot."""
    height_stance: float = 0.02
    """[m] foot height at and below which the height evidence says stance (*assumed*)."""
    height_swing: float = 0.06
    """[m] foot height at and above which the height evidence says swing (*assumed*)."""
    height_weight: float = 1.5
    """w_h (*assumed*)."""
    prior_saturation: float = 0.3
    """|g| at which the gait-phase prior is fully confident (*assumed*; gait bound of the trot 0.6)."""
    prior_weight: float = 1.5
    """w_p (*assumed*)."""
    bias: float = 0.0
    """Logit offset (*assumed*)."""
    probability_on: float = 0.6
    """The boolean turns on when the probability reaches this."""
    probability_off: float = 0.4
    """The boolean turns off when the probability falls to this."""
    jacobian_damping: float = 1e-3
    """λ of the damped pseudo-inverse (Jᵀ)⁺ ≈ (J Jᵀ + λ² I)⁻¹ J [m] (straight-leg singularity)."""

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if not math.isfinite(v):
                raise EstimatorConfigError(f"contact.{f.name} must be finite, got {v}")
        if not 0 <= self.force_off < self.force_on:
            raise EstimatorConfigError(
                f"contact: need 0 <= force_off < force_on, got {self.force_off}, {self.force_on}")
        if not 0 <= self.height_stance < self.height_swing:
            raise EstimatorConfigError("contact: need 0 <= height_stance < height_swing")
        if not 0 < self.probability_off <= self.probability_on < 1:
            raise EstimatorConfigError("contact: need 0 < probability_off <= probability_on < 1")
        for name in ("force_width", "prior_saturation", "jacobian_damping"):
            if getattr(self, name) <= 0:
                raise EstimatorConfigError(f"contact.{name} must be > 0")
        for name in ("force_weight", "height_weight", "prior_weight"):
            if getattr(self, name) < 0:
                raise EstimatorConfigError(f"contact.{name} must be >= 0")


@dataclass(frozen=True)
class InputConfig:
    """Which readings the estimators accept (anything else: skip the update, estimate invalid)."""

    max_quat_norm_error: float = 0.05
    """| ‖q‖ − 1 | above this: orientation rejected."""
    max_gyro: float = 35.0
    """[rad/s] above this (a saturated or broken gyro): IMU rejected (*assumed*: ±2000 °/s)."""
    max_accel: float = 160.0
    """[m/s²] above this: IMU rejected (*assumed*: ±16 g)."""
    max_joint_velocity: float = 100.0
    """[rad/s] above this: joint data rejected (*assumed*)."""
    max_joint_torque: float = 1000.0
    """[N·m] above this: joint data rejected (*assumed*)."""
    max_dt: float = 0.05
    """[s] a tick longer than this still predicts but the estimate of that tick is invalid."""
    use_unfresh_motors: bool = True
    """A motor that missed one reply (fresh False, not stale) holds its last value; use it for
    the kinematics, but its leg gets no trust that tick. False: treat it like stale."""
    gyro_delay: float = 0.005
    """[s] how much older the gyro reading is than the joint readings; the leg odometry
    extrapolates the gyro by this much (``LegOdometry``). Default: half the 10 ms control period,
    the lag of an IMU output averaged over the period (sim2sim's ``LockstepRobot``) (*assumed* for
    the real IMU: measure it); 0 turns it off."""

    def __post_init__(self) -> None:
        for f in fields(self):
            if f.type == "bool":
                continue
            v = getattr(self, f.name)
            zero_ok = f.name == "gyro_delay"
            if not (math.isfinite(v) and (v > 0 or (zero_ok and v == 0))):
                raise EstimatorConfigError(f"input.{f.name} must be a {'non-negative' if zero_ok else 'positive'} "
                                           f"number, got {v}")


_SECTIONS = {"kalman": KalmanConfig, "contact": ContactConfig, "input": InputConfig}


@dataclass(frozen=True)
class EstimatorConfig:
    """All estimator settings. ``foot_radius`` [m]: foot sites are sphere centres."""

    kalman: KalmanConfig = field(default_factory=KalmanConfig)
    contact: ContactConfig = field(default_factory=ContactConfig)
    input: InputConfig = field(default_factory=InputConfig)
    foot_radius: float = FOOT_RADIUS

    def __post_init__(self) -> None:
        if not (math.isfinite(self.foot_radius) and self.foot_radius >= 0):
            raise EstimatorConfigError(f"foot_radius must be a non-negative number, got {self.foot_radius}")

    # --- (de)serialisation ------------------------------------------------------------------
    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "EstimatorConfig":
        """From nested dicts (any subset of entries; the rest keep their defaults)."""
        if not isinstance(d, dict):
            raise EstimatorConfigError("estimator config must be a table")
        unknown = set(d) - set(_SECTIONS) - {"foot_radius"}
        if unknown:
            raise EstimatorConfigError(f"unknown estimator config entries {sorted(unknown)}; "
                                       f"known: {sorted(_SECTIONS) + ['foot_radius']}")
        kw: dict[str, Any] = {}
        for name, section_cls in _SECTIONS.items():
            if name in d:
                kw[name] = _section(section_cls, name, d[name])
        if "foot_radius" in d:
            kw["foot_radius"] = _number("foot_radius", d["foot_radius"])
        return cls(**kw)

    @classmethod
    def from_toml(cls, path: str | Path) -> "EstimatorConfig":
        path = Path(path)
        data = read_toml(path, EstimatorConfigError, "estimator config")
        data = data.get("estimator", data)  # a [estimator.*] block of a larger file, or the file itself
        try:
            return cls.from_dict(data)
        except EstimatorConfigError as e:
            raise EstimatorConfigError(f"{path}: {e}") from None

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"foot_radius": self.foot_radius}
        for name in _SECTIONS:
            sec = getattr(self, name)
            out[name] = {f.name: getattr(sec, f.name) for f in fields(sec)}
        return out

    def to_toml(self) -> str:
        """Every entry as TOML text (``from_toml`` reads it back to an equal config)."""
        d = self.to_dict()
        lines = ["# hound_deploy.estimation config", f"foot_radius = {_toml_value(d.pop('foot_radius'))}"]
        for name, sec in d.items():
            lines += ["", f"[{name}]"] + [f"{k} = {_toml_value(v)}" for k, v in sec.items()]
        return "\n".join(lines) + "\n"

    def replace(self, **sections: Any) -> "EstimatorConfig":
        """Copy with some entries changed: ``cfg.replace(kalman={"sensor_velocity": 0.05})``."""
        kw = {}
        for name, changes in sections.items():
            if name == "foot_radius":
                kw[name] = changes
                continue
            if name not in _SECTIONS:
                raise EstimatorConfigError(f"unknown estimator config section {name!r}")
            base = getattr(self, name)
            kw[name] = changes if isinstance(changes, _SECTIONS[name]) else _section(
                _SECTIONS[name], name, {**{f.name: getattr(base, f.name) for f in fields(base)}, **changes})
        return replace(self, **kw)


def _number(name: str, v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise EstimatorConfigError(f"{name} must be a number, got {v!r}")
    return float(v)


def _section(section_cls, name: str, d: Any):
    if not isinstance(d, dict):
        raise EstimatorConfigError(f"[{name}] must be a table")
    known = {f.name: f for f in fields(section_cls)}
    unknown = set(d) - set(known)
    if unknown:
        raise EstimatorConfigError(f"unknown entries in [{name}]: {sorted(unknown)}; known: {sorted(known)}")
    kw = {}
    for k, v in d.items():
        if known[k].type == "bool":
            if not isinstance(v, bool):
                raise EstimatorConfigError(f"{name}.{k} must be true or false, got {v!r}")
            kw[k] = v
        else:
            kw[k] = _number(f"{name}.{k}", v)
    return section_cls(**kw)


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    return repr(float(v))
