"""Load inertia on the coupled arm: a multi-input fit of the excited axis's link equation.

A one-axis two-inertia fit on the elastic six-axis arm reads the coupling (``M_ij`` with
the other links, which move on their own springs) as a change of the axis's inertia
(``pose.py``). Here the other axes' measured motion enters as additional regressors.
From one run that excites axis ``i`` (the others held by their loops), every axis's
motor angle ``phi_j = theta_m,j / r_j`` and commanded torque ``u_j`` are recorded. At the
excited lines ``w`` (period-averaged DFTs, so ``Phi_j(w)``, ``U_j(w)`` are the responses to
the excitation) the motor equation of each axis gives its spring torque and link angle::

    S_j = r_j z(w) U_j - r_j^2 (-w^2 J_m,j + j w B_m,j) Phi_j      (z: the ZOH of the torque)
    Q_j = Phi_j - S_j / (K_j + j w D_s,j)

and the linearised link equation of axis ``i`` (row ``i`` of ``M q'' + g'(q) dq + B_L q' =
S``, Coriolis is second order) is linear in the unknown row of the mass matrix::

    S_i(w) = sum_j (-w^2 M_ij + G_ij) Q_j(w) + j w B_L,i Q_i(w).

Weighted linear least squares over the lines (real and imaginary parts; each line scaled
by ``1/|S_i|`` so every frequency counts alike) gives ``M_ij``, ``G_ij = dg_i/dq_j`` and
``B_L,i`` with 95 % intervals from ``s^2 (A^T A)^-1``. ``M_ii`` is then the locked-joint
load inertia at the pose, the quantity the gain schedule uses (``RobotModel.load_inertia``).

The other axes' transmissions (``J_m``, ``B_m``, ``K``, ``D_s``, ``r``, Coulomb ``F_c``)
are given (their own runs, or the config); their errors enter ``Q_j`` through the spring
deflection ``S_j / K_j``. Axis ``i``'s ``J_m``, ``K``, ``D_s`` are fitted as well
(:func:`fit_link_row_own`, separable least squares started from the one-axis fit, which
is biased on the coupled arm). Coulomb friction is taken out of each torque as
``F_c sign(w_m)`` (central differences) before the transform: an approximation that, on
the nearly still held axes, limits the accuracy (docs/identification.md).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from .frf import period_spectra

TRANSMISSION = ('gear_ratio', 'motor_inertia', 'motor_damping', 'stiffness', 'spring_damping',
                'coulomb_friction')


class CoupledFitError(ValueError):
    """The record cannot give the coupled fit (missing channels, too few lines)."""


@dataclass
class LinkRow:
    """Row ``i`` of the linearised link dynamics at the pose, with 95 % half-widths."""

    index: int
    mass_row: np.ndarray          # M_ij [kg m^2]
    mass_row_ci: np.ndarray
    stiffness_row: np.ndarray     # G_ij = dg_i/dq_j [N m/rad]
    stiffness_row_ci: np.ndarray
    link_damping: float
    link_damping_ci: float
    rms_misfit: float             # weighted residual RMS (relative to |S_i|)

    @property
    def link_inertia(self) -> float:
        return float(self.mass_row[self.index])

    @property
    def link_inertia_ci95(self) -> tuple[float, float]:
        m, h = self.link_inertia, float(self.mass_row_ci[self.index])
        return m - h, m + h


def transmission(joint) -> dict:
    """The transmission parameters of a ``JointParams`` (or a dict with those keys)."""
    if isinstance(joint, dict):
        return {k: float(joint[k]) for k in TRANSMISSION}
    return {k: float(getattr(joint, k)) for k in TRANSMISSION}


def spectra(data: dict, transmissions: Sequence[dict]) -> tuple[np.ndarray, np.ndarray,
                                                                  np.ndarray]:
    """Period-averaged DFTs at the excited lines: (w [rad/s], U (L, N) net of Coulomb
    friction [N m], Phi (L, N) link-side motor angle [rad])."""
    if 'motor_angles' not in data or 'torques' not in data:
        raise CoupledFitError('the record has no all-axis channels (motor_angles, torques): '
                              'record it with this version of fj-identify')
    theta = np.asarray(data['motor_angles'], dtype=float)
    torque = np.asarray(data['torques'], dtype=float)
    n_joints = theta.shape[1]
    if len(transmissions) != n_joints:
        raise CoupledFitError(f'{len(transmissions)} transmissions for {n_joints} axes')
    n, periods, start = (int(data['samples_per_period']), int(data['periods']),
                         int(data['excitation_start']))
    period = float(data['period'])
    sl = slice(start, start + n * periods)
    lines = np.asarray(data['lines'], dtype=int)
    # with the mirrored hold drift only whole pairs of periods cancel its odd terms
    skip = 1 + (periods - 1) % 2 if float(data.get('hold_drift', 0.0)) > 0 else 1
    if periods - skip < 1:
        raise CoupledFitError(f'{periods} periods leave none to analyse')
    u_k, phi_k = [], []
    for j, t in enumerate(transmissions):
        th = theta[sl, j]
        u = torque[sl, j] - t['coulomb_friction'] * np.sign(np.gradient(th, period))
        u_k.append(period_spectra(u, n, skip)[:, lines].mean(axis=0))
        phi_k.append(period_spectra(th / t['gear_ratio'], n, skip)[:, lines].mean(axis=0))
    w = 2 * np.pi * lines / (n * period)
    return w, np.array(u_k).T, np.array(phi_k).T


def spring_and_link(w: np.ndarray, u: np.ndarray, phi: np.ndarray, t: dict,
                    period: float) -> tuple[np.ndarray, np.ndarray]:
    """``S_j`` and ``Q_j`` of one axis from its motor equation (module docstring)."""
    s = 1j * w
    zoh = (1 - np.exp(-s * period)) / (s * period)
    r = t['gear_ratio']
    spring = r * zoh * u - r * r * (t['motor_inertia'] * s * s + t['motor_damping'] * s) * phi
    link = phi - spring / (t['stiffness'] + t['spring_damping'] * s)
    return spring, link


def _prepared(data: dict, transmissions: Sequence[dict], band):
    t = [transmission(x) for x in transmissions]
    w, u, phi = spectra(data, t)
    if band is not None:
        keep = (w >= 2 * np.pi * band[0]) & (w <= 2 * np.pi * band[1])
        w, u, phi = w[keep], u[keep], phi[keep]
    return t, w, u, phi


def _solve(w, u, phi, t, i, period, scale=None):
    """The weighted linear least squares of the module docstring -> (x, half95, s2, scale,
    residual)."""
    n_joints = phi.shape[1]
    springs, links = zip(*(spring_and_link(w, u[:, j], phi[:, j], t[j], period)
                           for j in range(n_joints)))
    links = np.array(links).T                     # (L, N)
    target = springs[i]
    unknowns = 2 * n_joints + 1
    if 2 * len(w) <= unknowns:
        raise CoupledFitError(f'{len(w)} lines for {unknowns} unknowns: widen the band or '
                              f'lengthen the period')
    a = np.concatenate([-(w ** 2)[:, None] * links, links, (1j * w * links[:, i])[:, None]],
                       axis=1)
    if scale is None:
        scale = 1.0 / np.maximum(np.abs(target), 1e-300)
    a_w, b_w = a * scale[:, None], target * scale
    a_real = np.concatenate([a_w.real, a_w.imag])
    b_real = np.concatenate([b_w.real, b_w.imag])
    col = np.linalg.norm(a_real, axis=0)
    # an axis that did not move (a decoupled plant) has no column: its terms stay 0
    still = col <= 1e-9 * col.max()
    a_real[:, still] = 0.0
    col[still] = 1.0
    x, *_ = np.linalg.lstsq(a_real / col, b_real, rcond=None)
    residual = b_real - (a_real / col) @ x
    dof = max(len(b_real) - unknowns, 1)
    s2 = float(residual @ residual) / dof
    cov = s2 * np.linalg.pinv((a_real / col).T @ (a_real / col))
    half = 1.96 * np.sqrt(np.maximum(np.diag(cov), 0.0)) / col
    return x / col, half, s2, scale, residual


def _row(i, n_joints, x, half, s2) -> LinkRow:
    return LinkRow(i, x[:n_joints], half[:n_joints], x[n_joints:2 * n_joints],
                   half[n_joints:2 * n_joints], float(x[-1]), float(half[-1]),
                   float(np.sqrt(s2)))


def fit_link_row(data: dict, transmissions: Sequence[dict], index: int | None = None,
                 band: tuple[float, float] | None = None) -> LinkRow:
    """Row ``index`` (default: the excited axis) of ``M``, ``g'`` and ``B_L`` (module doc),
    all transmissions given. ``band`` [Hz] limits the lines used (default: all)."""
    i = int(data['joint_index']) if index is None else int(index)
    t, w, u, phi = _prepared(data, transmissions, band)
    x, half, s2, _, _ = _solve(w, u, phi, t, i, float(data['period']))
    return _row(i, phi.shape[1], x, half, s2)


#: The excited axis's transmission terms the separable fit adjusts (as logs).
#: ``B_m`` stays as given: the FRF in the band hardly sees it (the one-axis fit often ends
#: on its bound), and a wild start there would pull the others.
OWN = ('motor_inertia', 'stiffness', 'spring_damping')


def fit_link_row_own(data: dict, transmissions: Sequence[dict],
                     band: tuple[float, float] | None = None) -> tuple[LinkRow, dict]:
    """As :func:`fit_link_row`, with the excited axis's ``J_m``, ``K``, ``D_s``
    fitted too (separable least squares: ``scipy.optimize.least_squares`` over their logs,
    the linear row solved inside; the line weights fixed at the start values, so that
    the fit cannot gain by shrinking ``S_i``). The one-axis fit's values are biased on the
    coupled arm (it reads the coupling as the axis's own dynamics), so they are only the
    start. Returns the row and the excited axis's fitted transmission."""
    from scipy.optimize import least_squares
    i = int(data['joint_index'])
    t, w, u, phi = _prepared(data, transmissions, band)
    period = float(data['period'])
    _, _, _, scale, _ = _solve(w, u, phi, t, i, period)
    start = np.log([t[i][k] for k in OWN])

    def with_own(p):
        trial = list(t)
        trial[i] = dict(t[i], **dict(zip(OWN, np.exp(p))))
        return trial

    def residual(p):
        return _solve(w, u, phi, with_own(p), i, period, scale)[4]

    # within a factor 3 of the start (the one-axis fit is biased, not wild)
    solution = least_squares(residual, start, bounds=(start - np.log(3), start + np.log(3)),
                             x_scale='jac', method='trf')
    own = with_own(solution.x)
    x, half, s2, _, _ = _solve(w, u, phi, own, i, period, scale)
    return _row(i, phi.shape[1], x, half, s2), own[i]


#: Upper end of the lines used, times the axis's identified resonance: above it the link
#: hardly moves (``Q_i`` a small difference of large terms), so the regressor's errors (Coulomb
#: friction taken out only approximately, quantisation) would bias ``M_ii`` low.
BAND_FACTOR = 1.0


def from_run(data: dict, ident, joints: Sequence, band_factor: float = BAND_FACTOR,
             fit_own: bool = True) -> tuple[LinkRow, dict]:
    """The link row of the excited axis from a run record, lines up to ``band_factor``
    times the identified resonance (``ident``: ``analysis.Identification``). The other
    axes' transmissions come from ``joints`` (the config, or their identified values).
    ``fit_own``: the excited axis's ``J_m``, ``K``, ``D_s`` fitted too
    (:func:`fit_link_row_own`, started from its two-inertia fit ``ident``; ``B_m`` from
    ``joints``); else taken from ``joints`` as well (:func:`fit_link_row`: its
    transmission identified before, e.g. ``--identified``), which is the more accurate
    when they are known (docs/identification.md)."""
    i = int(data['joint_index'])
    trans = [transmission(j) for j in joints]
    f_r = float(ident.values['resonance_hz'])
    band = (0.0, band_factor * f_r)
    if not fit_own:
        return fit_link_row(data, trans, band=band), {k: trans[i][k] for k in OWN}
    trans[i].update({k: float(ident.values[k]) for k in OWN + ('coulomb_friction',)
                     if k in ident.values})
    return fit_link_row_own(data, trans, band=band)


#: identified.yaml gets the multi-input result only if every pose's M_ii is this tight.
MAX_CI = 0.10


def nominal_inertia(rows: Sequence[LinkRow], ratios: Sequence[float]) -> tuple[float, float]:
    """The config's ``link_inertia`` (nominal pose) from ``M_ii`` at several poses: weighted
    least squares of ``M_ii(q) = J_nom rho(q)``, ``rho`` the model's inertia ratio at the pose
    (what the gain schedule multiplies by), weights ``1/h_q^2`` (``h`` the 95 % half-widths);
    returns ``(J_nom, 95 % half-width)``."""
    m = np.array([r.link_inertia for r in rows])
    h = np.array([float(r.mass_row_ci[r.index]) for r in rows])
    rho = np.asarray(ratios, dtype=float)
    if len(m) == 0 or len(rho) != len(m) or not np.all(h > 0) or not np.all(rho > 0):
        raise CoupledFitError('need one multi-input row with a positive interval per pose')
    w = 1.0 / h ** 2
    j_nom = float(np.sum(w * rho * m) / np.sum(w * rho * rho))
    return j_nom, float(1.0 / np.sqrt(np.sum(w * rho * rho)))


def identified_values(rows: Sequence[LinkRow], owns: Sequence[dict], ratios: Sequence[float],
                      max_ci: float = MAX_CI) -> tuple[dict, list]:
    """identified.yaml keys of the excited axis from its multi-input fits at the poses:
    ``link_inertia`` (nominal, :func:`nominal_inertia`) and the mean of the fitted
    ``J_m``, ``K``, ``D_s``; and the reasons not to write them (an interval wider than
    ``max_ci``)."""
    reasons = [f'pose {k}: the 95 % interval of the multi-input M_ii is '
               f'+-{100 * r.mass_row_ci[r.index] / abs(r.link_inertia):.1f} % '
               f'(> {100 * max_ci:g} %): raise the amplitude or the number of periods'
               for k, r in enumerate(rows)
               if not r.mass_row_ci[r.index] <= max_ci * abs(r.link_inertia)]
    j_nom, _ = nominal_inertia(rows, ratios)
    values = {'link_inertia': j_nom}
    for key in OWN:
        values[key] = float(np.mean([o[key] for o in owns]))
    return values, reasons
