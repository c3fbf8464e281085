"""The motor drivers' own figures from their replies' torque (``hound-eval sysid``).

Each reply carries the torque the driver exerted (p, v, τ: motor space), under the command it
held when the reply was packed: the previous exchange's. A driver runs τ = s_kp·kp (p* − θ) +
s_kd·kd (v* − ω) + t_ff, clamped to its torque limit, so per motor:

- the effective gains (s_kp, s_kd: ``kp_scale``, ``kd_scale``) are a linear least squares of
  τ − t_ff on kp (p* − θ) and kd (v* − ω) over the replies that were not clamped;
- the torque limit is where the replies' |τ| stays while the law asks for more (only a log that
  saturates a motor tells it);
- the torque–speed bound is how that limit falls with the motor's speed in the torque's
  direction (back EMF): only a log that saturates a motor over a span of speeds tells it.

Walking and standing logs tell these as well as hung-up ones: the law holds whatever the feet do.
A reply's (θ, ω, τ) are taken as one sample (the simulated drivers pack them so:
``HoundPhysics.sampled_torque``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hound_deploy import robot

MIN_REPLIES = 200
"""Unclamped replies a motor needs for its gains."""
MIN_SATURATED = 20
"""Clamped replies a motor needs for its torque limit."""
SATURATION_SIGMAS = 4.0
"""A reply is clamped when the law asks for more than its |τ| by this many residual deviations."""
GAIN_SPREAD = 0.15
"""A gain scale is identified when its 95 % half-width is at most this."""
TORQUE_SPEED_SPAN = 2.0
"""rad/s of motor speed the clamped replies must span for the torque–speed slope."""
ITERATIONS = 4
PLATEAU_STEPS = 3
"""Replies within this many torque steps of the largest |τ| are left out of the first fit when
there are ``MIN_SATURATED`` of them (a limit's plateau would bend the gains)."""
"""Rounds of fit → find the clamped replies → fit again without them."""


@dataclass
class Figure:
    """One identified (or not) figure of ``hound-eval sysid``."""

    value: float
    half_width: float  # 95 % interval half-width, same unit
    identified: bool
    why: str = ""

    def to_dict(self) -> dict:
        """JSON's fields (a value the logs did not bound is null)."""
        return {k: (None if isinstance(v, float) and not np.isfinite(v) else v) for k, v in vars(self).items()}


@dataclass
class MotorFit:
    """One motor's figures (``kp_scale``, ``kd_scale``, ``torque_limit``) and its clamped replies."""

    figures: dict[str, Figure]
    torque_speed: dict | None  # {"stall_nm", "slope_nm_per_rad_s", "half_width"} where told
    replies: int
    clamped: int


def fit_motor(command: np.ndarray, reply: np.ndarray, t_range: tuple[float, float], step: float) -> MotorFit:
    """One motor's driver figures from its held commands (K, 5: p, v, kp, kd, t) and the replies
    to the next ones (K, 3: p, v, τ); ``t_range`` its CAN torque range [N·m], ``step`` the
    replies' torque resolution [N·m]."""
    ok = np.isfinite(command).all(1) & np.isfinite(reply).all(1)
    (p, v, kp, kd, t), (theta, omega, tau) = command[ok].T, reply[ok].T
    x = np.stack([kp * (p - theta), kd * (v - omega)], axis=1)  # (K, 2)
    y = tau - t
    top = np.abs(tau).max() if len(tau) else 0.0
    plateau = np.abs(tau) >= top - PLATEAU_STEPS * step  # a limit clamps many replies to one |τ|
    clamped = plateau if plateau.sum() >= MIN_SATURATED else np.zeros(len(y), bool)  # the first fit without them
    coef, half = np.full(2, np.nan), np.full(2, np.inf)
    for _ in range(ITERATIONS):
        free = ~clamped
        if free.sum() < MIN_REPLIES:
            break
        coef, *_ = np.linalg.lstsq(x[free], y[free], rcond=None)
        resid = y[free] - x[free] @ coef
        sd = max(float(resid.std()), step)
        demand = x @ coef + t
        new = (np.abs(demand) > np.abs(tau) + SATURATION_SIGMAS * sd) & (np.sign(demand) == np.sign(tau))
        dof = max(1, free.sum() - 2)
        cov = (resid @ resid / dof) * np.linalg.pinv(x[free].T @ x[free])
        half = 1.96 * np.sqrt(np.clip(np.diag(cov), 0.0, None))
        if (new == clamped).all():
            break
        clamped = new
    figures = {}
    for n, name in enumerate(("kp_scale", "kd_scale")):
        if (~clamped).sum() < MIN_REPLIES:
            figures[name] = Figure(float("nan"), float("inf"), False,
                                         f"{int((~clamped).sum())} unclamped replies, fewer than {MIN_REPLIES}")
        elif half[n] > GAIN_SPREAD:
            figures[name] = Figure(float(coef[n]), float(half[n]), False,
                                         f"its 95 % interval ±{half[n]:.3g} is wide: the log hardly moves the motor")
        else:
            figures[name] = Figure(float(coef[n]), float(half[n]), True)
    magnitude = np.abs(tau[clamped])
    speed = omega[clamped] * np.sign(tau[clamped])  # along the torque: back EMF lowers the limit
    torque_speed = None
    if clamped.sum() >= MIN_SATURATED:
        figures["torque_limit"] = Figure(float(np.median(magnitude)),
                                               float(1.96 * magnitude.std() / np.sqrt(len(magnitude)) + step), True)
        if np.ptp(speed) >= TORQUE_SPEED_SPAN:
            a = np.stack([np.ones_like(speed), -speed], axis=1)
            (stall, slope), *_ = np.linalg.lstsq(a, magnitude, rcond=None)
            r = magnitude - a @ [stall, slope]
            cov = (r @ r / max(1, len(r) - 2)) * np.linalg.pinv(a.T @ a)
            torque_speed = {"stall_nm": float(stall), "slope_nm_per_rad_s": float(slope),
                            "half_width": float(max(1.96 * np.sqrt(max(cov[1, 1], 0.0)), step / np.ptp(speed)))}
    else:
        figures["torque_limit"] = Figure(float("inf"), float("inf"), False,
                                               f"never clamped (the replies' |τ| at most {float(top):.3g} N·m, the CAN range "
                                               f"{t_range[0]:g}…{t_range[1]:g} N·m)")
    return MotorFit(figures, torque_speed, int(len(y)), int(clamped.sum()))


def fit_drivers(logs: list, t_min: np.ndarray, t_max: np.ndarray, steps: np.ndarray) -> dict[str, MotorFit]:
    """Every motor's figures from the exchanges of ``logs`` (each with ``command`` (K, 12, 5) and
    ``reply`` (K, 12, 3) in motor space: ``sysid.Exchanges``); ``t_min``/``t_max``/``steps`` (12,)
    the CAN torque range and resolution [N·m]. Exchange k's replies answer under exchange k−1's
    command (paired within each log)."""
    command = np.concatenate([ex.command[:-1] for ex in logs])
    reply = np.concatenate([ex.reply[1:] for ex in logs])
    return {joint: fit_motor(command[:, i], reply[:, i], (float(t_min[i]), float(t_max[i])), float(steps[i]))
            for i, joint in enumerate(robot.JOINT_NAMES)}


KEPT = {"kp_scale": "1 (as commanded)", "kd_scale": "1 (as commanded)", "torque_limit": "the CAN range"}
"""What a figure the logs do not tell stays at."""


def not_identified(fits: dict[str, MotorFit]) -> list[str]:
    """One line per figure the logs did not tell for some motors, each motor with its reason."""
    lines = []
    for name, kept in KEPT.items():
        bad = [f"{joint}: {fit.figures[name].why}" for joint, fit in fits.items() if not fit.figures[name].identified]
        if bad:
            lines.append(f"{name} kept at {kept} for {len(bad)} motors: " + "; ".join(bad))
    untold = [joint for joint, fit in fits.items() if fit.torque_speed is None]
    if untold:
        lines.append(f"torque-speed bound of {', '.join(untold)}: it needs replies clamped over {TORQUE_SPEED_SPAN:g} "
                     "rad/s of speed (a told one is in sysid.json; the simulated drivers have no such bound)")
    return lines
