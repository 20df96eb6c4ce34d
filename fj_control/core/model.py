"""The two-inertia elastic joint (Eq. 1 with damping), its observer form (Eq. 2) and exact ZOH.

Plant form, state ``x = [theta_m, omega_m, theta_L, omega_L]`` (motor side for m, link
side for L), input the motor torque ``tau``::

    J_m w_m' = tau - B_m w_m - (K/r) th_s - (D_s/r) (w_m/r - w_L)
    J_L w_L' = K th_s + D_s (w_m/r - w_L) - B_L w_L,        th_s = th_m/r - th_L

Observer form, state ``x = [theta_m, omega_m, theta_s, omega_L]``: the same equations with
the link-side torsion ``theta_s`` in place of ``theta_L``. With ``D_s = B_m = B_L = 0``
its last three states are exactly Eq. (2) of the paper; ``theta_m`` is added so that the
encoder angle itself is the measurement (``y = theta_m``) rather than a differentiated
velocity.
"""
from __future__ import annotations

import numpy as np
from scipy.linalg import expm

from .params import JointParams


def plant_matrices(joint: JointParams) -> tuple[np.ndarray, np.ndarray]:
    """Continuous ``(A, B)`` of Eq. (1) with damping, state ``[th_m, w_m, th_L, w_L]``."""
    r, jm, bm = joint.gear_ratio, joint.motor_inertia, joint.motor_damping
    k, ds, bl, jl = joint.stiffness, joint.spring_damping, joint.link_damping, joint.link_inertia
    a = np.array([
        [0.0, 1.0, 0.0, 0.0],
        [-k / (r * r * jm), -(bm + ds / (r * r)) / jm, k / (r * jm), ds / (r * jm)],
        [0.0, 0.0, 0.0, 1.0],
        [k / (r * jl), ds / (r * jl), -k / jl, -(ds + bl) / jl],
    ])
    b = np.array([[0.0], [1.0 / jm], [0.0], [0.0]])
    return a, b


def observer_matrices(joint: JointParams, disturbance: bool = False
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Continuous ``(A, B, C)`` of the observer form, state ``[th_m, w_m, th_s, w_L]``, y = th_m.

    With ``disturbance`` a fifth state ``d`` (a constant torque on the motor, ``d' = 0``,
    entering as ``w_m' += d / J_m``) is appended: it absorbs friction and load torques the
    model lacks, so the torsion estimate stays unbiased at rest.
    """
    r, jm, bm = joint.gear_ratio, joint.motor_inertia, joint.motor_damping
    k, ds, bl, jl = joint.stiffness, joint.spring_damping, joint.link_damping, joint.link_inertia
    a = np.array([
        [0.0, 1.0, 0.0, 0.0],
        [0.0, -(bm + ds / (r * r)) / jm, -k / (r * jm), ds / (r * jm)],
        [0.0, 1.0 / r, 0.0, -1.0],
        [0.0, ds / (r * jl), k / jl, -(ds + bl) / jl],
    ])
    b = np.array([[0.0], [1.0 / jm], [0.0], [0.0]])
    c = np.array([[1.0, 0.0, 0.0, 0.0]])
    if disturbance:
        a = np.pad(a, ((0, 1), (0, 1)))
        a[1, 4] = 1.0 / jm
        b = np.pad(b, ((0, 1), (0, 0)))
        c = np.pad(c, ((0, 0), (0, 1)))
    return a, b, c


def zoh(a: np.ndarray, b: np.ndarray, period: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretisation: ``Phi = e^{A T}``, ``Gamma = int_0^T e^{A s} ds B``.

    Computed as one matrix exponential of ``[[A, B], [0, 0]] T`` (Van Loan).
    """
    n, m = b.shape
    block = np.zeros((n + m, n + m))
    block[:n, :n] = a
    block[:n, n:] = b
    e = expm(block * period)
    return e[:n, :n], e[:n, n:]


def two_mass_resonance(joint: JointParams) -> float:
    """Closed-form free resonance ``sqrt(K (1/J_L + 1/(r^2 J_m)))`` [rad/s] (undamped)."""
    return joint.resonance
