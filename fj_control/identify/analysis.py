"""From a run's record to the identified joint: FRF, model fit, friction, and the verdict.

The verdict refuses (no ``identified.yaml``) when the 95 % interval of ``K`` or ``J_L``
is wider than +-``max_ci`` (10 %), or when the coherence is low in the band of the
resonances (mean ``gamma^2`` below ``min_coherence`` over ``[0.7 f_a, 1.3 f_r]``), and says
what to change.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from fj_control.core.params import JointParams

from . import fit as fitting
from . import frf as frf_mod

MAX_CI = 0.10
MIN_COHERENCE = 0.8
#: Parameters whose value is written to identified.yaml only if their interval is this tight
#: (the viscous terms are weakly seen by an FRF in the band; else the config's stay).
MAX_CI_WRITTEN = 0.5
GATED = ('stiffness', 'link_inertia')


@dataclass
class Identification:
    joint: str
    pose: str
    frf: frf_mod.Frf
    fit: fitting.FitResult
    friction: fitting.FrictionFit | None
    refusals: list = field(default_factory=list)
    values: dict = field(default_factory=dict)     # parameter -> value (all reported)
    ci95: dict = field(default_factory=dict)
    coupled: object = None      # coupled.LinkRow of a coupled-arm run (multi-input fit)
    coupled_own: dict | None = None   # the excited axis's J_m, K, D_s from that fit

    @property
    def accepted(self) -> bool:
        return not self.refusals

    def written(self) -> dict:
        """The joint parameters that go to identified.yaml (config keys)."""
        out = {}
        for name in ('motor_inertia', 'link_inertia', 'stiffness', 'spring_damping',
                     'motor_damping', 'link_damping', 'coulomb_friction'):
            if name not in self.values:
                continue
            lo, hi = self.ci95[name]
            value = self.values[name]
            if name in GATED or 0.5 * (hi - lo) <= MAX_CI_WRITTEN * abs(value):  # nan: no
                out[name] = float(value)
        return out


def friction_torque(theta: np.ndarray, period: float, coulomb: float) -> np.ndarray:
    """``F_c sign(w_m)`` with ``w_m`` the central difference of the encoder angle (0 at rest)."""
    speed = np.gradient(np.asarray(theta, dtype=float), period)
    return coulomb * np.sign(speed)


def record_frf(data: dict, coulomb: float = 0.0) -> frf_mod.Frf:
    """FRF torque -> motor angle over the excitation phase of a run record.

    With ``coulomb`` > 0 the torque is taken net of the Coulomb friction,
    ``u - F_c sign(w_m)``: the friction is then no longer a nonlinear distortion that the
    linear model reads as extra damping (and a shifted anti-resonance).
    """
    n, periods, start = int(data['samples_per_period']), int(data['periods']), \
        int(data['excitation_start'])
    sl = slice(start, start + n * periods)
    torque = np.asarray(data['torque'], dtype=float)[sl]
    if coulomb > 0:
        torque = torque - friction_torque(np.asarray(data['motor_angle'])[sl],
                                          float(data['period']), coulomb)
    return frf_mod.estimate(torque, data['motor_angle'][sl],
                            data['excitation'][sl], n, np.asarray(data['lines']),
                            float(data['period']), skip=1)


def record_friction(data: dict) -> fitting.FrictionFit | None:
    """Mean torque and motor speed over the last 60 % of each constant-speed hold."""
    phase = np.asarray(data['phase'])
    blend, hold = int(data['blend_samples']), int(data['hold_samples'])
    period = float(data['period'])
    speeds, torques, sds = [], [], []
    for code in sorted(set(phase[phase >= 3].tolist())):
        idx = np.flatnonzero(phase == code)
        if len(idx) < blend + hold:
            continue
        window = idx[blend + int(0.4 * hold): blend + hold]
        theta = np.asarray(data['motor_angle'])[window]
        tau = np.asarray(data['torque'])[window]
        speeds.append((theta[-1] - theta[0]) / ((len(window) - 1) * period))
        torques.append(float(np.mean(tau)))
        # batch means of 10 blocks: the torque is autocorrelated
        blocks = np.array_split(tau, 10)
        sds.append(float(np.std([b.mean() for b in blocks], ddof=1) / math.sqrt(10)))
    if len(speeds) < 3:
        return None
    return fitting.friction_from_segments(np.array(speeds), np.array(torques), np.array(sds))


def identify(data: dict, config: JointParams, pose: str = '', weights: str = 'covariance',
             max_ci: float = MAX_CI, min_coherence: float = MIN_COHERENCE,
             friction_correction: bool = True) -> Identification:
    """The identification of ``config.name`` from a run record.

    A poor but fittable record gives an :class:`Identification` with its refusals; a
    record that cannot be fitted at all (aborted, no response) raises ``FitError``.
    """
    if data.get('abort_reason'):
        raise fitting.FitError(f'the run was aborted: {data["abort_reason"]}')
    friction = record_friction(data)
    coulomb = max(friction.coulomb, 0.0) if (friction is not None and friction_correction) \
        else 0.0
    measured = record_frf(data, coulomb)
    start = dict(motor_inertia=config.motor_inertia, link_inertia=config.link_inertia,
                 stiffness=config.stiffness, spring_damping=config.spring_damping,
                 motor_damping=config.motor_damping, link_damping=config.link_damping,
                 transport_delay_s=0.0)
    refusals = []
    try:
        result = fitting.fit_two_inertia(measured, config.gear_ratio, float(data['period']),
                                         start, weights=weights)
    except fitting.FitError as exc:   # no clear peaks: fit from the config, and refuse
        refusals.append(str(exc))
        result = fitting.fit_two_inertia(measured, config.gear_ratio, float(data['period']),
                                         start, weights=weights, from_peaks=False)
    ident = Identification(config.name, pose, measured, result, friction, refusals)
    ident.values = dict(result.values)
    ident.ci95 = dict(result.ci95)
    if friction is not None:
        ident.values['coulomb_friction'] = max(friction.coulomb, 0.0)
        ident.ci95['coulomb_friction'] = friction.coulomb_ci95
    for name in GATED:
        half = result.relative_halfwidth(name)   # nan on a bound: refused
        if not half <= max_ci:
            ident.refusals.append(
                f'the 95 % interval of {name} is +-{100 * half:.1f} % (> {100 * max_ci:g} %): '
                f'raise the amplitude or the number of periods')
    ratio = result.values['link_inertia'] / config.link_inertia
    lo, hi = config.inertia_range
    if not 0.5 * lo <= ratio <= 2.0 * hi:
        ident.refusals.append(
            f'identified J_L is {ratio:.3g} x the config\'s, far outside its inertia range '
            f'[{lo:g}, {hi:g}]: check the pose and the band (a resonance may be missed)')
    fa, fr = result.values['antiresonance_hz'], result.values['resonance_hz']
    band = (measured.frequency >= 0.7 * fa) & (measured.frequency <= 1.3 * fr)
    if not np.any(band):
        ident.refusals.append(f'no measured line near the resonances {fa:.3g}-{fr:.3g} Hz: '
                              f'move the band to cover them')
    else:
        mean_coherence = float(np.mean(measured.coherence[band]))
        if mean_coherence < min_coherence:
            ident.refusals.append(
                f'mean coherence {mean_coherence:.2f} < {min_coherence:g} in the band of the '
                f'resonances {0.7 * fa:.3g}-{1.3 * fr:.3g} Hz: raise the amplitude, add '
                f'periods, or narrow the band to concentrate the power there')
    return ident
