"""The robot's hardware config against what a policy's training assumed (``TrainingContract``).

A policy trained through one transmission (hip→knee coupling, motor signs) commands another robot
wrongly in every joint it couples; ``mismatches`` names each difference with both values, so
``hound-deploy`` can refuse the bundle (or, with ``--accept-mismatch``, log it as a warning).
"""

from __future__ import annotations

import numpy as np

from hound_deploy.robot import JOINT_NAMES
from hound_deploy.training_contract import TrainingContract
from hw.config import TransmissionConfig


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
