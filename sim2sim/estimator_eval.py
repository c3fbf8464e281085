"""State-estimator evaluation: a policy in lockstep with MuJoCo, estimators against ground truth.

    from sim2sim.estimator_eval import evaluate, plot, to_json
    result = evaluate("policies/stand.pt", duration=10.0, command=(1.0, 0.0, 0.0), seed=0)
    to_json(result, "estimator.json"); plot(result, "estimator.png")

The loop (no wall clock): MuJoCo at the model's 1 ms step; every control period (the manifest's,
100 Hz) one reading of the robot -> estimators -> observation -> policy -> joint targets; between
readings joint PD at 1 kHz with the manifest's kp / kd (clipped to the robot's effort limits). The
reading carries the sensors of that instant, with IMU noise and bias (``SensorNoise``; values
*assumed*) and the drivers' CAN quantisation of joint position / velocity / torque; its
``tau`` is the PD torque the drivers applied last.

Metrics (after ``settle`` seconds), per estimator: body-frame velocity RMSE (vector and per axis),
height RMSE (trunk origin above the floor), contact precision / recall / F1 (truth: MuJoCo foot
contacts with normal force > 1 N, at 1 kHz), touchdown latency (truth touchdown at 1 kHz to the
first tick the estimate says contact; true contacts under 30 ms count as brief, not scored),
drift in % of the distance travelled, velocity NEES (where the estimator has a covariance),
share of invalid ticks, update cost per tick.

The IMU's specific force is the mean over the control period (``imu_average``: an IMU's output is
band-limited; a single 1 kHz sample at 100 Hz aliases foot impacts into the integrated velocity).

``policy`` is a policy-bundle path (any bundle: ``hound_deploy.bundle.load``) or a
``ScriptedTrot`` (open-loop joint trajectories: a walking-like test before trained policies).
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable

import mujoco
import numpy as np

from hound_deploy import robot
from hound_deploy.estimation import Estimator, EstimatorConfig, LinearKalmanEstimator, NaiveEstimator
from hound_deploy.gait import GaitClock, GaitSpec, GaitState
from hound_deploy.interface import RobotState
from hound_deploy.kinematics import Kinematics
from hound_deploy.observation import ObservationBuilder, raw_inputs

try:  # the shared physics module (sim2sim.physics); older trees had it in bus_robot
    from sim2sim.physics import load_sim_model
except ImportError:  # pragma: no cover
    from sim2sim.bus_robot import load_sim_model


# --- sensors ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class SensorNoise:
    """IMU noise and bias and joint quantisation of the readings (all values *assumed*: a
    tactical-grade MEMS IMU, the MIT driver frames' 16/12/12-bit fields)."""

    gyro_std: float = 0.005  # rad/s, white, per reading
    gyro_bias: float = 0.005  # rad/s, std of a constant bias per axis (drawn per run)
    accel_std: float = 0.05  # m/s², white
    accel_bias: float = 0.05  # m/s², std of a constant bias per axis
    tilt_std: float = 0.002  # rad, white orientation error (roll, pitch) of the IMU's filter
    tilt_bias: float = 0.005  # rad, std of a constant roll / pitch error
    yaw_bias: float = 0.02  # rad, std of a constant heading error
    q_step: float = 25.0 / 65535  # rad: p field 16 bit over ±12.5
    dq_step: float = 130.0 / 4095  # rad/s: v field 12 bit over ±65
    tau_step: float = 400.0 / 4095  # N·m: t field 12 bit over ±200

    @classmethod
    def none(cls) -> "SensorNoise":
        return cls(*([0.0] * 10))

    def without_imu(self) -> "SensorNoise":
        d = asdict(self)
        for k in ("gyro_std", "gyro_bias", "accel_std", "accel_bias", "tilt_std", "tilt_bias", "yaw_bias"):
            d[k] = 0.0
        return SensorNoise(**d)


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return np.array([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                     w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2])


def _small_rotation(v: np.ndarray) -> np.ndarray:
    a = float(np.linalg.norm(v))
    if a < 1e-12:
        return np.array([1.0, 0.0, 0.0, 0.0])
    return np.r_[math.cos(a / 2), math.sin(a / 2) * v / a]


def _quantise(x: np.ndarray, step: float) -> np.ndarray:
    return np.round(x / step) * step if step > 0 else x


# --- scripted gait ---------------------------------------------------------------------------
DIAGONAL_TROT = GaitSpec("diagonal_trot", 0.5, (0.0, 0.5, 0.5, 0.0), stand_mode=False)
"""A trot with diagonal pairs (RH+LF, LH+RF) in LEG_NAMES order, for the scripted gait."""


@dataclass
class ScriptedTrot:
    """Open-loop trot: per leg, phase u = (p + φ) mod 1; stance (g ≥ 0, u < ½) sweeps the hip
    back, swing lifts the foot (knee flexion) and brings it forward. Deterministic; with the
    gait's clock the contact prior matches the script."""

    gait: GaitSpec = DIAGONAL_TROT
    lift: float = 0.5  # rad of extra knee flexion at mid-swing
    sweep: float = 0.0  # rad of hip sweep either side of nominal (0: trot in place)
    kp: np.ndarray = field(default_factory=lambda: np.tile([300.0, 300.0, 400.0], 4))
    kd: np.ndarray = field(default_factory=lambda: np.tile([6.0, 6.0, 8.0], 4))
    control_period: float = 0.01
    name: str = "scripted_trot"

    def targets(self, gait: GaitState) -> np.ndarray:
        """Joint targets (12,) [rad] at the clock state."""
        u = np.mod(gait.phase[0] + np.asarray(gait.offsets)[0], 1.0)
        swing = u >= 0.5
        s = np.where(swing, (u - 0.5) / 0.5, u / 0.5)  # progress in the phase, 0..1
        bump = np.where(swing, np.sin(np.pi * s), 0.0)
        hip_sweep = self.sweep * np.where(swing, 1.0 - 2.0 * s, 2.0 * s - 1.0)
        q = robot.NOMINAL_POSE.copy().reshape(4, 3)
        q[:, 1] += hip_sweep + 0.5 * self.lift * bump
        q[:, 2] -= self.lift * bump
        return q.reshape(12)


# --- the run ---------------------------------------------------------------------------------
class _Controller:
    """What the loop needs from a policy: gait spec, gains, period, targets per tick."""

    def __init__(self, policy: str | Path | ScriptedTrot) -> None:
        if isinstance(policy, ScriptedTrot):
            self.name, self.gait, self.kp, self.kd = policy.name, policy.gait, policy.kp, policy.kd
            self.period, self.scripted, self.bundle = policy.control_period, policy, None
            return
        from hound_deploy.bundle import load  # torch only when a bundle is evaluated

        self.bundle = load(policy)
        man = self.bundle.manifest
        self.name, self.gait, self.kp, self.kd, self.period = str(policy), man.gait, man.kp, man.kd, man.control_period
        self.scripted = None
        self.obs = ObservationBuilder(man.observation_terms)
        self.kin = Kinematics()
        self.prev_action = np.zeros((1, 12))
        self.q_target = man.default_pose.copy()

    def targets(self, state: RobotState, gait: GaitState, command: np.ndarray) -> np.ndarray:
        if self.scripted is not None:
            return self.scripted.targets(gait)
        man = self.bundle.manifest
        feet = self.kin.foot_positions_body(state.q)
        inputs = raw_inputs(quat_wxyz=state.quat_wxyz[None], gyro=state.gyro[None], q=state.q[None],
                            dq=state.dq[None], q_target_prev=self.q_target[None], foot_pos_body=feet[None],
                            prev_action=self.prev_action, command=command[None], cyclic=gait.cyclic,
                            stand=gait.stand, nominal_pose=man.default_pose)
        action = self.bundle.act(self.obs.build(inputs))
        self.prev_action = action
        self.q_target = man.joint_targets(action)[0]
        return self.q_target


def evaluate(policy_path: str | Path | ScriptedTrot, duration: float = 10.0,
             command: tuple[float, float, float] = (1.0, 0.0, 0.0), seed: int = 0, imu_noise: bool = True, *,
             settle: float = 1.0, noise: SensorNoise | None = None, imu_average: bool = True,
             config: EstimatorConfig | None = None,
             estimators: dict[str, Callable[[], Estimator]] | None = None,
             keep_readings: bool = False) -> dict[str, Any]:
    """Run ``duration`` s of simulated time and score the estimators (KF and naive baseline by
    default) against MuJoCo's truth. Returns the summary dict (JSON-safe except ``trace``, numpy
    arrays per tick; ``to_json`` drops or converts it).

    settle: seconds at the start left out of the metrics (the drop from the key pose).
    noise: sensor model (default ``SensorNoise()``; ``imu_noise=False`` zeroes its IMU part).
    imu_average: the reading's accelerometer is the mean over the control period (else one sample).
    config: the estimators' config (default ``EstimatorConfig()``).
    estimators: {name: factory} to compare others (default linear_kf and naive, with ``config``).
    keep_readings: also return ``readings``, the (RobotState, GaitState, dt) fed each tick (replays,
    benchmarks).
    """
    rng = np.random.default_rng(seed)
    noise = noise or SensorNoise()
    if not imu_noise:
        noise = noise.without_imu()
    command = np.asarray(command, dtype=float).reshape(3)
    ctrl = _Controller(policy_path)
    model = load_sim_model()
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("nominal").id)
    mujoco.mj_forward(model, data)
    n_sub = max(1, int(round(ctrl.period / model.opt.timestep)))
    dt = n_sub * model.opt.timestep
    n_ticks = int(round(duration / dt))
    iq, iv, ia = robot.qpos_indices(model), robot.dof_indices(model), robot.actuator_indices(model)
    sensor = {n: slice(model.sensor_adr[model.sensor(n).id], model.sensor_adr[model.sensor(n).id]
                       + model.sensor_dim[model.sensor(n).id]) for n in ("imu_quat", "imu_gyro", "imu_acc")}
    foot_geoms = np.array([model.geom(f"{leg}_foot_geom").id for leg in robot.LEG_NAMES])
    geom_leg = np.full(model.ngeom, -1)
    geom_leg[foot_geoms] = np.arange(4)
    effort = robot.EFFORT_LIMIT
    trunk = model.body(robot.TRUNK_BODY).id

    # constant IMU errors of this run
    gyro_bias = rng.normal(0.0, noise.gyro_bias, 3)
    accel_bias = rng.normal(0.0, noise.accel_bias, 3)
    tilt_bias = np.r_[rng.normal(0.0, noise.tilt_bias, 2), rng.normal(0.0, noise.yaw_bias)]

    kin = Kinematics()
    if estimators is None:
        estimators = {"linear_kf": lambda: LinearKalmanEstimator(config, kin),
                      "naive": lambda: NaiveEstimator(config, kin)}
    ests = {name: make() for name, make in estimators.items()}
    clock = GaitClock(ctrl.gait)
    ones, zeros = np.ones(12, bool), np.zeros(12, bool)
    tau_applied = np.zeros(12)
    f6 = np.zeros(6)

    def true_contacts() -> np.ndarray:
        c = np.zeros(4, bool)
        for i in range(data.ncon):
            con = data.contact[i]
            leg = max(geom_leg[con.geom1], geom_leg[con.geom2])
            if leg >= 0 and not c[leg]:
                mujoco.mj_contactForce(model, data, i, f6)
                c[leg] = f6[0] > 1.0
        return c

    def reading() -> RobotState:
        s = data.sensordata
        quat = s[sensor["imu_quat"]]
        err = tilt_bias + np.r_[rng.normal(0.0, noise.tilt_std, 2), 0.0] if noise.tilt_std or noise.tilt_bias \
            or noise.yaw_bias else None
        quat_m = _quat_mul(quat, _small_rotation(err)) if err is not None else quat.copy()
        return RobotState(
            stamp=data.time, q=_quantise(data.qpos[iq], noise.q_step), dq=_quantise(data.qvel[iv], noise.dq_step),
            tau=_quantise(tau_applied, noise.tau_step), quat_wxyz=quat_m,
            gyro=s[sensor["imu_gyro"]] + gyro_bias + rng.normal(0.0, noise.gyro_std, 3),
            accel=(acc_sum / acc_n if imu_average and acc_n else s[sensor["imu_acc"]]) + accel_bias
            + rng.normal(0.0, noise.accel_std, 3),
            motor_fresh=ones, motor_stale=zeros, motor_error=np.zeros(12, int),
            motor_temperature=np.full(12, 35.0), imu_fresh=True)

    names = list(ests)
    tr = {k: np.zeros((n_ticks, 3)) for k in ("t_pos", "t_vel_body", "t_vel_world")}
    tr["time"] = np.zeros(n_ticks)
    tr["t_height"] = np.zeros(n_ticks)
    tr["t_contact"] = np.zeros((n_ticks, 4), bool)
    for n in names:
        tr[f"{n}/vel_body"] = np.zeros((n_ticks, 3))
        tr[f"{n}/vel_world"] = np.zeros((n_ticks, 3))
        tr[f"{n}/vel_cov"] = np.zeros((n_ticks, 3, 3))
        tr[f"{n}/pos"] = np.zeros((n_ticks, 3))
        tr[f"{n}/height"] = np.zeros(n_ticks)
        tr[f"{n}/contact"] = np.zeros((n_ticks, 4), bool)
        tr[f"{n}/contact_p"] = np.zeros((n_ticks, 4))
        tr[f"{n}/valid"] = np.zeros(n_ticks, bool)
        tr[f"{n}/cost"] = np.zeros(n_ticks)
    touchdowns: list[list] = []  # [leg, sim time, contact duration] at 1 kHz
    open_td: list[list | None] = [None] * 4
    acc_sum, acc_n = np.zeros(3), 0
    contact_prev = true_contacts()
    readings: list[tuple[RobotState, GaitState, float]] = []
    t_wall = time.perf_counter()
    for k in range(n_ticks):
        state = reading()
        gait = clock.state(command[None])
        if keep_readings:
            readings.append((state, gait, dt))
        rot = data.xmat[trunk].reshape(3, 3)
        tr["time"][k] = data.time
        tr["t_pos"][k] = data.qpos[0:3]
        tr["t_vel_world"][k] = data.qvel[0:3]
        tr["t_vel_body"][k] = rot.T @ data.qvel[0:3]
        tr["t_height"][k] = data.qpos[2]
        tr["t_contact"][k] = contact_prev
        for n, est in ests.items():
            t0 = time.perf_counter()
            e = est.update(state, dt, gait)
            tr[f"{n}/cost"][k] = time.perf_counter() - t0
            tr[f"{n}/vel_body"][k] = e.velocity_body
            tr[f"{n}/vel_world"][k] = e.velocity_world
            tr[f"{n}/vel_cov"][k] = e.velocity_covariance
            tr[f"{n}/pos"][k] = e.position
            tr[f"{n}/height"][k] = e.height
            tr[f"{n}/contact"][k] = e.contact
            tr[f"{n}/contact_p"][k] = e.contact_probability
            tr[f"{n}/valid"][k] = e.valid
        q_target = ctrl.targets(state, gait, command)
        kp, kd = ctrl.kp, ctrl.kd
        acc_sum, acc_n = np.zeros(3), 0
        for _ in range(n_sub):
            tau_applied = np.clip(kp * (q_target - data.qpos[iq]) - kd * data.qvel[iv], -effort, effort)
            data.ctrl[ia] = tau_applied
            mujoco.mj_step(model, data)
            acc_sum += data.sensordata[sensor["imu_acc"]]
            acc_n += 1
            c = true_contacts()
            if (c != contact_prev).any():
                for leg in np.flatnonzero(c & ~contact_prev):
                    open_td[leg] = [int(leg), data.time, None]
                    touchdowns.append(open_td[leg])
                for leg in np.flatnonzero(contact_prev & ~c):
                    if open_td[leg] is not None:
                        open_td[leg][2] = data.time - open_td[leg][1]
            contact_prev = c
        clock.step(dt, command[None])
    wall = time.perf_counter() - t_wall

    keep = tr["time"] >= settle
    result: dict[str, Any] = {
        "policy": ctrl.name, "duration": duration, "command": command.tolist(), "seed": seed,
        "imu_noise": imu_noise, "noise": asdict(noise), "settle": settle, "physics_dt": model.opt.timestep,
        "control_dt": dt, "ticks": int(keep.sum()), "wall_s": wall,
        "fell": bool(np.min(tr["t_height"]) < 0.3),
        "truth": _truth_summary(tr, keep),
        "estimators": {n: _score(tr, n, keep, touchdowns, settle, dt) for n in names},
        "trace": tr,
    }
    if keep_readings:
        result["readings"] = readings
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


def plot(result: dict, path: str | Path) -> Path:
    """PNG of estimate vs truth: body velocity per axis, height, contacts per leg."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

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
