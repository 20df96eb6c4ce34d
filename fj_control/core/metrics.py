"""Command-following metrics of one joint's point-to-point (step) response.

Signals are numpy arrays on a uniform time base ``t`` [s]: the link reference
``theta_d(t)`` [rad], the link position ``theta_L(t)`` [rad] and the motor
torque ``tau(t)`` [N m]. ``t_end`` is the time the reference motion ends (it
is constant afterwards). The *move* is ``theta_d[-1] - theta_d[0]``; every
metric is sign-agnostic, i.e. a negative move gives the same numbers as its
mirror image. The *error* is ``e = theta_d - theta_L``.

:func:`step_metrics` gathers all metrics in the units of the experiment table.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

DEFAULT_BAND = math.radians(0.01)   # settling band on |e| [rad]
DEFAULT_WINDOW = 1.0                # residual-vibration window [s]
DEFAULT_MAX_LAG = 0.25              # cross-correlation search range [s]
UNIFORM_RTOL = 1e-6                 # allowed relative deviation of a time step


def servo_delay_50(t: np.ndarray, reference: np.ndarray, response: np.ndarray) -> float:
    """Lag [s] between the 50 % crossings of reference and response.

    The level is ``theta_d[0] + 0.5 * move``. Each signal's crossing time is
    the first instant it reaches the level in the direction of the move,
    linearly interpolated between the two samples around it (``t[0]`` if it
    starts there). Returns ``t_response - t_reference`` (negative if the
    response leads), or ``inf`` if the response never reaches the level.

    Raises ValueError when the move is zero.
    """
    t, reference, response = _check_signals(t, reference=reference, response=response)
    move = reference[-1] - reference[0]
    if move == 0.0:
        raise ValueError('servo_delay_50: the reference does not move (final == initial)')
    level = reference[0] + 0.5 * move
    direction = math.copysign(1.0, move)
    t_reference = _first_crossing(t, direction * reference, direction * level)
    t_response = _first_crossing(t, direction * response, direction * level)
    return t_response - t_reference


def servo_delay_xcorr(t: np.ndarray, reference_velocity: np.ndarray,
                      response_velocity: np.ndarray, max_lag: float = DEFAULT_MAX_LAG) -> float:
    """Lag [s], ``0 <= lag <= max_lag``, maximising the velocity cross-correlation.

    ``c(k) = sum_n v_d[n] v_L[n + k]`` for integer lags ``k`` (response behind
    reference by ``k`` samples). The best ``k`` in ``0 .. floor(max_lag / dt)``
    is refined by the vertex of the parabola through ``c(k-1), c(k), c(k+1)``
    and the result is clipped to ``[0, max_lag]``. For velocities that differ
    by a pure delay this returns that delay, also for a fraction of a sample
    (to the accuracy of the parabolic fit).

    Raises ValueError when either velocity is identically zero.
    """
    t, v_ref, v_resp = _check_signals(t, reference_velocity=reference_velocity,
                                      response_velocity=response_velocity)
    dt = _period(t)
    max_lag = float(max_lag)
    if not math.isfinite(max_lag) or max_lag < dt * (1.0 - UNIFORM_RTOL):
        raise ValueError(f'servo_delay_xcorr: max_lag {max_lag!r} must be at least one sample '
                         f'({dt} s)')
    n_lags = int(math.floor(max_lag / dt + UNIFORM_RTOL))
    if n_lags >= len(t) - 1:
        raise ValueError(f'servo_delay_xcorr: max_lag {max_lag} s is not shorter than the record')
    if not np.any(v_ref) or not np.any(v_resp):
        raise ValueError('servo_delay_xcorr: a velocity is identically zero')
    n = len(t)
    lags = np.arange(-1, n_lags + 2)
    corr = np.array([np.dot(v_resp[k:], v_ref[:n - k]) if k >= 0 else
                     np.dot(v_resp[:n + k], v_ref[-k:]) for k in lags])
    best = int(np.argmax(corr[1:-1])) + 1   # index into corr, lag = lags[best] in 0..n_lags
    left, centre, right = corr[best - 1], corr[best], corr[best + 1]
    curvature = left - 2.0 * centre + right
    offset = 0.5 * (left - right) / curvature if curvature < 0.0 else 0.0
    return float(np.clip((lags[best] + offset) * dt, 0.0, max_lag))


def servo_delay_xcorr_positions(t: np.ndarray, reference: np.ndarray, response: np.ndarray,
                                max_lag: float = DEFAULT_MAX_LAG) -> float:
    """:func:`servo_delay_xcorr` on velocities ``np.gradient(position, t)`` of the positions."""
    t, reference, response = _check_signals(t, reference=reference, response=response)
    return servo_delay_xcorr(t, np.gradient(reference, t), np.gradient(response, t), max_lag)


def settling_time(t: np.ndarray, reference: np.ndarray, response: np.ndarray, t_end: float,
                  band: float = DEFAULT_BAND) -> float:
    """Time [s] after ``t_end`` from which ``|e|`` stays within ``band`` to the end of the record.

    Only samples with ``t >= t_end`` count. Returns 0 if they are all within
    the band, ``inf`` if the last sample is outside it (never settles within
    the record); otherwise, with ``k`` the last sample outside the band, the
    instant ``|e|`` crosses ``band`` between samples ``k`` and ``k + 1``
    (linear interpolation) minus ``t_end``. "Within" means ``|e| <= band``.
    """
    t, reference, response = _check_signals(t, reference=reference, response=response)
    t_end = _check_instant(t, t_end, 't_end')
    band = float(band)
    if not (math.isfinite(band) and band > 0.0):
        raise ValueError(f'settling_time: band must be positive and finite, got {band!r}')
    error = np.abs(reference - response)
    first = int(np.searchsorted(t, t_end - UNIFORM_RTOL * _period(t), side='left'))
    outside = np.flatnonzero(error[first:] > band)
    if outside.size == 0:
        return 0.0
    k = first + int(outside[-1])
    if k == len(t) - 1:
        return math.inf
    fraction = (error[k] - band) / (error[k] - error[k + 1])
    return max(0.0, float(t[k] + fraction * (t[k + 1] - t[k]) - t_end))


def max_tracking_error(reference: np.ndarray, response: np.ndarray) -> float:
    """``max |theta_d - theta_L|`` over the record [rad]."""
    reference, response = _check_series(reference=reference, response=response)
    return float(np.max(np.abs(reference - response)))


def peak_torque(tau: np.ndarray) -> float:
    """``max |tau|`` over the record [N m]."""
    (tau,) = _check_series(tau=tau)
    return float(np.max(np.abs(tau)))


def overshoot(reference_final: float, response: np.ndarray, direction: float) -> float:
    """How far ``response`` goes beyond ``reference_final`` in the direction of motion (>= 0).

    ``max(0, max(sign(direction) * (response - reference_final)))``;
    ``direction`` is the move (or any number of its sign) and must be non-zero.
    """
    (response,) = _check_series(response=response)
    reference_final, direction = float(reference_final), float(direction)
    if not math.isfinite(reference_final):
        raise ValueError(f'overshoot: reference_final must be finite, got {reference_final!r}')
    if not math.isfinite(direction) or direction == 0.0:
        raise ValueError(f'overshoot: direction must be non-zero and finite, got {direction!r}')
    beyond = math.copysign(1.0, direction) * (response - reference_final)
    return max(0.0, float(np.max(beyond)))


def residual_vibration(t: np.ndarray, reference: np.ndarray, response: np.ndarray,
                       t_settle: float, window: float = DEFAULT_WINDOW) -> float:
    """Peak-to-peak of ``e`` [rad] over the samples with ``t_settle <= t <= t_settle + window``.

    ``t_settle`` is the settling instant (``t_end`` + settling time). If the
    record ends before ``t_settle + window`` the samples that remain are used
    (a single sample gives 0). Raises ValueError if ``t_settle`` is not finite
    or lies after the last sample.
    """
    t, reference, response = _check_signals(t, reference=reference, response=response)
    t_settle = _check_instant(t, t_settle, 't_settle')
    window = float(window)
    if not (math.isfinite(window) and window > 0.0):
        raise ValueError(f'residual_vibration: window must be positive and finite, got {window!r}')
    tol = UNIFORM_RTOL * _period(t)
    inside = (t >= t_settle - tol) & (t <= t_settle + window + tol)
    error = (reference - response)[inside]
    return float(np.ptp(error))


DEFAULT_TREND = 0.1   # s: the moving average that residual_oscillation removes


def residual_oscillation(t: np.ndarray, reference: np.ndarray, response: np.ndarray,
                         t_settle: float, window: float = DEFAULT_WINDOW,
                         trend: float = DEFAULT_TREND) -> float:
    """Peak-to-peak [rad] of the *oscillating* part of ``e`` in the residual window.

    :func:`residual_vibration` starts where ``|e|`` enters the settling band, so an error
    that creeps from the band edge to zero already has one band of peak-to-peak with no
    vibration at all. Here the slow part is removed first: ``e`` minus its centred moving
    average over ``trend`` seconds (edges held), then the peak-to-peak over the window.
    A sinusoid faster than ``1/trend`` passes almost unchanged; a creep does not.
    """
    t, reference, response = _check_signals(t, reference=reference, response=response)
    t_settle = _check_instant(t, t_settle, 't_settle')
    from scipy.ndimage import uniform_filter1d
    samples = max(1, int(round(float(trend) / _period(t))) | 1)   # odd, centred
    error = reference - response
    fast = error - uniform_filter1d(error, samples, mode='nearest')
    tol = UNIFORM_RTOL * _period(t)
    inside = (t >= t_settle - tol) & (t <= t_settle + float(window) + tol)
    return float(np.ptp(fast[inside]))


@dataclass(frozen=True)
class StepMetrics:
    """Metrics of one step response in the units of the experiment table.

    ``settling_ms`` is ``inf`` and ``residual_deg`` NaN when the response does
    not settle within the record; ``servo_delay_ms`` is ``inf`` when it never
    reaches 50 % of the move.
    """

    servo_delay_ms: float        # servo_delay_50
    servo_delay_xcorr_ms: float  # servo_delay_xcorr on np.gradient velocities
    settling_ms: float           # settling_time after t_end
    max_error_deg: float         # max_tracking_error
    peak_torque_nm: float        # peak_torque
    residual_deg: float          # residual_vibration after t_end + settling time
    overshoot_deg: float         # overshoot beyond the final reference
    residual_oscillation_deg: float = math.nan   # residual_oscillation, same window


def step_metrics(t: np.ndarray, reference: np.ndarray, response: np.ndarray, torque: np.ndarray,
                 t_end: float, band: float = DEFAULT_BAND, max_lag: float = DEFAULT_MAX_LAG,
                 window: float = DEFAULT_WINDOW) -> StepMetrics:
    """All metrics of one step: inputs in rad, s, N m; outputs in ms, deg, N m.

    ``max_lag`` is shortened to the record length minus one sample when the
    record is shorter than it.
    """
    t, reference, response, torque = _check_signals(t, reference=reference, response=response,
                                                    torque=torque)
    dt = _period(t)
    lag = min(float(max_lag), (len(t) - 2) * dt)
    settle = settling_time(t, reference, response, t_end, band)
    residual = (residual_vibration(t, reference, response, t_end + settle, window)
                if math.isfinite(settle) else math.nan)
    oscillation = (residual_oscillation(t, reference, response, t_end + settle, window)
                   if math.isfinite(settle) else math.nan)
    final = reference[-1]
    return StepMetrics(
        servo_delay_ms=1e3 * servo_delay_50(t, reference, response),
        servo_delay_xcorr_ms=1e3 * servo_delay_xcorr_positions(t, reference, response, lag),
        settling_ms=1e3 * settle,
        max_error_deg=math.degrees(max_tracking_error(reference, response)),
        peak_torque_nm=peak_torque(torque),
        residual_deg=math.degrees(residual),
        overshoot_deg=math.degrees(overshoot(final, response, final - reference[0])),
        residual_oscillation_deg=math.degrees(oscillation),
    )


def _first_crossing(t: np.ndarray, signal: np.ndarray, level: float) -> float:
    """First time ``signal >= level`` (interpolated); ``t[0]`` if at once, ``inf`` if never."""
    reached = np.flatnonzero(signal >= level)
    if reached.size == 0:
        return math.inf
    k = int(reached[0])
    if k == 0:
        return float(t[0])
    fraction = (level - signal[k - 1]) / (signal[k] - signal[k - 1])
    return float(t[k - 1] + fraction * (t[k] - t[k - 1]))


def _check_series(**signals: np.ndarray) -> list[np.ndarray]:
    """1-D, finite, float arrays of one common length >= 2."""
    out = []
    length = None
    for name, signal in signals.items():
        array = np.asarray(signal, dtype=float)
        if array.ndim != 1:
            raise ValueError(f'{name} must be a 1-D array, got shape {array.shape}')
        if length is None:
            length, first = len(array), name
        elif len(array) != length:
            raise ValueError(f'{name} has {len(array)} samples but {first} has {length}')
        if len(array) < 2:
            raise ValueError(f'{name} needs at least 2 samples, got {len(array)}')
        if not np.all(np.isfinite(array)):
            raise ValueError(f'{name} contains non-finite values')
        out.append(array)
    return out


def _check_signals(t: np.ndarray, **signals: np.ndarray) -> list[np.ndarray]:
    """``_check_series`` plus a uniform, increasing time base ``t``."""
    arrays = _check_series(t=t, **signals)
    steps = np.diff(arrays[0])
    step = (arrays[0][-1] - arrays[0][0]) / (len(arrays[0]) - 1)
    if step <= 0.0 or np.max(np.abs(steps - step)) > UNIFORM_RTOL * step:
        raise ValueError('t must be uniformly sampled and increasing '
                         f'(steps within {UNIFORM_RTOL:g} relative)')
    return arrays


def _period(t: np.ndarray) -> float:
    return float((t[-1] - t[0]) / (len(t) - 1))


def _check_instant(t: np.ndarray, instant: float, name: str) -> float:
    instant = float(instant)
    if not math.isfinite(instant):
        raise ValueError(f'{name} must be finite, got {instant!r}')
    if not (t[0] <= instant <= t[-1]):
        raise ValueError(f'{name} {instant} s lies outside the record [{t[0]}, {t[-1]}] s')
    return instant
