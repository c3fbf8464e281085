"""Treadmill evaluation: the deploy controller in lockstep on a moving belt, speed by speed.

Each speed runs for ``segment`` seconds after a 2 s stand-up; the belt ramps (1 m/s²) to the
commanded forward speed, so a tracking robot stays in place. An operator keeps the robot along the
belt, as on a real treadmill: the yaw-rate command is ``HEADING_GAIN`` times the heading error
(the mode's frame), within the policy's trained range (``steer=False``: the schedule alone). Per speed: survival, forward-speed tracking
relative to the belt, stance time per leg and where it falls in the gait constraint's desirable
range (``hound_deploy.gait.stance_time_range``), contact-schedule agreement and pitch; the
paper's contact/pitch figure as PNG.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hound_deploy.errors import HoundInputError
from hound_deploy import bundle as bundle_mod
from hound_deploy.commands import CommandSchedule
from hound_deploy.rotations import in_nominal_frame, yaw
from sim2sim.actuator_params import ActuatorParams
from sim2sim.episode import FIDELITIES, fidelity_name, make_episode, named_fidelity
from sim2sim.lockstep import IDEAL, Fidelity
from sim2sim.metrics import gait_analysis, plot_contacts_and_pitch

WARMUP = 2.0  # s: stand-up (1 s) and settling before the first speed
SETTLE = 2.0  # s skipped at the start of each speed
WINDOW_S = 2.0  # s of each speed in its own figure (the paper's treadmill figures)
HEADING_GAIN = 1.0  # rad/s of yaw-rate command per rad of heading away from the belt's direction
BELT_ACCEL = 1.0  # m/s²: the belt ramps between speeds, as treadmills do


@dataclass
class TreadmillRun:
    summary: dict
    telemetry: dict


def run(policy: str | Path, speeds: list[float], segment: float = 10.0, fidelity: Fidelity = IDEAL,
        seed: int = 0, estimator: bool = False, steer: bool = True) -> TreadmillRun:
    """``estimator``: the deploy loop's state estimator in the loop (its contacts logged);
    ``steer``: the operator's heading hold (module docstring)."""
    if not speeds or any(not np.isfinite(v) or v < 0 or v > 6 for v in speeds):
        raise HoundInputError(f"speeds must be 0..6 m/s, got {speeds}")
    if not segment > SETTLE:
        raise HoundInputError(f"segment must be longer than {SETTLE} s")
    duration = WARMUP + len(speeds) * segment
    ep = make_episode(policy, duration, fidelity, seed=seed, belt_length=2 * sum(speeds) * segment + 10.0,
                      estimator=estimator)
    b, clock, robot_if, c = ep.bundle, ep.clock, ep.robot, ep.controller
    times = np.concatenate([[0.0], WARMUP + segment * np.arange(len(speeds))])
    schedule = CommandSchedule(times, np.array([[0.0, 0.0, 0.0]] + [[v, 0.0, 0.0] for v in speeds]))

    belt_speed = [0.0]

    nominal = b.manifest.nominal_orientation

    def belt_follows_command() -> None:
        command = schedule.at(clock.now() - c.t0)
        step = BELT_ACCEL * b.manifest.control_period
        belt_speed[0] += float(np.clip(float(command[0]) - belt_speed[0], -step, step))
        robot_if.physics.set_belt_speed(belt_speed[0])
        if steer:  # the operator: back along the belt (the controller clamps it to the trained range)
            heading = float(yaw(in_nominal_frame(robot_if.physics.data.qpos[3:7], nominal)))
            c.set_command(np.array([command[0], command[1], -HEADING_GAIN * heading]))

    res = c.run(duration, schedule, should_stop=lambda: belt_follows_command())
    tele = ep.telemetry()
    t = tele["t"][:, 0] - c.t0
    fell_at = next((f["t"] - c.t0 for f in res.faults), None)
    per_speed = []
    for i, v in enumerate(speeds):
        start = WARMUP + i * segment
        mask = (t >= start + SETTLE) & (t < start + segment) & (tele["state"][:, 0] == 3)
        survived = fell_at is None or fell_at >= start + segment
        entry = {"speed": v, "survived": bool(survived)}
        if mask.sum() > 10:
            entry.update(gait_analysis(tele, b.manifest.gait, mask, b.manifest.nominal_orientation))
        per_speed.append(entry)
    summary = {"policy": str(policy), "fidelity": fidelity_name(fidelity), "segment_s": segment, "seed": seed,
               "steered": steer,
               "survived": fell_at is None, "faults": res.faults, "speeds": per_speed}
    return TreadmillRun(summary, tele)


def evaluate(policy: str | Path, speeds: list[float], segment: float, out: Path, seed: int = 0,
             params: ActuatorParams | None = None, estimator: bool = False) -> dict:
    """Ideal and faithful runs, their ratio (faithful / ideal) for the tracking error, JSON + PNGs:
    the whole run and, per speed, a ``WINDOW_S`` window after its settling, as the paper's treadmill
    figures (contacts from the estimator with ``estimator``, else the simulator's).
    ``params``: the faithful robot's actuator figures (an identified fidelity file), if not the
    robot file's."""
    out.mkdir(parents=True, exist_ok=True)
    manifest = bundle_mod.read_manifest(policy)
    report = {"scenario": "treadmill", "runs": {}, "lifted_leg": manifest.gait.lifted_leg}
    for name in FIDELITIES:
        r = run(policy, speeds, segment, named_fidelity(name, params), seed, estimator)
        report["runs"][name] = r.summary
        source = "estimate" if estimator else "truth"
        plot_contacts_and_pitch(r.telemetry, manifest.gait, out / f"treadmill_{name}.png",
                                title=f"{Path(policy).name} on the treadmill ({name}): {speeds} m/s",
                                nominal_orientation=manifest.nominal_orientation, contact_source=source)
        t = r.telemetry["t"][:, 0] - r.telemetry["t"][0, 0]
        for i, v in enumerate(speeds):
            start = WARMUP + i * segment + SETTLE
            window = (t >= start) & (t < min(start + WINDOW_S, WARMUP + (i + 1) * segment))
            if window.sum() > 10 and r.summary["speeds"][i]["survived"]:
                plot_contacts_and_pitch({k: x[window] for k, x in r.telemetry.items()}, manifest.gait,
                                        out / f"treadmill_{name}_{v:g}.png",
                                        title=f"{Path(policy).name}, {v:g} m/s ({name}; contacts: {source})",
                                        nominal_orientation=manifest.nominal_orientation, contact_source=source)
    report["transfer"] = []
    for a, b in zip(report["runs"]["ideal"]["speeds"], report["runs"]["faithful"]["speeds"]):
        ea, eb = a.get("forward_speed", {}).get("rmse"), b.get("forward_speed", {}).get("rmse")
        report["transfer"].append({"speed": a["speed"], "survived": [a["survived"], b["survived"]],
                                   "speed_rmse_ratio": (eb / ea) if ea and eb is not None else None})
    return report
