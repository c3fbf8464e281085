"""Identification from a robot's own logs (``hound-eval sysid``): what the simulator's actuator
figures should be, with confidence intervals, and what the logs cannot tell.

From the candump log beside each MCAP log (``hound-deploy --log``):

- **command-to-reply latency** per motor: each command frame to a motor, then that motor's
  first reply in the same exchange; median and jitter (10–90 % spread).
- from a **hung-up** run (trunk still, from the MCAP telemetry's gyro: ``hound-deploy --excite
  ... --hung-up``), per joint, as MuJoCo applies them: **armature** A [kg·m²], **viscous damping**
  b [N·m·s/rad] and **Coulomb friction** c [N·m], with the **command delay** (how long the drivers
  hold the previous command, in physics steps). The simulator itself is the model: the logged
  commands are replayed in MuJoCo from each logged state for one control period (``Replay``), and
  least squares (scipy) fits the figures that make the prediction meet the next logged state.
  95 % intervals from the fit's Jacobian; a figure whose interval is wider than
  ``IDENTIFIED_SPREAD`` of its value (or of ``ABSOLUTE_FLOOR``) is reported as not identified.

From every candump log (hung-up, standing or walking: the drivers' law holds whatever the feet
do), per motor, the **drivers' effective PD** (gain scales), **torque limit** and **torque–speed
bound** from the replies' torque (``sim2sim.driver_fit``); the replay fit then runs with them.

From the telemetry of a hung-up run, the **gyro bias** [rad/s]: its mean reading.

A log whose trunk moved (standing, walking) holds the ground's forces on the feet, which no
signal of the log measures: its joints' figures are not identified from it, and the report says so.
"""

from __future__ import annotations

import copy
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import mujoco.rollout
import numpy as np

from hound_deploy import robot
from hound_deploy.errors import HoundInputError
from hound_deploy.rotations import quat_mul
from hound_deploy.runlog import can_log_path, read_log
from hound_deploy.supervisor import Mode
from hound_deploy.userfiles import write_atomically
from hw.config import HardwareConfig
from sim2sim import driver_fit
from sim2sim.actuator_params import DRIVER_FIELDS, JOINT_FIELDS, UNITS, ActuatorParams
from sim2sim.driver_fit import Figure
from sim2sim.plotting import drawn_alone, pyplot

MOVING_RAD_S = 0.1
"""rad/s: a joint counts as moving in an exchange from this speed (its friction acts then)."""
MIN_SAMPLES = 200
"""Exchanges (2 s at 100 Hz) a joint needs, moving, for its figures to be told at all."""
STATE_SCALE = np.array([1e-3, 2e-2])
"""(rad, rad/s): the prediction errors of q and q̇ are weighed in these units (about the replies'
resolution and the drivers' sampling jitter)."""
EXCHANGE_GAP_S = 0.002
"""s (the log's clock): a command to the first motor this long after the exchange's first frame
opens the next exchange (a probe's second frame comes within it)."""
REGULAR_SHARE = 0.25
"""Exchanges whose interval differs from the median by more than this share are not replayed."""
MAX_DELAY_STEPS = 3
"""The command delays tried, 0 to this many physics steps."""
DELAY_SEARCH_NFEV = 8
"""Function evaluations of the short fit that ranks each command delay."""
DELAY_SEARCH_EVERY = 4
"""The short fits that rank the delays replay every this many-th exchange."""
MAX_EVALUATIONS = 200
"""Evaluations of the replay the fit may take (it converged in 9 on the 16 s excitation of the tests)."""
FIGURE_EXCHANGES = 400
"""Exchanges the fit figure shows per joint (4 s at 100 Hz)."""
IDENTIFIED_SPREAD = 0.3
"""A figure counts as identified when its 95 % interval's half-width is at most this share of its
value (or of ``ABSOLUTE_FLOOR``, whichever is larger)."""
ABSOLUTE_FLOOR = {"armature": 0.005, "damping": 0.05, "friction": 0.05}
"""The smallest values worth telling apart from zero, per figure (units as ``UNITS``)."""
STILL_GYRO_RAD_S = 0.05
"""rad/s: the trunk counts as held still when every gyro reading stays under this (p99)."""
MIN_STILL_S = 5.0
GYRO_LAG_MIN_RATE = 0.1
"""rad/s RMS of body rate a log needs for the gyro's lag."""
GYRO_LAG_MAX_S, GYRO_LAG_STEP_S = 0.03, 0.0005
"""The lags tried [s]."""
GYRO_LAG_SPREAD_S = 0.002
"""The gyro's lag is identified when its 95 % half-width is at most this [s]."""
"""s of still trunk in POLICY a log needs for the joint figures and the gyro bias."""


class SysidError(HoundInputError):
    """Logs that cannot be identified from (the message says which file and what is missing)."""


@dataclass
class Run:
    """One log's telemetry in POLICY with every motor's reply fresh (n samples): what tells
    whether the trunk was held, and the gyro's bias (the joints' figures come from its candump log)."""

    path: Path
    t: np.ndarray  # (n,) s
    quat: np.ndarray  # (n, 4) wxyz, the IMU's orientation
    gyro: np.ndarray  # (n, 3) rad/s, body frame
    still: bool  # the trunk was held still (a hung-up run)
    can_log: Path | None


@dataclass
class Result:
    params: ActuatorParams
    joints: dict[str, dict[str, Figure]] = field(default_factory=dict)
    latency: dict | None = None
    gyro_bias: list[float] | None = None
    not_identified: list[str] = field(default_factory=list)
    command_delay_ms: float | None = None
    fit_rms: float | None = None  # the replay's RMS prediction error, in STATE_SCALE units
    fits: dict[str, tuple[np.ndarray, ...]] = field(default_factory=dict)  # joint -> q̇ (log, fitted, defaults)
    torque_speed: dict[str, dict] = field(default_factory=dict)  # motor -> driver_fit.MotorFit.torque_speed
    gyro_lag: Figure | None = None  # s

    def to_dict(self) -> dict:
        return {"joints": {j: {f: x.to_dict() for f, x in figs.items()} for j, figs in self.joints.items()},
                "torque_speed": self.torque_speed,
                "latency": self.latency, "command_delay_ms": self.command_delay_ms, "fit_rms": self.fit_rms,
                "gyro_bias_rad_s": self.gyro_bias,
                "gyro_lag_s": None if self.gyro_lag is None else self.gyro_lag.to_dict(), "not_identified": self.not_identified, "units": UNITS}


def read_run(path: str | Path) -> Run:
    """The samples of one ``hound-deploy --log`` MCAP file (SysidError if it has none to use)."""
    path = Path(path)
    tele = read_log(path)["telemetry"]  # a LogError names the file and what is wrong with it
    needed = ("t", "state", "q", "dq", "tau", "gyro", "motor_fresh")
    if not len(tele["t"]) or any(np.isnan(tele[k]).all() for k in needed):
        missing = [k for k in needed if not len(tele[k]) or np.isnan(tele[k]).all()]
        raise SysidError(f"{path}: the log lacks the signals {', '.join(missing)} (a hound-deploy --log run has them)")
    keep = (tele["state"][:, 0] == Mode.POLICY) & (np.nan_to_num(tele["motor_fresh"]) > 0.5).all(1)
    keep &= np.isfinite(tele["q"]).all(1) & np.isfinite(tele["dq"]).all(1) & np.isfinite(tele["tau"]).all(1)
    if keep.sum() < MIN_SAMPLES:
        raise SysidError(f"{path}: {int(keep.sum())} samples in POLICY with every reply fresh, fewer than "
                         f"{MIN_SAMPLES}: too short a run")
    gyro = tele["gyro"][keep]
    t = tele["t"][keep, 0]
    still = bool(np.nanpercentile(np.linalg.norm(gyro, axis=1), 99) < STILL_GYRO_RAD_S and t[-1] - t[0] >= MIN_STILL_S)
    can = can_log_path(path)
    return Run(path, t, tele["quat"][keep], gyro, still, can if can.is_file() else None)


@dataclass
class Exchanges:
    """A candump log's command exchanges (K of them), motor space, JOINT_NAMES order."""

    t: np.ndarray  # (K,) s (the log's clock): the exchange's first command frame
    command: np.ndarray  # (K, 12, 5) p, v, kp, kd, t of each motor's command (NaN: none, or a special frame)
    reply: np.ndarray  # (K, 12, 3) p, v, τ of each motor's first reply after its command (NaN: none)
    latency: np.ndarray  # (K, 12) s, command to that reply (NaN: none)
    foreign: set[int]  # ids the config does not have


def read_can_log(path: Path, config: HardwareConfig) -> Exchanges:
    """Every exchange of a candump log (SysidError if it is not one of the config's motors)."""
    import can

    from hw import protocol

    ids = {int(i): k for k, i in enumerate(config.motor_ids)}
    imu_ids = range(config.imu.base_id, config.imu.base_id + 3)
    ranges = dict(zip(config.motor_ids.tolist(), config.ranges))
    rows: list[tuple[float, np.ndarray, np.ndarray, np.ndarray]] = []
    foreign: set[int] = set()
    t0, cmd, rep, lat, sent = -math.inf, None, None, None, None

    def new_exchange(t: float) -> None:
        nonlocal t0, cmd, rep, lat, sent
        if cmd is not None:
            rows.append((t0, cmd, rep, lat))
        t0, cmd, rep, lat, sent = t, np.full((12, 5), np.nan), np.full((12, 3), np.nan), np.full(12, np.nan), np.full(12, np.nan)

    try:
        for msg in can.CanutilsLogReader(str(path)):
            aid, data, t = msg.arbitration_id, bytes(msg.data), msg.timestamp
            if aid in ids and len(data) == 8:
                i = ids[aid]
                if i == 0 and t - t0 > EXCHANGE_GAP_S:  # the first motor's frame opens an exchange
                    new_exchange(t)
                if cmd is None or not math.isnan(sent[i]):
                    continue  # before the first exchange, or a probe's second frame
                sent[i] = t
                if data not in protocol.SPECIAL_FRAMES:
                    cmd[i] = protocol.decode_command(data, ranges[aid])
            elif aid == config.master_id and data:
                k = ids.get(data[0])
                if k is None:
                    foreign.add(data[0])
                elif cmd is not None and not math.isnan(sent[k]) and math.isnan(lat[k]) and len(data) in (6, 7, 8):
                    r = protocol.decode_reply(data, ranges)
                    rep[k], lat[k] = (r.position, r.velocity, r.torque), t - sent[k]
            elif aid not in imu_ids:
                foreign.add(aid)
    except (ValueError, OSError, IndexError, protocol.ProtocolError) as e:
        raise SysidError(f"{path}: not a candump log of this robot ({e})") from None
    new_exchange(math.inf)
    if not rows:
        raise SysidError(f"{path}: no command exchange of the config's motors (ids "
                         f"{', '.join(str(i) for i in ids)}; ids the config does not have: "
                         f"{', '.join(str(i) for i in sorted(foreign)[:8]) or 'none'}): a log of another robot or "
                         "config? (--config)")
    t, c, r, la = (np.array(x) for x in zip(*rows))
    silent = [robot.JOINT_NAMES[i] for i in np.flatnonzero(np.isnan(la).all(0))]
    if silent and (foreign or len(silent) == 12):
        raise SysidError(f"{path}: no reply of {', '.join(silent)} (the config's ids {', '.join(str(i) for i in ids)}; "
                         f"ids the config does not have: {', '.join(str(i) for i in sorted(foreign)[:8]) or 'none'}): "
                         "a log of another robot or config? (--config)")
    return Exchanges(t, c, r, la, foreign)


def latency_summary(ex: Exchanges) -> dict:
    """Command-to-reply latency [ms]: per motor and over all (median, 10–90 % spread, count)."""
    ms = 1e3 * ex.latency
    out = {}
    for i, joint in enumerate(robot.JOINT_NAMES):
        x = ms[:, i][np.isfinite(ms[:, i])]
        if len(x):
            out[joint] = {"median_ms": float(np.median(x)), "jitter_ms": float(np.percentile(x, 90) - np.percentile(x, 10)),
                          "replies": int(len(x))}
    every = ms[np.isfinite(ms)]
    return {"per_motor": out, "median_ms": float(np.median(every)),
            "jitter_ms": float(np.percentile(every, 90) - np.percentile(every, 10)),
            "silent_motors": [j for j in robot.JOINT_NAMES if j not in out], "foreign_ids": sorted(ex.foreign)}


class Replay:
    """The logged exchanges replayed in MuJoCo on a fixed base, one control period from each
    logged state: the simulator's prediction of the next reply's (q, q̇) under given figures.

    From the state in exchange k's replies, the drivers hold exchange k−1's command for ``delay``
    physics steps (the command's way to the motor), then exchange k's, for the steps to exchange
    k+1, whose replies' state the prediction is compared with (one ``mujoco.rollout`` call for
    every exchange)."""

    def __init__(self, ex: Exchanges, config: HardwareConfig, period: float, drivers: ActuatorParams | None = None
                 ) -> None:
        """``drivers``: the drivers' figures (gain scales, torque limits) the replay's drivers run."""
        from sim2sim.physics import HoundPhysics

        ph = HoundPhysics(config, fixed_base=True, drivers="mujoco", params=drivers)
        self.model = ph.model
        self.steps = int(round(period / self.model.opt.timestep))
        dt = np.diff(ex.t)
        regular = np.abs(dt / np.median(dt) - 1) < REGULAR_SHARE
        whole = np.isfinite(ex.command).all((1, 2)) & np.isfinite(ex.reply).all((1, 2))
        # exchange k is used when k-1 (its held command), k (state, command) and k+1 (the outcome) are whole
        k = np.flatnonzero(whole[1:-1] & whole[:-2] & whole[2:] & regular[1:]) + 1
        self.n = len(k)
        tr = ph.transmission
        q, dq = tr.to_joint_position(ex.reply[..., 0]), tr.to_joint_velocity(ex.reply[..., 1])
        self.target = np.stack([q[k + 1], dq[k + 1]], axis=-1)  # (n, 12, 2)
        m = self.model
        d = mujoco.MjData(m)
        mujoco.mj_forward(m, d)
        spec = int(mujoco.mjtState.mjSTATE_FULLPHYSICS)
        template = np.empty(mujoco.mj_stateSize(m, spec))
        mujoco.mj_getState(m, d, template, spec)
        self._data = d
        nt = mujoco.mj_stateSize(m, int(mujoco.mjtState.mjSTATE_TIME))
        self._qpos_at, self._qvel_at = nt + robot.qpos_indices(m), nt + m.nq + robot.dof_indices(m)
        self.state0 = np.tile(template, (self.n, 1))
        self.state0[:, self._qpos_at], self.state0[:, self._qvel_at] = q[k], dq[k]
        self._held, self._new = ph.driver_controls(ex.command[k - 1]), ph.driver_controls(ex.command[k])
        self._rollout = mujoco.rollout.Rollout(nthread=0)

    def subset(self, every: int) -> "Replay":
        """Every ``every``-th exchange only (the same model)."""
        out = copy.copy(self)
        out.state0, out.target = self.state0[::every], self.target[::every]
        out._held, out._new = self._held[::every], self._new[::every]
        out.n = len(out.state0)
        return out

    def predict(self, params: ActuatorParams, delay: int) -> np.ndarray:
        """(n, 12, 2): predicted (q, q̇) at each next exchange's replies."""
        params.apply(self.model)
        control = np.repeat(self._new[:, None, :], self.steps, axis=1)
        control[:, :delay] = self._held[:, None, :]
        states, _ = self._rollout.rollout([self.model], [self._data], self.state0, control,
                                          control_spec=int(mujoco.mjtState.mjSTATE_CTRL), nstep=self.steps)
        last = states[:, -1]
        return np.stack([last[:, self._qpos_at], last[:, self._qvel_at]], axis=-1)

    def residual(self, params: ActuatorParams, delay: int) -> np.ndarray:
        """(n, 12, 2) prediction errors, each in units of its scale (``STATE_SCALE``)."""
        return (self.predict(params, delay) - self.target) / STATE_SCALE


def _vector_to_params(x: np.ndarray, base: ActuatorParams) -> ActuatorParams:
    a, b, c = x.reshape(12, 3).T
    return base.replace(armature=a, damping=b, friction=c)


def fit_replay(replay: Replay, base: ActuatorParams, max_evaluations: int = MAX_EVALUATIONS,
               ) -> tuple[ActuatorParams, int, np.ndarray, float]:
    """Least squares over each joint's (A, b, c) and the command delay [physics steps]: the
    figures, the delay, their 95 % half-widths (12, 3) and the fit's RMS residual. SysidError
    when the fit has not converged within ``max_evaluations`` evaluations of the replay."""
    from scipy.optimize import least_squares
    from scipy.sparse import lil_matrix

    x0 = np.stack([base.armature, base.damping, base.friction], axis=1).ravel()
    scale = np.tile([ABSOLUTE_FLOOR[f] for f in JOINT_FIELDS], 12)

    def sparsity(n: int):
        """A joint's prediction depends only on its own leg's figures (the trunk is held)."""
        s = lil_matrix((n * 24, 36), dtype=int)
        for j in range(12):
            for comp in range(2):
                s[np.arange(n) * 24 + j * 2 + comp, (j // 3) * 9:(j // 3 + 1) * 9] = 1
        return s

    def solve(r: Replay, delay: int, max_nfev: int | None):
        return least_squares(lambda x: r.residual(_vector_to_params(x, base), delay).ravel(), x0,
                             bounds=(0.0, np.inf), x_scale=scale, jac_sparsity=sparsity(r.n), max_nfev=max_nfev)

    search = replay.subset(DELAY_SEARCH_EVERY)
    tried = {d: solve(search, d, DELAY_SEARCH_NFEV) for d in range(MAX_DELAY_STEPS + 1)}
    delay = min(tried, key=lambda d: tried[d].cost)
    best = solve(replay, delay, max_evaluations)
    if not best.success:
        raise SysidError(f"the replay fit did not converge within {max_evaluations} evaluations ({best.message}); "
                         "nothing written (--max-evaluations N allows more)")
    jac = best.jac.toarray() if hasattr(best.jac, "toarray") else best.jac
    dof = max(1, len(best.fun) - len(best.x))
    sigma2 = float(2 * best.cost / dof)
    try:
        cov = sigma2 * np.linalg.pinv(jac.T @ jac)
    except np.linalg.LinAlgError:
        cov = np.full((36, 36), np.inf)
    half = 1.96 * np.sqrt(np.clip(np.diag(cov), 0.0, None)).reshape(12, 3)
    return _vector_to_params(best.x, base), delay, half, float(np.sqrt(2 * best.cost / len(best.fun)))


def identify(paths: list[str | Path], config: HardwareConfig, period: float = 0.01,
             base: ActuatorParams | None = None, max_evaluations: int = MAX_EVALUATIONS) -> Result:
    """Every figure the logs at ``paths`` tell, over ``base`` (default: the robot file's);
    ``max_evaluations``: the replay fit's budget (``fit_replay``)."""
    base = base or ActuatorParams.defaults()
    runs = [read_run(p) for p in paths]
    result = Result(base)
    logs = {r.path: read_can_log(r.can_log, config) for r in runs if r.can_log is not None}
    if logs:
        summaries = [latency_summary(ex) for ex in logs.values()]
        result.latency = summaries[0] if len(summaries) == 1 else {
            "median_ms": float(np.median([x["median_ms"] for x in summaries])),
            "jitter_ms": float(np.median([x["jitter_ms"] for x in summaries])), "per_log": summaries}
        base = _fit_drivers(list(logs.values()), config, result, base)
    else:
        result.not_identified.append("latency and the drivers' figures: no candump log beside the MCAP logs "
                                     "(hound-deploy --log writes it)")
    still = [r for r in runs if r.still]
    if moved := [str(r.path) for r in runs if not r.still]:
        result.not_identified.append(
            f"armature, damping, friction from {', '.join(moved)}: the trunk moved, so the feet carried forces the "
            "log does not measure; record a hung-up run (hound-deploy --excite SPEC --hung-up)")
    if still:
        result.gyro_bias = np.concatenate([r.gyro for r in still]).mean(0).tolist()
        replayable = [logs[r.path] for r in still if r.path in logs]
        if replayable:
            _fit_joints(replayable, config, period, result, base, max_evaluations)
        else:
            result.not_identified.append("armature, damping, friction: the hung-up runs have no candump log")
    else:
        result.not_identified.append("gyro bias: no log with the trunk held still")
    moving = [r for r in runs if not r.still]
    lag = gyro_lag(moving) if moving else None
    if lag is not None and lag.identified:
        result.gyro_lag = lag
    else:
        result.not_identified.append("gyro lag: " + (lag.why if lag is not None else "no log in which the trunk "
                                                     "turned (a standing or walking run tells it)"))
    result.not_identified.append(
        "encoder offsets: the drivers run their PD on their own encoders, so an offset moves the commands and the "
        "replies alike; only gravity's pull on a hung-up leg and the feet's kinematics on the ground see it, "
        "weaker than friction there: it needs a calibration pose (each joint at a known angle) against set-zero")
    values = {f: getattr(base, f).copy() for f in JOINT_FIELDS + DRIVER_FIELDS}
    for i, joint in enumerate(robot.JOINT_NAMES):
        for f, fig in result.joints.get(joint, {}).items():
            if fig.identified:
                values[f][i] = fig.value
    latency_s = result.latency["median_ms"] / 1e3 if result.latency else base.reply_latency
    lag_s = result.gyro_lag.value if result.gyro_lag is not None else base.gyro_lag
    result.params = ActuatorParams(**values, reply_latency=latency_s, gyro_lag=lag_s)
    return result


def gyro_lag(runs: list[Run]) -> Figure:
    """The gyro's lag [s] behind the IMU's orientation: the body rates from the logged quaternions
    (ω = 2 vec(q_k⁻¹ ⊗ q_k+1) / Δt, at the midpoints, linearly interpolated) shifted by each lag of a
    grid, the lag that meets the logged gyro best (a parabola through the best three), with its
    95 % interval from the residual's curvature. Identified when the trunk turned enough."""
    t_all, w_all, g_all = [], [], []
    for r in runs:
        dt = np.diff(r.t)
        dq = quat_mul(r.quat[:-1] * np.array([1.0, -1.0, -1.0, -1.0]), r.quat[1:])
        rate = 2.0 * dq[:, 1:] * np.sign(dq[:, :1]) / dt[:, None]
        t_all.append((r.t[:-1] + r.t[1:]) / 2)
        w_all.append(rate)
        g_all.append((r.t, r.gyro))
    turned = float(np.sqrt(np.mean(np.concatenate(w_all) ** 2)))
    if turned < GYRO_LAG_MIN_RATE:
        return Figure(0.0, float("inf"), False, f"the trunk turned at {turned:.2g} rad/s RMS, under "
                                                f"{GYRO_LAG_MIN_RATE:g} (a walking run tells it)")
    lags = np.arange(0.0, GYRO_LAG_MAX_S + 1e-12, GYRO_LAG_STEP_S)

    def residuals(lag: float) -> np.ndarray:
        out = []
        for tm, w, (t, g) in zip(t_all, w_all, g_all):
            inside = (t - lag >= tm[0]) & (t - lag <= tm[-1])
            pred = np.stack([np.interp(t[inside] - lag, tm, w[:, a]) for a in range(3)], axis=1)
            out.append((g[inside] - g[inside].mean(0)) - (pred - pred.mean(0)))  # a bias is not a lag
        return np.concatenate(out).ravel()

    cost = np.array([np.mean(residuals(x) ** 2) for x in lags])
    k = int(np.clip(np.argmin(cost), 1, len(lags) - 2))
    c0, c1, c2 = cost[k - 1:k + 2]
    curvature = (c0 - 2 * c1 + c2) / GYRO_LAG_STEP_S ** 2
    best = lags[k] + (0.5 * GYRO_LAG_STEP_S * (c0 - c2) / (c0 - 2 * c1 + c2) if curvature > 0 else 0.0)
    n = len(residuals(best))
    half = float(1.96 * np.sqrt(2 * c1 / (n * curvature))) if curvature > 0 else float("inf")
    if not half <= GYRO_LAG_SPREAD_S:
        return Figure(float(best), half, False, f"its 95 % interval ±{1e3 * half:.2g} ms is wide")
    return Figure(float(max(best, 0.0)), half, True)


def _fit_drivers(logs: list[Exchanges], config: HardwareConfig, result: Result, base: ActuatorParams) -> ActuatorParams:
    """The drivers' figures per motor into ``result``; ``base`` with the identified ones."""
    from hw.protocol import BITS, RangeTable

    ranges = RangeTable(config.ranges)
    step = (ranges.t_max - ranges.t_min) / (2 ** BITS["t"] - 1)
    fits = driver_fit.fit_drivers(logs, ranges.t_min, ranges.t_max, step)
    values = {f: getattr(base, f).copy() for f in DRIVER_FIELDS}
    for i, (joint, fit) in enumerate(fits.items()):
        result.joints.setdefault(joint, {}).update(fit.figures)
        for f, fig in fit.figures.items():
            if fig.identified:
                values[f][i] = fig.value
        if fit.torque_speed is not None:
            result.torque_speed[joint] = fit.torque_speed
    result.not_identified += driver_fit.not_identified(fits)
    return base.replace(**values)


def _fit_joints(logs: list[Exchanges], config: HardwareConfig, period: float, result: Result,
                base: ActuatorParams, max_evaluations: int) -> None:
    ex = logs[0] if len(logs) == 1 else _concatenate(logs)
    replay = Replay(ex, config, period, drivers=base)
    moving = np.abs(replay.target[..., 1]) >= MOVING_RAD_S  # (n, 12)
    if replay.n < MIN_SAMPLES:
        result.not_identified.append(f"armature, damping, friction: {replay.n} whole exchanges to replay, fewer than "
                                     f"{MIN_SAMPLES}: too short a run")
        return
    found, delay, half, rms = fit_replay(replay, base, max_evaluations)
    result.command_delay_ms = 1e3 * delay * replay.model.opt.timestep
    result.fit_rms = rms
    with_defaults, with_found = replay.predict(base, delay), replay.predict(found, delay)
    for i, joint in enumerate(robot.JOINT_NAMES):
        figures = {}
        for n, f in enumerate(JOINT_FIELDS):
            value, h = float(getattr(found, f)[i]), float(half[i, n])
            if moving[:, i].sum() < MIN_SAMPLES:
                why = (f"it moved in {int(moving[:, i].sum())} exchanges, fewer than {MIN_SAMPLES} "
                       "(excite it: --excite ...,joints=JOINT)")
                ok = False
            else:
                ok = h <= IDENTIFIED_SPREAD * max(abs(value), ABSOLUTE_FLOOR[f])
                why = "" if ok else (f"its 95 % interval ±{h:.3g} {UNITS[f]} is wide against {value:.3g}: the log "
                                     "does not excite it enough (a wider band or amplitude)")
            figures[f] = Figure(value, h, bool(ok), why)
            if not ok:
                result.not_identified.append(f"{joint} {f}: {why} (kept {float(getattr(base, f)[i]):.3g} {UNITS[f]})")
        result.joints.setdefault(joint, {}).update(figures)
        result.fits[joint] = (replay.target[:, i, 1], with_found[:, i, 1], with_defaults[:, i, 1])


def _concatenate(logs: list[Exchanges]) -> Exchanges:
    """Several logs' exchanges as one, a gap between them (never replayed across)."""
    t, offset = [], 0.0
    for ex in logs:
        t.append(ex.t - ex.t[0] + offset)
        offset = t[-1][-1] + 1e3  # far: the exchanges around the seam are irregular
    return Exchanges(np.concatenate(t), *(np.concatenate([getattr(x, f) for x in logs]) for f in ("command", "reply", "latency")),
                     set().union(*(x.foreign for x in logs)))


def write_outputs(result: Result, out: str | Path, sources: list[str]) -> dict[str, Path]:
    """``fidelity.toml`` (the params file ``--params`` / ``--fidelity`` take), ``sysid.json`` and
    ``fit.png`` (measured vs fitted residual torque per joint) in ``out``; each written whole."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    header = ("Identified by hound-eval sysid from " + ", ".join(sources) + "\n"
              "Figures it could not identify keep the robot file's values:\n"
              + "\n".join(f"- {x}" for x in result.not_identified))
    paths = {"fidelity": out / "fidelity.toml", "report": out / "sysid.json", "figure": out / "fit.png"}
    write_atomically(paths["report"], json.dumps(result.to_dict() | {"logs": sources}, indent=2))
    _figure(result, paths["figure"])
    write_atomically(paths["fidelity"], result.params.to_toml(header))  # last: its presence means the rest is there
    return paths


@drawn_alone
def _figure(result: Result, path: Path) -> None:
    """Per joint: the logged joint velocity at each exchange against the replay's prediction with
    the identified figures and with the defaults (the first 4 s of exchanges)."""
    plt = pyplot()

    fig, axes = plt.subplots(4, 3, figsize=(12, 10))
    for ax, joint in zip(axes.ravel(), robot.JOINT_NAMES):
        ax.set_title(joint, fontsize=9)
        if joint in result.fits:
            log, fitted, default = (x[:FIGURE_EXCHANGES] for x in result.fits[joint])
            ax.plot(log, lw=0.8, color="k", label="log")
            ax.plot(default, lw=0.6, color="tab:red", label="replay, defaults")
            ax.plot(fitted, lw=0.6, color="tab:blue", label="replay, identified")
        else:
            ax.text(0.5, 0.5, "not replayed", ha="center", va="center", transform=ax.transAxes)
    if result.fits:
        axes[0, 0].legend(fontsize=7)
    fig.supxlabel("exchange")
    fig.supylabel("joint velocity [rad/s]")
    fig.tight_layout()
    tmp = path.with_name(f".{path.name}.tmp.png")
    fig.savefig(tmp, dpi=80)
    plt.close(fig)
    tmp.replace(path)
