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
contact prior from ``hound_deploy.gait.GaitState``. No torch here.
"""

from hound_deploy.errors import HoundInputError
from hound_deploy.estimation.base import (Estimate, Estimator, InputCheck, LegMeasurement, NaiveEstimator,
                                          LegOdometry, check_inputs)
from hound_deploy.estimation.config import (ContactConfig, EstimatorConfig, EstimatorConfigError, InputConfig,
                                            KalmanConfig)
from hound_deploy.estimation.contact import ContactEstimate, ContactEstimator, leg_trust
from hound_deploy.estimation.linear_kf import STATE_LAYOUT, LinearKalmanEstimator

ESTIMATORS = {LinearKalmanEstimator.name: LinearKalmanEstimator, NaiveEstimator.name: NaiveEstimator}
"""Estimators by name (for CLIs and reports)."""


def default_estimator(config: "EstimatorConfig | str | None" = None, name: str = "linear_kf") -> Estimator:
    """The estimator the robot loop runs: the linear KF with the default config, or with a config
    (``EstimatorConfig`` or a TOML path); ``name`` picks another from ``ESTIMATORS``."""
    if name not in ESTIMATORS:
        raise HoundInputError(f"unknown estimator {name!r}; known: {sorted(ESTIMATORS)}")
    if config is not None and not isinstance(config, EstimatorConfig):
        config = EstimatorConfig.from_toml(config)
    return ESTIMATORS[name](config)


def loop_estimator(own_process: bool = False, start_timeout: float | None = None) -> Estimator:
    """The estimator ``hound-deploy`` runs: the default one in a process of its own
    (``ProcessEstimator``, started here, waiting up to ``start_timeout`` [s] for it; one reading
    behind), or to run inside the tick."""
    if own_process:
        from hound_deploy.estimation.process import ProcessEstimator

        kw = {} if start_timeout is None else {"start_timeout": start_timeout}
        return ProcessEstimator(**kw).start()
    return default_estimator()


__all__ = [
    "ESTIMATORS", "STATE_LAYOUT", "default_estimator", "loop_estimator", "ContactConfig", "ContactEstimate", "ContactEstimator",
    "Estimate", "Estimator",
    "EstimatorConfig", "EstimatorConfigError", "InputCheck", "InputConfig", "KalmanConfig", "LegMeasurement",
    "LinearKalmanEstimator", "NaiveEstimator", "LegOdometry", "check_inputs", "leg_trust",
]
