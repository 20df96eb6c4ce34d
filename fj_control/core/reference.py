"""Point-to-point references for one joint, sampled at the control period.

Three profiles, all starting and ending at rest:

* :func:`bang_bang` -- time-optimal under velocity and acceleration limits
  (triangle, or trapezoid when the velocity limit binds), sampled exactly from
  its piecewise-polynomial closed form;
* :func:`jerk_limited` -- time-optimal under velocity, acceleration and jerk
  limits, computed by ruckig;
* :func:`smooth_step` -- a quintic or septic polynomial of given duration
  (:func:`smooth_step_duration` gives the shortest duration within limits).

Each returns a :class:`Reference`; :func:`sample` evaluates one at any time.
Units are SI (rad, s); the module does no I/O.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, NamedTuple

import numpy as np
import ruckig

DEFAULT_HOLD = 1.0  # s of final position sampled after the move ends


class ReferenceSample(NamedTuple):
    """Position, velocity, acceleration and jerk at the requested times."""

    position: np.ndarray | float
    velocity: np.ndarray | float
    acceleration: np.ndarray | float
    jerk: np.ndarray | float


Evaluator = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]


@dataclass(frozen=True, eq=False)
class Reference:
    """A sampled one-joint motion from rest to rest.

    ``t`` is ``k * period`` for ``k = 0 .. n-1``; the motion ends at
    ``duration`` and every sample at ``t >= duration`` holds the final position
    with zero velocity, acceleration and jerk. The arrays are read-only.

    ``evaluator`` (optional, not compared or printed) maps an array of times
    inside ``[0, duration)`` to exact ``(position, velocity, acceleration,
    jerk)``; :func:`sample` uses it and falls back to linear interpolation of
    the samples when it is ``None``.
    """

    t: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    jerk: np.ndarray
    duration: float
    evaluator: Evaluator | None = field(default=None, repr=False, compare=False)

    def __post_init__(self) -> None:
        names = ('t', 'position', 'velocity', 'acceleration', 'jerk')
        arrays = [np.array(getattr(self, name), dtype=float) for name in names]
        for name, array in zip(names, arrays):
            if array.ndim != 1:
                raise ValueError(f'Reference.{name} must be 1-D, got shape {array.shape}')
            if len(array) != len(arrays[0]):
                raise ValueError(f'Reference.{name} has {len(array)} samples, '
                                 f't has {len(arrays[0])}')
            if not np.all(np.isfinite(array)):
                raise ValueError(f'Reference.{name} contains non-finite values')
            array.setflags(write=False)
            object.__setattr__(self, name, array)
        t = arrays[0]
        if len(t) < 2:
            raise ValueError('Reference needs at least 2 samples')
        step = t[1] - t[0]
        if t[0] != 0.0 or step <= 0.0 or not np.allclose(np.diff(t), step, rtol=1e-9, atol=0.0):
            raise ValueError('Reference.t must be uniform, increasing and start at 0')
        if not (math.isfinite(self.duration) and 0.0 <= self.duration <= t[-1] + 1e-9 * step):
            raise ValueError(f'Reference.duration {self.duration!r} must lie in [0, t[-1]]')

    @property
    def period(self) -> float:
        """Sampling period [s]."""
        return float(self.t[1] - self.t[0])

    @property
    def start(self) -> float:
        """Initial position [rad]."""
        return float(self.position[0])

    @property
    def goal(self) -> float:
        """Final position [rad]."""
        return float(self.position[-1])


def sample(ref: Reference, t: np.ndarray | float) -> ReferenceSample:
    """Evaluate ``ref`` at arbitrary times ``t`` (scalar or array) [s].

    Boundary cases:

    * ``t < 0`` (before the start): start position, zero derivatives;
    * ``0 <= t < duration``: exact values from ``ref.evaluator`` when present,
      else linear interpolation between the two neighbouring samples (exact on
      a sample);
    * ``t >= duration``, including past the last sample: final position, zero
      derivatives.

    Returns floats for a scalar ``t`` and arrays shaped like ``t`` otherwise.
    """
    times = np.asarray(t, dtype=float)
    if not np.all(np.isfinite(times)):
        raise ValueError('sample: times must be finite')
    flat = times.ravel()
    position = np.where(flat < 0.0, ref.start, ref.goal)
    velocity = np.zeros_like(flat)
    acceleration = np.zeros_like(flat)
    jerk = np.zeros_like(flat)
    moving = (flat >= 0.0) & (flat < ref.duration)
    if np.any(moving):
        inside = flat[moving]
        if ref.evaluator is not None:
            values = ref.evaluator(inside)
        else:
            values = tuple(np.interp(inside, ref.t, series) for series in
                           (ref.position, ref.velocity, ref.acceleration, ref.jerk))
        for out, value in zip((position, velocity, acceleration, jerk), values):
            out[moving] = value
    shaped = [out.reshape(times.shape) for out in (position, velocity, acceleration, jerk)]
    if times.ndim == 0:
        return ReferenceSample(*(float(out) for out in shaped))
    return ReferenceSample(*shaped)


def bang_bang(start: float, goal: float, max_velocity: float, max_acceleration: float,
              period: float, hold: float = DEFAULT_HOLD) -> Reference:
    """Time-optimal rest-to-rest move under velocity and acceleration limits.

    With distance ``d = |goal - start|``, acceleration ``a`` and velocity limit
    ``v``: if ``sqrt(d a) <= v`` the velocity is a triangle of duration
    ``sqrt(4 d / a)`` and peak ``sqrt(d a)``; otherwise a trapezoid that
    accelerates for ``v / a``, cruises for ``d / v - v / a`` and decelerates
    for ``v / a`` (duration ``d / v + v / a``).

    Samples are the exact closed form (no integration). Acceleration is
    right-continuous: ``+a`` from ``t = 0``, ``-a`` from the start of
    deceleration, 0 from ``duration``. Jerk is reported as 0: the profile's
    jerk is zero almost everywhere, with Dirac impulses at the switching
    instants that a sampled array cannot represent.

    Example: axis 1, 0 to -10 deg at 5 rad/s^2 and 110 deg/s is a triangle of
    0.374 s peaking at 53.5 deg/s.
    """
    start, goal = _check_finite(start=start, goal=goal)
    _check_positive(max_velocity=max_velocity, max_acceleration=max_acceleration, period=period)
    _check_hold(hold)
    distance = abs(goal - start)
    direction = math.copysign(1.0, goal - start)
    a = float(max_acceleration)
    if math.sqrt(distance * a) <= max_velocity:
        t_acc = math.sqrt(distance / a)
        t_cruise = 0.0
    else:
        t_acc = max_velocity / a
        t_cruise = distance / max_velocity - t_acc
    peak = a * t_acc
    t_dec = t_acc + t_cruise
    duration = 2.0 * t_acc + t_cruise

    def evaluate(times: np.ndarray):
        times = np.asarray(times, dtype=float)
        rising = times < t_acc
        cruising = (times >= t_acc) & (times < t_dec)
        falling = times >= t_dec
        remaining = duration - times
        progress = np.select(
            [rising, cruising, falling],
            [0.5 * a * times ** 2,
             0.5 * a * t_acc ** 2 + peak * (times - t_acc),
             distance - 0.5 * a * remaining ** 2])
        speed = np.select([rising, cruising, falling], [a * times, peak, a * remaining])
        accel = np.select([rising, cruising, falling], [a, 0.0, -a])
        return (start + direction * progress, direction * speed, direction * accel,
                np.zeros_like(times))

    return _build(start, goal, duration, period, hold, evaluate)


def jerk_limited(start: float, goal: float, max_velocity: float, max_acceleration: float,
                 max_jerk: float, period: float, hold: float = DEFAULT_HOLD) -> Reference:
    """Time-optimal rest-to-rest move under velocity, acceleration and jerk limits.

    Computed offline with ruckig (``Ruckig(1, period)``, ``InputParameter``,
    ``Trajectory``, ``calculate``) and sampled with ``Trajectory.at_time``.
    Ruckig is used because it is a maintained, tested library that gives the
    time-optimal jerk-limited (seven-phase, piecewise-cubic) profile in closed
    form, which a hand-written S-curve would have to re-derive for every case
    (limits reached or not). Jerk is taken analytically from the ruckig
    profile: constant in each phase, right-continuous at the switches.

    The duration is at least that of :func:`bang_bang` with the same velocity
    and acceleration limits, and tends to it as ``max_jerk`` grows.
    """
    start, goal = _check_finite(start=start, goal=goal)
    _check_positive(max_velocity=max_velocity, max_acceleration=max_acceleration,
                    max_jerk=max_jerk, period=period)
    _check_hold(hold)
    if goal == start:
        return _build(start, goal, 0.0, period, hold, None)

    otg = ruckig.Ruckig(1, period)
    inp = ruckig.InputParameter(1)
    inp.current_position = [start]
    inp.current_velocity = [0.0]
    inp.current_acceleration = [0.0]
    inp.target_position = [goal]
    inp.target_velocity = [0.0]
    inp.target_acceleration = [0.0]
    inp.max_velocity = [float(max_velocity)]
    inp.max_acceleration = [float(max_acceleration)]
    inp.max_jerk = [float(max_jerk)]
    trajectory = ruckig.Trajectory(1)
    result = otg.calculate(inp, trajectory)
    if result not in (ruckig.Result.Working, ruckig.Result.Finished):
        raise ValueError(f'jerk_limited: ruckig could not plan the move ({result})')
    duration = float(trajectory.duration)

    profile = trajectory.profiles[0][0]
    phase_ends = profile.brake.duration + np.cumsum(profile.t)
    phase_jerks = np.append(np.asarray(profile.j, dtype=float), 0.0)
    if not math.isclose(phase_ends[-1], duration, rel_tol=1e-9, abs_tol=1e-12):
        raise ValueError('jerk_limited: ruckig profile phases do not add up to its duration')

    def evaluate(times: np.ndarray):
        times = np.asarray(times, dtype=float)
        states = np.array([[values[0] for values in trajectory.at_time(float(time))]
                           for time in times]).reshape(len(times), 3)
        phase = np.searchsorted(phase_ends, times, side='right')
        jerk = np.where(times < profile.brake.duration, 0.0, phase_jerks[phase])
        return states[:, 0], states[:, 1], states[:, 2], jerk

    return _build(start, goal, duration, period, hold, evaluate)


def _polynomial(order: int) -> np.polynomial.Polynomial:
    """Normalised rest-to-rest step s(x) on [0, 1]; order 7 also has zero jerk at the ends."""
    if order == 5:
        return np.polynomial.Polynomial([0, 0, 0, 10, -15, 6])
    if order == 7:
        return np.polynomial.Polynomial([0, 0, 0, 0, 35, -84, 70, -20])
    raise ValueError(f'smooth_step: order must be 5 or 7, got {order!r}')


def _peak(poly: np.polynomial.Polynomial) -> float:
    """max |poly(x)| over x in [0, 1] (endpoints and stationary points)."""
    candidates = [0.0, 1.0] + [r.real for r in poly.deriv().roots()
                               if abs(r.imag) < 1e-12 and 0.0 <= r.real <= 1.0]
    return float(max(abs(poly(x)) for x in candidates))


def smooth_step_duration(distance: float, max_velocity: float, max_acceleration: float,
                         max_jerk: float | None = None, order: int = 5) -> float:
    """Shortest duration of :func:`smooth_step` over ``|distance|`` within the limits.

    For the normalised step ``s(x)`` the peaks scale as ``d c1 / T``,
    ``d c2 / T^2`` and ``d c3 / T^3`` with ``c_k = max |s^(k)|`` (quintic:
    1.875, 10/sqrt(3), 60), so ``T = max(c1 d / v, sqrt(c2 d / a),
    cbrt(c3 d / j))``.
    """
    (distance,) = _check_finite(distance=distance)
    _check_positive(max_velocity=max_velocity, max_acceleration=max_acceleration)
    if max_jerk is not None:
        _check_positive(max_jerk=max_jerk)
    poly = _polynomial(order)
    d = abs(distance)
    times = [_peak(poly.deriv(1)) * d / max_velocity,
             math.sqrt(_peak(poly.deriv(2)) * d / max_acceleration)]
    if max_jerk is not None:
        times.append((_peak(poly.deriv(3)) * d / max_jerk) ** (1.0 / 3.0))
    return max(times)


def smooth_step(start: float, goal: float, duration: float, period: float,
                hold: float = DEFAULT_HOLD, order: int = 5) -> Reference:
    """Polynomial rest-to-rest move of given ``duration``.

    ``position = start + (goal - start) s(t / duration)`` with the quintic
    ``s = 10x^3 - 15x^4 + 6x^5`` (zero velocity and acceleration at both ends)
    or the septic ``s = 35x^4 - 84x^5 + 70x^6 - 20x^7`` (also zero jerk).
    Derivatives are analytic. Use :func:`smooth_step_duration` for the
    shortest duration within given limits.
    """
    start, goal = _check_finite(start=start, goal=goal)
    _check_positive(duration=duration, period=period)
    _check_hold(hold)
    poly = _polynomial(order)
    derivatives = [poly.deriv(k) for k in (1, 2, 3)]
    move = goal - start

    def evaluate(times: np.ndarray):
        x = np.asarray(times, dtype=float) / duration
        return (start + move * poly(x),
                *(move * d(x) / duration ** k for k, d in enumerate(derivatives, start=1)))

    return _build(start, goal, duration, period, hold, evaluate)


def _build(start: float, goal: float, duration: float, period: float, hold: float,
           evaluate: Evaluator | None) -> Reference:
    """Sample ``evaluate`` on ``[0, duration)`` and hold ``goal`` for ``hold`` seconds after."""
    n_move = max(0, math.ceil(duration / period - 1e-9))
    n_hold = max(0, math.ceil(hold / period - 1e-9))
    t = np.arange(max(n_move + n_hold + 1, 2)) * period
    partial = Reference(t=t, position=np.full_like(t, goal), velocity=np.zeros_like(t),
                        acceleration=np.zeros_like(t), jerk=np.zeros_like(t),
                        duration=duration, evaluator=evaluate)
    position, velocity, acceleration, jerk = sample(partial, t)
    return Reference(t=t, position=position, velocity=velocity, acceleration=acceleration,
                     jerk=jerk, duration=duration, evaluator=evaluate)


def _check_finite(**values: float) -> tuple[float, ...]:
    out = []
    for name, value in values.items():
        value = float(value)
        if not math.isfinite(value):
            raise ValueError(f'{name} must be finite, got {value!r}')
        out.append(value)
    return tuple(out)


def _check_positive(**values: float) -> None:
    for name, value in values.items():
        value = float(value)
        if not (math.isfinite(value) and value > 0.0):
            raise ValueError(f'{name} must be positive and finite, got {value!r}')


def _check_hold(hold: float) -> None:
    hold = float(hold)
    if not (math.isfinite(hold) and hold >= 0.0):
        raise ValueError(f'hold must be non-negative and finite, got {hold!r}')
