"""Compiled (numba) arithmetic of :meth:`CoupledRobotPlant.step`; the rigid-body part
(``pinocchio.aba``) stays a call between them.

The numpy step is the reference: these are its operations per axis, as scalars, in its
order (the same products and sums, numba without ``fastmath``: no reassociation, no fused
multiply-add), so the two agree to the last bit (``test/test_coupled_kernels.py`` holds
them to 1e-9 rad). What is saved is numpy's call overhead: ~120 array operations per
fine step become two compiled calls per RK4 stage and one per fine step.

Layout: ``state`` (4, N) rows ``th_m, w_m, q, qd``; ``deriv`` (4, 4, N): per RK4 stage
the derivative rows ``th_m' = w_m, w_m', q' = qd, q''``.
"""
from __future__ import annotations

import math

from numba import njit


@njit(cache=True)
def clip_torque(torque, limit, out):
    """``np.clip(np.nan_to_num(torque), -limit, limit)`` into ``out``."""
    for i in range(torque.shape[0]):
        t = torque[i]
        if math.isnan(t):
            t = 0.0
        lo, hi = -limit[i], limit[i]
        out[i] = lo if t < lo else hi if t > hi else t


@njit(cache=True)
def coupled_stage(state, deriv, stage, c, u, k, r, ds, bl, bm, jm, out, link_torque):
    """RK4 stage ``stage``: its state ``out = state + c deriv[stage - 1]`` (``state`` for
    stage 0), and at it the link torque (for ``aba``) and the motor rows of
    ``deriv[stage]``: ``spring = K (th_m/r - q) + D_s (w_m/r - qd)``,
    ``link_torque = spring - B_L qd``, ``w_m' = (u - B_m w_m - spring/r) / J_m``."""
    n = state.shape[1]
    for j in range(4):
        for i in range(n):
            out[j, i] = state[j, i] if stage == 0 else state[j, i] + c * deriv[stage - 1, j, i]
    for i in range(n):
        th_m, w_m, q, qd = out[0, i], out[1, i], out[2, i], out[3, i]
        spring = k[i] * (th_m / r[i] - q) + ds[i] * (w_m / r[i] - qd)
        link_torque[i] = spring - bl[i] * qd
        deriv[stage, 0, i] = w_m
        deriv[stage, 1, i] = (u[i] - bm[i] * w_m - spring / r[i]) / jm[i]
        deriv[stage, 2, i] = qd


@njit(cache=True)
def coupled_finish(state, deriv, h, jm, friction):
    """In place: the RK4 sum ``x + h/6 (k1 + 2 k2 + 2 k3 + k4)``, then the implicit
    Coulomb friction of the fine step (stick if ``|w_m J_m / h| <= F_c``, else ``F_c``
    against the motion; a motor at rest that sticks keeps its angle)."""
    n = state.shape[1]
    c = h / 6.0
    th_m0 = state[0].copy()
    for i in range(n):
        at_rest = state[1, i] == 0.0
        for j in range(4):
            state[j, i] = state[j, i] + c * (deriv[0, j, i] + 2.0 * deriv[1, j, i]
                                             + 2.0 * deriv[2, j, i] + deriv[3, j, i])
        stop = state[1, i] * jm[i] / h
        f_c = friction[i]
        if math.isnan(stop):
            f = stop
        else:
            f = -f_c if stop < -f_c else f_c if stop > f_c else stop
        stopped = f == stop and f_c > 0
        if stopped:
            state[1, i] = 0.0
        else:
            state[1, i] = state[1, i] - f * (h / jm[i])
        if stopped and at_rest:
            state[0, i] = th_m0[i]
        else:
            state[0, i] = state[0, i] - f * (0.5 * h * h / jm[i])
