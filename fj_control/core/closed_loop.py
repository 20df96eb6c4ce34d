"""The linearised discrete closed loop of one joint: true plant + observer + controller.

The matrix is found by probing the controller's own ``step`` on unit vectors (reference
zero, no torque limit), so it describes exactly the code that runs, not a re-derivation.
Loop state ``X[k] = [x_plant (4), controller state]``; ``X[k+1] = M X[k]``.
"""
from __future__ import annotations



import numpy as np

from .model import plant_matrices, zoh
from .params import JointParams


def closed_loop_matrix(make_controller, true_joint: JointParams, period: float) -> np.ndarray:
    """``M`` of the loop; ``make_controller()`` returns a fresh 1-joint controller."""
    phi_p, gam_p = zoh(*plant_matrices(true_joint), period)
    ctrl = make_controller()
    ctrl.limit = np.full(ctrl.n, np.inf)
    nc = ctrl.get_state().shape[1]
    n = 4 + nc
    m = np.zeros((n, n))
    zero = np.zeros(1)
    for i in range(n):
        x = np.zeros(n)
        x[i] = 1.0
        ctrl.set_state(x[None, 4:])
        ctrl.theta_m0 = np.zeros(1)
        tau = ctrl.step(x[None, 0], zero, zero, zero)
        m[:4, i] = phi_p @ x[:4] + gam_p[:, 0] * tau[0]
        m[4:, i] = ctrl.get_state()[0]
    return m


def damping_ratios(m: np.ndarray, period: float) -> tuple[np.ndarray, np.ndarray]:
    """Continuous-equivalent ``(damping ratio, natural frequency)`` of each eigenvalue of ``M``.

    ``s = ln(z)/T``; ``zeta = -Re(s)/|s|``. Eigenvalues at the origin (pure delays of the
    probing, e.g. a stored torque that is overwritten) are left out.
    """
    z = np.linalg.eigvals(m)
    z = z[np.abs(z) > 1e-9]
    s = np.log(z.astype(complex)) / period
    wn = np.abs(s)
    zeta = np.where(wn > 0, -s.real / np.maximum(wn, 1e-300), 1.0)
    return zeta, wn


def minimum_damping(make_controller, true_joint: JointParams, period: float) -> float:
    """The smallest damping ratio of the loop (negative when unstable)."""
    zeta, _ = damping_ratios(closed_loop_matrix(make_controller, true_joint, period), period)
    return float(zeta.min())



