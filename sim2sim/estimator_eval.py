"""State-estimator evaluation: the deploy controller in lockstep with MuJoCo, estimators against
ground truth.

    from sim2sim.estimator_eval import evaluate, plot, to_json
    result = evaluate("policies/stand.pt", duration=10.0, command=(1.0, 0.0, 0.0), seed=0)
    to_json(result, "estimator.json"); plot(result, "estimator.png")

One source of truth for the loop: ``hound_deploy.controller.Controller`` runs unchanged on
``sim2sim.lockstep.LockstepRobot`` with a ``hound_deploy.clock.SimClock`` (as ``sim2sim.treadmill``
and ``sim2sim.push`` do): read -> estimate -> observe -> policy -> supervise -> write, the
supervisor's stand-up first (``STAND_UP_TIME``), the drivers' motor-space PD at 1 kHz between
ticks. The Controller takes one estimator; here it gets ``_EstimatorFanout``, which updates every
compared estimator with the same (reading, dt, gait state) each tick, records their estimates
and the truth of that instant, and hands the first one (the primary, ``linear_kf`` by default)
back to the Controller (its supervisor checks that one's height, as on the robot).

Robot and sensors (``SensorNoise``; values *assumed*): ``IDEAL`` (the training-like robot: the
drivers' motor-space PD through the coupled transmission) plus ``quantise=True, imu_noise=ImuNoise(...)``:
the drivers' CAN quantisation of commands and replies, the IMU output averaged over the control
period (``LockstepRobot``), white noise and random-walk bias on gyro / accelerometer
(``sim2sim.models.ImuNoise``). ``ImuNoise`` has no constant bias and no orientation error, so
``_EvalRobot`` (here, not in ``sim2sim.models``) adds a constant gyro / accel bias drawn per run
and a constant roll / pitch / yaw error plus white roll / pitch noise on the IMU quaternion.
``imu_noise=False``: no IMU errors at all (no ``ImuNoise``, no constant part).

Truth (``LockstepRobot.truth()`` read at the instant of the reading, not the Controller's
telemetry row, which is sampled after the write): body-frame velocity over the ground, trunk
height, foot contacts (``HoundPhysics.foot_contacts``: ``robot.in_contact``, more than 1 N on the foot). Foot
contacts are also logged at every physics step (1 kHz, ``_EvalRobot`` wraps its physics' step)
for the touchdown latency.

Metrics (after ``settle`` seconds), per estimator: body-frame velocity RMSE (vector and per axis),
height RMSE, contact precision / recall / F1, touchdown latency (truth touchdown at 1 kHz to the
first tick the estimate says contact; true contacts under 30 ms count as brief, not scored),
drift in % of the distance travelled, velocity NEES (where the estimator has a covariance),
share of invalid ticks, update cost per tick.

``policy`` is a policy-bundle path (``hound_deploy.bundle.load``) or a ``ScriptedTrot``
(open-loop joint trajectories, a walking-like test before trained policies): it runs through the
same Controller as a bundle whose ``act`` maps the observation's gait phase to the script's joint
targets (``ScriptedTrot.bundle``).
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from hound_deploy.errors import HoundInputError
from hound_deploy import robot
from hound_deploy.bundle import Bundle
from hound_deploy.clock import SimClock
from hound_deploy.commands import CommandSchedule
from hound_deploy.controller import Controller
from hound_deploy.estimation import Estimator, EstimatorConfig, NaiveEstimator, default_estimator
from hound_deploy.gait import GaitSpec, GaitState
from hound_deploy.interface import CONTROL_PERIOD_S, RobotState
from hound_deploy.kinematics import Kinematics
from hound_deploy.policy_runtime import PolicyRuntime
from hound_deploy.rotations import quat_from_rotvec, quat_mul
from hound_deploy.supervisor import SupervisorConfig
from hound_deploy.telemetry import TelemetryRing
from sim2sim.lockstep import IDEAL, LockstepRobot
from sim2sim.models import ImuNoise
from sim2sim.plotting import drawn_alone, pyplot

STAND_UP_TIME = 0.5
"""[s] the supervisor's stand-up (from the key pose, already nominal) before the policy runs."""


# --- sensors ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class SensorNoise:
    """IMU errors of the readings (all values *assumed*: a tactical-grade MEMS IMU). White noise
    and bias random walk go to ``sim2sim.models.ImuNoise``; the constant parts (drawn once per
    run) and the orientation errors are ``_EvalRobot``'s. Joint readings are always quantised as
    the MIT driver frames are (``Fidelity.quantise``)."""

    gyro_std: float = 0.005  # rad/s, white, per reading
    accel_std: float = 0.05  # m/s², white
    gyro_bias_walk: float = 0.002  # rad/s per √s
    accel_bias_walk: float = 0.01  # m/s² per √s
    gyro_bias: float = 0.005  # rad/s, std of a constant bias per axis
    accel_bias: float = 0.05  # m/s², std of a constant bias per axis
    tilt_std: float = 0.002  # rad, white orientation error (roll, pitch) of the IMU's filter
    tilt_bias: float = 0.005  # rad, std of a constant roll / pitch error
    yaw_bias: float = 0.02  # rad, std of a constant heading error

    @classmethod
    def none(cls) -> "SensorNoise":
        return cls(*([0.0] * 9))

    def without_imu(self) -> "SensorNoise":
        return SensorNoise.none()

    def imu_noise(self, seed: int) -> ImuNoise | None:
        """The white + random-walk part, or None when it is all zero."""
        if not (self.gyro_std or self.accel_std or self.gyro_bias_walk or self.accel_bias_walk):
            return None
        return ImuNoise(self.gyro_std, self.accel_std, self.gyro_bias_walk, self.accel_bias_walk, seed=seed)


class _EvalRobot(LockstepRobot):
    """``LockstepRobot`` plus what ``ImuNoise`` lacks (constant gyro / accel bias, orientation
    error), and a 1 kHz log of the true foot contacts (touchdowns: [leg, time, duration])."""

    def __init__(self, clock: SimClock, control_period: float, noise: SensorNoise, seed: int) -> None:
        # the drivers' per-step law: its steps are where the true contacts are logged at 1 kHz
        super().__init__(clock, control_period, fidelity=dataclasses.replace(
            IDEAL, quantise=True, imu_noise=noise.imu_noise(seed), seed=seed, drivers="python"))
        rng = np.random.default_rng(seed)
        self.noise = noise
        self._err_rng = rng
        self.gyro_bias = rng.normal(0.0, noise.gyro_bias, 3)
        self.accel_bias = rng.normal(0.0, noise.accel_bias, 3)
        self.tilt_bias = np.r_[rng.normal(0.0, noise.tilt_bias, 2), rng.normal(0.0, noise.yaw_bias)]
        ph = self.physics
        self.touchdowns: list[list] = []
        self._open: list[list | None] = [None] * 4
        self._contact = ph.foot_contacts()
        step = ph.step

        def step_and_log() -> None:
            step()
            c = ph.foot_contacts()
            if (c != self._contact).any():
                t = ph.data.time
                for leg in np.flatnonzero(c & ~self._contact):
                    self._open[leg] = [int(leg), t, None]
                    self.touchdowns.append(self._open[leg])
                for leg in np.flatnonzero(self._contact & ~c):
                    if self._open[leg] is not None:
                        self._open[leg][2] = t - self._open[leg][1]
                self._contact = c

        ph.step = step_and_log

    def read(self) -> RobotState:
        s = super().read()
        n = self.noise
        s.gyro = s.gyro + self.gyro_bias
        s.accel = s.accel + self.accel_bias
        if n.tilt_std or n.tilt_bias or n.yaw_bias:
            err = self.tilt_bias + np.r_[self._err_rng.normal(0.0, n.tilt_std, 2), 0.0]
            s.quat_wxyz = quat_mul(s.quat_wxyz, quat_from_rotvec(err))
        return s


# --- scripted gait ---------------------------------------------------------------------------
DIAGONAL_TROT = GaitSpec("diagonal_trot", 0.5, (0.0, 0.5, 0.5, 0.0), stand_mode=False)
"""A trot with diagonal pairs (RH+LF, LH+RF) in LEG_NAMES order, for the scripted gait."""


@dataclass
class ScriptedTrot:
    """Open-loop trot: per leg, phase u = (p + φ) mod 1; stance (g ≥ 0, u < ½) sweeps the hip
    back, swing lifts the foot (knee flexion) and brings it forward. Deterministic; with the
    gait's clock the contact prior matches the script. Runs through the Controller as
    ``bundle()``."""

    gait: GaitSpec = DIAGONAL_TROT
    lift: float = 0.5  # rad of extra knee flexion at mid-swing
    sweep: float = 0.0  # rad of hip sweep either side of nominal (0: trot in place)
    kp: np.ndarray = field(default_factory=lambda: np.tile([300.0, 300.0, 400.0], 4))
    kd: np.ndarray = field(default_factory=lambda: np.tile([6.0, 6.0, 8.0], 4))
    control_period: float = CONTROL_PERIOD_S
    name: str = "scripted_trot"

    def targets_at(self, phase: float) -> np.ndarray:
        """Joint targets (12,) [rad] at the gait clock's phase."""
        u = np.mod(phase + np.asarray(self.gait.offsets), 1.0)
        swing = u >= 0.5
        s = np.where(swing, (u - 0.5) / 0.5, u / 0.5)  # progress in the phase, 0..1
        bump = np.where(swing, np.sin(np.pi * s), 0.0)
        hip_sweep = self.sweep * np.where(swing, 1.0 - 2.0 * s, 2.0 * s - 1.0)
        q = robot.NOMINAL_POSE.copy().reshape(4, 3)
        q[:, 1] += hip_sweep + 0.5 * self.lift * bump
        q[:, 2] -= self.lift * bump
        return q.reshape(12)

    def targets(self, gait: GaitState) -> np.ndarray:
        return self.targets_at(float(gait.phase[0]))

    def bundle(self) -> "ScriptedBundle":
        return ScriptedBundle(self)


class ScriptedBundle(Bundle):
    """A ``ScriptedTrot`` as a policy bundle (no TorchScript): the stand bundle's manifest with the
    script's gait, gains and period, evaluated by ``ScriptedRuntime``."""

    def __init__(self, script: ScriptedTrot) -> None:
        from hound_deploy.stand import stand_manifest

        m = stand_manifest(gait=script.gait, kp=np.asarray(script.kp, float).copy(),
                           kd=np.asarray(script.kd, float).copy(), control_period=script.control_period,
                           provenance={"tool": "sim2sim.estimator_eval.ScriptedTrot", "name": script.name})
        super().__init__(None, m, None, runtime=ScriptedRuntime(script, m))
        self.script = script


class ScriptedRuntime(PolicyRuntime):
    """Actions that reach the script's joint targets; the gait phase read from the observation's
    ``gait_phase`` term (sin, cos of 2π·phase; zero in stand mode: the default pose)."""

    name = "scripted"

    def __init__(self, script: ScriptedTrot, manifest) -> None:
        self.script, self.manifest = script, manifest
        start = 0
        for t in manifest.observation_terms:
            if t.name == "gait_phase":
                self._phase = slice(start, start + 2)
                self._scale = t.scale
            start += t.width

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        m = self.manifest
        out = np.zeros((len(obs), 12))
        for i, (s, c) in enumerate(np.asarray(obs, float)[:, self._phase] / self._scale):
            if s * s + c * c > 1e-6:
                target = self.script.targets_at(math.atan2(s, c) / (2 * math.pi) % 1.0)
                out[i] = (target - m.default_pose) / m.action_scale
        return out


# --- the estimators, fanned out ----------------------------------------------------------------
class _EstimatorFanout(Estimator):
    """The Controller's estimator: updates every estimator with the same inputs, records their
    estimates and the truth at the reading, returns the first (primary) estimate."""

    name = "fanout"

    def __init__(self, estimators: dict[str, Estimator], robot_if: _EvalRobot, keep_readings: bool) -> None:
        self.estimators = estimators
        self.robot = robot_if
        self.keep_readings = keep_readings
        self.readings: list[tuple[RobotState, GaitState, float]] = []
        self.rows: list[dict] = []
        self._primary = next(iter(estimators), None)  # none: readings only (benchmarks)

    def reset(self, state: RobotState | None = None) -> None:
        """Reset every estimator and forget what was recorded (the Controller's warm-up updates
        before tick 0 end with a reset)."""
        self.readings.clear()
        self.rows.clear()
        for e in self.estimators.values():
            e.reset(state)

    def update(self, state: RobotState, dt: float, gait: GaitState | None = None):
        truth = self.robot.truth()
        data = self.robot.physics.data
        row: dict[str, Any] = {"time": state.stamp, "t_pos": data.qpos[0:3].copy(),
                               "t_vel_world": data.qvel[0:3].copy(), "t_vel_body": truth["velocity_body"],
                               "t_height": truth["height"], "t_contact": truth["contact"]}
        if self.keep_readings:
            self.readings.append((state, gait, dt))
        primary = None
        for n, est in self.estimators.items():
            t0 = time.perf_counter()
            e = est.update(state, dt, gait)
            row[f"{n}/cost"] = time.perf_counter() - t0
            row[f"{n}/vel_body"] = e.velocity_body
            row[f"{n}/vel_world"] = e.velocity_world
            row[f"{n}/vel_cov"] = e.velocity_covariance
            row[f"{n}/pos"] = e.position
            row[f"{n}/height"] = e.height
            row[f"{n}/contact"] = e.contact
            row[f"{n}/contact_p"] = e.contact_probability
            row[f"{n}/valid"] = e.valid
            if n == self._primary:
                primary = e
        self.rows.append(row)
        return primary

    def trace(self) -> dict[str, np.ndarray]:
        return {k: np.array([r[k] for r in self.rows]) for k in self.rows[0]} if self.rows else {}


# --- the run ---------------------------------------------------------------------------------
def evaluate(policy_path: str | Path | ScriptedTrot, duration: float = 10.0,
             command: tuple[float, float, float] = (1.0, 0.0, 0.0), seed: int = 0, imu_noise: bool = True, *,
             settle: float = 1.0, noise: SensorNoise | None = None, imu_average: bool = True,
             config: EstimatorConfig | None = None,
             estimators: dict[str, Callable[[], Estimator]] | None = None,
             keep_readings: bool = False) -> dict[str, Any]:
    """Run the deploy Controller for ``duration`` s of simulated time (stand-up included) and score
    the estimators (KF and naive baseline by default) against MuJoCo's truth. Returns the summary
    dict (JSON-safe except ``trace``, numpy arrays per tick; ``to_json`` drops or converts it).

    settle: seconds at the start left out of the metrics (stand-up, settling).
    noise: IMU errors (default ``SensorNoise()``; ``imu_noise=False``: none).
    imu_average: must stay True: ``LockstepRobot``'s IMU output is the mean over the control period.
    config: the estimators' config (default ``EstimatorConfig()``).
    estimators: {name: factory} to compare others (default linear_kf = ``default_estimator(config)``
    and naive); the first is the one the Controller's supervisor sees.
    keep_readings: also return ``readings``, the (RobotState, GaitState, dt) fed each tick (replays,
    benchmarks).
    """
    if not imu_average:
        raise HoundInputError("imu_average=False is not modelled: LockstepRobot's IMU averages over the control period")
    noise = noise or SensorNoise()
    if not imu_noise:
        noise = noise.without_imu()
    command = np.asarray(command, dtype=float).reshape(3)
    if isinstance(policy_path, ScriptedTrot):
        bundle, name = policy_path.bundle(), policy_path.name
    else:
        from hound_deploy.bundle import load  # torch only when a bundle is evaluated

        bundle, name = load(policy_path), str(policy_path)
    period = bundle.manifest.control_period
    clock = SimClock()
    robot_if = _EvalRobot(clock, period, noise, seed)
    if estimators is None:
        kin = Kinematics()
        estimators = {"linear_kf": lambda: default_estimator(config), "naive": lambda: NaiveEstimator(config, kin)}
    fan = _EstimatorFanout({n: make() for n, make in estimators.items()}, robot_if, keep_readings)
    ring = TelemetryRing(capacity=int(duration / period) + 100)
    ctrl = Controller(robot_if, bundle, clock, estimator=fan, truth=robot_if.truth, telemetry=ring,
                      supervisor_config=SupervisorConfig(stand_up_time=STAND_UP_TIME))
    t_wall = time.perf_counter()
    res = ctrl.run(duration, CommandSchedule.constant(command), damp_time=0.0)
    wall = time.perf_counter() - t_wall

    tr = fan.trace()
    n_ticks = int(round(duration / period))
    tr = {k: v[:n_ticks] for k, v in tr.items()}  # the run's ticks (no damping after it)
    tr["time"] = tr["time"] - ctrl.t0
    touchdowns = [[leg, t - ctrl.t0, length] for leg, t, length in robot_if.touchdowns]
    keep = tr["time"] >= settle - 1e-9
    names = list(fan.estimators)
    result: dict[str, Any] = {
        "policy": name, "duration": duration, "command": command.tolist(), "seed": seed,
        "imu_noise": imu_noise, "noise": asdict(noise), "settle": settle, "physics_dt": robot_if.physics.dt,
        "control_dt": period, "ticks": int(keep.sum()), "wall_s": wall,
        "fell": bool(np.min(tr["t_height"]) < 0.3),
        "final_mode": res.final_mode, "faults": [f.get("reason") if isinstance(f, dict) else str(f) for f in res.faults],
        "truth": _truth_summary(tr, keep),
        "estimators": {n: _score(tr, n, keep, touchdowns, settle, period) for n in names},
        "trace": tr,
    }
    if keep_readings:
        result["readings"] = fan.readings[:n_ticks]
    return result


# --- metrics ---------------------------------------------------------------------------------
MIN_TOUCHDOWN = 0.03
"""[s] true contacts shorter than this (scuffs, bounces) are not touchdowns for the latency."""

def _path_length(p: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(p[:, :2], axis=0), axis=1).sum()) if len(p) > 1 else 0.0


def _truth_summary(tr: dict, keep: np.ndarray) -> dict:
    v = tr["t_vel_body"][keep]
    return {"mean_velocity_body": v.mean(axis=0).tolist() if len(v) else None,
            "distance_m": _path_length(tr["t_pos"][keep]),
            "mean_height": float(tr["t_height"][keep].mean()) if keep.any() else None,
            "duty_factor": tr["t_contact"][keep].mean(axis=0).tolist() if keep.any() else None}


def _f1(truth: np.ndarray, est: np.ndarray) -> dict:
    tp = int((truth & est).sum())
    fp = int((~truth & est).sum())
    fn = int((truth & ~est).sum())
    precision = tp / (tp + fp) if tp + fp else 1.0
    recall = tp / (tp + fn) if tp + fn else 1.0
    f1 = 2 * precision * recall / (precision + recall) if precision + recall else 0.0
    return {"precision": precision, "recall": recall, "f1": f1,
            "accuracy": float((truth == est).mean()) if truth.size else None}


def _score(tr: dict, n: str, keep: np.ndarray, touchdowns: list, settle: float, dt: float) -> dict:
    err = tr[f"{n}/vel_body"][keep] - tr["t_vel_body"][keep]
    werr = tr[f"{n}/vel_world"][keep] - tr["t_vel_world"][keep]
    herr = tr[f"{n}/height"][keep] - tr["t_height"][keep]
    finite = np.isfinite(err).all(axis=1) & np.isfinite(herr)
    err, werr, herr = err[finite], werr[finite], herr[finite]
    out: dict[str, Any] = {
        "velocity_rmse": float(np.sqrt((err ** 2).sum(axis=1).mean())) if len(err) else None,
        "velocity_rmse_xy": float(np.sqrt((err[:, :2] ** 2).sum(axis=1).mean())) if len(err) else None,
        "velocity_rmse_axis": np.sqrt((err ** 2).mean(axis=0)).tolist() if len(err) else None,
        "velocity_bias_axis": err.mean(axis=0).tolist() if len(err) else None,
        "height_rmse": float(np.sqrt((herr ** 2).mean())) if len(herr) else None,
        "height_bias": float(herr.mean()) if len(herr) else None,
        "invalid_fraction": float(1.0 - tr[f"{n}/valid"][keep].mean()) if keep.any() else None,
    }
    # velocity NEES (world frame), where the covariance is a real one
    cov = tr[f"{n}/vel_cov"][keep][finite]
    try:
        nees = np.einsum("ni,nij,nj->n", werr, np.linalg.inv(cov), werr)
        out["velocity_nees"] = float(nees.mean())
    except np.linalg.LinAlgError:
        out["velocity_nees"] = None
    truth_c, est_c = tr["t_contact"][keep], tr[f"{n}/contact"][keep]
    out["contact"] = _f1(truth_c, est_c)
    out["contact"]["per_leg_f1"] = [_f1(truth_c[:, i], est_c[:, i])["f1"] for i in range(4)]
    # touchdown latency: truth touchdown (1 kHz) -> first tick whose estimate says contact
    t = tr["time"]
    lat, missed = [], 0
    brief = 0
    for leg, t_td, length in touchdowns:
        if t_td < settle:
            continue
        if length is not None and length < MIN_TOUCHDOWN:
            brief += 1  # a scuff or bounce, not a stance: not scored
            continue
        after = np.flatnonzero((t >= t_td - 1e-9) & (t <= t_td + 0.2))
        hit = after[tr[f"{n}/contact"][after, leg]] if len(after) else after
        if len(hit):
            lat.append(t[hit[0]] - t_td)
        elif len(after) and t[after[-1]] >= t_td + 0.2 - dt:
            missed += 1
    out["touchdown_latency_ms"] = {
        "count": len(lat), "missed": missed, "brief_contacts": brief,
        "mean": float(np.mean(lat) * 1e3) if lat else None, "median": float(np.median(lat) * 1e3) if lat else None,
        "max": float(np.max(lat) * 1e3) if lat else None}
    # drift: final position error (xy) after settling, in % of the distance travelled
    p_est, p_true = tr[f"{n}/pos"][keep], tr["t_pos"][keep]
    if len(p_est) > 1:
        e = (p_est[-1, :2] - p_est[0, :2]) - (p_true[-1, :2] - p_true[0, :2])
        dist = _path_length(p_true)
        out["drift_m"] = float(np.linalg.norm(e))
        out["drift_percent"] = float(100 * np.linalg.norm(e) / dist) if dist > 0.1 else None
    cost = tr[f"{n}/cost"] * 1e6
    out["update_us"] = {"p50": float(np.percentile(cost, 50)), "p99": float(np.percentile(cost, 99))}
    return out


# --- outputs ---------------------------------------------------------------------------------
def to_json(result: dict, path: str | Path | None = None, include_trace: bool = False) -> dict:
    """JSON-safe copy of a result (trace dropped, or converted to lists); written when ``path``."""
    out = {k: v for k, v in result.items() if k not in ("trace", "readings")}
    if include_trace:
        out["trace"] = {k: np.asarray(v).tolist() for k, v in result["trace"].items()}
    if path is not None:
        Path(path).write_text(json.dumps(out, indent=2))
    return out


@drawn_alone
def plot(result: dict, path: str | Path) -> Path:
    """PNG of estimate vs truth: body velocity per axis, height, contacts per leg."""
    plt = pyplot()

    tr = result["trace"]
    t = tr["time"]
    names = list(result["estimators"])
    colors = dict(zip(names, ["tab:blue", "tab:orange", "tab:green", "tab:red"]))
    fig, axes = plt.subplots(6, 1, figsize=(11, 14), sharex=True)
    for i, axis in enumerate("xyz"):
        ax = axes[i]
        ax.plot(t, tr["t_vel_body"][:, i], "k", lw=1.5, label="truth")
        for n in names:
            r = result["estimators"][n]["velocity_rmse_axis"]
            ax.plot(t, tr[f"{n}/vel_body"][:, i], color=colors[n], lw=0.8,
                    label=f"{n} (RMSE {r[i]:.3f})" if r else n)
        ax.set_ylabel(f"v_{axis} body [m/s]")
        ax.legend(loc="upper right", fontsize=7)
    ax = axes[3]
    ax.plot(t, tr["t_height"], "k", lw=1.5, label="truth")
    for n in names:
        ax.plot(t, tr[f"{n}/height"], color=colors[n], lw=0.8, label=n)
    ax.set_ylabel("height [m]")
    ax.legend(loc="upper right", fontsize=7)
    ax = axes[4]
    for leg in range(4):
        base = 3.2 * leg
        ax.fill_between(t, base, base + tr["t_contact"][:, leg] * 0.9, step="post", color="0.7", lw=0)
        for j, n in enumerate(names[:2]):
            ax.plot(t, base + 1.0 + j + 0.8 * tr[f"{n}/contact"][:, leg], color=colors[n], lw=0.8,
                    drawstyle="steps-post")
    ax.set_yticks([3.2 * i + 1.5 for i in range(4)], robot.LEG_NAMES)
    ax.set_ylabel("contact\n(grey truth)")
    ax = axes[5]
    n0 = names[0]
    for leg in range(4):
        ax.plot(t, tr[f"{n0}/contact_p"][:, leg], lw=0.8, label=robot.LEG_NAMES[leg])
    ax.set_ylabel(f"P(contact)\n{n0}")
    ax.set_xlabel("time [s]")
    ax.legend(loc="upper right", fontsize=7, ncol=4)
    cmd = result["command"]
    fig.suptitle(f"{Path(str(result['policy'])).name}: command {cmd}, seed {result['seed']}, "
                 f"IMU noise {'on' if result['imu_noise'] else 'off'}")
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path
