"""Treadmill evaluation: the deploy controller in lockstep on a moving belt, speed by speed.

Each speed runs for ``segment`` seconds after a 2 s stand-up; the belt ramps (1 m/s²) to the
commanded forward speed, so a tracking robot stays in place. An operator keeps the robot along the
belt, as on a real treadmill: the yaw-rate command is ``HEADING_GAIN`` times the heading error
(the mode's frame), within the policy's trained range (``steer=False``: the schedule alone).

Per speed: survival, forward-speed tracking relative to the belt, stance time per leg and where it
falls in the gait constraint's desirable range (``hound_deploy.gait.stance_time_range``),
contact-schedule agreement and pitch, and the motors' use of their operating region
(``sim2sim.saturation``: how near a faster command is to their torque–speed edge); the paper's
contact/pitch figure and the motors' torque–speed figure as PNG.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hound_deploy.errors import HoundInputError
from hound_deploy import bundle as bundle_mod
from hound_deploy.commands import CommandSchedule
from hound_deploy.rotations import in_nominal_frame, yaw
from hound_deploy.supervisor import Mode
from sim2sim.actuator_params import ActuatorParams
from sim2sim.episode import FIDELITIES, fidelity_name, make_episode, named_fidelity
from sim2sim.lockstep import IDEAL, Fidelity
from sim2sim.metrics import gait_analysis, plot_contacts_and_pitch
from sim2sim.models import MotorRegion
from sim2sim.saturation import plot_saturation, saturation_figures

WARMUP = 2.0  # s: stand-up (1 s) and settling before the first speed
SETTLE = 2.0  # s skipped at the start of each speed
WINDOW_S = 2.0  # s of each speed in its own figure (the paper's treadmill figures)
HEADING_GAIN = 1.0  # rad/s of yaw-rate command per rad of heading away from the belt's direction
BELT_ACCEL = 1.0  # m/s²: the belt ramps between speeds, as treadmills do


@dataclass
class TreadmillRun:
    summary: dict
    telemetry: dict
    motors: dict  # per tick in POLICY: "tau" and "omega" (n, 12) motor space; "speed" (n,) the index of its
    # speed where it counts (past the settling, a speed survived), else -1
    region: MotorRegion  # what the motors' figures were judged against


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
    ph = robot_if.physics
    samples: list[tuple[float, np.ndarray, np.ndarray]] = []  # the motors' torque and speed per POLICY tick

    nominal = b.manifest.nominal_orientation

    def belt_follows_command() -> None:
        command = schedule.at(clock.now() - c.t0)
        step = BELT_ACCEL * b.manifest.control_period
        belt_speed[0] += float(np.clip(float(command[0]) - belt_speed[0], -step, step))
        ph.set_belt_speed(belt_speed[0])
        if c.supervisor.mode == Mode.POLICY:
            samples.append((clock.now() - c.t0, ph.motor_tau.copy(), ph.motor_vel.copy()))
        if steer:  # the operator: back along the belt (the controller clamps it to the trained range)
            heading = float(yaw(in_nominal_frame(ph.data.qpos[3:7], nominal)))
            c.set_command(np.array([command[0], command[1], -HEADING_GAIN * heading]))

    res = c.run(duration, schedule, should_stop=lambda: belt_follows_command())
    tele = ep.telemetry()
    t = tele["t"][:, 0] - c.t0
    fell_at = next((f["t"] - c.t0 for f in res.faults), None)
    sample_t = np.array([x[0] for x in samples])
    motors = {"tau": np.array([x[1] for x in samples]).reshape(-1, 12),
              "omega": np.array([x[2] for x in samples]).reshape(-1, 12), "speed": np.full(len(samples), -1)}
    region, t_range = fidelity.motor_region or MotorRegion(), (ph.ranges.t_min, ph.ranges.t_max)
    per_speed = []
    for i, v in enumerate(speeds):
        start = WARMUP + i * segment
        mask = _segment(t, start, segment) & (tele["state"][:, 0] == Mode.POLICY)
        survived = fell_at is None or fell_at >= start + segment
        entry = {"speed": v, "survived": bool(survived)}
        if mask.sum() > 10:
            entry.update(gait_analysis(tele, b.manifest.gait, mask, b.manifest.nominal_orientation))
        motor_mask = _segment(sample_t, start, segment) & survived  # (a fall's stumble is no figure of the speed)
        motors["speed"][motor_mask] = i
        if motor_mask.sum() > 10:
            entry["motors"] = saturation_figures(motors["tau"][motor_mask], motors["omega"][motor_mask], region,
                                                 t_range)
        per_speed.append(entry)
    summary = {"policy": str(policy), "fidelity": fidelity_name(fidelity), "segment_s": segment, "seed": seed,
               "steered": steer,
               "survived": fell_at is None, "faults": res.faults, "speeds": per_speed}
    return TreadmillRun(summary, tele, motors, region)


def _segment(t: np.ndarray, start: float, segment: float) -> np.ndarray:
    """Samples at times ``t`` [s from the run's start] of the speed starting at ``start``, past its settling."""
    return (t >= start + SETTLE) & (t < start + segment)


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
        fidelity = named_fidelity(name, params)
        r = run(policy, speeds, segment, fidelity, seed, estimator)
        report["runs"][name] = r.summary
        source = "estimate" if estimator else "truth"
        plot_contacts_and_pitch(r.telemetry, manifest.gait, out / f"treadmill_{name}.png",
                                title=f"{Path(policy).name} on the treadmill ({name}): {speeds} m/s",
                                nominal_orientation=manifest.nominal_orientation, contact_source=source)
        label = {i: f"{v:g} m/s" + (f" (#{i + 1})" if speeds.count(v) > 1 else "") for i, v in enumerate(speeds)}
        speed_of = r.motors["speed"]
        plot_saturation({label[i]: (r.motors["tau"][speed_of == i], r.motors["omega"][speed_of == i])
                         for i in np.unique(speed_of[speed_of >= 0]).tolist()}, r.region,
                        out / f"treadmill_{name}_motors.png",
                        title=f"{Path(policy).name}: motor torque against speed ({name})")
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
