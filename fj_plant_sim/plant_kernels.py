"""Compiled (numba) kernels of the plants' steps; the numpy code of the plants is the reference.

:func:`joint_plant_step` is :meth:`JointPlant.step` written per joint as scalar operations
in the same order (no ``fastmath``: no reassociation, no fused multiply-add). Which kernel
runs is chosen as for the controller (:func:`fj_control.core.kernels.choose_kernel`).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from fj_control.core._numba_kernels import controller_tick


@njit(cache=True)
def joint_plant_step(x, phi, gam, stop_gain, friction, limit, torque, substeps, applied):
    """One period of ``JointPlant.step`` for every joint, ``x`` (N, 4) updated in place.

    ``torque`` (N,) is read as the numpy step reads it (NaN -> 0, +-inf -> +-max, then
    clipped to ``+-limit``); the held torque goes to ``applied`` (N,). Per fine step:
    ``free = Phi x + Gamma tau``, the implicit Coulomb friction
    ``f = clip(free_w / Gamma_w, -F_c, F_c)``, ``x+ = free - Gamma f``, stuck motors
    at zero speed (and at their angle if they were at rest).
    """
    n = x.shape[0]
    big = 1.7976931348623157e308   # np.finfo(float).max, as np.nan_to_num
    free = np.empty(4)
    for j in range(n):
        tau = torque[j]
        if math.isnan(tau):
            tau = 0.0
        elif math.isinf(tau):
            tau = big if tau > 0 else -big
        lim = limit[j]
        tau = -lim if tau < -lim else tau    # np.maximum, then np.minimum
        tau = lim if tau > lim else tau
        applied[j] = tau
        fc = friction[j]
        g0, g1, g2, g3 = gam[j, 0] * tau, gam[j, 1] * tau, gam[j, 2] * tau, gam[j, 3] * tau
        x0, x1, x2, x3 = x[j, 0], x[j, 1], x[j, 2], x[j, 3]
        p = phi[j]
        for _ in range(substeps):   # sums in np.einsum's order: (0 + 2) + (1 + 3)
            free[0] = ((p[0, 0] * x0 + p[0, 2] * x2) + (p[0, 1] * x1 + p[0, 3] * x3)) + g0
            free[1] = ((p[1, 0] * x0 + p[1, 2] * x2) + (p[1, 1] * x1 + p[1, 3] * x3)) + g1
            free[2] = ((p[2, 0] * x0 + p[2, 2] * x2) + (p[2, 1] * x1 + p[2, 3] * x3)) + g2
            free[3] = ((p[3, 0] * x0 + p[3, 2] * x2) + (p[3, 1] * x1 + p[3, 3] * x3)) + g3
            stop = free[1] * stop_gain[j]
            f = -fc if stop < -fc else stop
            f = fc if f > fc else f
            stopped = f == stop and fc > 0
            held = stopped and x1 == 0.0
            start0 = x0
            x0 = free[0] - gam[j, 0] * f
            x1 = free[1] - gam[j, 1] * f
            x2 = free[2] - gam[j, 2] * f
            x3 = free[3] - gam[j, 3] * f
            if stopped:
                x1 = 0.0
                if held:
                    x0 = start0
        x[j, 0], x[j, 1], x[j, 2], x[j, 3] = x0, x1, x2, x3

@njit(cache=True)
def closed_loop(buf, period, delay, x_hat, torque, pending, iota, theta_m0, theta_f, s,
                fault, position, velocity, acceleration, jerk, offset, x, phi, gam,
                stop_gain, friction, limit, substeps, quantise, step_size, link, applied):
    """``steps`` ticks of controller and plant, as the loop ::

        for t in range(steps):
            tau = ctrl.step(plant.measured_motor_angle, position[t], velocity[t],
                            acceleration[t], jerk[t], offset[t])
            plant.step(tau); link[t] = plant.link_angle; applied[t] = plant.applied_torque

    in one call (:func:`controller_tick`, :func:`joint_plant_step`); the references
    and offsets are (steps, N), the states are updated in place."""
    n = x.shape[0]
    y = np.empty(n)
    tau = np.empty(n)
    for t in range(position.shape[0]):
        for j in range(n):
            y[j] = math.floor(x[j, 0] / step_size[j]) * step_size[j] if quantise \
                else x[j, 0]
        controller_tick(buf, period, delay, x_hat, torque, pending, iota, theta_m0,
                        theta_f, s, fault, y, position[t], velocity[t], acceleration[t],
                        jerk[t], offset[t], tau)
        joint_plant_step(x, phi, gam, stop_gain, friction, limit, tau, substeps,
                         applied[t])
        for j in range(n):
            link[t, j] = x[j, 2]
