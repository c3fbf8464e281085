"""The compiled estimator kernels against independent formulations: filterpy's KalmanFilter for
the filter's equations, the leg-odometry formula written out with numpy, the damped 12×12 force
solve for all legs at once."""

import numpy as np
import pytest
from filterpy.kalman import KalmanFilter

from hound_deploy import robot
from hound_deploy.estimation import kernels
from hound_deploy.estimation.linear_kf import DIM_U, DIM_X, DIM_Z, _measurement_matrix
from hound_deploy.kinematics import Kinematics
from tests.estimation.helpers import expm_so3, skew


@pytest.fixture(scope="module")
def kin():
    return Kinematics()


def test_predict_and_update_are_filterpys():
    """Random states, covariances, process and measurement noise, the estimator's structure of F,
    B and H: the kernels' prediction and update equal filterpy's (Joseph form) to 1e-12."""
    rng = np.random.default_rng(0)
    H = _measurement_matrix()
    for _ in range(20):
        a = rng.normal(size=(DIM_X, DIM_X))
        P = a @ a.T + 0.1 * np.eye(DIM_X)
        F = np.eye(DIM_X)
        F[0:3, 3:6] = 0.01 * np.eye(3)
        F[0:6, 18:21] = rng.normal(size=(6, 3)) * 1e-3
        B = np.zeros((DIM_X, DIM_U))
        B[0:3, 0:3], B[3:6, 0:3], B[6:18, 3:15] = 5e-5 * np.eye(3), 0.01 * np.eye(3), 0.01 * np.eye(12)
        x, u, z = rng.normal(size=(DIM_X, 1)), rng.normal(size=(DIM_U, 1)), rng.normal(size=(DIM_Z, 1))
        Q, R = np.diag(rng.uniform(1e-6, 1e-2, DIM_X)), np.diag(rng.uniform(1e-3, 10.0, DIM_Z))
        kf = KalmanFilter(DIM_X, DIM_Z, DIM_U)
        kf.x, kf.P, kf.F, kf.B, kf.Q, kf.R, kf.H = x.copy(), P.copy(), F, B, Q, R, H
        kf.predict(u=u)
        xp, Pp = kernels.predict(x, P, F, B, u, Q)
        np.testing.assert_allclose(xp, kf.x, rtol=0, atol=1e-12)
        np.testing.assert_allclose(Pp, kf.P, rtol=0, atol=1e-12 * np.abs(kf.P).max())
        kf.update(z)
        xu, Pu = kernels.update(xp, Pp, H, z, R)
        np.testing.assert_allclose(xu, kf.x, rtol=0, atol=1e-12 * np.abs(kf.x).max())
        np.testing.assert_allclose(Pu, kf.P, rtol=0, atol=1e-12 * np.abs(kf.P).max())
        np.testing.assert_allclose(Pu, Pu.T, rtol=0, atol=1e-14 * np.abs(Pu).max())


def test_leg_odometry_is_the_formula(kin):
    """v_i = −R (J_i q̇ + ω × (r_i + c) + (J_ω,i q̇) × c), c = −ρ Rᵀ e_z, the centre rolling at
    −R ((J_ω,i q̇ + ω) × c), and foot heights above the lowest, at random poses."""
    rng = np.random.default_rng(1)
    rho = robot.FOOT_RADIUS
    for _ in range(10):
        q = robot.NOMINAL_POSE + rng.uniform(-0.3, 0.3, 12)
        dq, w = rng.normal(0, 3, 12), rng.normal(0, 1, 3)
        rot = expm_so3(rng.normal(0, 0.3, 3))
        pos, jac = kin.foot_frame_kinematics_body(q)
        legs = kernels.leg_odometry(pos, jac, dq, rot, w, rho)
        c = -rho * rot.T @ np.array([0.0, 0.0, 1.0])
        for i in range(4):
            jv, jw = jac[i, :3] @ dq, jac[i, 3:] @ dq
            np.testing.assert_allclose(legs[i, 0:3], rot @ pos[i], atol=1e-13)
            np.testing.assert_allclose(legs[i, 3:6], -rot @ (jv + skew(w) @ (pos[i] + c) + skew(jw) @ c), atol=1e-12)
            np.testing.assert_allclose(legs[i, 6:9], -rot @ (skew(jw + w) @ c), atol=1e-12)
        z = legs[:, 2]
        np.testing.assert_allclose(legs[:, 9], z - z.min(), atol=1e-15)


def test_contact_forces_are_the_damped_solve_for_all_legs(kin):
    """The per-leg 3×3 solves equal the damped pseudo-inverse over the stacked 12×12 Jacobian,
    f = −(J Jᵀ + λ² I)⁻¹ J τ, its world z; the fusion's flags follow its probabilities."""
    from hound_deploy.estimation.contact import ContactEstimator

    rng = np.random.default_rng(2)
    c = ContactEstimator()
    lam2 = c.config.jacobian_damping ** 2
    for _ in range(10):
        q = robot.NOMINAL_POSE + rng.uniform(-0.3, 0.3, 12)
        tau, rot = rng.normal(0, 30, 12), expm_so3(rng.normal(0, 0.3, 3))
        jac = kin.foot_frame_kinematics_body(q)[1][:, :3]
        j = jac.reshape(12, 12)
        f = -np.linalg.solve(j @ j.T + lam2 * np.eye(12), j @ tau).reshape(4, 3)
        was = rng.uniform(size=4) < 0.5
        values, flags = kernels.contact_fusion(jac, tau, rot[2], rng.uniform(0, 0.1, 4), rng.uniform(-1, 1, 4), was,
                                               rng.uniform(0, 1, 4), 0.01, c._fusion, lam2)
        np.testing.assert_allclose(values[2], f @ rot[2], rtol=1e-10, atol=1e-9)
        p_on, p_off = c.config.probability_on, c.config.probability_off
        np.testing.assert_array_equal(flags[0], np.where(was, values[0] > p_off, values[0] >= p_on))
        np.testing.assert_array_equal(flags[1], flags[0] & ~was)
        np.testing.assert_array_equal(flags[2], was & ~flags[0])


def test_a_corrupt_covariance_resets_the_filter_instead_of_raising(kin):
    """A covariance that is no longer positive definite (the update's S cannot be factored): the
    tick's estimate is invalid and says the filter was reset; the next tick is valid again."""
    from hound_deploy.estimation import LinearKalmanEstimator
    from tests.estimation.helpers import standing_reading

    est = LinearKalmanEstimator(kinematics=kin)
    for k in range(5):
        est.update(standing_reading(kin, stamp=0.01 * k), 0.01)
    est.kf.P = np.eye(DIM_X)
    est.kf.P[0:3, 0:3] = -10.0 * np.eye(3)  # the base position's variance negative
    e = est.update(standing_reading(kin, stamp=0.05), 0.01)
    assert not e.valid and "filter reset" in e.reason
    assert est.update(standing_reading(kin, stamp=0.06), 0.01).valid
