"""Periodic excitation signals for frequency-response measurement.

Every signal is one period of ``n`` samples at the sample time ``period``; the experiment
repeats it, so the response in steady state is periodic and its DFT over whole periods
has no leakage at the period's harmonics ``f_k = k / (n * period)``.

* :func:`multisine` - flat amplitude on the harmonics in a band, Schroeder phases
  ``phi_k = -pi k (k - 1) / F`` (M. R. Schroeder, "Synthesis of low-peak-factor signals
  and binary sequences with low autocorrelation", IEEE Trans. IT-16, 1970): crest factor
  about 1.7 instead of ~3 for random phases.
* :func:`chirp` - a linear or logarithmic sweep over the band in one period (scipy).
* :func:`prbs` - a maximum-length binary sequence (scipy ``max_len_seq``), each bit held
  ``hold`` samples: the spectrum rolls off like ``sinc`` above ``1 / (hold * period)``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import signal

KINDS = ('multisine', 'chirp', 'prbs')


class ExcitationError(ValueError):
    """An excitation that cannot be built as asked (band, length, amplitude)."""


@dataclass(frozen=True)
class Excitation:
    """One period of an excitation torque and the harmonics it excites."""

    kind: str
    samples: np.ndarray      # (n,) torque [N m], one period
    period: float            # sample time [s]
    lines: np.ndarray        # DFT bins (harmonic numbers) that carry the excitation

    @property
    def n(self) -> int:
        return len(self.samples)

    @property
    def base_frequency(self) -> float:
        """Frequency resolution 1 / (n T) [Hz]."""
        return 1.0 / (self.n * self.period)

    @property
    def frequencies(self) -> np.ndarray:
        """Excited frequencies [Hz]."""
        return self.lines * self.base_frequency

    @property
    def peak(self) -> float:
        return float(np.max(np.abs(self.samples)))

    @property
    def rms(self) -> float:
        return float(np.sqrt(np.mean(self.samples ** 2)))

    @property
    def crest_factor(self) -> float:
        """peak / rms."""
        return self.peak / self.rms

    def spectrum(self) -> np.ndarray:
        """DFT of one period at every bin 0..n/2 (``numpy.fft.rfft``)."""
        return np.fft.rfft(self.samples)


def band_lines(n: int, period: float, band: tuple[float, float]) -> np.ndarray:
    """The harmonics ``k`` of an ``n``-sample period with ``band[0] <= k / (n T) <= band[1]``."""
    lo, hi = float(band[0]), float(band[1])
    nyquist = 0.5 / period
    if not (0 < lo < hi < nyquist):
        raise ExcitationError(f'band must satisfy 0 < low < high < Nyquist {nyquist:g} Hz, '
                              f'got {band!r}')
    f0 = 1.0 / (n * period)
    k = np.arange(math.ceil(lo / f0 - 1e-9), math.floor(hi / f0 + 1e-9) + 1)
    k = k[k >= 1]
    if len(k) < 2:
        raise ExcitationError(f'band {band!r} holds fewer than 2 harmonics of '
                              f'f0 = {f0:g} Hz: lengthen the period')
    return k


def _check(n: int, period: float, amplitude: float) -> None:
    if not (isinstance(n, (int, np.integer)) and n >= 16):
        raise ExcitationError(f'period length must be an integer >= 16 samples, got {n!r}')
    if not (math.isfinite(period) and period > 0):
        raise ExcitationError(f'sample time must be positive, got {period!r}')
    if not (math.isfinite(amplitude) and amplitude > 0):
        raise ExcitationError(f'amplitude must be positive, got {amplitude!r}')


def multisine(n: int, period: float, band: tuple[float, float], amplitude: float) -> Excitation:
    """Flat-spectrum multisine on the harmonics in ``band``, Schroeder phases, peak ``amplitude``.

    ``u[t] = a sum_k cos(2 pi k t / n + phi_k)``, ``phi_k = -pi j (j - 1) / F`` for the
    ``j``-th of the ``F`` lines; ``a`` scales the peak to ``amplitude``.
    """
    _check(n, period, amplitude)
    lines = band_lines(n, period, band)
    count = len(lines)
    j = np.arange(1, count + 1)
    phases = -np.pi * j * (j - 1) / count
    spectrum = np.zeros(n // 2 + 1, dtype=complex)
    spectrum[lines] = np.exp(1j * phases)
    u = np.fft.irfft(spectrum, n)
    u *= amplitude / np.max(np.abs(u))
    return Excitation('multisine', u, period, lines)


def chirp(n: int, period: float, band: tuple[float, float], amplitude: float,
          method: str = 'logarithmic') -> Excitation:
    """A sweep from ``band[0]`` to ``band[1]`` over one period, peak ``amplitude``.

    Repeated, it is periodic; its energy spreads over every harmonic in the band (and a
    little beyond), the lines are those of the band.
    """
    _check(n, period, amplitude)
    lines = band_lines(n, period, band)
    t = np.arange(n) * period
    u = amplitude * signal.chirp(t, band[0], n * period, band[1], method=method, phi=-90.0)
    taper = signal.windows.tukey(n, 0.05)   # no step at the period's wrap-around
    return Excitation('chirp', u * taper, period, lines)


def prbs(order: int, hold: int, period: float, amplitude: float,
         band: tuple[float, float] | None = None) -> Excitation:
    """Maximum-length sequence of ``2**order - 1`` bits, each held ``hold`` samples, +-amplitude.

    The lines are the harmonics up to ``band[1]`` (default: 0.4 / (hold T), where the
    ``sinc`` roll-off is 2 dB) and from ``band[0]`` (default: the first).
    """
    if not (isinstance(order, int) and 4 <= order <= 20):
        raise ExcitationError(f'PRBS order must be an integer in [4, 20], got {order!r}')
    if not (isinstance(hold, int) and hold >= 1):
        raise ExcitationError(f'PRBS hold must be an integer >= 1, got {hold!r}')
    bits = signal.max_len_seq(order)[0].astype(float) * 2.0 - 1.0
    u = amplitude * np.repeat(bits, hold)
    n = len(u)
    _check(n, period, amplitude)
    f0 = 1.0 / (n * period)
    lo, hi = band if band is not None else (f0, 0.4 / (hold * period))
    return Excitation('prbs', u, period, band_lines(n, period, (max(lo, f0), hi)))


def make(kind: str, n: int, period: float, band: tuple[float, float],
         amplitude: float) -> Excitation:
    """The excitation ``kind`` (one of :data:`KINDS`) with ``n`` samples per period.

    For ``prbs`` the order and hold are chosen so that ``(2**order - 1) * hold`` is the
    largest length <= ``n`` whose 2 dB band ``0.4 / (hold T)`` still covers ``band[1]``.
    """
    if kind == 'multisine':
        return multisine(n, period, band, amplitude)
    if kind == 'chirp':
        return chirp(n, period, band, amplitude)
    if kind == 'prbs':
        hold = max(1, int(0.4 / (band[1] * period)))
        order = int(math.floor(math.log2(n / hold + 1)))
        if order < 4:
            raise ExcitationError(f'{n} samples are too few for a PRBS with hold {hold}')
        return prbs(min(order, 20), hold, period, amplitude, band)
    raise ExcitationError(f'excitation must be one of {KINDS}, got {kind!r}')
