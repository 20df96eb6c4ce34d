"""Luenberger observer of the elastic joint (Eq. 3), in current-estimator form.

With the ZOH model ``x[k+1] = Phi x[k] + Gamma u[k]`` and ``y = C x``, one step is::

    x_pred  = Phi x_hat[k-1] + Gamma u[k-1]          (predict)
    x_hat[k] = x_pred + L (y[k] - C x_pred)           (correct with this sample)

so the estimation error obeys ``e[k] = (I - L C) Phi e[k-1]``; ``L`` places the
eigenvalues of ``Phi - L C Phi`` (pole placement on the pair ``(Phi^T, (C Phi)^T)``).
Using ``y[k]`` in ``x_hat[k]`` removes the one-sample lag of the predictor form.
"""
from __future__ import annotations

import numpy as np
from scipy.signal import place_poles


def poles_from_spec(spec: tuple[tuple[float, float], ...], scale: float) -> np.ndarray:
    """Continuous poles from ``(frequency/scale, damping)`` pairs; damping >= 1 gives one real pole."""
    poles: list[complex] = []
    for ratio, zeta in spec:
        w = ratio * scale
        if zeta >= 1.0:
            poles.append(-w)
        else:
            wd = w * np.sqrt(1.0 - zeta * zeta)
            poles += [complex(-zeta * w, wd), complex(-zeta * w, -wd)]
    return np.array(poles)


def discrete_poles(poles: np.ndarray, period: float) -> np.ndarray:
    """Map continuous poles to the z-plane, ``z = exp(s T)``."""
    return np.exp(np.asarray(poles) * period)


def observer_gain(phi: np.ndarray, c: np.ndarray, poles_z: np.ndarray) -> np.ndarray:
    """Gain ``L`` (n,) with ``eig(Phi - L C Phi) = poles_z`` (current-estimator form)."""
    result = place_poles(phi.T, (c @ phi).T, poles_z)
    return result.gain_matrix.T[:, 0]


def observer_error_matrix(phi: np.ndarray, c: np.ndarray, gain: np.ndarray) -> np.ndarray:
    """Error dynamics ``(I - L C) Phi`` of the current estimator."""
    n = phi.shape[0]
    return (np.eye(n) - np.outer(gain, c[0])) @ phi
