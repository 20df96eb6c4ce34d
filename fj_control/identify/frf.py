"""Closed-loop frequency response with the excitation as instrument, averaged over periods.

In closed loop the torque ``u = r - C y`` is correlated with the output noise through the
feedback, so the open-loop estimate ``H1 = S_yu / S_uu`` is biased towards ``-1/C``. The
excitation ``r`` is independent of the noise; with it as instrument

    G(f_k) = S_yr(f_k) / S_ur(f_k) = sum_p Y_p R^* / sum_p U_p R^* = mean_p Y_p / mean_p U_p

on the excited harmonics ``f_k`` of a periodic ``r`` (``R`` is the same every period, so
the cross spectra reduce to the period means of the DFTs). Transient periods are dropped.

Uncertainty (J. Schoukens, R. Pintelon, Y. Rolain, *Mastering System Identification in
100 Exercises*, Wiley 2012, sec. 2.5; periodic excitation, errors in variables): from the
period-to-period sample (co)variances of ``Y_p`` and ``U_p``,

    var(G) = |G|^2 (s_Y^2/|Y|^2 + s_U^2/|U|^2 - 2 Re(s_YU / (Y conj(U)))) / P.

Coherence of the output with the instrument over ``P`` periods,
``gamma^2 = |S_yr|^2 / (S_yy S_rr) = |mean Y_p|^2 / mean |Y_p|^2``, and its 95 % band from
the normalised random error ``eps = sqrt(2) (1 - gamma^2) / (|gamma| sqrt(P))`` (J. S.
Bendat, A. G. Piersol, *Random Data*, 4th ed., Wiley 2010, eq. 9.73).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

Z95 = 1.959964


class FrfError(ValueError):
    """Records that cannot give an FRF (lengths, too few periods)."""


@dataclass(frozen=True)
class Frf:
    """A measured frequency response on the excited lines."""

    frequency: np.ndarray     # [Hz]
    response: np.ndarray      # complex G(f) (output / input)
    sigma: np.ndarray         # standard deviation of the complex G (sqrt(var(G)))
    coherence: np.ndarray     # gamma^2 of the output with the excitation
    coherence_low: np.ndarray     # 95 % band of gamma^2
    coherence_high: np.ndarray
    periods: int              # averaged periods P

    def times(self, factor: np.ndarray) -> 'Frf':
        """The same measurement multiplied by ``factor(f)`` (e.g. ``j w`` for velocity)."""
        factor = np.asarray(factor)
        return Frf(self.frequency, self.response * factor, self.sigma * np.abs(factor),
                   self.coherence, self.coherence_low, self.coherence_high, self.periods)

    def select(self, mask: np.ndarray) -> 'Frf':
        return Frf(self.frequency[mask], self.response[mask], self.sigma[mask],
                   self.coherence[mask], self.coherence_low[mask], self.coherence_high[mask],
                   self.periods)


def coherence_band(gamma2: np.ndarray, periods: int) -> tuple[np.ndarray, np.ndarray]:
    """95 % band of an estimated coherence from ``periods`` averages (Bendat & Piersol 9.73)."""
    g2 = np.clip(gamma2, 1e-12, 1.0)
    eps = np.sqrt(2.0) * (1.0 - g2) / (np.sqrt(g2) * np.sqrt(periods))
    return np.clip(g2 * (1 - Z95 * eps), 0.0, 1.0), np.clip(g2 * (1 + Z95 * eps), 0.0, 1.0)


def period_spectra(signal: np.ndarray, n: int, skip: int = 1) -> np.ndarray:
    """DFT (rfft) of every whole period after the first ``skip``: shape (P, n // 2 + 1)."""
    x = np.asarray(signal, dtype=float)
    periods = len(x) // n - skip
    if periods < 2:
        raise FrfError(f'need at least 2 periods after {skip} transient ones: {len(x)} '
                       f'samples of {n} per period give {periods}')
    blocks = x[skip * n:(skip + periods) * n].reshape(periods, n)
    return np.fft.rfft(blocks, axis=1)


def estimate(u: np.ndarray, y: np.ndarray, r: np.ndarray, n: int, lines: np.ndarray,
             period: float, skip: int = 1) -> Frf:
    """FRF from input ``u`` to output ``y`` with the periodic excitation ``r`` as instrument.

    ``u``, ``y``, ``r`` are aligned sample by sample (``r`` a repetition of one ``n``-sample
    period); the first ``skip`` periods are transient. ``lines`` are the excited bins.
    """
    u, y, r = (np.asarray(a, dtype=float) for a in (u, y, r))
    if not (u.shape == y.shape == r.shape and u.ndim == 1):
        raise FrfError(f'u, y, r must be 1-D of equal length, got {u.shape}, {y.shape}, '
                       f'{r.shape}')
    if not np.all(np.isfinite(u)) or not np.all(np.isfinite(y)):
        raise FrfError('records hold non-finite samples')
    lines = np.asarray(lines, dtype=int)
    uk, yk, rk = (period_spectra(a, n, skip)[:, lines] for a in (u, y, r))
    p = uk.shape[0]
    # the instrument: R is the same each period; S_yr / S_ur keeps its phase reference
    s_yr = np.mean(yk * np.conj(rk), axis=0)
    s_ur = np.mean(uk * np.conj(rk), axis=0)
    if np.any(np.abs(s_ur) == 0):
        raise FrfError('the excitation does not reach the input on some lines')
    g = s_yr / s_ur
    y_mean, u_mean = yk.mean(axis=0), uk.mean(axis=0)
    dy, du = yk - y_mean, uk - u_mean
    var_y = np.sum(np.abs(dy) ** 2, axis=0) / (p - 1)
    var_u = np.sum(np.abs(du) ** 2, axis=0) / (p - 1)
    cov_yu = np.sum(dy * np.conj(du), axis=0) / (p - 1)
    with np.errstate(divide='ignore', invalid='ignore'):
        rel = (var_y / np.abs(y_mean) ** 2 + var_u / np.abs(u_mean) ** 2
               - 2.0 * np.real(cov_yu / (y_mean * np.conj(u_mean)))) / p
        sigma = np.abs(g) * np.sqrt(np.maximum(rel, 0.0))
    # a line the output never showed (e.g. below one encoder count) carries no information
    sigma = np.where(np.isfinite(sigma) & (np.abs(y_mean) > 0), sigma, np.inf)
    s_yy = np.mean(np.abs(yk) ** 2, axis=0)
    s_rr = np.mean(np.abs(rk) ** 2, axis=0)
    gamma2 = np.abs(s_yr) ** 2 / np.maximum(s_yy * s_rr, 1e-300)
    low, high = coherence_band(gamma2, p)
    freq = lines / (n * period)
    return Frf(freq, g, sigma, gamma2, low, high, p)
