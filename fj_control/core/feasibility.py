"""Dynamic feasibility of a joint trajectory: the reference the servo will sample, checked
against the joints' limits before the trajectory is accepted.

The check runs on the interpolated reference, not on the waypoints: the trajectory is
built into a :class:`~fj_control.core.trajectory.TrajectorySampler` from the start state
(exactly as the servo will build it) and evaluated on the control ticks ``t_k = k T``
from its start up to its end, which is what the servo samples. Per joint and tick:

* position inside ``position_limits``;
* velocity, acceleration and jerk within ``max_velocity``, ``max_acceleration`` and
  ``max_jerk`` -- each both as the polynomial's derivative and as the difference of
  the next lower derivative over one tick, so that steps at the start, at knots and into
  the final hold (a point 0 at ``t = 0`` away from the start state, a velocity left at the
  last point, an acceleration step between cubic segments) count as what they are;
* the motor torque that the two-inertia model needs (:func:`required_torque`) at the
  worst load inertia of the joint's ``inertia_range``, within ``torque_margin`` times the
  torque limit.

Inverse model (model.py's Eq. 1 with damping; link angle ``q``, motor angle on the link
side ``phi = th_m / r``, spring load ``f = J_L q'' + B_L q'``, which the spring carries:
``K (phi - q) + D_s (phi' - q') = f``)::

    phi'' = q'' + (J_L q'''' + B_L q''') / K                 (D_s f'' / K^2 neglected)
    tau   = r J_m phi'' + r B_m phi' + f / r + F_c sign(q')

The rigid part is ``(r J_m + J_L / r) q''``; the elastic part ``r J_m J_L q'''' / K``
needs the snap, which a jerk-limited profile has only as impulses. The check takes the
snap as the jerk's change over one resonance period ``2 pi / w_r`` of the joint at that
inertia (a centred difference): the part of the reference above the resonance is not
something the drive has to follow torque for torque, while a sustained snap is counted
in full. Gravity, which the per-joint model lacks, enters through an optional
``gravity(q) -> motor torque`` callable (the controller's feedforward ``g(q)/r``).

``policy='scale'`` slows a trajectory down instead of rejecting it: times are stretched
by ``s >= 1`` (velocities given at the points divided by ``s``, accelerations by
``s^2``) with ``s`` from the power law of each violated quantity (``v ~ 1/s``,
``a ~ 1/s^2``, ``j ~ 1/s^3``), then checked again and raised by 10 % until feasible
or ``max_scale``. A position violation is never scaled away (the shape of the path does
not change with time scaling), nor is a step at the start.

Everything is vectorised over ticks and joints and bounded: a trajectory longer than
``max_duration`` is refused before any sampling, and ticks are processed in chunks.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Optional, Sequence

import numpy as np

from .params import RobotConfig
from .trajectory import TrajectoryError, TrajectoryPoints, TrajectorySampler

POLICIES = ('reject', 'scale')

#: Relative slack on every limit, so that a reference planned exactly at a limit passes.
TOLERANCE = 1e-6

#: Ticks evaluated per chunk (memory: about 1 kB per tick and joint).
CHUNK = 4096



@dataclass(frozen=True)
class FeasibilityLimits:
    """Per-joint limits and the inverse model's parameters, each (N,) in command order."""

    names: tuple[str, ...]
    period: float
    position_low: np.ndarray
    position_high: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    jerk: np.ndarray
    torque: np.ndarray              # torque_margin x torque_limit [N m, motor side]
    gear_ratio: np.ndarray
    motor_inertia: np.ndarray
    motor_damping: np.ndarray
    stiffness: np.ndarray
    link_damping: np.ndarray
    coulomb: np.ndarray
    inertia_low: np.ndarray         # link inertia at the low end of inertia_range [kg m^2]
    inertia_high: np.ndarray        # ... at the high end
    torque_margin: float = 0.9
    max_duration: float = 120.0     # [s]; longer trajectories are refused unsampled
    max_scale: float = 20.0         # largest time stretch policy 'scale' may apply

    @classmethod
    def from_robot(cls, robot: RobotConfig, period: float | None = None,
                   torque_margin: float = 0.9, max_duration: float = 120.0,
                   max_scale: float = 20.0) -> 'FeasibilityLimits':
        """Limits of ``robot``'s joints; ``period`` defaults to the controller's."""
        if not (0.0 < torque_margin <= 1.0):
            raise ValueError(f'torque_margin must be in (0, 1], got {torque_margin!r}')
        j = robot.joints

        def col(get) -> np.ndarray:
            array = np.array([float(get(x)) for x in j])
            array.setflags(write=False)
            return array
        return cls(
            names=robot.names,
            period=float(robot.controller.period if period is None else period),
            position_low=col(lambda x: x.position_limits[0]),
            position_high=col(lambda x: x.position_limits[1]),
            velocity=col(lambda x: x.max_velocity),
            acceleration=col(lambda x: x.max_acceleration),
            jerk=col(lambda x: x.max_jerk),
            torque=col(lambda x: torque_margin * x.torque_limit),
            gear_ratio=col(lambda x: x.gear_ratio),
            motor_inertia=col(lambda x: x.motor_inertia),
            motor_damping=col(lambda x: x.motor_damping),
            stiffness=col(lambda x: x.stiffness),
            link_damping=col(lambda x: x.link_damping),
            coulomb=col(lambda x: x.coulomb_friction),
            inertia_low=col(lambda x: x.link_inertia * x.inertia_range[0]),
            inertia_high=col(lambda x: x.link_inertia * x.inertia_range[1]),
            torque_margin=float(torque_margin), max_duration=float(max_duration),
            max_scale=float(max_scale))

    @property
    def n(self) -> int:
        return len(self.names)

    def resonance_period(self, inertia: np.ndarray) -> np.ndarray:
        """``2 pi / w_r`` with ``w_r = sqrt(K (1/J_L + 1/(r^2 J_m)))`` [s], per joint."""
        reflected = self.gear_ratio ** 2 * self.motor_inertia
        return 2.0 * np.pi / np.sqrt(self.stiffness * (1.0 / inertia + 1.0 / reflected))


@dataclass(frozen=True)
class Violation:
    """The worst excess of one quantity: where, when, how much."""

    quantity: str
    joint: int
    time: float          # from the trajectory's start [s]
    value: float
    limit: float
    ratio: float         # |value| / limit (> 1 is a violation)


@dataclass(frozen=True)
class FeasibilityResult:
    """``points`` to run (time-scaled when ``scale > 1``) and ``reason`` ('' = accepted)."""

    points: Optional[TrajectoryPoints]
    reason: str
    scale: float = 1.0
    peaks: tuple[Violation, ...] = ()     # worst ratio of each quantity (of the run points)

    @property
    def accepted(self) -> bool:
        return self.points is not None


def required_torque(q1, q2, q3, snap, inertia, limits: FeasibilityLimits) -> np.ndarray:
    """Motor torque of the inverse two-inertia model (module docstring), (K, N).

    ``q1..q3`` are the link velocity, acceleration and jerk, ``snap`` the fourth
    derivative, ``inertia`` the link inertia (N,); Coulomb friction adds ``F_c`` against
    the motion (nothing at exactly zero velocity).
    """
    r, jm, bm, k = limits.gear_ratio, limits.motor_inertia, limits.motor_damping, limits.stiffness
    bl = limits.link_damping
    spring = inertia * q2 + bl * q1
    motor_acc = q2 + (inertia * snap + bl * q3) / k
    motor_vel = q1 + (inertia * q3 + bl * q2) / k
    return r * jm * motor_acc + r * bm * motor_vel + spring / r + limits.coulomb * np.sign(q1)


def _horner(c: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """Evaluate ascending coefficients ``c`` (K, D, N) at ``tau`` (K, 1)."""
    out = c[:, -1]
    for i in range(c.shape[1] - 2, -1, -1):
        out = out * tau + c[:, i]
    return out


def _derivatives(sampler: TrajectorySampler, ts: np.ndarray) -> np.ndarray:
    """(4, K, N): position, velocity, acceleration and jerk of the segment polynomials
    at ``ts`` (from the trajectory's start; ``ts`` inside ``[0, end)``)."""
    c = sampler.coefficients                          # (S, 6, N)
    starts = sampler.segment_start_times - sampler.start_time
    k = np.clip(np.searchsorted(starts, ts, side='right') - 1, 0, len(starts) - 1)
    tau = (ts - starts[k])[:, None]
    ck = c[k]                                         # (K, 6, N)
    out = np.empty((4,) + ck.shape[:1] + ck.shape[2:])
    for order in range(4):
        if order:
            powers = np.arange(order, 6)
            factor = np.ones(len(powers))
            for m in range(order):
                factor *= powers - m
            ck_d = ck[:, order:] * factor[None, :, None]
        else:
            ck_d = ck
        out[order] = _horner(ck_d, tau)
    return out


def _worst(name: str, values: np.ndarray, limit: np.ndarray, ts: np.ndarray,
           current: Optional[Violation]) -> Optional[Violation]:
    """Update ``current`` with the largest ``|values| / limit`` over (K, N)."""
    if values.size == 0:
        return current
    ratio = np.abs(values) / limit
    ratio[~np.isfinite(ratio)] = np.inf              # overflow or NaN counts as unbounded
    flat = int(np.argmax(ratio))
    i, j = divmod(flat, ratio.shape[1])
    best = float(ratio[i, j])
    if current is not None and current.ratio >= best:
        return current
    return Violation(name, j, float(ts[i]), float(values[i, j]), float(limit[j]), best)


def _position_excess(q: np.ndarray, limits: FeasibilityLimits, ts: np.ndarray,
                     current: Optional[Violation]) -> Optional[Violation]:
    """Position as a ratio > 1 outside the limits: 1 + excess / range."""
    span = limits.position_high - limits.position_low
    excess = np.maximum(q - limits.position_high, limits.position_low - q)
    ratio = 1.0 + excess / span
    ratio[~np.isfinite(ratio)] = np.inf
    flat = int(np.argmax(ratio))
    i, j = divmod(flat, ratio.shape[1])
    best = float(ratio[i, j])
    if current is not None and current.ratio >= best:
        return current
    bound = limits.position_high[j] if q[i, j] > limits.position_high[j] else limits.position_low[j]
    return Violation('position', j, float(ts[i]), float(q[i, j]), float(bound), best)


def evaluate(points: TrajectoryPoints, start: Sequence, limits: FeasibilityLimits,
             gravity: Optional[Callable[[np.ndarray], np.ndarray]] = None
             ) -> tuple[dict[str, Violation], str]:
    """The worst ratio of each quantity over the ticks, or ({}, reason) when ``points``
    cannot be sampled at all. Keys: position, velocity, acceleration, jerk, torque, and
    'start' (the step from the start state at ``t = 0``, in the quantity it is largest)."""
    n = limits.n
    if points.positions.ndim != 2 or points.positions.shape[1] != n:
        return {}, f'trajectory has {points.positions.shape[-1]} joints, the limits {n}'
    duration = float(points.times[-1]) if points.times.size else 0.0
    if not duration <= limits.max_duration:
        return {}, (f'trajectory lasts {duration:.6g} s, longer than the limit '
                    f'{limits.max_duration:g} s')
    p0, v0, a0 = (np.asarray(x, dtype=float) for x in start)
    try:
        sampler = TrajectorySampler(points, 0.0, p0, v0, a0)
    except TrajectoryError as exc:
        return {}, str(exc)
    T = limits.period
    count = max(1, int(math.ceil(duration / T - 1e-9)))      # ticks 0 .. count-1 move
    ts = np.arange(count) * T
    d = np.empty((4, count, n))                              # p, v, a, jerk at the ticks
    for first in range(0, count, CHUNK):
        chunk = slice(first, min(first + CHUNK, count))
        d[:, chunk] = _derivatives(sampler, ts[chunk])
    worst: dict[str, Violation] = {}

    def update(name, values, limit, times):
        found = _worst(name, values, limit, times, worst.get(name))
        if found is not None:
            worst[name] = found
    found = _position_excess(d[0], limits, ts, None)
    worst['position'] = found
    for order, name, limit in ((1, 'velocity', limits.velocity),
                               (2, 'acceleration', limits.acceleration),
                               (3, 'jerk', limits.jerk)):
        update(name, d[order], limit, ts)
        # the next lower derivative's change over each tick, from the start state before
        # tick 0 into the hold after the last tick (position exact, the rest zero)
        before = (p0, v0, a0)[order - 1]
        after = np.asarray(points.positions[-1], dtype=float) if order == 1 else np.zeros(n)
        series = np.vstack([before[None, :], d[order - 1], after[None, :]])
        update(name, np.diff(series, axis=0) / T, limit, np.append(ts, count * T))
    for inertia in (limits.inertia_low, limits.inertia_high):
        snap = _windowed_snap(d[3], limits.resonance_period(inertia), T)
        tau = required_torque(d[1], d[2], d[3], snap, inertia, limits)
        if gravity is not None:
            tau = tau + np.asarray(gravity(d[0]), dtype=float)
        update('torque', tau, limits.torque, ts)
    if points.times[0] == 0.0:     # point 0 at t = 0 replaces the start state: a step
        p, v, _ = sampler.sample(0.0)
        step = None
        for name, diff, limit in (('velocity', (p - p0) / T, limits.velocity),
                                  ('acceleration', (v - v0) / T, limits.acceleration)):
            step = _worst('step ' + name, diff[None, :], limit, np.zeros(1), step)
        worst['start'] = step
    return worst, ''


def _windowed_snap(jerk: np.ndarray, window: np.ndarray, period: float) -> np.ndarray:
    """Snap (K, N) as the jerk's centred change over ``window`` (N,) [s] around each tick:
    ``(j(t + w/2) - j(t - w/2)) / w`` on the tick grid, with zero jerk before the start
    and after the end (rest)."""
    count, n = jerk.shape
    half = np.maximum(1, np.round(0.5 * window / period).astype(int))
    pad = int(half.max())
    padded = np.zeros((count + 2 * pad, n))
    padded[pad:pad + count] = jerk
    out = np.empty_like(jerk)
    k = np.arange(count) + pad
    for j in range(n):
        out[:, j] = (padded[k + half[j], j] - padded[k - half[j], j]) / (2 * half[j] * period)
    return out


def _describe(v: Violation, names: Sequence[str]) -> str:
    units = {'position': 'rad', 'velocity': 'rad/s', 'acceleration': 'rad/s^2',
             'jerk': 'rad/s^3', 'torque': 'N m'}
    if v.quantity == 'position':
        side = 'above' if v.value > v.limit else 'below'
        return (f'{names[v.joint]} at t={v.time:.4f} s: position {v.value:.6g} rad {side} '
                f'the limit {v.limit:.6g} rad')
    what = 'motor torque (worst inertia of the range)' if v.quantity == 'torque' else v.quantity
    unit = units[v.quantity.split()[-1]]
    return (f'{names[v.joint]} at t={v.time:.4f} s: {what} {abs(v.value):.4g} '
            f'{unit} above the limit {v.limit:.4g} {unit}')


def time_scaled(points: TrajectoryPoints, scale: float) -> TrajectoryPoints:
    """The same path ``scale`` times slower: ``t -> s t``, ``v -> v / s``, ``a -> a / s^2``."""
    s = float(scale)
    return TrajectoryPoints(
        points.times * s, points.positions,
        None if points.velocities is None else points.velocities / s,
        None if points.accelerations is None else points.accelerations / (s * s))


_POWER = {'velocity': 1.0, 'acceleration': 2.0, 'jerk': 3.0, 'torque': 2.0}


def check_feasibility(points: TrajectoryPoints, start: Sequence, limits: FeasibilityLimits,
                      policy: str = 'reject',
                      gravity: Optional[Callable[[np.ndarray], np.ndarray]] = None
                      ) -> FeasibilityResult:
    """Accept ``points`` (from the start state ``start = (p, v, a)``), slow them down
    (``policy='scale'``) or reject them with the worst violation named.

    Never raises for bad input: anything that cannot be sampled is a rejection.
    """
    if policy not in POLICIES:
        return FeasibilityResult(None, f'policy must be one of {POLICIES}, got {policy!r}')
    try:
        with np.errstate(all='ignore'):        # overflow is caught as an infinite ratio
            peaks, reason = evaluate(points, start, limits, gravity)
    except (ValueError, FloatingPointError, MemoryError) as exc:
        return FeasibilityResult(None, f'trajectory cannot be checked: {exc}')
    if reason:
        return FeasibilityResult(None, reason)
    violated = [v for v in peaks.values() if v.ratio > 1.0 + TOLERANCE]
    if not violated:
        return FeasibilityResult(points, '', 1.0, tuple(peaks.values()))
    hard = [v for v in violated if v.quantity == 'position'] + (
        [peaks['start']] if 'start' in peaks and peaks['start'].ratio > 1.0 + TOLERANCE else [])
    worst = max(violated, key=lambda v: v.ratio)
    if policy == 'reject' or hard:
        parts = []
        for v in hard + sorted((v for v in violated if v not in hard), key=lambda v: -v.ratio):
            text = _describe(v, limits.names)
            if v is peaks.get('start'):
                text = f'at the start: {text} (a step from the current reference)'
            parts.append(text)
        suffix = '' if policy == 'reject' or not hard else '; time scaling cannot fix it'
        return FeasibilityResult(None, '; '.join(parts) + suffix, 1.0, tuple(peaks.values()))
    scale = max(v.ratio ** (1.0 / _POWER[v.quantity]) for v in violated)
    while scale <= limits.max_scale:
        scaled = time_scaled(points, scale)
        with np.errstate(all='ignore'):
            peaks_s, reason = evaluate(scaled, start, limits, gravity)
        if reason:
            return FeasibilityResult(None, reason, scale)
        if all(v.ratio <= 1.0 + TOLERANCE for k, v in peaks_s.items()):
            return FeasibilityResult(scaled, '', scale, tuple(peaks_s.values()))
        scale *= 1.1
    return FeasibilityResult(None, _describe(worst, limits.names)
                             + f'; not feasible even {limits.max_scale:g} x slower', scale,
                             tuple(peaks.values()))
