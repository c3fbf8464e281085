"""The robot's hardware config against what a policy's training assumed (``TrainingContract``)
and against the gains a bundle asks for.

A policy trained through one transmission (hip→knee coupling, motor signs) commands another robot
wrongly in every joint it couples; ``mismatches`` names each difference with both values, so
``hound-deploy`` can refuse the bundle (or, with ``--accept-mismatch``, log it as a warning).
"""

from __future__ import annotations

import numpy as np

from hound_deploy.robot import JOINT_NAMES
from hound_deploy.training_contract import TrainingContract
from hw.config import HardwareConfig, TransmissionConfig
from hw.transmission import Transmission


def mismatches(training: TrainingContract, transmission: TransmissionConfig) -> list[str]:
    """One line per difference between the trained and the configured transmission."""
    out = []
    trained, config = np.asarray(training.coupling, float), np.asarray(transmission.coupling, float)
    if trained.shape != config.shape or not np.allclose(trained, config):
        out.append(f"transmission coupling: the bundle was trained with {trained.tolist()}, the config has "
                   f"{config.tolist()}")
    sign_t, sign_c = np.asarray(training.sign, float), np.asarray(transmission.sign, float)
    differ = [JOINT_NAMES[i] for i in np.flatnonzero(sign_t != sign_c)]
    if differ:
        out.append(f"transmission sign of {', '.join(differ)}: the bundle was trained with "
                   f"{sign_t[np.flatnonzero(sign_t != sign_c)].tolist()}, the config has "
                   f"{sign_c[np.flatnonzero(sign_t != sign_c)].tolist()}")
    return out


def gains_beyond_range(kp: np.ndarray, kd: np.ndarray, config: HardwareConfig) -> list[str]:
    """One line per gain (joint kp, kd (12,)) that the drivers' frame cannot carry once turned to
    motor gains (the encoder would clamp it on every frame): joint, asked and carried values."""
    tr = Transmission(config.transmission)
    out = []
    for name, joint_gains, hi in (("kp", kp, [r.kp_max for r in config.ranges]),
                                  ("kd", kd, [r.kd_max for r in config.ranges])):
        motor = tr.gains_to_motor(joint_gains)
        for i in np.flatnonzero(motor > np.asarray(hi) + 1e-9):
            out.append(f"{JOINT_NAMES[i]} {name} {joint_gains[i]:g} needs {motor[i]:g} at the motor, beyond the "
                       f"frame's {hi[i]:g}: the drivers get {hi[i]:g}")
    return out
