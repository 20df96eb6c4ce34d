"""State feedback with integral action and the position loop (Eq. 4, Fig. 3).

Fig. 3 as written in the paper::

    w_mr = Kp (th_mr - th_m)
    xi   = int (w_mr - w_m) dt
    tau  = Kx4 xi - Kx1 w_m - Kx2 th_s - Kx3 w_L

Because ``int w_m dt = th_m - th_m(0)`` exactly, ``xi = Kp iota - (th_m - th_m(0))`` with
``iota = int (th_mr - th_m) dt``; so Fig. 3 is the five-state feedback
``tau = -k . [iota, th_m - th_m(0), w_m, th_s, w_L]`` with ``Kx4 = k_th``,
``Kp = -k_iota / k_th`` (the reference enters only through the integrator: an I-PD loop,
which is why the conventional servo lags). The five gains are found by discrete pole
placement on the ZOH plant augmented with ``iota[k+1] = iota[k] + T (th_mr - th_m)[k]``,
and implemented with the measured motor angle, so the integral needs no velocity.

Pole choice: the poles are specified relative to the joint's anti-resonance
``w_a = sqrt(K/J_L)`` at the assumed load inertia, so one set fits every pose and axis.
The link can only be moved as fast as the spring lets it, so the slow poles stay below
``w_a`` (a pair at 0.5 w_a with damping 0.7, a real pole at 0.8 w_a) and the pair that
rides on the two-mass mode sits above it (1.4 w_a, damping 0.8) to damp it actively.
This set was chosen by a search over pole sets for the largest worst-case damping of
the loop with the plant's inertia and stiffness at +-20 % (0.42, against 0.25 for a
faster set with 9 % less lag); see docs/method.md.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.signal import place_poles

from .model import observer_matrices, zoh
from .observer import discrete_poles, poles_from_spec
from .params import ControllerParams, JointParams


@dataclass(frozen=True)
class FeedbackGains:
    """Five-state gains ``k = [k_iota, k_th, k_wm, k_ths, k_wL]`` and their Fig. 3 names."""

    k: np.ndarray          # (5,)
    poles_z: np.ndarray    # placed discrete poles

    @property
    def kp(self) -> float:
        """Position-loop gain Kp of Fig. 3 [1/s]."""
        return float(-self.k[0] / self.k[1])

    @property
    def kx(self) -> np.ndarray:
        """``[Kx1, Kx2, Kx3, Kx4]`` of Eq. (4) in the sign convention of the module docstring."""
        return np.array([self.k[2], self.k[3], self.k[4], self.k[1]])


def augmented_matrices(phi: np.ndarray, gamma: np.ndarray, period: float
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """ZOH plant ``[th_m, w_m, th_s, w_L]`` augmented with ``iota``: returns ``(Phi5, Gamma5, E5)``.

    State ``z = [iota, th_m, w_m, th_s, w_L]``; ``z[k+1] = Phi5 z + Gamma5 tau + E5 th_mr``.
    """
    phi5 = np.zeros((5, 5))
    phi5[0, 0] = 1.0
    phi5[0, 1] = -period
    phi5[1:, 1:] = phi
    gamma5 = np.concatenate([[0.0], gamma[:, 0]])[:, None]
    e5 = np.zeros((5, 1))
    e5[0, 0] = period
    return phi5, gamma5, e5


def feedback_design(joint: JointParams, controller: ControllerParams,
                    poles: tuple[tuple[float, float], ...] | None = None) -> FeedbackGains:
    """Place the closed-loop poles of the augmented loop for ``joint`` (its assumed inertia)."""
    a, b, _ = observer_matrices(joint)
    phi, gamma = zoh(a, b, controller.period)
    phi5, gamma5, _ = augmented_matrices(phi, gamma, controller.period)
    spec = poles if poles is not None else controller.feedback_poles
    poles_z = discrete_poles(poles_from_spec(spec, joint.anti_resonance), controller.period)
    result = place_poles(phi5, gamma5, poles_z)
    return FeedbackGains(k=result.gain_matrix[0].copy(), poles_z=poles_z)
