"""Gait and tracking measures of the paper, from telemetry (a live run or a ``hound-deploy`` log).

Inputs are telemetry dicts of (n, width) arrays (``hound_deploy.telemetry.FIELDS``): the same
for a lockstep evaluation, the simulated robot and the real one, so the treadmill and push
analyses serve hardware experiments too.
"""

from __future__ import annotations

import itertools

import numpy as np

from hound_deploy.gait import (GaitClock, GaitSpec, debounce_contact, desirable_stance_range, effective_cycle,
                               enforced_phases, percent_of_range, stance_durations)
from hound_deploy.robot import LEG_NAMES
from hound_deploy.rotations import in_nominal_frame, pitch, quat_to_rot
from hound_deploy.training_contract import NOMINAL_ORIENTATION
from hound_deploy.telemetry import foot_contacts
from sim2sim.plotting import drawn_alone, pyplot

LEVEL = NOMINAL_ORIENTATION["quadruped"]


def contacts(tele: dict) -> np.ndarray:
    """(n, 4) bool: the simulator's true contacts (scoring a policy), the estimate where not logged."""
    return foot_contacts(tele, prefer="truth")


def clock_footfall_order(offsets: np.ndarray) -> tuple[str, ...]:
    """The legs in the order the clock sets them down (its stance starts where (p + φ_i) mod 1 = 0),
    starting at RH; offsets (4,)."""
    touchdown = np.mod(-np.asarray(offsets, dtype=float), 1.0)
    return tuple(LEG_NAMES[i] for i in np.argsort(touchdown, kind="stable"))


def footfall_agreement(contact: np.ndarray, t: np.ndarray, order: tuple[str, ...], min_gap: float = 0.03) -> float:
    """Share of consecutive touchdowns (all legs, in time order) whose next leg is the one the
    cyclic ``order`` names next; NaN with fewer than two touchdowns. A footfall order the clock
    asks for scores near 1, another gait's far below (a trot's pairs land together: ~0.5)."""
    events = []
    for leg in range(contact.shape[1]):
        c = debounce_contact(contact[:, leg], t, min_gap).astype(int)
        events += [(t[i], LEG_NAMES[leg]) for i in np.flatnonzero(np.diff(c) == 1) + 1]
    events.sort()
    if len(events) < 2:
        return float("nan")
    following = {leg: order[(order.index(leg) + 1) % len(order)] for leg in order}
    return float(np.mean([following[a] == b for (_, a), (_, b) in itertools.pairwise(events)]))


def effective_g(tele: dict) -> np.ndarray:
    """g_i (n, 4) as the gait constraint sees it: +1 (stance everywhere) in stand mode."""
    return effective_cycle(tele["gait_g"], np.nan_to_num(tele["stand"][:, 0]) > 0.5)


def schedule_agreement(contact: np.ndarray, g: np.ndarray, bound: float) -> float:
    """Share of ticks outside the flexible margin (|g| ≥ −d) where contact follows the schedule
    (stance where g ≥ −d, swing where g ≤ d). NaN if there are no such ticks."""
    stance, swing = enforced_phases(g, bound)
    judged = stance | swing
    if not judged.any():
        return float("nan")
    ok = (stance & contact) | (swing & ~contact)
    return float(ok[judged].mean())


def gait_analysis(tele: dict, gait: GaitSpec, mask: np.ndarray | None = None,
                  nominal_orientation=LEVEL) -> dict:
    """Stance time per leg, where it falls in the desirable range and the share of ticks in contact,
    contact-schedule agreement, pitch and the largest tilt (in the mode's frame: ``nominal_orientation``
    wxyz, the manifest's, reads 0) and forward-speed tracking over the ticks in ``mask``."""
    n = len(tele["t"])
    mask = np.ones(n, bool) if mask is None else mask
    t = tele["t"][mask, 0]
    c = contacts(tele)[mask]
    cmd = tele["command"][mask]
    lo, hi = desirable_stance_range(gait, np.median(cmd, axis=0) if len(cmd) else np.zeros(3))
    legs = {}
    for i, (leg, d) in enumerate(zip(LEG_NAMES, stance_durations(c, t))):
        mean = float(d.mean()) if len(d) else None
        legs[leg] = {"stances": int(len(d)), "stance_time_s": mean,
                     "percent_of_range": float(percent_of_range(mean, (lo, hi))) if mean is not None else None,
                     "contact_share": float(c[:, i].mean()) if len(c) else None}
    g = effective_g(tele)[mask]
    vel = tele["vel_true"][mask] if not np.all(np.isnan(tele["vel_true"])) else tele["vel_est"][mask]
    err = vel[:, 0] - cmd[:, 0]
    q_mode = in_nominal_frame(tele["quat"][mask], nominal_orientation)
    p = pitch(q_mode)
    tilt = np.degrees(np.arccos(np.clip(quat_to_rot(q_mode)[..., 2, 2], -1.0, 1.0)))  # the mode's up from world up
    _, offsets, _ = GaitClock(gait).timing((np.median(cmd, axis=0) if len(cmd) else np.zeros(3)).reshape(1, 3))
    order = clock_footfall_order(offsets[0])
    return {
        "desirable_stance_range_s": [lo, hi], "legs": legs,
        "footfall": {"clock_order": list(order), "agreement": footfall_agreement(c, t, order)},
        "schedule_agreement": schedule_agreement(c, g, gait.gait_bound) if np.isfinite(g).all() else None,
        "pitch_deg": {"mean": float(np.degrees(p.mean())), "std": float(np.degrees(p.std()))},
        "tilt_deg": {"max": float(tilt.max()) if len(tilt) else None},
        "forward_speed": {"command_mean": float(cmd[:, 0].mean()), "mean": float(np.nanmean(vel[:, 0])),
                          "rmse": float(np.sqrt(np.nanmean(err ** 2)))},
        "yaw_rate_command_abs_mean": float(np.abs(cmd[:, 2]).mean()) if len(cmd) else None,
    }


def _spans(t: np.ndarray, on: np.ndarray) -> list[tuple[float, float]]:
    """(start, width) [s] of each run of ``on`` (n,) samples at times ``t`` (n,), a sample holding
    until the next one's time (the last one's for the last)."""
    edges = np.diff(np.concatenate(([0], on.astype(np.int8), [0])))
    start, stop = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    end = np.append(t[1:], t[-1])[stop - 1] if len(t) else t
    return list(zip(t[start].tolist(), (end - t[start]).tolist()))


@drawn_alone
def plot_contacts_and_pitch(tele: dict, gait: GaitSpec, path, title: str = "", nominal_orientation=LEVEL,
                            contact_source: str = "truth") -> None:
    """The paper's gait figure: per-leg contact bars over the gait schedule, pitch (the mode's
    frame, as ``gait_analysis``) below; ``contact_source``: 'truth' (the simulator's) or
    'estimate' (the robot's estimator's, as the paper's figures show, where logged)."""
    plt = pyplot()

    t = tele["t"][:, 0] - tele["t"][0, 0]
    c = foot_contacts(tele, prefer=contact_source)
    g = effective_g(tele)
    fig, (ax, axp) = plt.subplots(2, 1, figsize=(9, 4.5), sharex=True, gridspec_kw={"height_ratios": [2, 1]})
    for i, leg in enumerate(LEG_NAMES):
        y = 3 - i
        sched = enforced_phases(np.nan_to_num(g[:, i], nan=-2.0), gait.gait_bound)[0]
        ax.broken_barh(_spans(t, sched), (y - 0.4, 0.8), color="0.85", lw=0)
        ax.broken_barh(_spans(t, c[:, i]), (y - 0.25, 0.5), color="tab:blue", lw=0)
    ax.set_yticks(range(4), LEG_NAMES[::-1])
    ax.set_title(title or "contacts (blue) over the enforced stance window (grey)")
    axp.plot(t, np.degrees(pitch(in_nominal_frame(tele["quat"], nominal_orientation))), color="tab:red", lw=1)
    axp.set_ylabel("pitch [deg]")
    axp.set_xlabel("time [s]")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
