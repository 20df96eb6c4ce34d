"""Sampling a joint trajectory the way joint_trajectory_controller users expect.

A trajectory is a list of waypoints with times measured from its start; the
sampler joins the reference state held when the trajectory arrives (the start
state) to those waypoints with one polynomial per segment and answers
``sample(t)`` on an absolute clock. It knows nothing of messages or nodes: a
node converts a ``JointTrajectory`` into :class:`TrajectoryPoints` and calls
:func:`validate_points` itself.

References: ros2_controllers ``joint_trajectory_controller/src/trajectory.cpp``
(boundary cases, cubic and quintic segments); C. de Boor, *A Practical Guide to
Splines*, ch. IV (clamped cubic spline in Hermite form).
"""
from __future__ import annotations

from bisect import bisect_right
from dataclasses import dataclass
from typing import Optional

import numpy as np
from scipy.linalg import solve_banded

#: Interpolation chosen from the fields the points carry.
SPLINE = 'clamped_cubic_spline'   # positions only
CUBIC = 'cubic_hermite'           # positions and velocities
QUINTIC = 'quintic'               # positions, velocities and accelerations


class TrajectoryError(ValueError):
    """Points or a start state that cannot define a trajectory."""


def _frozen_array(value) -> Optional[np.ndarray]:
    if value is None:
        return None
    array = np.array(value, dtype=float)
    array.setflags(write=False)
    return array


@dataclass(frozen=True, eq=False)
class TrajectoryPoints:
    """Waypoints of a joint trajectory, as a ``JointTrajectory`` carries them.

    Attributes
    ----------
    times : (M,) array
        Time of each point from the start of the trajectory [s]; strictly
        increasing and >= 0.
    positions : (M, N) array
        Joint positions at each point, N joints in command order.
    velocities, accelerations : (M, N) array or None
        Joint velocities / accelerations at each point, or None when not given.

    The fields are stored as read-only float copies. Construction does not
    validate (so a bad message can still be described); call
    :func:`validate_points`, or let :class:`TrajectorySampler` do it. Equality is
    identity (``eq=False``): element-wise array comparison has no truth value.
    """

    times: np.ndarray
    positions: np.ndarray
    velocities: Optional[np.ndarray] = None
    accelerations: Optional[np.ndarray] = None

    def __post_init__(self) -> None:
        for name in ('times', 'positions', 'velocities', 'accelerations'):
            object.__setattr__(self, name, _frozen_array(getattr(self, name)))

    @property
    def interpolation(self) -> str:
        """The segment polynomial the given fields select (SPLINE, CUBIC or QUINTIC)."""
        if self.velocities is None:
            return SPLINE
        return CUBIC if self.accelerations is None else QUINTIC


def validate_points(points: TrajectoryPoints) -> str:
    """Return why ``points`` cannot be sampled, or '' when they can.

    Checks, in order: at least one point and one joint; ``positions`` is (M, N)
    and ``times`` is (M,); ``velocities`` and ``accelerations`` are (M, N) when
    given, and accelerations come with velocities; every value is finite; the
    first time is >= 0; times are strictly increasing.
    """
    times, positions = points.times, points.positions
    if times.size == 0 or positions.size == 0:
        return 'trajectory has no points'
    if positions.ndim != 2:
        return f'positions must be (points, joints), got shape {positions.shape}'
    m, n = positions.shape
    if times.shape != (m,):
        return (f'times must have shape ({m},) to match positions {positions.shape}, '
                f'got {times.shape}')
    for name in ('velocities', 'accelerations'):
        field = getattr(points, name)
        if field is not None and field.shape != (m, n):
            return f'{name} must have shape {(m, n)} to match positions, got {field.shape}'
    if points.accelerations is not None and points.velocities is None:
        return 'accelerations given without velocities'
    for name in ('times', 'positions', 'velocities', 'accelerations'):
        field = getattr(points, name)
        if field is not None and not np.all(np.isfinite(field)):
            index = int(np.argwhere(~np.isfinite(field))[0][0])
            return f'{name} not finite (NaN or inf) at point {index}'
    if times[0] < 0:
        return f'times must be >= 0, got {times[0]!r} at point 0'
    steps = np.diff(times)
    if np.any(steps <= 0):
        index = int(np.argmax(steps <= 0)) + 1
        return (f'times must be strictly increasing, got {times[index]!r} at point {index} '
                f'after {times[index - 1]!r}')
    return ''


def _hermite_cubic(h, p0, v0, p1, v1) -> np.ndarray:
    """Ascending coefficients (S, 6, N) of the cubic with p, v given at both ends of each h."""
    h = h[:, None]
    c = np.zeros((len(h), 6, p0.shape[1]))
    c[:, 0] = p0
    c[:, 1] = v0
    c[:, 2] = (3.0 * (p1 - p0) - (2.0 * v0 + v1) * h) / h ** 2
    c[:, 3] = (2.0 * (p0 - p1) + (v0 + v1) * h) / h ** 3
    return c


def _quintic(h, p0, v0, a0, p1, v1, a1) -> np.ndarray:
    """Ascending coefficients (S, 6, N) of the quintic with p, v, a given at both ends."""
    h = h[:, None]
    d = p1 - p0
    c = np.empty((len(h), 6, p0.shape[1]))
    c[:, 0] = p0
    c[:, 1] = v0
    c[:, 2] = 0.5 * a0
    c[:, 3] = (20.0 * d - (8.0 * v1 + 12.0 * v0) * h - (3.0 * a0 - a1) * h ** 2) / (2.0 * h ** 3)
    c[:, 4] = (-30.0 * d + (14.0 * v1 + 16.0 * v0) * h + (3.0 * a0 - 2.0 * a1) * h ** 2) \
        / (2.0 * h ** 4)
    c[:, 5] = (12.0 * d - 6.0 * (v1 + v0) * h - (a0 - a1) * h ** 2) / (2.0 * h ** 5)
    return c


def _clamped_slopes(h, y, v_start, v_end) -> np.ndarray:
    """Knot slopes (K, N) of the C2 cubic spline through y (K, N) with end slopes clamped.

    Interior knot i: h_i m_{i-1} + 2 (h_{i-1} + h_i) m_i + h_{i-1} m_{i+1}
    = 3 (h_i delta_{i-1} + h_{i-1} delta_i), delta_i = (y_{i+1} - y_i) / h_i.
    """
    k = len(y)
    slopes = np.empty_like(y)
    slopes[0], slopes[-1] = v_start, v_end
    if k <= 2:
        return slopes
    delta = np.diff(y, axis=0) / h[:, None]
    left, right = h[:-1], h[1:]                       # h_{i-1}, h_i for interior knots
    rhs = 3.0 * (right[:, None] * delta[:-1] + left[:, None] * delta[1:])
    rhs[0] -= right[0] * v_start
    rhs[-1] -= left[-1] * v_end
    bands = np.zeros((3, k - 2))
    bands[0, 1:] = left[:-1]                          # super-diagonal: h_{i-1} m_{i+1}
    bands[1] = 2.0 * (left + right)
    bands[2, :-1] = right[1:]                         # sub-diagonal: h_i m_{i-1}
    slopes[1:-1] = solve_banded((1, 1), bands, rhs)
    return slopes


def _poly_tables(coefficients: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Position, velocity and acceleration coefficients side by side, (S, 6, 3, N), and the
    jerk's (S, 3, N): ``6 c3 + 24 c4 tau + 60 c5 tau^2``, from ascending coefficients."""
    powers = np.arange(6.0)
    poly = np.zeros(coefficients.shape[:2] + (3,) + coefficients.shape[2:])
    poly[:, :, 0] = coefficients
    poly[:, :5, 1] = coefficients[:, 1:] * powers[1:, None]
    poly[:, :4, 2] = coefficients[:, 2:] * (powers[2:] * powers[1:-1])[:, None]
    jerk = coefficients[:, 3:] * (powers[3:] * powers[2:-1] * powers[1:-2])[:, None]
    return poly, jerk


def _start_array(name: str, value, n: int) -> np.ndarray:
    array = np.zeros(n) if value is None else np.array(value, dtype=float)
    if array.shape != (n,):
        raise TrajectoryError(f'{name} must have shape ({n},) to match the points, '
                              f'got {array.shape}')
    if not np.all(np.isfinite(array)):
        raise TrajectoryError(f'{name} not finite: {array!r}')
    return array


class PreparedTrajectory:
    """The start-independent, O(points) part of a :class:`TrajectorySampler`.

    Built once (off the control tick: validation, knots, every segment's coefficients and
    their derivative tables); :meth:`TrajectorySampler.from_prepared` then binds a start
    time and state in O(1). Segment 0 is the only one that depends on the start state for
    CUBIC and QUINTIC points. The clamped SPLINE couples every slope to the start (through
    the first spline equation), so its slopes are solved for the start state
    ``(assumed_position, assumed_velocity)`` given here; a sampler bound to another start
    re-joins segment 0 only (see ``first_segment``).

    Raises :class:`TrajectoryError` with the :func:`validate_points` reason.
    """

    def __init__(self, points: TrajectoryPoints, assumed_position=None,
                 assumed_velocity=None) -> None:
        error = validate_points(points)
        if error:
            raise TrajectoryError(error)
        n = points.positions.shape[1]
        self.points = points
        self.num_joints = n
        self.interpolation = points.interpolation
        self.degree = 3 if self.interpolation != QUINTIC else 5
        self.taken = bool(points.times[0] == 0.0)       # point 0 replaces the start state
        self.knot_times = points.times if self.taken else np.concatenate([[0.0], points.times])
        self.h = np.diff(self.knot_times)
        p_start = _start_array('start_position', assumed_position, n)
        v_start = _start_array('start_velocity', assumed_velocity, n)
        self.assumed_position, self.assumed_velocity = p_start, v_start
        p = self._knots(points.positions, p_start)
        if self.interpolation == SPLINE:
            self.slopes = _clamped_slopes(self.h, p, v_start, np.zeros(n))
            coefficients = _hermite_cubic(self.h, p[:-1], self.slopes[:-1], p[1:],
                                          self.slopes[1:])
        elif self.interpolation == CUBIC:
            v = self._knots(points.velocities, v_start)
            coefficients = _hermite_cubic(self.h, p[:-1], v[:-1], p[1:], v[1:])
        else:
            v = self._knots(points.velocities, v_start)
            a = self._knots(points.accelerations, np.zeros(n))
            coefficients = _quintic(self.h, p[:-1], v[:-1], a[:-1], p[1:], v[1:], a[1:])
        coefficients.setflags(write=False)
        self.coefficients = coefficients
        self.poly, self.jerk_poly = _poly_tables(coefficients)
        self.poly.setflags(write=False)
        self.jerk_poly.setflags(write=False)

    def _knots(self, field, start):
        return field if self.taken else np.vstack([start, field])

    def start_state(self, position, velocity=None, acceleration=None) -> tuple:
        """The start state as three checked (N,) arrays (zeros where None)."""
        n = self.num_joints
        return (_start_array('start_position', position, n),
                _start_array('start_velocity', velocity, n),
                _start_array('start_acceleration', acceleration, n))

    def first_segment(self, p0, v0, a0) -> tuple[np.ndarray, np.ndarray, bool]:
        """Segment 0's tables ``(6, 3, N)`` and jerk ``(3, N)`` from the start state, and
        whether a SPLINE had to be re-joined (start not the assumed one). O(1)."""
        if len(self.h) == 0:                             # a single point at time 0
            n = self.num_joints
            return np.zeros((6, 3, n)), np.zeros((3, n)), False
        pts, h = self.points, self.h[:1]
        if self.taken:        # segment 0 joins point 0 to point 1
            p_a, p_b = pts.positions[0:1], pts.positions[1:2]
        else:                 # segment 0 joins the start state to point 0
            p_a, p_b = p0[None], pts.positions[0:1]
        rebased = False
        if self.interpolation == SPLINE:
            same = (np.array_equal(v0, self.assumed_velocity)
                    and (self.taken or np.array_equal(p0, self.assumed_position)))
            if same:
                return self.poly[0], self.jerk_poly[0], False
            rebased = True
            c = _hermite_cubic(h, p_a, v0[None], p_b, self.slopes[1:2])
        elif self.interpolation == CUBIC:
            v_a = pts.velocities[0:1] if self.taken else v0[None]
            v_b = pts.velocities[1:2] if self.taken else pts.velocities[0:1]
            c = _hermite_cubic(h, p_a, v_a, p_b, v_b)
        else:
            v_a = pts.velocities[0:1] if self.taken else v0[None]
            v_b = pts.velocities[1:2] if self.taken else pts.velocities[0:1]
            a_a = pts.accelerations[0:1] if self.taken else a0[None]
            a_b = pts.accelerations[1:2] if self.taken else pts.accelerations[0:1]
            c = _quintic(h, p_a, v_a, a_a, p_b, v_b, a_b)
        poly, jerk = _poly_tables(c)
        return poly[0], jerk[0], rebased


class TrajectorySampler:
    """Reference position, velocity and acceleration of a trajectory on an absolute clock.

    Built from validated :class:`TrajectoryPoints`, the absolute time
    ``start_time`` [s] at which the trajectory starts (``times`` count from it),
    and the start state: the reference position, velocity and acceleration held
    at ``start_time`` (velocity and acceleration default to zero).

    Knots are the start state at ``start_time`` followed by point k at
    ``start_time + times[k]``. Segment 0 joins the start state to point 0; when
    ``times[0] == 0`` point 0 replaces the start state and segment 0 is empty
    (point 0 is taken immediately). Segment k >= 1 joins point k-1 to point k.
    Each segment is one polynomial in the local time ``tau = t - t_k``, chosen by
    the fields the points give (:attr:`interpolation`):

    * positions only -> C2 clamped cubic spline through all knots: the first
      slope is the start-state velocity (so velocity is continuous at the start,
      also when ``times[0] == 0``) and the last slope is zero (so velocity is
      continuous into the hold at the end). Position, velocity and acceleration
      are continuous at interior knots; acceleration steps at the start (the
      start-state acceleration is not matched) and at the end (to zero). A
      natural spline was rejected: its end velocity is not zero, so velocity
      would step when the hold begins.
    * positions and velocities -> cubic Hermite per segment (as JTC): position
      and velocity continuous, acceleration steps at knots; segment 0 uses the
      start position and velocity, not its acceleration.
    * positions, velocities and accelerations -> quintic per segment (as JTC):
      position, velocity and acceleration continuous, including at the start.

    Boundary cases of ``sample(t)``, which is right-continuous in ``t``:

    * before the start, ``t < start_time``: the start position, zero velocity
      and acceleration (the reference holds still until the trajectory begins);
    * at ``start_time``: the start state (point 0 if ``times[0] == 0``);
    * on point k with a segment after it, ``t == start_time + times[k]``: the
      segment starting there at ``tau = 0``, so exactly point k's position (and
      its velocity and acceleration where given; for CUBIC the acceleration is
      that of the segment after the point);
    * between points: the segment polynomial;
    * after the end, ``t >= end_time`` (the last point's time, included): the
      last point's position exactly, zero velocity and acceleration. Velocity
      and acceleration given at the last point are not held.
    * empty or malformed points: rejected at construction with
      :class:`TrajectoryError` carrying the :func:`validate_points` reason.

    Coefficients are precomputed as :attr:`coefficients` (segments, 6, N),
    ascending powers of ``tau`` in seconds (zero above degree 3 for cubics);
    ``sample`` bisects the segment start times and evaluates by Horner.
    """

    def __init__(self, points: TrajectoryPoints, start_time: float, start_position,
                 start_velocity=None, start_acceleration=None) -> None:
        plan = PreparedTrajectory(points, start_position, start_velocity)
        self._bind(plan, start_time, *plan.start_state(start_position, start_velocity,
                                                        start_acceleration))

    @classmethod
    def from_prepared(cls, plan: 'PreparedTrajectory', start_time: float, start_position,
                      start_velocity=None, start_acceleration=None) -> 'TrajectorySampler':
        """The sampler of ``plan`` from this start state, in O(1) of the points.

        Only segment 0 depends on the start state (for CUBIC and QUINTIC exactly; for
        SPLINE when the start equals the state ``plan`` assumed, else segment 0 is re-joined
        as a cubic Hermite to point 0's spline slope: position and velocity continuous,
        acceleration steps there, see :attr:`rebased`). Raises ``TrajectoryError`` on a bad
        start state.
        """
        sampler = cls.__new__(cls)
        sampler._bind(plan, start_time, *plan.start_state(start_position, start_velocity,
                                                           start_acceleration))
        return sampler

    def _bind(self, plan: 'PreparedTrajectory', start_time: float, p_start, v_start,
              a_start) -> None:
        start_time = float(start_time)
        if not np.isfinite(start_time):
            raise TrajectoryError(f'start_time must be finite, got {start_time!r}')
        points = plan.points
        self.points = points
        self.interpolation = plan.interpolation
        self._n = plan.num_joints
        self._start_time = start_time
        self._end_time = start_time + float(points.times[-1])
        self._start_position = p_start
        self._end_position = np.array(points.positions[-1])
        self._degree = plan.degree
        self._plan = plan
        self._poly = plan.poly
        self._jerk_poly = plan.jerk_poly
        self._first, self._first_jerk, self.rebased = plan.first_segment(p_start, v_start,
                                                                         a_start)
        starts = start_time + plan.knot_times[:-1]
        self._starts_array = starts
        self._starts = starts.tolist()

    @property
    def start_time(self) -> float:
        """Absolute time the trajectory starts [s]."""
        return self._start_time

    @property
    def end_time(self) -> float:
        """Absolute time of the last point [s]; from then on the sampler holds."""
        return self._end_time

    @property
    def num_joints(self) -> int:
        """Number of joints N."""
        return self._n

    @property
    def coefficients(self) -> np.ndarray:
        """Read-only (segments, 6, N) ascending polynomial coefficients in tau [s] (a copy
        of the prepared ones with segment 0 of this start state: O(points))."""
        c = np.array(self._plan.coefficients)
        if len(c):
            c[0] = self._first[:, 0]
        c.setflags(write=False)
        return c

    @property
    def segment_start_times(self) -> np.ndarray:
        """Absolute start time of each non-empty segment [s], shape (segments,)."""
        return self._starts_array.copy()

    def is_done(self, t: float) -> bool:
        """True once ``t`` has reached the last point's time."""
        return t >= self._end_time

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Reference (position, velocity, acceleration), each (N,), at absolute time ``t``."""
        t = float(t)
        if t < self._start_time:
            return self._start_position.copy(), np.zeros(self._n), np.zeros(self._n)
        if t >= self._end_time:
            return self._end_position.copy(), np.zeros(self._n), np.zeros(self._n)
        k = bisect_right(self._starts, t) - 1
        tau = t - self._starts[k]
        c = self._poly[k] if k else self._first
        r = c[self._degree]
        for i in range(self._degree - 1, -1, -1):
            r = r * tau + c[i]
        return r[0], r[1], r[2]

    def jerk(self, t: float) -> np.ndarray:
        """Reference jerk (N,) at absolute time ``t``: the segment polynomial's third derivative.

        Same boundary cases as :meth:`sample` (zero before the start and from the end on);
        on a point, the jerk of the segment starting there. Zero for cubic segments
        except their constant ``6 c3``.
        """
        t = float(t)
        if t < self._start_time or t >= self._end_time:
            return np.zeros(self._n)
        k = bisect_right(self._starts, t) - 1
        tau = t - self._starts[k]
        c = self._jerk_poly[k] if k else self._first_jerk
        return (c[2] * tau + c[1]) * tau + c[0]

    def snap(self, t: float) -> np.ndarray:
        """Reference snap (fourth derivative, N,) at absolute time ``t``: the segment
        polynomial's ``24 c4 + 120 c5 tau``.

        Same boundary cases as :meth:`jerk`; zero for cubic segments. For the quintic
        segments of dense (p, v, a) points this is what the points allow of the snap of the
        motion they sample (``robust_ff_coupled`` needs it, ``core.coupled_servo``).
        """
        t = float(t)
        if t < self._start_time or t >= self._end_time or self._degree < 4:
            return np.zeros(self._n)
        k = bisect_right(self._starts, t) - 1
        tau = t - self._starts[k]
        c = self._poly[k] if k else self._first       # (6, 3, N): column 0 the coefficients
        return 24.0 * c[4, 0] + 120.0 * c[5, 0] * tau

    def sample_many(self, ts) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Vectorised :meth:`sample` at times ``ts`` (K,); returns three (K, N) arrays."""
        ts = np.atleast_1d(np.asarray(ts, dtype=float))
        if ts.ndim != 1:
            raise TrajectoryError(f'ts must be one-dimensional, got shape {ts.shape}')
        out = np.zeros((3, len(ts), self._n))
        before = ts < self._start_time
        after = ts >= self._end_time
        inside = ~(before | after)
        out[0, before] = self._start_position
        out[0, after] = self._end_position
        if np.any(inside):
            t_in = ts[inside]
            k = np.searchsorted(self._starts_array, t_in, side='right') - 1
            tau = (t_in - self._starts_array[k])[:, None, None]
            c = self._poly[k]                                  # (K_in, 6, 3, N)
            c[k == 0] = self._first
            r = c[:, self._degree]
            for i in range(self._degree - 1, -1, -1):
                r = r * tau + c[:, i]
            out[:, inside] = r.transpose(1, 0, 2)
        return out[0], out[1], out[2]
