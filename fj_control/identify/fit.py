"""The two-inertia model fitted to a measured FRF, and Coulomb friction from constant speeds.

Model (Eq. 1 with damping, ``core/model.py``), motor torque ``tau`` to motor angle, with
``k(s) = K + D_s s`` across the spring (link side) and the gear ratio ``r`` known::

    theta_m / tau = N / D,   N = J_L s^2 + B_L s + k(s),
    D = (J_m s^2 + B_m s) N + (k(s) / r^2) (J_L s^2 + B_L s),

times the zero-order hold of the sampled loop, ``(1 - e^{-sT}) / (sT)``, and a transport
delay ``e^{-s tau_d}`` (``tau_d`` = 0 when the torque acts in the period it is computed for).
Undamped anti-resonance ``w_a = sqrt(K / J_L)`` (a zero of N), resonance
``w_r = sqrt(K (1/J_L + 1/(r^2 J_m)))``.

The fit: weighted complex least squares ``min sum |(G_k - G(j w_k; p)) / sigma_k|^2``
(``scipy.optimize.least_squares``, trust-region reflective), positive parameters as logs,
started from the peaks: ``J_tot = J_m + J_L/r^2`` from the mass line below the
anti-resonance (``-1 / (w^2 G)``), ``J_m = J_tot (w_a / w_r)^2``,
``J_L = r^2 (J_tot - J_m)``, ``K = J_L w_a^2``. 95 % intervals from the Jacobian at the
solution, ``cov = s^2 (J^T J)^-1`` with ``s^2`` the residual variance (intervals of the
logs, so multiplicative), the frequencies' by the delta method.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares

from .frf import Z95, Frf

#: Fitted parameters in order; all but the delay are positive and fitted as logs.
PARAMETERS = ('motor_inertia', 'link_inertia', 'stiffness', 'spring_damping',
              'motor_damping', 'link_damping', 'transport_delay_s')
UNITS = {'motor_inertia': 'kg m^2', 'link_inertia': 'kg m^2', 'stiffness': 'N m/rad',
         'spring_damping': 'N m s/rad', 'motor_damping': 'N m s/rad',
         'link_damping': 'N m s/rad', 'transport_delay_s': 's', 'resonance_hz': 'Hz',
         'antiresonance_hz': 'Hz', 'coulomb_friction': 'N m'}
_LOG = PARAMETERS[:-1]


class FitError(ValueError):
    """An FRF that cannot start or support the fit."""


def two_inertia_response(values: dict, gear_ratio: float, frequency: np.ndarray,
                         period: float = 0.0) -> np.ndarray:
    """``theta_m / tau`` at ``frequency`` [Hz] (module docstring), with ZOH if ``period`` > 0."""
    s = 2j * np.pi * np.asarray(frequency, dtype=float)
    jm, jl, k = values['motor_inertia'], values['link_inertia'], values['stiffness']
    ds, bm, bl = values['spring_damping'], values['motor_damping'], values['link_damping']
    spring = k + ds * s
    link = jl * s * s + bl * s
    num = link + spring
    den = (jm * s * s + bm * s) * num + spring * link / gear_ratio ** 2
    g = num / den * np.exp(-s * values.get('transport_delay_s', 0.0))
    if period > 0:
        g = g * (1.0 - np.exp(-s * period)) / (s * period)
    return g


def resonances(values: dict, gear_ratio: float) -> tuple[float, float]:
    """Undamped (anti-resonance, resonance) [Hz]."""
    wa2 = values['stiffness'] / values['link_inertia']
    wr2 = values['stiffness'] * (1.0 / values['link_inertia']
                                 + 1.0 / (gear_ratio ** 2 * values['motor_inertia']))
    return math.sqrt(wa2) / (2 * math.pi), math.sqrt(wr2) / (2 * math.pi)


@dataclass
class FitResult:
    """Fitted values, 95 % intervals (low, high), and how well the model fits."""

    values: dict
    ci95: dict
    gear_ratio: float
    period: float
    cost: float                   # weighted residual sum of squares / 2
    dof: int                      # residuals - free parameters
    free: tuple = field(default_factory=tuple)

    @property
    def chi2_per_dof(self) -> float:
        return 2.0 * self.cost / max(self.dof, 1)

    def relative_halfwidth(self, name: str) -> float:
        """Half the 95 % interval over the value."""
        lo, hi = self.ci95[name]
        return 0.5 * (hi - lo) / abs(self.values[name])

    def response(self, frequency: np.ndarray) -> np.ndarray:
        return two_inertia_response(self.values, self.gear_ratio, frequency, self.period)


def peak_start(frf: Frf, gear_ratio: float, fallback: dict) -> dict:
    """Start values from the anti-resonance and the resonance above it.

    Both are read from the acceleration response ``|w^2 G|`` (1/J_tot below, 1/J_m above):
    its minimum is the anti-resonance, its maximum above that the resonance. (The speed
    response ``|w G|`` falls towards high frequency and may dip below a shallow
    anti-resonance there.)
    """
    f, g = frf.frequency, frf.response
    accel = np.abs((2 * np.pi * f) ** 2 * g)
    i_a = int(np.argmin(accel))
    if i_a == 0 or i_a >= len(f) - 2:
        raise FitError(f'no anti-resonance inside the measured band {f[0]:.3g}-{f[-1]:.3g} Hz '
                       f'(minimum of |w^2 G| at its edge): widen the band')
    i_r = i_a + 1 + int(np.argmax(accel[i_a + 1:]))
    if i_r >= len(f) - 1:
        raise FitError(f'no resonance inside the measured band (maximum of |w^2 G| at '
                       f'{f[-1]:.3g} Hz, its edge): widen the band upwards')
    wa, wr = 2 * np.pi * f[i_a], 2 * np.pi * f[i_r]
    low = f < 0.5 * f[i_a]
    if np.any(low):
        w = 2 * np.pi * f[low]
        j_total = float(np.median(np.real(-1.0 / (w * w * g[low]))))
    else:
        j_total = fallback['motor_inertia'] + fallback['link_inertia'] / gear_ratio ** 2
    if not j_total > 0:
        raise FitError('the FRF below the anti-resonance is not a mass line (J_tot <= 0)')
    jm = j_total * (wa / wr) ** 2
    jl = gear_ratio ** 2 * (j_total - jm)
    start = dict(fallback)
    start.update(motor_inertia=jm, link_inertia=jl, stiffness=jl * wa * wa)
    return start


def _solve(frf: Frf, gear_ratio: float, period: float, start: dict, x0: dict,
           fixed: tuple, weight: np.ndarray):
    """One trust-region least-squares run from ``x0``; returns (solution, unpack)."""
    x0 = dict(x0)
    for name in _LOG:
        if not x0[name] > 0:
            x0[name] = max(start[name], 1e-9) if start[name] > 0 else 1e-9
    free = tuple(p for p in PARAMETERS if p not in fixed)

    def unpack(z: np.ndarray) -> dict:
        values = dict(x0)
        for name, v in zip(free, z):
            values[name] = math.exp(v) if name in _LOG else v
        return values

    def residual(z: np.ndarray) -> np.ndarray:
        e = (frf.response - two_inertia_response(unpack(z), gear_ratio, frf.frequency,
                                                  period)) * weight
        return np.concatenate([e.real, e.imag])

    z0 = np.array([math.log(x0[p]) if p in _LOG else x0[p] for p in free])
    lower = np.array([z - math.log(1e4) if p in _LOG else -0.1 for p, z in zip(free, z0)])
    upper = np.array([z + math.log(1e4) if p in _LOG else 0.1 for p, z in zip(free, z0)])
    z0 = np.clip(z0, lower + 1e-9, upper - 1e-9)
    sol = least_squares(residual, z0, bounds=(lower, upper), x_scale='jac', method='trf',
                        xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=2000)
    return sol, unpack


def fit_two_inertia(frf: Frf, gear_ratio: float, period: float, start: dict,
                    fixed: tuple[str, ...] = (), weights: str = 'covariance',
                    from_peaks: bool = True) -> FitResult:
    """Weighted least squares of the two-inertia model to ``frf`` (theta_m / tau).

    ``start`` holds every name of :data:`PARAMETERS` (e.g. the config's joint, delay 0);
    ``fixed`` names keep their start value. ``weights``: ``'covariance'`` (1 / sigma of
    the FRF from the period-to-period scatter) or ``'coherence'`` (``sigma = |G|
    sqrt((1 - gamma^2) / (2 P gamma^2))``, Bendat & Piersol eq. 9.90).
    """
    missing = [p for p in PARAMETERS if p not in start]
    if missing:
        raise FitError(f'start values missing for {missing}')
    if len(frf.frequency) < len(PARAMETERS):
        raise FitError(f'{len(frf.frequency)} lines are too few for {len(PARAMETERS)} '
                       f'parameters: lengthen the period or widen the band')
    if weights == 'covariance':
        sigma = frf.sigma.copy()
    elif weights == 'coherence':
        g2 = np.clip(frf.coherence, 1e-9, 1 - 1e-12)
        sigma = np.abs(frf.response) * np.sqrt((1 - g2) / (2 * frf.periods * g2))
    else:
        raise FitError(f"weights must be 'covariance' or 'coherence', got {weights!r}")
    sigma = np.maximum(sigma, 1e-4 * np.abs(frf.response))   # noise-free records
    weight = np.where(np.isfinite(sigma) & (sigma > 0), math.sqrt(2.0) / sigma, 0.0)
    if np.count_nonzero(weight) < len(PARAMETERS):
        raise FitError('fewer informative lines than parameters: the output did not respond '
                       'to the excitation (raise the amplitude)')
    starts = [dict(start)]
    if from_peaks:
        starts.insert(0, peak_start(frf, gear_ratio, start))
    best = None
    for x0 in starts:   # from the peaks and from the config: keep the better optimum
        sol, unpack = _solve(frf, gear_ratio, period, start, x0, fixed, weight)
        if best is None or sol.cost < best[0].cost:
            best = (sol, unpack)
    sol, unpack = best
    free = tuple(p for p in PARAMETERS if p not in fixed)
    values = unpack(sol.x)
    dof = len(sol.fun) - len(free)
    s2 = 2.0 * sol.cost / max(dof, 1)
    jac = sol.jac
    cov = s2 * np.linalg.pinv(jac.T @ jac, rcond=1e-12)
    sd = np.sqrt(np.maximum(np.diag(cov), 0.0))
    ci = {}
    for i, name in enumerate(free):
        if name in _LOG:
            ci[name] = (values[name] * math.exp(-Z95 * sd[i]), values[name] * math.exp(Z95 * sd[i]))
        else:
            ci[name] = (values[name] - Z95 * sd[i], values[name] + Z95 * sd[i])
    for i, name in enumerate(free):
        if sol.active_mask[i] != 0:   # on a bound: the data did not determine it
            ci[name] = (math.nan, math.nan)
    for name in fixed:
        ci[name] = (values[name], values[name])
    # the frequencies by the delta method in the log parameters
    fa, fr = resonances(values, gear_ratio)
    index = {p: i for i, p in enumerate(free)}
    ratio = values['link_inertia'] / (gear_ratio ** 2 * values['motor_inertia'])
    grads = {'antiresonance_hz': {'stiffness': 0.5, 'link_inertia': -0.5},
             'resonance_hz': {'stiffness': 0.5,
                              'link_inertia': -0.5 / (1 + ratio),
                              'motor_inertia': -0.5 * ratio / (1 + ratio)}}
    for name, value in (('antiresonance_hz', fa), ('resonance_hz', fr)):
        grad = np.zeros(len(free))
        for p, d in grads[name].items():
            if p in index:
                grad[index[p]] = d
        sdl = math.sqrt(max(float(grad @ cov @ grad), 0.0))
        values[name] = value
        ci[name] = (value * math.exp(-Z95 * sdl), value * math.exp(Z95 * sdl))
    return FitResult(values, ci, gear_ratio, period, float(sol.cost), dof, free)


@dataclass(frozen=True)
class FrictionFit:
    """Motor torque at constant speed: ``tau = F_c sign(w) + B w``."""

    coulomb: float
    viscous: float
    coulomb_ci95: tuple[float, float]
    viscous_ci95: tuple[float, float]


def friction_from_segments(speeds: np.ndarray, torques: np.ndarray,
                           torque_sd: np.ndarray | None = None) -> FrictionFit:
    """``F_c``, ``B`` from the mean torques ``torques`` held at constant motor speeds ``speeds``.

    Linear least squares on ``[sign(w), w]``; speeds in both directions are needed (else
    ``F_c`` and an offset such as gravity cannot be told apart). 95 % intervals from the
    residual scatter (Student t) or, when the segments fit exactly, from ``torque_sd``.
    """
    from scipy.stats import t as student_t
    w = np.asarray(speeds, dtype=float)
    tau = np.asarray(torques, dtype=float)
    if w.shape != tau.shape or w.ndim != 1:
        raise FitError('speeds and torques must be 1-D of equal length')
    if not (np.any(w > 0) and np.any(w < 0)):
        raise FitError('constant-speed segments in both directions are needed')
    if len(w) < 3:
        raise FitError('at least 3 constant-speed segments are needed')
    a = np.column_stack([np.sign(w), w])
    coef, *_ = np.linalg.lstsq(a, tau, rcond=None)
    dof = len(w) - 2
    res = tau - a @ coef
    s2 = float(res @ res) / dof if dof > 0 else 0.0
    if torque_sd is not None:
        s2 = max(s2, float(np.mean(np.asarray(torque_sd) ** 2)))
    cov = s2 * np.linalg.inv(a.T @ a)
    q = float(student_t.ppf(0.975, max(dof, 1)))
    sd = np.sqrt(np.diag(cov))
    return FrictionFit(float(coef[0]), float(coef[1]),
                       (float(coef[0] - q * sd[0]), float(coef[0] + q * sd[0])),
                       (float(coef[1] - q * sd[1]), float(coef[1] + q * sd[1])))
