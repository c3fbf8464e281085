"""The estimators' per-tick arithmetic, compiled (numba): one call per part instead of dozens of
numpy calls on 3- and 4-vectors, whose Python overhead was most of an update.

- ``leg_odometry``: a reading's leg kinematics in world axes (``base.LegOdometry.measure``);
- ``contact_fusion``: the feet's ground reactions and the cues' fusion (``contact.ContactEstimator``);
- ``leg_trust``: the trust in each leg's kinematics (``contact.leg_trust``);
- ``kf_measurement_tick``: the KF's slip gate, noise inflation, prediction, measurement and update
  (``linear_kf.LinearKalmanEstimator.update``), with ``predict`` / ``update`` the filter's own
  equations, as filterpy's ``KalmanFilter`` computes them (tested equal to it).

Shapes and frames are the callers'; every function returns new arrays (an ``Estimate`` keeps
them) and writes only where it says. Compiled on first use and cached next to this file
(``cache=True``): the first process after an install spends a few seconds here.
"""

from __future__ import annotations

import numpy as np
from numba import njit

N_LEGS = 4
FUSION_PARAMS = 12
"""Length of ``contact_fusion``'s ``params``: f_on, f_off, 1/force_width, w_force, h_mid, k_height,
w_height, 1/prior_saturation, w_prior, bias, p_on, p_off."""
KF_PARAMS = 7
"""Length of ``kf_measurement_tick``'s ``params``: dt [s], slip_gate [m/s], untrusted_scale,
q_foot (the foot's process variance per tick), sensor_position (< 0: the position rows keep their
noise), sensor_foot_height, foot_ground (the foot centre's height in stance [m])."""


@njit(cache=True)
def _clip1(e: float) -> float:
    return -1.0 if e < -1.0 else 1.0 if e > 1.0 else e


@njit(cache=True)
def _rotate(rot, v):
    """rot (3, 3) @ v (3,), any layout."""
    out = np.empty(3)
    for a in range(3):
        out[a] = rot[a, 0] * v[0] + rot[a, 1] * v[1] + rot[a, 2] * v[2]
    return out


@njit(cache=True)
def leg_odometry(pos, jac, dq, rot, w, rho):
    """Per leg, world axes: rows [foot centre − base (3), base velocity if the contact point is
    still (3), the foot centre's rolling velocity (3), foot height above the lowest foot (1)] (4, 10).

    pos (4, 3) foot centres, body frame [m]; jac (4, 6, 12) their linear and shank angular
    Jacobians, body frame; dq (12,) [rad/s]; rot (3, 3) body → world; w (3,) the aligned gyro
    [rad/s, body]; rho the foot radius [m]. With Ω_i = R (J_ω,i q̇ + ω) the centre rolls at
    ρ Ω_i × e_z and the base moves at that − R J_i q̇ − (R ω) × (R r_i)."""
    out = np.empty((N_LEGS, 10))
    rw = _rotate(rot, w)
    for i in range(N_LEGS):
        jv = np.zeros(3)
        jw = np.zeros(3)
        for a in range(3):
            s_v = 0.0
            s_w = 0.0
            for j in range(12):
                s_v += jac[i, a, j] * dq[j]
                s_w += jac[i, 3 + a, j] * dq[j]
            jv[a] = s_v
            jw[a] = s_w + w[a]
        r = _rotate(rot, pos[i])
        v = _rotate(rot, jv)
        om = _rotate(rot, jw)
        roll_x, roll_y = rho * om[1], -rho * om[0]
        out[i, 0:3] = r
        out[i, 3] = -(rw[1] * r[2] - rw[2] * r[1]) - v[0] + roll_x
        out[i, 4] = -(rw[2] * r[0] - rw[0] * r[2]) - v[1] + roll_y
        out[i, 5] = -(rw[0] * r[1] - rw[1] * r[0]) - v[2]
        out[i, 6] = roll_x
        out[i, 7] = roll_y
        out[i, 8] = 0.0
    low = out[:, 2].min()
    for i in range(N_LEGS):
        out[i, 9] = out[i, 2] - low
    return out


@njit(cache=True)
def _solve3(a, b):
    """x of a x = b for a 3×3 symmetric positive definite a (Cholesky)."""
    l00 = np.sqrt(a[0, 0])
    l10 = a[1, 0] / l00
    l20 = a[2, 0] / l00
    l11 = np.sqrt(a[1, 1] - l10 * l10)
    l21 = (a[2, 1] - l20 * l10) / l11
    l22 = np.sqrt(a[2, 2] - l20 * l20 - l21 * l21)
    y0 = b[0] / l00
    y1 = (b[1] - l10 * y0) / l11
    y2 = (b[2] - l20 * y0 - l21 * y1) / l22
    x2 = y2 / l22
    x1 = (y1 - l21 * x2) / l11
    x0 = (y0 - l10 * x1 - l20 * x2) / l00
    return np.array([x0, x1, x2])


@njit(cache=True)
def contact_fusion(jac, tau, rot_z, foot_height, g, was, time_in_contact, dt, params, damping):
    """(rows [probability, time in contact [s], vertical ground reaction [N, world]] (3, 4),
    rows [contact, touchdown, lift-off] (3, 4) bool) of one tick.

    jac (4, ≥3, 12) the feet's Jacobians, body frame (rows 0:3 used: leg i's block moves with its
    own joints only); tau (12,) [N·m]; rot_z (3,) the body → world rotation's last row; foot_height
    (4,) [m]; g (4,) the gait prior; was (4,) bool, the previous contact; time_in_contact (4,) [s];
    params (``FUSION_PARAMS``,); damping λ² of the pseudo-inverse. Per foot f = −(J Jᵀ + λ² I)⁻¹ J τ."""
    f_on, f_off, k_f, w_f, h_mid, k_h, w_h, k_p, w_p, bias, p_on, p_off = (
        params[0], params[1], params[2], params[3], params[4], params[5], params[6], params[7], params[8],
        params[9], params[10], params[11])
    out = np.zeros((3, N_LEGS))
    flags = np.zeros((3, N_LEGS), dtype=np.bool_)
    a = np.empty((3, 3))
    b = np.empty(3)
    for i in range(N_LEGS):
        for r in range(3):
            s = 0.0
            for j in range(12):
                s += jac[i, r, j] * tau[j]
            b[r] = s
            for c in range(3):
                s = 0.0
                for j in range(12):
                    s += jac[i, r, j] * jac[i, c, j]
                a[r, c] = s + (damping if r == c else 0.0)
        f = _solve3(a, b)
        fz = -(f[0] * rot_z[0] + f[1] * rot_z[1] + f[2] * rot_z[2])
        on_before = was[i]
        e_f = (fz - (f_off if on_before else f_on)) * k_f
        e_h = (foot_height[i] - h_mid) * k_h
        logit = w_f * _clip1(e_f) + w_h * _clip1(e_h) + w_p * _clip1(g[i] * k_p) + bias
        p = 1.0 / (1.0 + np.exp(-logit))  # |logit| ≤ Σw + |bias|: no overflow
        on = p > p_off if on_before else p >= p_on
        out[0, i] = p
        out[1, i] = time_in_contact[i] + dt if on and on_before else 0.0  # 0 at touchdown and in swing
        out[2, i] = fz
        flags[0, i] = on
        flags[1, i] = on and not on_before
        flags[2, i] = on_before and not on
    return out, flags


@njit(cache=True)
def leg_trust(probability, contact, time_in_contact, stance_remaining, p_low, p_high, k_time, k_left):
    """(4,) trust: confidence (0 at ``p_low``, 1 at ``p_high``) × the nearer of the touchdown ramp
    (time in contact · ``k_time``) and the lift-off ramp (stance remaining · ``k_left``), capped
    at 1; 0 out of contact."""
    k = 1.0 / (p_high - p_low)
    trust = np.zeros(N_LEGS)
    for i in range(N_LEGS):
        if contact[i]:
            confidence = (probability[i] - p_low) * k
            rise, fall = time_in_contact[i] * k_time, stance_remaining[i] * k_left
            edge = rise if rise < fall else fall
            v = min(confidence, 1.0) * min(edge, 1.0)
            trust[i] = v if v > 0.0 else 0.0
    return trust


@njit(cache=True)
def _rows_nonzero(A):
    """A's nonzeros by row (CSR): (start (m + 1,), columns, values)."""
    m, n = A.shape
    start = np.zeros(m + 1, dtype=np.int64)
    cols = np.empty(m * n, dtype=np.int64)
    vals = np.empty(m * n)
    k = 0
    for r in range(m):
        for c in range(n):
            if A[r, c] != 0.0:
                cols[k] = c
                vals[k] = A[r, c]
                k += 1
        start[r + 1] = k
    return start, cols, vals


@njit(cache=True)
def _sparse_times(start, cols, vals, B):
    """A @ B for A given by ``_rows_nonzero``: (m, B's columns)."""
    m = start.shape[0] - 1
    out = np.zeros((m, B.shape[1]))
    for r in range(m):
        for k in range(start[r], start[r + 1]):
            c, v = cols[k], vals[k]
            for j in range(B.shape[1]):
                out[r, j] += v * B[c, j]
    return out


@njit(cache=True)
def predict(x, P, F, B, u, Q):
    """(x⁻, P⁻) = (F x + B u, F P Fᵀ + Q), new arrays: filterpy's ``predict`` (α = 1), F's zeros
    skipped (F is the identity but for a few blocks)."""
    fs, fc, fv = _rows_nonzero(F)
    bs, bc, bv = _rows_nonzero(B)
    x_new = _sparse_times(fs, fc, fv, x) + _sparse_times(bs, bc, bv, u)
    FP = _sparse_times(fs, fc, fv, P)
    P_new = _sparse_times(fs, fc, fv, FP.T.copy()).T + Q  # F (F P)ᵀ = (F P Fᵀ)ᵀ
    return x_new, P_new


@njit(cache=True)
def _cholesky(S):
    """L (lower) of S = L Lᵀ; raises ``np.linalg.LinAlgError`` where S is not positive definite."""
    n = S.shape[0]
    L = np.zeros((n, n))
    for j in range(n):
        d = S[j, j]
        for k in range(j):
            d -= L[j, k] * L[j, k]
        if not d > 0.0:  # NaN included
            raise np.linalg.LinAlgError("the innovation covariance is not positive definite")
        L[j, j] = np.sqrt(d)
        for i in range(j + 1, n):
            v = S[i, j]
            for k in range(j):
                v -= L[i, k] * L[j, k]
            L[i, j] = v / L[j, j]
    return L


@njit(cache=True)
def update(x, P, H, z, R):
    """(x⁺, P⁺) of the measurement z (filterpy's ``update``: K = P Hᵀ S⁻¹, S = H P Hᵀ + R,
    x⁺ = x + K (z − H x), P⁺ = (I − K H) P), new arrays. With S = L Lᵀ (Cholesky) and
    W = P Hᵀ L⁻ᵀ: K y = W (L⁻¹ y) and K H P = W Wᵀ, so P⁺ = P − W Wᵀ (symmetric to rounding); H's zeros
    are skipped (each row has one or two ±1)."""
    hs, hc, hv = _rows_nonzero(H)
    m, n = H.shape
    y = z - _sparse_times(hs, hc, hv, x)
    HP = _sparse_times(hs, hc, hv, P)  # (m, n) = (P Hᵀ)ᵀ, P symmetric
    S = _sparse_times(hs, hc, hv, HP.T.copy()) + R
    L = _cholesky(S)
    # Wᵀ = L⁻¹ H P (forward substitution, column by column of H P), and L⁻¹ y
    Wt = HP.copy()
    ly = y.copy()
    for r in range(m):
        for k in range(r):
            l = L[r, k]
            ly[r, 0] -= l * ly[k, 0]
            for j in range(n):
                Wt[r, j] -= l * Wt[k, j]
        d = 1.0 / L[r, r]
        ly[r, 0] *= d
        for j in range(n):
            Wt[r, j] *= d
    x_new = x.copy()
    P_new = P.copy()
    for r in range(m):
        for i in range(n):
            w = Wt[r, i]
            x_new[i, 0] += w * ly[r, 0]
            for j in range(n):
                P_new[i, j] -= w * Wt[r, j]
    return x_new, P_new


@njit(cache=True)
def kf_measurement_tick(x, P, F, B, u, Q, H, R, trust, rel, leg_velocity, r_vel_axes, params):
    """One tick of the linear KF with a leg measurement: (x⁺, P⁺, trust, inflation (4,)).

    x (21, 1), P (21, 21), F, B, u, Q, H, R the filter's (``linear_kf`` layout); trust (4,) before
    the slip gate; rel (4, 3) foot centre − base and leg_velocity (4, 3) the base velocity each leg
    implies (world axes, ``leg_odometry``); r_vel_axes (3,) the leg velocity's noise per
    axis; params (``KF_PARAMS``,). Writes Q's foot and R's leg diagonals (the tick's inflation)."""
    dt, gate, scale, q_foot, r_pos, r_height, foot_ground = (params[0], params[1], params[2], params[3],
                                                            params[4], params[5], params[6])
    trust = trust.copy()
    if gate > 0.0:  # slip gate against the predicted velocity v + a dt (F's bias term left out)
        g2 = gate * gate + 3.0 * (P[3, 3] + P[4, 4] + P[5, 5])
        for i in range(N_LEGS):
            n2 = 1e-12
            for a in range(3):
                d = leg_velocity[i, a] - (x[3 + a, 0] + u[a, 0] * dt)
                n2 += d * d
            trust[i] *= min(1.0, g2 / n2)
    inflate = 1.0 + scale * (1.0 - trust)
    for i in range(N_LEGS):
        for a in range(3):
            Q[6 + 3 * i + a, 6 + 3 * i + a] = inflate[i] * q_foot
    x, P = predict(x, P, F, B, u, Q)
    z = np.empty((28, 1))
    for i in range(N_LEGS):
        t = trust[i]
        for a in range(3):
            z[3 * i + a, 0] = -rel[i, a]
            v = x[3 + a, 0]
            z[12 + 3 * i + a, 0] = (leg_velocity[i, a] - v) * t + v  # untrusted: towards the prediction
            if r_pos >= 0.0:
                R[3 * i + a, 3 * i + a] = inflate[i] * r_pos
            R[12 + 3 * i + a, 12 + 3 * i + a] = inflate[i] * r_vel_axes[a]
        f = x[2, 0] + rel[i, 2]  # foot height: (1 − t) kinematics + t ground
        z[24 + i, 0] = f + t * (foot_ground - f)
        R[24 + i, 24 + i] = inflate[i] * r_height
    x, P = update(x, P, H, z, R)
    return x, P, trust, inflate
