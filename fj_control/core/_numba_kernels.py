"""The compiled (numba) controller tick; see :mod:`fj_control.core.kernels` (imported by it
on first use, so that importing the core does not import numba)."""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from .design_columns import (DAMPING, DISTURBANCE, FEEDFORWARD, GAMMA, INERTIA, K, LIMIT,
                             MODIFICATION, MOTOR_DAMPING, MOTOR_INERTIA, OBS_GAIN, PHI, R,
                             ROBUST_GAIN, SLOPE, SPRING_DAMPING, STIFFNESS)


@njit(cache=True)
def element(a, i):
    """``a[i]`` of an (N,) array, or its only entry if it has one (numpy broadcasting)."""
    return a[0] if a.shape[0] == 1 else a[i]


@njit(cache=True)
def _width_ok(a, n):
    """Whether the (1,) or (N,) array ``a`` broadcasts against N joints."""
    return a.shape[0] == 1 or a.shape[0] == n


@njit(cache=True)
def _clip(value, lower, upper):
    """``np.minimum(np.maximum(value, lower), upper)``: NaN in any argument gives NaN."""
    if math.isnan(value) or math.isnan(lower):
        m = math.nan
    else:
        m = value if value >= lower else lower
    if math.isnan(m) or math.isnan(upper):
        return math.nan
    return m if m <= upper else upper

@njit(cache=True)
def _row5(b, at, v):
    """``sum_c b[at + c] v[c]`` in the order of ``np.einsum``'s 2-lane SIMD loop:
    ``((p0 + p2) + p4) + (p1 + p3)`` (bit for bit, checked by the tests)."""
    p0, p1, p2 = b[at] * v[0], b[at + 1] * v[1], b[at + 2] * v[2]
    p3, p4 = b[at + 3] * v[3], b[at + 4] * v[4]
    return ((p0 + p2) + p4) + (p1 + p3)

@njit(cache=True)
def _np_sign(x):
    if math.isnan(x):
        return math.nan
    return 1.0 if x > 0 else (-1.0 if x < 0 else 0.0)

@njit(cache=True)
def controller_tick(buf, period, delay, x_hat, torque, pending, iota, theta_m0, theta_f, s,
                    fault, motor_angle, ref_position, ref_velocity, ref_acceleration,
                    ref_jerk, torque_offset, out):
    """One tick of ``JointController.step`` for every joint, state updated in place.

    ``buf`` (N, 53) is the design buffer; the state arrays (``x_hat`` (N, 5),
    ``torque``, ``pending``, ``iota``, ``theta_f``, ``s``, ``fault``) are overwritten
    with the tick's new state, exactly as the numpy path rebinds them; ``out`` (N,)
    receives the clipped torques. The references and ``torque_offset`` may be (N,),
    (1,) or scalars. Returns False (and changes nothing) if a width does not fit.
    """
    n = buf.shape[0]
    if not (_width_ok(motor_angle, n) and _width_ok(ref_position, n)
            and _width_ok(ref_velocity, n) and _width_ok(ref_acceleration, n)
            and _width_ok(ref_jerk, n) and _width_ok(torque_offset, n)):
        return False
    pred = np.empty(5)
    ahead = np.empty(5)
    for j in range(n):
        b = buf[j]
        # 1. observer: predict with the applied torque, correct with the encoder angle
        u = torque[j]
        for i in range(5):
            pred[i] = _row5(b, PHI + 5 * i, x_hat[j]) + b[GAMMA + i] * u
        y = element(motor_angle, j)
        innovation = y - pred[0]
        for i in range(5):
            pred[i] += b[OBS_GAIN + i] * innovation
        r = b[R]
        if delay:   # predict to when the new command acts: x(k+1|k)
            for i in range(5):
                ahead[i] = _row5(b, PHI + 5 * i, pred) + b[GAMMA + i] * pending[j]
            est = ahead
            position = ahead[0]
        else:
            est = pred
            position = y
        theta_l = est[0] / r - est[2]
        # 2. motor reference (input_modification.modified_reference)
        rp, rv = element(ref_position, j), element(ref_velocity, j)
        ra, rj = element(ref_acceleration, j), element(ref_jerk, j)
        stiffness, inertia, damping = b[STIFFNESS], b[INERTIA], b[DAMPING]
        slope = b[SLOPE]
        error = theta_l - rp
        w_r = rv - slope * error
        a_r = ra - slope * (est[3] - rv)
        s_j = est[3] - w_r
        theta_fm = r * ((inertia * a_r + damping * w_r) / stiffness + theta_l)
        theta_fj = theta_fm - r * b[ROBUST_GAIN] * s_j
        m = b[MODIFICATION]
        theta_mr = m * theta_fj + (1.0 - m) * r * rp
        # 3. state feedback with integral action, tracking form weighted by ff
        ff = b[FEEDFORWARD]
        ths_ref = (inertia * ra + damping * rv) / stiffness
        ws_ref = (inertia * rj + damping * ra) / stiffness
        wm_ref = r * (rv + ws_ref)
        tau_ff = (b[MOTOR_INERTIA] * r * ra + b[MOTOR_DAMPING] * wm_ref
                  + (stiffness * ths_ref + b[SPRING_DAMPING] * ws_ref) / r)
        tau_ff = tau_ff - b[DISTURBANCE] * est[4]
        m0 = theta_m0[j]
        position_ref = m0 + ff * (theta_mr - m0)
        tau = ff * tau_ff - (b[K] * iota[j] + b[K + 1] * (position - position_ref)
                             + b[K + 2] * (est[1] - ff * wm_ref)
                             + b[K + 3] * (est[2] - ff * ths_ref)
                             + b[K + 4] * (est[3] - ff * rv))
        # torque limit, conditional-integration anti-windup, fault
        offset = element(torque_offset, j)
        tau = tau + offset
        limit = b[LIMIT]
        clipped = _clip(tau, -limit, limit)
        increment = period * (theta_mr - position)
        if clipped != tau and _np_sign(-b[K] * increment) == _np_sign(tau):
            increment = 0.0
        iota[j] = iota[j] + increment
        if not math.isfinite(clipped):
            fault[j] = True
            clipped = 0.0
        out[j] = clipped
        for i in range(5):
            x_hat[j, i] = pred[i]
        theta_f[j] = theta_mr
        s[j] = s_j
        if delay:   # the new command waits one period behind the pending one
            torque[j] = pending[j]
            pending[j] = clipped - offset
        else:
            torque[j] = clipped - offset
    return True


