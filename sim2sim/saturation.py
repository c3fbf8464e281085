"""How close the motors run to their operating region: the torque–speed saturation figures.

A policy that cannot go faster is held back either by its training or by its motors. The motors'
side is measured here from motor-space samples (torque τ_m [N·m], speed ω_m [rad/s], (n, 12) in
``JOINT_NAMES`` order) against ``sim2sim.models.MotorRegion`` and the drivers' torque range: per
joint kind, the share of samples at the current limit (|τ_m| = τ_peak or the drivers' range) and at
the voltage limit (back-EMF: the speed-limited edge), and how much of the region the samples use
(the 99th percentile of |ω_m| over the no-load speed V_bus k_v, of |τ_m| over τ_peak). Per commanded
speed, those figures show whether a faster command would meet the region's edge; the figure draws
each kind's samples on the region.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hound_deploy.robot import JOINT_KINDS, KIND_MASKS
from sim2sim.models import MotorRegion
from sim2sim.plotting import drawn_alone, pyplot

USE_PERCENTILE = 99.0
"""The percentile of |ω_m| and |τ_m| that says how much of the region a run uses (the largest
samples are single impacts)."""


def at_limits(tau: np.ndarray, omega: np.ndarray, region: MotorRegion,
              t_range: tuple[np.ndarray, np.ndarray] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Motor torques τ (..., 12) at speeds ω at the current limit (|τ| = τ_peak, or the drivers'
    torque range ``t_range`` (lo, hi) (12,)) and at the voltage limit, as bool arrays (..., 12)."""
    current, voltage = region.saturation(tau, omega)
    if t_range is not None:
        current = current | (tau >= t_range[1] - 1e-6) | (tau <= t_range[0] + 1e-6)
    return current, voltage


def saturation_figures(tau: np.ndarray, omega: np.ndarray, region: MotorRegion,
                       t_range: tuple[np.ndarray, np.ndarray] | None = None) -> dict:
    """Per joint kind: ``current_limit_share`` and ``voltage_limit_share`` of the samples (n, 12)
    at those edges (any motor of the kind), ``speed_use`` and ``torque_use`` (``USE_PERCENTILE`` of
    |ω_m| / no-load speed, of |τ_m| / τ_peak), ``peak_speed`` [rad/s] and ``no_load_speed``.
    ``t_range``: the drivers' torque range (lo, hi) (12,), a current limit too. Needs n ≥ 1."""
    if len(tau) == 0:
        raise ValueError("saturation figures need at least one sample")
    current, voltage = at_limits(tau, omega, region, t_range)
    no_load = region.v_bus * np.asarray(region.k_v, float)
    out = {}
    for k, kind in enumerate(JOINT_KINDS):
        m = KIND_MASKS[kind]
        speed = np.abs(omega[:, m])
        out[kind] = {
            "current_limit_share": float(current[:, m].any(axis=1).mean()),
            "voltage_limit_share": float(voltage[:, m].any(axis=1).mean()),
            "speed_use": float(np.percentile(speed, USE_PERCENTILE) / no_load[k]),
            "torque_use": float(np.percentile(np.abs(tau[:, m]), USE_PERCENTILE) / region.tau_peak[k]),
            "peak_speed": float(speed.max()),
            "no_load_speed": float(no_load[k]),
        }
    return out


@drawn_alone
def plot_saturation(samples: dict[str, tuple[np.ndarray, np.ndarray]], region: MotorRegion, path: str | Path,
                    title: str = "") -> None:
    """One panel per joint kind: the motor-space samples (ω_m, τ_m) of each labelled set
    (``samples``: label → (τ (n, 12), ω (n, 12))) on the region's edges."""
    plt = pyplot()

    fig, axes = plt.subplots(1, len(JOINT_KINDS), figsize=(4.2 * len(JOINT_KINDS), 3.8))
    for k, (ax, kind) in enumerate(zip(axes, JOINT_KINDS)):
        m = KIND_MASKS[kind]
        reach = region.v_bus * region.k_v[k] * 1.15
        w = np.linspace(-reach, reach, 241)
        lo, hi = region.bounds(np.repeat(w[:, None], 12, axis=1))
        i = int(np.flatnonzero(m)[0])
        ax.fill_between(w, lo[:, i], hi[:, i], color="0.92", label="operating region")
        ax.plot(w, hi[:, i], "k-", lw=0.8)
        ax.plot(w, lo[:, i], "k-", lw=0.8)
        for label, (tau, omega) in samples.items():
            ax.scatter(omega[:, m].ravel(), tau[:, m].ravel(), s=1.5, alpha=0.35, label=label, rasterized=True)
        ax.set_title(f"{kind} motors")
        ax.set_xlabel("motor speed ω_m [rad/s]")
        ax.set_xlim(-reach, reach)
        ax.set_ylim(-1.1 * region.tau_peak[k], 1.1 * region.tau_peak[k])
    axes[0].set_ylabel("motor torque τ_m [N·m]")
    axes[-1].legend(loc="lower left", fontsize=7, markerscale=6)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
