"""Rewards of the paper: relaxed log barrier B (eq. 1), R_barrier (eq. 2), R_standard.

All functions are batched over n environments (numpy, float64).
"""

from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np

from hound_deploy.constraints import element_bounds
from hound_deploy.errors import HoundInputError


def relaxed_log_barrier(z: np.ndarray, delta: float | np.ndarray) -> np.ndarray:
    """B(z; δ) of eq. (1): log z for z > δ, else log δ − ½[((z − 2δ)/δ)² − 1] (finite for all z)."""
    z = np.asarray(z, dtype=float)
    delta = np.asarray(delta, dtype=float)
    quad = np.log(delta) - 0.5 * (((z - 2.0 * delta) / delta) ** 2 - 1.0)
    return np.where(z > delta, np.log(np.maximum(z, delta)), quad)


def _bounds(term, width: int, speed: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(lower, upper) (k,), or (n, k) where the term has ``fast`` bounds and ``speed`` (n,) is given."""
    try:
        return element_bounds(term.lower, term.upper, term.fast, width, speed)
    except HoundInputError as e:
        raise HoundInputError(f"barrier {term.name!r}: {e}") from None


def barrier_reward(values: Mapping[str, np.ndarray], table: Sequence, active: Mapping[str, np.ndarray] | None = None,
                   speed: np.ndarray | None = None):
    """R_barrier of eq. (2) over a table of BarrierTerm rows.

    values: {name: (n, k)} constraint variables C_k; every element is one constraint, weighted α.
    active: optional {name: (n, k) bool} — elements outside it contribute 0 (e.g. biped's lifted legs).
    speed: forward commands v_x^cmd (n,) [m/s] for rows with ``fast`` bounds.
    Returns (total (n,), per-term {name: (n,)} barrier sums, per-term {name: (n,)} violation fraction).
    """
    total = None
    terms: dict[str, np.ndarray] = {}
    violations: dict[str, np.ndarray] = {}
    for t in table:
        c = np.asarray(values[t.name], dtype=float)
        c = c.reshape(len(c), -1)
        lo, hi = _bounds(t, c.shape[1], speed)
        b = relaxed_log_barrier(c - lo, t.delta) + relaxed_log_barrier(hi - c, t.delta)
        viol = (c < lo) | (c > hi)
        if active is not None and t.name in active:
            m = np.broadcast_to(active[t.name], c.shape)
            b = np.where(m, b, 0.0)
            viol = viol & m
        r = t.alpha * b.sum(axis=1)
        terms[t.name] = r
        violations[t.name] = viol.mean(axis=1)
        total = r if total is None else total + r
    if total is None:
        n = len(next(iter(values.values()))) if values else 0
        total = np.zeros(n)
    return total, terms, violations


def standard_reward(cfg, *, vel_err_xy_sq, yaw_err_sq, foot_slip, torque_sq, action_smooth_sq,
                    orientation_sq, height_diff_sq, foot_pos_sq, air_time=None):
    """R_standard = r_pos · exp(exp_scale · r_neg) with r_pos tracking terms and r_neg ≤ 0 penalties.

    All inputs (n,) non-negative squared errors / magnitudes; cfg: StandardRewardConfig.
    Returns (reward (n,), r_pos (n,), r_neg (n,)).
    """
    r_pos = (cfg.lin_vel_tracking * np.exp(-vel_err_xy_sq / cfg.tracking_sigma)
             + cfg.ang_vel_tracking * np.exp(-yaw_err_sq / cfg.tracking_sigma))
    if air_time is not None and cfg.air_time:
        r_pos = r_pos + cfg.air_time * air_time
    r_neg = -(cfg.foot_slip * foot_slip + cfg.torque * torque_sq + cfg.action_smoothness * action_smooth_sq
              + cfg.orientation * orientation_sq + cfg.height_difference * height_diff_sq
              + cfg.foot_position * foot_pos_sq)
    return r_pos * np.exp(cfg.exp_scale * r_neg), r_pos, r_neg
