"""``hound-eval replay``: a robot's run against the simulator, signal by signal.

The policy that ran is run again closed-loop in lockstep MuJoCo (the faithful robot: latency,
quantisation, IMU noise, the motor region; the deploy loop's state estimator in the loop; the
observation as old as the deploy loop's, ``deploy_like``) on the log's own velocity-command stream, once with the robot file's actuator figures and once with each
given fidelity file (``hound-eval sysid``'s). The same measures are taken from the log and from
each replay over POLICY, after ``SETTLE_S``; the gap of a measure is replay − log:

- ``joint_tracking_rms_rad``: RMS of q − q_target per joint kind and over ``all`` joints (how well
  the drivers follow);
- ``torque_rms_nm``: RMS joint torque per joint kind;
- ``forward_speed_rmse``: the base's forward speed against the command (the log's velocity
  source: the simulator's truth where it has one, else the estimate, the same for the replay);
- ``pitch_mean_deg``, ``pitch_std_deg``;
- ``stance_time_s`` per leg (contacts as the log has them).
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np

from hound_deploy import robot
from hound_deploy.commands import CommandSchedule
from hound_deploy.errors import HoundInputError
from hound_deploy.rotations import in_nominal_frame, pitch
from hound_deploy.runlog import read_log
from hound_deploy.supervisor import Mode
from hound_deploy.userfiles import write_atomically
from sim2sim.actuator_params import ActuatorParams
from sim2sim.episode import make_episode, physics_dt
from sim2sim.lockstep import FAITHFUL, Fidelity
from sim2sim.metrics import gait_analysis, plot_contacts_and_pitch
from sim2sim.plotting import drawn_alone, pyplot

SETTLE_S = 2.0
"""s of POLICY left out of every measure (the gait's start)."""
MIN_POLICY_S = 4.0
"""s of POLICY a log needs beyond ``SETTLE_S``."""


class ReplayError(HoundInputError):
    """A log that cannot be replayed (the message says why)."""


def measures(tele: dict, manifest) -> dict[str, object]:
    """The replay's measures over the POLICY rows of ``tele`` after ``SETTLE_S`` (``manifest``: the
    policy's, for its gait and mode)."""
    policy = tele["state"][:, 0] == Mode.POLICY
    t = tele["t"][:, 0]
    start = t[policy][0] if policy.any() else np.inf
    mask = policy & (t >= start + SETTLE_S)
    err = tele["q"][mask] - tele["q_target"][mask]
    tau = tele["tau"][mask]
    masks = robot.KIND_MASKS | {"all": np.ones(len(robot.JOINT_NAMES), bool)}
    out: dict[str, object] = {
        "joint_tracking_rms_rad": {k: float(np.sqrt(np.nanmean(err[:, m] ** 2))) for k, m in masks.items()},
        "torque_rms_nm": {k: float(np.sqrt(np.nanmean(tau[:, m] ** 2))) for k, m in robot.KIND_MASKS.items()}}
    g = gait_analysis(tele, manifest.gait, mask, manifest.nominal_orientation)
    out["forward_speed_rmse"] = g["forward_speed"]["rmse"]
    out["pitch_mean_deg"], out["pitch_std_deg"] = g["pitch_deg"]["mean"], g["pitch_deg"]["std"]
    out["stance_time_s"] = {leg: v["stance_time_s"] for leg, v in g["legs"].items()}
    return out


def deploy_like(control_period: float, dt: float, params: ActuatorParams | None) -> Fidelity:
    """``FAITHFUL`` with the readings as old as the deploy loop's at ``control_period``: a tick reads the replies to
    the previous tick's command, which carry the state the drivers had when it arrived, about a
    control period before (less the tick's compute: one physics step of ``dt`` [s])."""
    return dataclasses.replace(FAITHFUL, obs_delay=int(round(control_period / dt)) - 1, params=params)


def gaps(sim: dict, log: dict) -> dict[str, object]:
    """replay − log for every measure (nested like ``measures``; None where either is missing)."""
    out: dict[str, object] = {}
    for k, v in log.items():
        if isinstance(v, dict):
            out[k] = {j: (None if x is None or sim[k][j] is None else sim[k][j] - x) for j, x in v.items()}
        else:
            out[k] = None if v is None or sim[k] is None else sim[k] - v
    return out


def _schedule(tele: dict) -> tuple[CommandSchedule, float]:
    """The log's velocity commands as a schedule from its first row, and the log's length [s]."""
    t = tele["t"][:, 0] - tele["t"][0, 0]
    cmd = np.nan_to_num(tele["command"])
    change = np.r_[True, (np.diff(cmd, axis=0) != 0).any(1)]
    return CommandSchedule(t[change], cmd[change]), float(t[-1])


def replay(log: str | Path, policy: str | Path, fidelities: dict[str, ActuatorParams | None], out: Path,
           seed: int = 0) -> dict:
    """The log and a replay per named set of figures (None: the robot file's): measures, gaps, the
    paper's contact/pitch figure of each, ``replay.json`` and ``index.html`` in ``out``."""
    from hound_deploy.bundle import read_manifest

    log = Path(log)
    tele = read_log(log)["telemetry"]  # a LogError names the file and what is wrong with it
    policy_rows = tele["state"][:, 0] == Mode.POLICY if len(tele["t"]) else np.zeros(0, bool)
    span = np.ptp(tele["t"][policy_rows, 0]) if policy_rows.sum() > 1 else 0.0
    if span < SETTLE_S + MIN_POLICY_S:
        raise ReplayError(f"{log}: {span:.1f} s in POLICY, fewer than {SETTLE_S + MIN_POLICY_S:g}: too short a run")
    manifest = read_manifest(policy)
    gait, nominal = manifest.gait, manifest.nominal_orientation
    out.mkdir(parents=True, exist_ok=True)
    schedule, duration = _schedule(tele)
    report = {"log": str(log), "policy": str(policy), "measures": {"log": measures(tele, manifest)}, "gaps": {}}
    plot_contacts_and_pitch(tele, gait, out / "log.png", title=f"{log.name} (log)", nominal_orientation=nominal)
    replays = {}
    for name, params in fidelities.items():
        fid = deploy_like(manifest.control_period, physics_dt(), params)
        ep = make_episode(policy, duration, fid, seed=seed, estimator=True)
        ep.controller.run(duration, schedule)
        sim = replays[name] = ep.telemetry()
        report["measures"][name] = measures(sim, manifest)
        report["gaps"][name] = gaps(report["measures"][name], report["measures"]["log"])
        plot_contacts_and_pitch(sim, gait, out / _figure_name(name), title=f"{Path(policy).name} replayed ({name})",
                                nominal_orientation=nominal)
    _overlay(tele, replays, nominal, out / OVERLAY_PNG, f"{log.name} against its replays")
    write_atomically(out / "replay.json", json.dumps(report, indent=2))
    write_atomically(out / "index.html", _html(report, list(fidelities)))
    return report


OVERLAY_PNG = "overlay.png"
OVERLAY_JOINT = "LF_knee"  # the joint whose angle the overlay draws (the knees' tracking moves most with the figures)


@drawn_alone
def _overlay(log: dict, replays: dict[str, dict], nominal, path: Path, title: str) -> None:
    """The log and every replay on one time axis (from the start of POLICY): forward speed,
    pitch (the mode's frame) and one knee's angle, robot against simulator."""
    plt = pyplot()

    j = robot.JOINT_NAMES.index(OVERLAY_JOINT)
    fig, axes = plt.subplots(3, 1, figsize=(10, 7), sharex=True)
    for (name, tele), style in zip({"log": log, **replays}.items(),
                                   [dict(color="k", lw=1.2)] + [dict(lw=0.9, alpha=0.8)] * len(replays)):
        policy = tele["state"][:, 0] == Mode.POLICY
        if not policy.any():
            continue
        t = tele["t"][policy, 0] - tele["t"][policy, 0][0]
        vel = tele["vel_true"] if np.isfinite(tele["vel_true"][policy]).any() else tele["vel_est"]
        axes[0].plot(t, vel[policy, 0], label=name, **style)
        axes[1].plot(t, np.degrees(pitch(in_nominal_frame(tele["quat"][policy], nominal))), **style)
        axes[2].plot(t, tele["q"][policy, j], **style)
    axes[0].set_ylabel("forward speed [m/s]")
    axes[1].set_ylabel("pitch [deg]")
    axes[2].set_ylabel(f"{OVERLAY_JOINT} [rad]")
    axes[2].set_xlabel("time in POLICY [s]")
    axes[0].legend(fontsize=7)
    axes[0].set_title(title)
    fig.tight_layout()
    tmp = path.with_name(f".{path.name}.tmp.png")
    fig.savefig(tmp, dpi=90)
    plt.close(fig)
    tmp.replace(path)


def _figure_name(name: str) -> str:
    """The replay's PNG for a named set of figures (a path made a file name)."""
    return "replay_" + "".join(c if c.isalnum() else "_" for c in name) + ".png"


def table_rows(report: dict) -> list[tuple[str, list[float | None]]]:
    """(signal, [gap per replay]) for the flat and nested measures, in the report's order."""
    names = list(report["gaps"])
    rows = []
    for k, v in report["measures"]["log"].items():
        keys = list(v) if isinstance(v, dict) else [None]
        for j in keys:
            label = k if j is None else f"{k}.{j}"
            rows.append((label, [report["gaps"][n][k] if j is None else report["gaps"][n][k][j] for n in names]))
    return rows


def _html(report: dict, names: list[str]) -> str:
    def cell(x):
        return "–" if x is None else f"{x:+.4g}"

    head = "".join(f"<th>gap, {n}</th>" for n in names)
    body = "".join(f"<tr><td>{label}</td>{''.join(f'<td>{cell(x)}</td>' for x in row)}</tr>"
                   for label, row in table_rows(report))
    images = "".join(f'<figure><img src="{p}" width="600"><figcaption>{p}</figcaption></figure>'
                     for p in [OVERLAY_PNG, "log.png", *(_figure_name(n) for n in names)])
    return (f"<!doctype html><meta charset='utf-8'><title>replay of {report['log']}</title>"
            f"<h1>{report['log']} against the simulator</h1><p>policy {report['policy']}; gap = replay − log</p>"
            f"<table border=1 cellpadding=4><tr><th>signal</th>{head}</tr>{body}</table>{images}")
