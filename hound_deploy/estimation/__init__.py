"""Proprioceptive state estimation: base velocity, height and foot contacts from joint encoders,
joint torques and the IMU (no foot sensors, no vision).

- ``Estimator`` / ``Estimate`` (``base``): the interface every estimator implements;
- ``LegOdometry`` (``base``): per-reading leg kinematics, the stance velocity at a rolling foot's
  contact point, the gyro aligned to the joint readings;
- ``LinearKalmanEstimator`` (``linear_kf``): the MIT Cheetah linear KF on filterpy;
- ``NaiveEstimator`` (``base``): the baseline, mean of the stance legs' velocities, no filter;
- ``ContactEstimator`` (``contact``): gait prior + joint-torque force + foot height, hysteresis;
- ``EstimatorConfig`` (``config``): every noise value and threshold, TOML-loadable.

Kinematics come from ``hound_deploy.kinematics.Kinematics`` (the one Pinocchio adapter); the
contact prior from ``hound_deploy.gait.GaitState``. No torch here. The filters (and with them
scipy and filterpy, which imports scipy.stats: seconds on a slow computer) are imported on first
use, so a loop whose estimator runs in its own process never imports them.
"""

import importlib

from hound_deploy.errors import HoundInputError
from hound_deploy.estimation.base import (Estimate, Estimator, InputCheck, LegMeasurement, NaiveEstimator,
                                          LegOdometry, check_inputs)
from hound_deploy.estimation.config import (ContactConfig, EstimatorConfig, EstimatorConfigError, InputConfig,
                                            KalmanConfig)

ESTIMATOR_CLASSES = {"linear_kf": "linear_kf.LinearKalmanEstimator", "naive": "base.NaiveEstimator"}
"""Estimators by name (each class's ``name``): module.class in this package, imported on use."""
_LAZY = {"LinearKalmanEstimator": "linear_kf", "STATE_LAYOUT": "linear_kf", "ContactEstimate": "contact",
         "ContactEstimator": "contact", "leg_trust": "contact"}
"""Names of this package imported from their module on first use."""


def __getattr__(name: str):
    if name in _LAZY:
        return getattr(importlib.import_module(f"{__name__}.{_LAZY[name]}"), name)
    if name == "ESTIMATORS":
        return {n: estimator_class(n) for n in ESTIMATOR_CLASSES}
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def estimator_class(name: str) -> type[Estimator]:
    """The estimator class called ``name`` (``ESTIMATOR_CLASSES``; ``ESTIMATORS`` has them all)."""
    if name not in ESTIMATOR_CLASSES:
        raise HoundInputError(f"unknown estimator {name!r}; known: {sorted(ESTIMATOR_CLASSES)}")
    module, cls = ESTIMATOR_CLASSES[name].rsplit(".", 1)
    return getattr(importlib.import_module(f"{__name__}.{module}"), cls)


def default_estimator(config: "EstimatorConfig | str | None" = None, name: str = "linear_kf") -> Estimator:
    """The estimator the robot loop runs: the linear KF with the default config, or with a config
    (``EstimatorConfig`` or a TOML path); ``name`` picks another from ``ESTIMATOR_CLASSES``."""
    cls = estimator_class(name)
    if config is not None and not isinstance(config, EstimatorConfig):
        config = EstimatorConfig.from_toml(config)
    return cls(config)


def loop_estimator(own_process: bool = False, start_timeout: float | None = None) -> Estimator:
    """The estimator ``hound-deploy`` runs: the default one in a process of its own
    (``ProcessEstimator``, launched here; its ``ready`` waits up to ``start_timeout`` [s] for it;
    one reading behind), or to run inside the tick. Call ``ready()`` before the first reading."""
    if own_process:
        from hound_deploy.estimation.process import ProcessEstimator

        kw = {} if start_timeout is None else {"start_timeout": start_timeout}
        return ProcessEstimator(**kw).launch()
    return default_estimator()


__all__ = [
    "ESTIMATORS", "ESTIMATOR_CLASSES", "STATE_LAYOUT", "default_estimator", "estimator_class", "loop_estimator",
    "ContactConfig", "ContactEstimate", "ContactEstimator", "Estimate", "Estimator", "EstimatorConfig",
    "EstimatorConfigError", "InputCheck", "InputConfig", "KalmanConfig", "LegMeasurement", "LinearKalmanEstimator",
    "NaiveEstimator", "LegOdometry", "check_inputs", "leg_trust",
]
