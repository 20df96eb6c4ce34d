"""``fj-experiment path``: six-axis path following on the coupled robot (paper sec. 4.2, Figs 9-10).

The path is a rectangle with rounded corners in a horizontal plane near full reach,
followed by the tool point (payload centre) with the flange pointing down. Pipeline:

1. **Geometry** (:class:`RoundedRectangle`): straight sides joined by 90-degree turns whose
   curvature rises and falls smoothly (heading ``phi = phi0 + (pi/2) S(sigma/l)``, ``S`` the
   quintic smooth step), between the same tangent points as a circular arc of the corner
   radius. A circular arc would step the curvature, hence the joint acceleration at
   constant speed; this turn keeps acceleration and jerk of the reference continuous, which
   ``robust_ff``'s feedforward uses. Its peak curvature is 1.73 / radius (58 mm at 0.1 m).
2. **Joint path** ``q(s)``: position IK with the flange down (``RobotModel.inverse_kinematics``,
   ``wrist='down'``, tolerance 1e-11 m) every 1 mm of arc length, warm-started along the
   path; a quintic interpolating spline gives ``q'(s)``, ``q''(s)``, ``q'''(s)``.
3. **Time scaling** (:func:`time_optimal_scaling`): near-time-optimal ``s(t)`` under every
   joint's velocity and acceleration limit by a forward-backward pass on ``x = s'^2`` over
   the 1-mm grid (the classic phase-plane method: maximum acceleration forward, maximum
   deceleration backward, clipped by the maximum-velocity curve), then made jerk-limited by
   two causal moving averages of ``s(t)`` (25 ms and 10 ms; the jerk is then at most about
   (peak s'') / 10 ms), interpolated by one quintic spline on the 0.1 ms grid (so ``s'``,
   ``s''``, ``s'''`` and the joint reference's derivatives are the exact derivatives of one
   smooth function: a JointTrajectory of its (p, v, a) samples every 1 ms gives back its
   jerk within 0.7 % of the peak through the quintic segments of ``core.trajectory``; with
   separately interpolated ``s``, ``s'``, ``s''`` the mismatch, weighted 1/dt^3 by a
   segment's jerk, was 60 %), and finally stretched uniformly in time if the filtered
   motion exceeds a limit anywhere (so the limits hold exactly on the sampled reference).
4. **Control**: each method decentralised per axis (one batch of six joints), designed at
   the model's load inertia at the start pose, ``joint.at_inertia(M_ii(q_0) / link_inertia)``
   -- ``config/robot.yaml``'s ``link_inertia`` is the model's ``M_ii`` at pose iii
   (``docs/robot_model.md``), so these ratios are near 1 (1.05, 1.04, 0.99, 1.07, 1.00, 1.00
   at the start pose), and the plant is the model. Methods
   (:data:`PATH_METHODS`): the paper's four and ``robust_ff`` (``JointController``, gains as
   in the sec. 4.1 experiment, ``SETUPS``/``GainBook``, at that ratio); the peers
   (``core.peers``): ``ppi_ff``, the P-PI cascade with rigid-body feedforward tuned per axis
   at its ratio, and ``shaper_zv`` / ``shaper_zvd``, the conventional loop fed each axis's
   joint reference shaped on the dominant mode of that axis's loop (:func:`shape_path`;
   the axes get different delays, so the command itself leaves the path); and the
   pose-scheduled variants below. The coupling the decentralised design ignores
   (off-diagonal ``M_ij`` up to ``M_35 = 90`` against ``M_55 = 34``) costs damping:
   :func:`coupled_loop_damping` reports the least-damped mode of the linearised coupled
   loop (conventional: 0.17 at 35 Hz, against the 0.70 placed).
   **Scheduling by the pose** (axes 1, 2, 4 reach 1.4-1.6 x their start inertia at the far
   side): with ``pose_gain`` (default) robust_scheduled and robust_ff look up their robust
   gain k at ``M_ii(q_d(t))`` every tick (:class:`PoseSchedule`) -- which changes nothing
   (< 0.001 mm), since this model's k is inertia-independent (``P ~ J_L``, see
   ``schedule``). ``conventional_posesched`` and ``robust_ff_posesched`` in addition switch
   observer and feedback every 20 ms to the nearest of 12 designs per axis built up front
   over the inertia the path visits (:class:`DesignGrid`; one design costs ~16 ms, too
   much to redesign online every tick), carrying the state over (for the conventional
   form, whose integrator holds the whole command, with a bumpless integrator re-set).
5. **Gravity** (:func:`simulate_path`): ``g(q_d)/r`` on every axis (the model's gravity
   at the reference pose through the gear; along the flange-down path only axes 2 and 3
   carry any), by default added at the drive with the link
   reference shifted by the spring twist ``g(q_d)/K`` (deflection compensation), so that
   the observers, which know no gravity, see their own model; the same for every method
   (the shapers: at the shaped pose). ``gravity='offset'`` passes it as the controller's
   ``torque_offset`` instead, which differs only by the missing deflection compensation
   (the controller feeds its observer the torque net of the offset). The plant starts in
   static equilibrium.
6. **Metric**: the distance of the tool point at the *true* link angles (forward
   kinematics) to the nearest point of the *reference* path, max and RMS [mm] over the
   method's record (motion and 0.3 s hold; the shapers' motion is longer by their delay).
"""
from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, NamedTuple, Sequence

import numpy as np
from scipy.interpolate import make_interp_spline
from scipy.spatial import cKDTree

from .core import peers
from .core.joint_controller import JointController, JointDesign, design_joint
from .core.params import JointParams, RobotConfig, load_robot
from .core.gravity import GRAVITY_AXES, GravityFeedforward
from .core.robot_model import JOINTS, POSES, RobotModel
from .core.schedule import GainSchedule
from .experiment import SETUPS, GainBook, MethodSetup, write_csv as write_table
from fj_plant_sim.coupled_plant import CoupledRobotPlant

PATH_METHODS = ('conventional', 'modified', 'robust', 'robust_scheduled', 'robust_aggressive',
                'robust_ff', 'ppi_ff',
                'shaper_zv', 'shaper_zvd', 'conventional_posesched', 'robust_ff_posesched')
CSV_COLUMNS = ('method', 'max_path_error_mm', 'rms_path_error_mm', 'duration_s')
CENTRE = (2.1, 0.0, 0.5)      # m: rectangle centre; far corners at 2.38 m of 2.63 m reach
SIZE = (0.5, 0.8)             # m: extent along x (radial) and y (across)
CORNER_RADIUS = 0.1           # m
PATH_STEP = 1e-3              # m: IK / time-scaling grid along the path
FILTERS = (0.025, 0.010)      # s: moving averages that make s(t) jerk-limited
HOLD = 0.3                    # s recorded after the path ends
FINE = 1e-4                   # s: time grid of the scaling and filtering
_GAUSS = np.polynomial.legendre.leggauss(24)


class PathError(ValueError):
    """A path or trajectory that cannot be built (geometry, IK or limits)."""


def _smooth_step(u):
    return u ** 3 * (10.0 + u * (-15.0 + 6.0 * u))


# --- geometry ------------------------------------------------------------------------------

@dataclass(frozen=True)
class RoundedRectangle:
    """Closed path of arc length ``length`` in the plane ``z = centre[2]``, counter-clockwise
    seen from above, starting and ending at the middle of the side nearest the robot
    (``x = centre[0] - size[0]/2``), heading -y.

    ``size`` is the extent along x and y [m]; ``radius`` the distance of each corner's
    tangent points from the sharp corner (that of a circular arc of this radius). The
    corner is a curvature-continuous turn (see the module docstring).
    """

    centre: tuple[float, float, float] = CENTRE
    size: tuple[float, float] = SIZE
    radius: float = CORNER_RADIUS
    _pieces: tuple = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        lx, ly = self.size
        d = self.radius
        if not (d > 0 and lx > 2 * d and ly > 2 * d):
            raise PathError(f'need 0 < radius < size/2, got size {self.size}, radius {d}')
        turn = d / self.corner_shape()    # corner arc length l, with extent d = l * c
        cx, cy, _ = self.centre
        point = np.array([cx - lx / 2, cy])
        heading = -0.5 * math.pi
        pieces = []
        for straight in (ly / 2 - d, lx - 2 * d, ly - 2 * d, lx - 2 * d):
            pieces.append(('line', point.copy(), heading, straight))
            point = point + straight * np.array([math.cos(heading), math.sin(heading)])
            pieces.append(('turn', point.copy(), heading, turn))
            point = point + d * (np.array([math.cos(heading), math.sin(heading)])
                                 + np.array([-math.sin(heading), math.cos(heading)]))
            heading += 0.5 * math.pi
        pieces.append(('line', point.copy(), heading, ly / 2 - d))
        object.__setattr__(self, '_pieces', tuple(pieces))

    @staticmethod
    def corner_shape() -> float:
        """``c = int_0^1 cos((pi/2) S(u)) du``: a turn of arc length l reaches c l along
        each side (0.588)."""
        x, w = _GAUSS
        u = 0.5 * (x + 1.0)
        return float(0.5 * np.sum(w * np.cos(0.5 * math.pi * _smooth_step(u))))

    @property
    def turn_length(self) -> float:
        """Arc length of one corner turn [m]."""
        return self._pieces[1][3]

    @property
    def peak_curvature(self) -> float:
        """Largest curvature of the turns [1/m] (at their middle): (pi/2) 1.875 / l."""
        return 0.5 * math.pi * 1.875 / self.turn_length

    @property
    def length(self) -> float:
        """Total arc length [m]."""
        return float(sum(p[3] for p in self._pieces))

    @property
    def corners(self) -> np.ndarray:
        """The four sharp corners (4, 3) [m] (the turns cut them)."""
        cx, cy, cz = self.centre
        hx, hy = self.size[0] / 2, self.size[1] / 2
        return np.array([[cx - hx, cy - hy, cz], [cx + hx, cy - hy, cz],
                         [cx + hx, cy + hy, cz], [cx - hx, cy + hy, cz]])

    def points(self, s) -> np.ndarray:
        """Tool points (n, 3) [m] at arc lengths ``s`` (clipped to [0, length])."""
        s = np.clip(np.atleast_1d(np.asarray(s, dtype=float)), 0.0, self.length)
        starts = np.cumsum([0.0] + [p[3] for p in self._pieces])
        index = np.clip(np.searchsorted(starts, s, side='right') - 1, 0, len(self._pieces) - 1)
        out = np.empty((len(s), 3))
        out[:, 2] = self.centre[2]
        x, w = _GAUSS
        for i, (kind, start, heading, length) in enumerate(self._pieces):
            mask = index == i
            if not mask.any():
                continue
            sigma = s[mask] - starts[i]
            if kind == 'line':
                out[mask, :2] = start + sigma[:, None] * np.array([math.cos(heading),
                                                                   math.sin(heading)])
            else:       # Gauss-Legendre quadrature of (cos phi, sin phi) over [0, sigma]
                nodes = 0.5 * sigma[:, None] * (x + 1.0)
                phi = heading + 0.5 * math.pi * _smooth_step(nodes / length)
                half = 0.5 * sigma[:, None]
                out[mask, 0] = start[0] + np.sum(half * w * np.cos(phi), axis=1)
                out[mask, 1] = start[1] + np.sum(half * w * np.sin(phi), axis=1)
        return out


class PathDistance:
    """Distance of points to the nearest point of a path, from a dense polyline of it.

    The polyline has vertices every ``spacing`` of arc length; a query takes the two
    nearest vertices (k-d tree) and the distance to the segments next to each (two, not
    one: on a closed path the first and last vertex coincide, and the nearest may be
    either). With 0.2 mm spacing the polyline departs from the curve by
    ``spacing^2 kappa / 8`` < 0.1 um.
    """

    def __init__(self, path: RoundedRectangle, spacing: float = 2e-4):
        count = int(math.ceil(path.length / spacing)) + 1
        self.vertices = path.points(np.linspace(0.0, path.length, count))
        self._tree = cKDTree(self.vertices)

    def __call__(self, points) -> np.ndarray:
        """Distances (n,) [m] of ``points`` (n, 3) to the path."""
        points = np.atleast_2d(np.asarray(points, dtype=float))
        _, nearest = self._tree.query(points, k=2)
        last = len(self.vertices) - 1
        best = np.full(len(points), np.inf)
        pairs = [(v - 1, v) for v in nearest.T] + [(v, v + 1) for v in nearest.T]
        for a, b in pairs:
            a, b = np.clip(a, 0, last), np.clip(b, 0, last)
            pa, pb = self.vertices[a], self.vertices[b]
            seg = pb - pa
            den = np.maximum(np.einsum('ij,ij->i', seg, seg), 1e-300)
            u = np.clip(np.einsum('ij,ij->i', points - pa, seg) / den, 0.0, 1.0)
            best = np.minimum(best, np.linalg.norm(points - (pa + u[:, None] * seg), axis=1))
        return best


# --- joint path and time scaling -------------------------------------------------------------

def joint_path(model: RobotModel, path: RoundedRectangle, step: float = PATH_STEP,
               q_guess=None) -> tuple[np.ndarray, np.ndarray]:
    """Arc lengths (n,) and IK joint vectors (n, 6) every ``step`` along ``path``.

    Flange down (``wrist='down'``); the first point starts from ``q_guess`` (default pose
    iv, elbow up), every later one from its predecessor.
    """
    count = int(math.ceil(path.length / step)) + 1
    s = np.linspace(0.0, path.length, count)
    targets = path.points(s)
    q = np.empty((count, 6))
    previous = np.asarray(POSES['iv'] if q_guess is None else q_guess, dtype=float)
    for i, target in enumerate(targets):
        previous = model.inverse_kinematics(target, previous, wrist='down', tol=1e-11)
        q[i] = previous
    return s, q


def _acceleration_bounds(dq, ddq, a_max, x):
    """Bounds on s'' from ``|q' s'' + q'' x| <= a_max`` per joint: (lower, upper), (n,)."""
    lo = np.full(len(x), -np.inf)
    hi = np.full(len(x), np.inf)
    for i in range(dq.shape[1]):
        a, b = dq[:, i], ddq[:, i]
        moving = np.abs(a) > 1e-12
        safe = np.where(moving, a, 1.0)
        b1 = (-a_max[i] - b * x) / safe
        b2 = (a_max[i] - b * x) / safe
        lo = np.where(moving, np.maximum(lo, np.minimum(b1, b2)), lo)
        hi = np.where(moving, np.minimum(hi, np.maximum(b1, b2)), hi)
        # where q' = 0 the joint only bounds x (handled in the maximum-velocity curve)
    return lo, hi


def maximum_velocity_curve(dq, ddq, v_max, a_max) -> np.ndarray:
    """Largest ``x = s'^2`` at each grid point (n,) that keeps velocity and acceleration feasible.

    Velocity: ``x <= v_i^2 / q'_i^2``. Acceleration: the interval of admissible s'' must
    not be empty; it shrinks as x grows (the admissible (x, s'') set is convex and holds
    (0, 0)), so its end is found by bisection.
    """
    with np.errstate(divide='ignore'):
        x_vel = np.min(np.where(np.abs(dq) > 1e-12, v_max ** 2 / dq ** 2, np.inf), axis=1)
        x_acc0 = np.min(np.where(np.abs(dq) <= 1e-12,
                                 np.where(np.abs(ddq) > 1e-12, a_max / np.abs(ddq), np.inf),
                                 np.inf), axis=1)
    upper = np.minimum(np.minimum(x_vel, x_acc0), 1e6)
    low, high = np.zeros(len(dq)), upper.copy()
    lo, hi = _acceleration_bounds(dq, ddq, a_max, high)
    feasible = lo <= hi
    low[feasible] = high[feasible]
    for _ in range(60):
        mid = 0.5 * (low + high)
        lo, hi = _acceleration_bounds(dq, ddq, a_max, mid)
        ok = lo <= hi
        low = np.where(ok, mid, low)
        high = np.where(ok, high, mid)
    return low


def time_optimal_scaling(ds: float, dq, ddq, v_max, a_max) -> np.ndarray:
    """``x = s'^2`` at the grid points (n,), rest to rest, under the joint limits.

    Forward: from ``x_0 = 0`` accelerate as hard as the limits allow,
    ``x_{k+1} = min(x_max,k+1, x_k + 2 ds s''_max(x_k))``; backward: from ``x_n = 0``
    decelerate as hard as allowed, ``x_k = min(x_k, x_{k+1} - 2 ds s''_min(x_{k+1}))``.
    Between grid points s'' is constant, ``(x_{k+1} - x_k) / (2 ds)``. Bounds are taken at
    one end of each interval, so a limit may be exceeded by O(ds); the caller checks.
    """
    v_max, a_max = np.asarray(v_max, float), np.asarray(a_max, float)
    x_max = maximum_velocity_curve(dq, ddq, v_max, a_max)
    n = len(x_max)
    x = np.empty(n)
    x[0] = 0.0
    for k in range(n - 1):
        _, hi = _acceleration_bounds(dq[k:k + 1], ddq[k:k + 1], a_max, x[k:k + 1])
        x[k + 1] = max(0.0, min(x_max[k + 1], x[k] + 2.0 * ds * hi[0]))
    x[-1] = 0.0
    for k in range(n - 2, -1, -1):
        lo, _ = _acceleration_bounds(dq[k + 1:k + 2], ddq[k + 1:k + 2], a_max, x[k + 1:k + 2])
        x[k] = max(0.0, min(x[k], x[k + 1] - 2.0 * ds * lo[0]))
    return x


def _moving_average(y: np.ndarray, count: int) -> np.ndarray:
    """Mean of the ``count`` samples before each one (strictly causal: the output at the
    first sample is the signal's rest value 0, so the filtered motion starts at rest)."""
    padded = np.concatenate([np.zeros(count + 1), y])
    c = np.cumsum(padded)
    return (c[count:-1] - c[:-count - 1]) / count


class PathSample(NamedTuple):
    """The path reference at given times: path parameter ``s``, ``s'``, ``s''`` (n,) and the
    joint reference with its first three derivatives (n, 6)."""

    s: np.ndarray
    sd: np.ndarray
    sdd: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    qddd: np.ndarray


@dataclass(frozen=True, eq=False)
class PathTrajectory:
    """The joint reference of the path, sampled at the control period.

    ``t`` (n,), path parameter ``s`` and its derivatives (n,), joint reference ``q``,
    ``qd``, ``qdd``, ``qddd`` (n, 6); ``duration`` the end of the motion (the rest is hold).
    ``evaluator`` (if set) gives the same reference at any times (:meth:`sample`).
    """

    t: np.ndarray
    s: np.ndarray
    sd: np.ndarray
    sdd: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    qddd: np.ndarray
    duration: float
    stretch: float           # uniform time stretch applied after filtering (1 = none)
    evaluator: Callable[[np.ndarray], PathSample] | None = field(default=None, repr=False)

    @property
    def period(self) -> float:
        """Sample period [s]."""
        return float(self.t[1] - self.t[0])

    def sample(self, t) -> PathSample:
        """The reference at times ``t`` (n,) [s], not necessarily on the grid: exact (the
        same interpolation of the filtered ``s(t)`` and the same spline as the samples) with
        an evaluator, else linear between samples. Before 0 and after ``duration`` at rest."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        if self.evaluator is not None:
            return self.evaluator(t)
        out = [np.interp(t, self.t, y) for y in (self.s, self.sd, self.sdd)]
        out += [np.column_stack([np.interp(t, self.t, y[:, i]) for i in range(y.shape[1])])
                for y in (self.q, self.qd, self.qdd, self.qddd)]
        rest = (t < 0.0) | (t >= self.duration)
        for y in out[4:]:
            y[rest] = 0.0
        return PathSample(*out)


def path_trajectory(model: RobotModel, joints: Sequence[JointParams], path: RoundedRectangle,
                    period: float = 1e-3, filters: Sequence[float] = FILTERS,
                    hold: float = HOLD, step: float = PATH_STEP) -> PathTrajectory:
    """IK, time scaling and jerk-limiting filter (module docstring, steps 2-3)."""
    s_grid, q_grid = joint_path(model, path, step)
    spline = make_interp_spline(s_grid, q_grid, k=5)
    d1, d2, d3 = spline.derivative(1), spline.derivative(2), spline.derivative(3)
    v_max = np.array([j.max_velocity for j in joints])
    a_max = np.array([j.max_acceleration for j in joints])
    ds = s_grid[1] - s_grid[0]
    x = time_optimal_scaling(ds, d1(s_grid), d2(s_grid), v_max, a_max)
    # time of each grid point; s'' is constant between them
    sd_grid = np.sqrt(x)
    dt = 2.0 * ds / np.maximum(sd_grid[:-1] + sd_grid[1:], 1e-12)
    t_grid = np.concatenate([[0.0], np.cumsum(dt)])
    u = (x[1:] - x[:-1]) / (2.0 * ds)
    counts = [max(1, int(round(f / FINE))) for f in filters]
    t_end = t_grid[-1] + (sum(counts) + len(counts)) * FINE
    t_fine = np.arange(0.0, t_end + FINE, FINE)
    k = np.clip(np.searchsorted(t_grid, t_fine, side='right') - 1, 0, len(u) - 1)
    tau = t_fine - t_grid[k]
    moving = t_fine < t_grid[-1]
    s = np.where(moving, s_grid[k] + sd_grid[k] * tau + 0.5 * u[k] * tau ** 2, path.length)
    for count in counts:
        s = _moving_average(s, count)
    # one quintic spline of the filtered s(t): s', s'', s''' are its exact derivatives, so
    # the joint reference below is the exact chain rule of one smooth function of time (a
    # JointTrajectory of its samples then reproduces the jerk: see ros_path)
    at_rest = [(1, 0.0), (2, 0.0)]        # the filtered motion starts and ends at rest
    s_of_t = make_interp_spline(t_fine, np.clip(s, 0.0, path.length), k=5,
                                bc_type=(at_rest, at_rest))
    s_derivatives = [s_of_t.derivative(k) for k in (1, 2, 3)]
    s, sd, sdd, sddd = s_of_t(t_fine), *(d(t_fine) for d in s_derivatives)

    def joint_reference(s, sd, sdd, sddd):
        q1, q2, q3 = d1(s), d2(s), d3(s)
        return (spline(s), q1 * sd[:, None], q1 * sdd[:, None] + q2 * (sd ** 2)[:, None],
                q1 * sddd[:, None] + 3.0 * q2 * (sd * sdd)[:, None] + q3 * (sd ** 3)[:, None])

    _, qd, qdd, _ = joint_reference(s, sd, sdd, sddd)
    stretch = max(1.0, float(np.max(np.abs(qd) / v_max)),
                  math.sqrt(float(np.max(np.abs(qdd) / a_max))))
    stretch *= 1.0 + 1e-9
    duration = t_fine[-1] * stretch

    def evaluate(when: np.ndarray) -> PathSample:
        tf = np.clip(when / stretch, 0.0, t_fine[-1])
        s_c = s_of_t(tf)
        sd_c, sdd_c, sddd_c = (d(tf) / stretch ** (k + 1) for k, d in enumerate(s_derivatives))
        q, qd, qdd, qddd = joint_reference(s_c, sd_c, sdd_c, sddd_c)
        # the reference has come to rest by the end of the filters: clean the hold
        rest = (when < 0.0) | (when >= duration)
        qd[rest] = qdd[rest] = qddd[rest] = 0.0
        return PathSample(s_c, sd_c, sdd_c, q, qd, qdd, qddd)

    n = int(math.ceil((duration + hold) / period)) + 1
    t = np.arange(n) * period
    at = evaluate(t)
    return PathTrajectory(t=t, s=at.s, sd=at.sd, sdd=at.sdd, q=at.q, qd=at.qd, qdd=at.qdd,
                          qddd=at.qddd, duration=float(duration), stretch=float(stretch),
                          evaluator=evaluate)


# --- controllers and simulation --------------------------------------------------------------

POSE_SCHEDULED = {'conventional_posesched': 'conventional', 'robust_ff_posesched': 'robust_ff'}
POSE_GAIN_KINDS = ('scheduled', 'scheduled_ff')   # the gains pose_gain schedules by the pose
REDESIGN_PERIOD = 0.02        # s: how often the *_posesched methods pick the nearest design
GRID_POINTS = 12              # designs per axis over the inertia the path visits
DESIGN_ARRAYS = ('phi', 'gamma', 'obs_gain', 'k', 'r', 'stiffness', 'inertia', 'damping',
                 'limit', 'motor_inertia', 'motor_damping', 'spring_damping', 'disturbance',
                 'slope')         # the per-joint numbers of JointController that a design sets


def design_ratios(model: RobotModel, joints: Sequence[JointParams], q) -> np.ndarray:
    """``M_ii(q) / link_inertia`` per axis: the ``at_inertia`` ratio that puts the design on
    the model's inertia at ``q``."""
    return model.load_inertia(q) / np.array([j.link_inertia for j in joints])


def pose_ratios(model: RobotModel, joints: Sequence[JointParams], q) -> np.ndarray:
    """:func:`design_ratios` at every row of ``q`` (n, 6): the inertia ratios along a path."""
    return np.array([design_ratios(model, joints, row) for row in np.atleast_2d(q)])


def method_setup(method: str) -> MethodSetup:
    """The ``experiment.SETUPS`` entry a path method runs with (``*_posesched``: their base
    method's; the shapers: the conventional loop's). ``ppi_ff`` has none."""
    name = POSE_SCHEDULED.get(method, method)
    if name not in SETUPS:
        raise ValueError(f'unknown path method {method!r}; choose from {PATH_METHODS}')
    return SETUPS[name]


def method_design(method: str, joint: JointParams, robot: RobotConfig, ratio: float) -> JointDesign:
    """Observer and feedback of ``method`` for ``joint`` at inertia ``ratio`` (robust_ff and
    its variant: ``ControllerParams.tracking`` with the disturbance observer)."""
    setup = method_setup(method)
    return design_joint(joint.at_inertia(float(ratio)), setup.controller(robot.controller),
                        disturbance=bool(setup.feedforward))


def build_path_controller(method: str, joints: Sequence[JointParams], robot: RobotConfig,
                          ratios, books: Sequence[GainBook]):
    """One decentralised controller for all axes with ``method``, each axis designed at its
    ratio (as ``experiment.build_controller``: robust_ff uses ``ControllerParams.tracking``).

    ``ppi_ff``: the P-PI cascade, each axis tuned at its ratio (``peers.build_ppi_axes``).
    The shapers run the conventional loop (their reference is shaped: :func:`method_reference`).
    """
    if method == 'ppi_ff':
        return peers.build_ppi_axes([j.at_inertia(float(r)) for j, r in zip(joints, ratios)],
                                    robot.controller.period)
    setup = method_setup(method)
    designs = [method_design(method, j, robot, r) for j, r in zip(joints, ratios)]
    design = setup.controller(robot.controller)
    gains = [book.gain(setup.gain, float(r), design) for book, r in zip(books, ratios)]
    n = len(designs)
    return JointController(designs, [setup.modification] * n, gains, [setup.feedforward] * n)


# --- gain scheduling by the pose --------------------------------------------------------------

class PoseSchedule:
    """Robust gain of each axis from the load inertia at the reference pose (issue item 3).

    Per call: ``M_ii(q_d)`` of the model (payload included; one CRBA, ~15 us), the ratio
    to the configured ``link_inertia``, and the axis's :class:`GainSchedule` lookup at it
    (a Horner step). ``schedules`` is one schedule per axis, or None for a method whose
    robust gain is not scheduled (then :meth:`gains` is None).
    """

    def __init__(self, model: RobotModel, joints: Sequence[JointParams],
                 schedules: Sequence[GainSchedule] | None = None):
        self.model = model
        self.link_inertia = np.array([j.link_inertia for j in joints])
        self.schedules = None if schedules is None else tuple(schedules)

    @classmethod
    def for_method(cls, method: str, model: RobotModel, joints: Sequence[JointParams],
                   books: Sequence[GainBook], pose_gain: bool = True) -> 'PoseSchedule':
        """The schedule of ``method``: the gain follows the pose when ``pose_gain`` and the
        method's gain is one of :data:`POSE_GAIN_KINDS` (robust_scheduled, robust_ff and
        robust_ff_posesched); 'robust' keeps its exact LMI gain of the start pose."""
        kind = None if method == 'ppi_ff' else method_setup(method).gain
        if not (pose_gain and kind in POSE_GAIN_KINDS):
            return cls(model, joints, None)
        return cls(model, joints, [b.schedule if kind == 'scheduled' else b.ff_schedule
                                   for b in books])

    def ratios(self, q) -> np.ndarray:
        """``M_ii(q) / link_inertia`` (6,)."""
        return self.model.load_inertia(q) / self.link_inertia

    def gains(self, q) -> np.ndarray | None:
        """Scheduled robust gains k (6,) at the pose ``q``, or None (not scheduled)."""
        if self.schedules is None:
            return None
        return np.array([s.gain(float(r)) for s, r in zip(self.schedules, self.ratios(q))])


def inertia_grid(start: float, low: float, high: float, points: int = GRID_POINTS) -> np.ndarray:
    """Geometric grid of inertia ratios over ``[low, high]`` with ``start`` on it.

    Spacing ``log(high/low)/(points - 1)`` in ``log rho``, anchored at ``start`` (so the
    design at t = 0 is the start-pose design), extended by whole steps to cover both ends:
    ``points`` ratios when ``start`` is an end, one more otherwise; one ratio when the range
    is a point.
    """
    low, high = min(low, start), max(high, start)
    if not (low > 0 and math.isfinite(high)):
        raise ValueError(f'inertia_grid needs 0 < low <= high, got {low!r}, {high!r}')
    if points < 2 or high <= low * (1.0 + 1e-9):
        return np.array([float(start)])
    step = math.log(high / low) / (points - 1)
    first = math.floor(math.log(low / start) / step + 1e-9)
    last = math.ceil(math.log(high / start) / step - 1e-9)
    return float(start) * np.exp(step * np.arange(first, last + 1))


class DesignGrid:
    """A method's designs at a grid of inertia ratios per axis, to switch to along a path.

    ``ratios[i]`` is axis i's grid (:func:`inertia_grid`); each point holds a one-joint
    :class:`JointController` built from :func:`method_design` there, whose
    :data:`DESIGN_ARRAYS` :meth:`install` copies into row i of the running controller. The
    state (``x_hat``, ``torque``, ``iota``) is left as it is: ``x_hat`` and ``torque`` are
    physical quantities of the same plant, and ``iota`` is the integral of the same error.
    """

    def __init__(self, method: str, joints: Sequence[JointParams], robot: RobotConfig,
                 start, low, high, points: int = GRID_POINTS):
        setup = method_setup(method)
        self.ratios = tuple(inertia_grid(float(s), float(lo), float(hi), points)
                            for s, lo, hi in zip(start, low, high))
        self.start = tuple(int(np.argmin(np.abs(np.log(g / s))))
                           for g, s in zip(self.ratios, start))
        self.templates = tuple(
            tuple(JointController([method_design(method, joint, robot, r)], [setup.modification],
                                  [0.0], setup.feedforward) for r in grid)
            for joint, grid in zip(joints, self.ratios))

    @property
    def size(self) -> int:
        """Number of designs over all axes."""
        return sum(len(g) for g in self.ratios)

    def nearest(self, ratios) -> np.ndarray:
        """Index (6,) of each axis's grid point nearest (in log) to ``ratios``."""
        return np.array([int(np.argmin(np.abs(np.log(g / float(r)))))
                         for g, r in zip(self.ratios, ratios)])

    def install(self, ctrl: JointController, axis: int, index: int) -> None:
        """Put design ``index`` of ``axis`` into ``ctrl`` (its state carried over)."""
        template = self.templates[axis][index]
        for name in DESIGN_ARRAYS:
            getattr(ctrl, name)[axis] = getattr(template, name)[0]

    def switch(self, ctrl: JointController, axes, indices, inputs, bumpless: bool = True) -> None:
        """Install design ``indices[j]`` on ``axes[j]`` just before ``ctrl.step(*inputs)``.

        ``inputs`` are that step's arguments (motor angle, the four references, torque
        offset). With ``bumpless`` the integrator of each switched axis is re-set so that
        this step gives the torque the old design would have given (bumpless transfer):
        the torque is affine in ``iota`` with slope ``-k_iota``, so one probe step with each
        design (from the same state, which is then restored) gives the shift.
        """
        if not bumpless:
            for axis, index in zip(axes, indices):
                self.install(ctrl, int(axis), int(index))
            return
        state = ctrl.get_state()
        keep = (ctrl.theta_f.copy(), ctrl.s.copy(), ctrl.fault.copy())
        args, offset = inputs[:5], inputs[5]
        old = ctrl.step(*args, torque_offset=offset)
        ctrl.set_state(state)
        for axis, index in zip(axes, indices):
            self.install(ctrl, int(axis), int(index))
        new = ctrl.step(*args, torque_offset=offset)
        ctrl.set_state(state)
        ctrl.theta_f, ctrl.s, ctrl.fault = keep
        axes = np.asarray(axes, dtype=int)
        ctrl.iota[axes] += (new - old)[axes] / ctrl.k[axes, 0]


# --- references and simulation ----------------------------------------------------------------

def shape_path(ref: PathTrajectory, shapers: Sequence[tuple[np.ndarray, np.ndarray]]
               ) -> PathTrajectory:
    """Each axis's joint reference convolved with its own shaper (``(times, amplitudes)``).

    ``q_i(t) = sum_j A_ij q_d,i(t - t_ij)`` for position, velocity, acceleration and jerk
    alike, with exact delays (:meth:`PathTrajectory.sample`), as ``peers.shape_reference``
    does for one axis. Axes shaped differently no longer move along the path in step, so
    the tool leaves the path: the cost of shaping a multi-axis path. The motion ends
    ``max t_ij`` later; the record is extended by as many whole periods, so the hold after
    it is kept. ``s``, ``sd``, ``sdd`` are those of the unshaped command at the same times.
    """
    if len(shapers) != ref.q.shape[1]:
        raise ValueError(f'shape_path: {ref.q.shape[1]} axes but {len(shapers)} shapers')
    for times, amplitudes in shapers:
        if not math.isclose(float(np.sum(amplitudes)), 1.0, rel_tol=0.0, abs_tol=1e-9):
            raise ValueError('shape_path: shaper amplitudes must sum to 1 (the final pose '
                             'would move)')
    period = ref.period
    delay = max(float(np.max(times)) for times, _ in shapers)
    duration = ref.duration + delay
    t = np.arange(len(ref.t) + math.ceil(delay / period - 1e-9)) * period
    base = ref.sample(t)
    series = [np.zeros_like(base.q) for _ in range(4)]
    for axis, (times, amplitudes) in enumerate(shapers):
        for ti, ai in zip(times, amplitudes):
            copy = ref.sample(t - ti)
            for out, part in zip(series, (copy.q, copy.qd, copy.qdd, copy.qddd)):
                out[:, axis] += ai * part[:, axis]
    q, qd, qdd, qddd = series
    after = t >= duration
    q[after] = ref.q[-1]
    qd[after] = qdd[after] = qddd[after] = 0.0
    return PathTrajectory(t=t, s=base.s, sd=base.sd, sdd=base.sdd, q=q, qd=qd, qdd=qdd,
                          qddd=qddd, duration=duration, stretch=ref.stretch)


def method_reference(method: str, ref: PathTrajectory, joints: Sequence[JointParams],
                     robot: RobotConfig, ratios) -> PathTrajectory:
    """The joint reference ``method`` runs: ``ref`` itself, or for ``shaper_zv`` /
    ``shaper_zvd`` each axis shaped on the dominant mode of its conventional loop at its
    design inertia (``peers.scheduled_shaper``)."""
    kind = peers.SHAPER_KINDS.get(method)
    if kind is None:
        return ref
    return shape_path(ref, [peers.axis_shaper(j.at_inertia(float(r)), robot.controller, kind)
                            for j, r in zip(joints, ratios)])


GRAVITY_MODES = ('drive', 'offset', 'none')


@dataclass
class SimulationLog:
    """What :func:`simulate_path` did besides the plant response (for reports and tests)."""

    t: np.ndarray                          # time of the run (the shapers' is longer)
    duration: float                        # end of the method's reference motion [s]
    reference: PathTrajectory | None = None   # the reference the method ran
    gains: np.ndarray | None = None        # robust gains k per tick (n, 6), if scheduled
    design: np.ndarray | None = None       # grid ratio in use per tick (n, 6), *_posesched
    switches: int = 0                      # design changes over all axes, *_posesched
    grid_size: int = 0                     # designs built up front, *_posesched


def simulate_path(method: str, ref: PathTrajectory, model: RobotModel, joints, robot: RobotConfig,
                  ratios, books, gravity_axes=GRAVITY_AXES, gravity: str = 'drive',
                  coupling: bool = True, pose_gain: bool = True,
                  redesign_period: float = REDESIGN_PERIOD, grid_points: int = GRID_POINTS,
                  bumpless: bool | None = None, log: SimulationLog | None = None
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Run one method along ``ref`` on the coupled plant; link angles and torques (n, 6).

    ``ref`` is the path's reference; a shaper runs its shaped version
    (:func:`method_reference`, a longer record). ``ratios`` are the start-pose design
    inertias. Scheduling by the pose, every tick, from the reference pose ``q_d(t)``:

    * ``pose_gain`` (default on): robust_scheduled, robust_ff and robust_ff_posesched set
      the robust gain k of each axis from ``M_ii(q_d)`` through its gain schedule
      (:class:`PoseSchedule`, ``set_robust_gain``). Their observer and feedback stay at the
      start pose -- a pole-placement design costs ~16 ms per axis, far beyond a 1 ms tick.
    * ``*_posesched``: in addition every ``redesign_period`` the observer and feedback of
      each axis switch to the nearest of ``grid_points`` designs built up front over the
      inertia the path visits (:class:`DesignGrid`), the state carried over. ``bumpless``
      (default None: for the conventional form only) re-sets the integrator so that the
      torque does not jump at a switch (:meth:`DesignGrid.switch`). The conventional
      integrator holds the whole command, so new gains on it jump the torque (on the
      full path 45.9 mm max error without, 19.6 mm with); in robust_ff's tracking form it
      holds only the error, and the torque change at a switch is mostly the feedforward
      taking the new inertia, which is wanted (2.0 mm without, 5.0 mm with).

    ``gravity`` says how the motor torque ``g(q_d)/r`` on ``gravity_axes`` is applied:

    * ``'drive'`` (default): the controller's ``torque_offset`` (added before its torque
      limit; its observer and anti-windup see the torque net of it, so a saturated total
      is accounted for), and the link reference handed to the controller is shifted by the
      spring twist ``g(q_d)/K`` that carries gravity (deflection compensation), with its
      derivatives: exactly what the controller node does (``core.gravity``). The controllers' observers know no
      gravity; seen from them the plant is then exactly their model in deviation
      variables (torsion ``th_s - g/K``), and the link settles on ``q_d``.
    * ``'offset'``: the same ``torque_offset`` without the deflection compensation: the observers take the gravity twist ``g/K``
      of the spring for link motion, and the link settles ``g/K`` off ``q_d``.
    * ``'none'``: no compensation (the integrators carry gravity).

    ``log``, if given, is filled in (:class:`SimulationLog`).
    """
    if gravity not in GRAVITY_MODES:
        raise ValueError(f'gravity must be one of {GRAVITY_MODES}, got {gravity!r}')
    ref = method_reference(method, ref, joints, robot, ratios)
    ctrl = build_path_controller(method, joints, robot, ratios, books)
    period = robot.controller.period
    schedule = PoseSchedule.for_method(method, model, joints, books, pose_gain)
    grid = None
    if method in POSE_SCHEDULED:
        visited = pose_ratios(model, joints, ref.q)
        grid = DesignGrid(method, joints, robot, ratios, visited.min(0), visited.max(0),
                          grid_points)
        every = max(1, int(round(redesign_period / period)))
        current = np.array(grid.start)
        if bumpless is None:          # the integrator carries the command only without ff
            bumpless = not method_setup(method).feedforward
    plant = CoupledRobotPlant(joints, model, period, coupling=coupling)
    plant.reset(ref.q[0], preload=True)
    ctrl.reset(plant.measured_motor_angle)
    feedforward = GravityFeedforward(model, joints, gravity_axes)
    offset = np.array([feedforward.torque(q) for q in ref.q])
    position, velocity, acceleration, jerk = ref.q, ref.qd, ref.qdd, ref.qddd
    if gravity == 'drive':        # the controller node's compensation (core.gravity)
        shifted = [feedforward.reference(*row) for row in zip(ref.q, ref.qd, ref.qdd, ref.qddd)]
        position, velocity, acceleration, jerk = (np.array(c) for c in
                                                  tuple(zip(*shifted))[1:])
    elif gravity == 'none':
        offset = np.zeros_like(offset)
    n = len(ref.t)
    link = np.empty_like(ref.q)
    torque = np.empty_like(ref.q)
    gains = np.empty((n, ctrl.n)) if schedule.schedules is not None else None
    design = np.empty((n, ctrl.n)) if grid is not None else None
    switches = 0
    for i in range(n):
        if gains is not None:
            gains[i] = schedule.gains(ref.q[i])
            ctrl.set_robust_gain(gains[i])
        inputs = (plant.measured_motor_angle, position[i], velocity[i], acceleration[i],
                  jerk[i], offset[i])
        if grid is not None:
            if i % every == 0:
                wanted = grid.nearest(schedule.ratios(ref.q[i]))
                changed = np.flatnonzero(wanted != current)
                if changed.size:
                    grid.switch(ctrl, changed, wanted[changed], inputs, bumpless)
                    switches += changed.size
                current = wanted
            design[i] = [g[c] for g, c in zip(grid.ratios, current)]
        link[i] = plant.link_angle               # at t_i, where the reference is scored
        plant.step(ctrl.step(*inputs[:5], torque_offset=inputs[5]))
        torque[i] = plant.applied_torque
    if log is not None:
        log.t, log.duration, log.reference = ref.t, ref.duration, ref
        log.gains, log.design = gains, design
        log.switches, log.grid_size = switches, (grid.size if grid is not None else 0)
    return link, torque


def coupled_loop_damping(method: str, q, model: RobotModel, joints, robot: RobotConfig,
                         ratios, books, gravity_axes=GRAVITY_AXES, eps: float = 1e-7
                         ) -> tuple[float, float]:
    """Smallest damping ratio and its frequency [Hz] of the linearised closed loop at rest at ``q``.

    The loop is the coupled plant (no friction, no quantisation, no torque limit) with the
    method's six decentralised controllers, gravity applied the ``'drive'`` way, holding
    ``q``. Its one-period map is linearised by central differences of the actual ``step``
    code around the equilibrium (66 states: plant 24, controllers 6 x 7; the P-PI 6 x 3);
    the damping follows from its eigenvalues as in ``closed_loop.damping_ratios``. For
    comparison, the decoupled design loop of each axis has the damping its poles were
    placed for. The shapers' loop is the conventional one; at the start pose the
    ``*_posesched`` methods run their base method's design.
    """
    from .core.closed_loop import damping_ratios
    smooth = [dataclasses.replace(j, coulomb_friction=0.0) for j in joints]
    ctrl = build_path_controller(method, joints, robot, ratios, books)
    period = robot.controller.period
    plant = CoupledRobotPlant(smooth, model, period, quantise=False)
    q = np.asarray(q, dtype=float)
    plant.reset(q, preload=True)
    ctrl.reset(plant.motor_angle)
    ctrl.limit = np.full(ctrl.n, np.inf)
    plant.limit = np.full(plant.n, np.inf)
    feedforward = GravityFeedforward(model, joints, gravity_axes)
    offset, target = feedforward.torque(q), q + feedforward.twist(q)   # as 'drive'
    theta_m0 = ctrl.theta_m0.copy()
    zero = np.zeros(plant.n)
    n_plant = plant.x.size

    def advance(state):
        plant.x = state[:n_plant].reshape(plant.x.shape).copy()
        ctrl.set_state(state[n_plant:].reshape(ctrl.n, -1))
        ctrl.theta_m0 = theta_m0.copy()
        plant.step(ctrl.step(plant.motor_angle, target, zero, zero, zero, torque_offset=offset))
        return np.concatenate([plant.x.ravel(), ctrl.get_state().ravel()])

    rest = np.concatenate([plant.x.ravel(), ctrl.get_state().ravel()])
    jacobian = np.empty((rest.size, rest.size))
    for i in range(rest.size):
        delta = np.zeros(rest.size)
        delta[i] = eps
        jacobian[:, i] = (advance(rest + delta) - advance(rest - delta)) / (2.0 * eps)
    zeta, wn = damping_ratios(jacobian, period)
    worst = int(np.argmin(zeta))
    return float(zeta[worst]), float(wn[worst] / (2.0 * math.pi))


def tool_points(model: RobotModel, q) -> np.ndarray:
    """Tool points (n, 3) [m] of joint vectors (n, 6)."""
    return np.array([model.forward_kinematics(row) for row in q])


@dataclass
class PathRun:
    """Everything one call of :func:`run_path` computed (for figures and tests)."""

    path: RoundedRectangle
    ref: PathTrajectory
    ratios: np.ndarray               # design M_ii(q_0) / link_inertia per axis
    inertia_span: np.ndarray         # (2, 6): min and max of M_ii(q) / M_ii(q_0) along the path
    tool: dict[str, np.ndarray]       # method -> (n, 3) tool points of the true links
    error: dict[str, np.ndarray]      # method -> (n,) path error [m]
    torque: dict[str, np.ndarray]
    rows: list[dict]
    logs: dict[str, SimulationLog] = field(default_factory=dict)   # method -> time grid etc.
    elapsed: dict[str, float] = field(default_factory=dict)        # method -> wall time [s]


def run_path(out_dir: Path | str | None = None, methods: Sequence[str] = PATH_METHODS,
             robot: RobotConfig | None = None, model: RobotModel | None = None,
             path: RoundedRectangle | None = None, figures: bool = True,
             details: bool = False, gravity: str = 'drive', damping: bool = True,
             pose_gain: bool = True, redesign_period: float = REDESIGN_PERIOD,
             grid_points: int = GRID_POINTS, **trajectory_options):
    """Run the sec. 4.2 path for each method; one row per method (CSV/figures in ``out_dir``).

    Rows: ``method``, ``max_path_error_mm``, ``rms_path_error_mm``, ``duration_s`` (the
    method's motion, without the hold: for the shapers the shaped one, later by the
    largest shaper delay), plus ``end_path_error_mm`` (at the end of the hold),
    ``peak_torque_ratio`` (largest |tau| / limit), ``command_path_error_mm`` (largest
    distance of the tool at the *commanded* joint angles to the path: 0 but for the
    shapers, whose per-axis shaping bends the path), ``switches`` (design changes of the
    ``*_posesched`` methods) and, with ``damping``, ``zeta_min`` and ``zeta_hz``
    (:func:`coupled_loop_damping` at the start pose). The errors are over the method's
    whole record (motion and 0.3 s hold). ``gravity``, ``pose_gain``, ``redesign_period``,
    ``grid_points``: see :func:`simulate_path`. With ``details`` returns a :class:`PathRun`
    instead of the rows.
    """
    robot = robot or load_robot()
    model = model or RobotModel()
    path = path or RoundedRectangle()
    joints = robot.joints
    for method in methods:
        if method != 'ppi_ff':
            method_setup(method)                  # unknown names fail before any work
    ref = path_trajectory(model, joints, path, robot.controller.period, **trajectory_options)
    ratios = design_ratios(model, joints, ref.q[0])
    visited = pose_ratios(model, joints, ref.q[::20]) / ratios
    books = [GainBook(j, robot.controller) for j in joints]
    distance = PathDistance(path)
    run = PathRun(path, ref, ratios, np.array([visited.min(0), visited.max(0)]), {}, {}, {}, [])
    limits = np.array([j.torque_limit for j in joints])
    for method in methods:
        start = time.perf_counter()
        log = SimulationLog(ref.t, ref.duration)
        link, torque = simulate_path(method, ref, model, joints, robot, ratios, books,
                                     gravity=gravity, pose_gain=pose_gain,
                                     redesign_period=redesign_period, grid_points=grid_points,
                                     log=log)
        tool = tool_points(model, link)
        error = distance(tool)
        run.tool[method], run.error[method], run.torque[method] = tool, error, torque
        run.logs[method] = log
        row = {'method': method, 'max_path_error_mm': 1e3 * float(error.max()),
               'rms_path_error_mm': 1e3 * float(np.sqrt(np.mean(error ** 2))),
               'duration_s': log.duration, 'end_path_error_mm': 1e3 * float(error[-1]),
               'peak_torque_ratio': float(np.max(np.abs(torque) / limits)),
               'command_path_error_mm': 1e3 * float(
                   distance(tool_points(model, log.reference.q)).max()),
               'switches': log.switches}
        if damping:
            row['zeta_min'], row['zeta_hz'] = coupled_loop_damping(
                method, ref.q[0], model, joints, robot, ratios, books)
        run.rows.append(row)
        run.elapsed[method] = time.perf_counter() - start
    if out_dir is not None:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        write_csv(out / 'path.csv', run.rows)
        if figures:
            path_figures(out, run)
    return run if details else run.rows


def write_csv(path: Path, rows: list[dict]) -> None:
    """``path.csv``: the issue's four columns."""
    write_table(path, rows, CSV_COLUMNS)


def markdown_table(rows: list[dict]) -> str:
    """One line per method: path errors, motion duration, how far the command itself leaves
    the path, peak torque, coupled-loop damping."""
    head = ['method', 'max path error [mm]', 'RMS path error [mm]', 'duration [s]',
            'error at end of hold [mm]', 'command off path [mm]', 'peak torque / limit',
            'coupled loop zeta_min (at Hz)']
    lines = ['| ' + ' | '.join(head) + ' |', '|' + '---|' * len(head)]
    for r in rows:
        zeta = (f"{r['zeta_min']:.3f} ({r['zeta_hz']:.1f})" if 'zeta_min' in r else '-')
        lines.append(f"| {r['method']} | {r['max_path_error_mm']:.3f} | {r['rms_path_error_mm']:.3f}"
                     f" | {r['duration_s']:.3f} | {r.get('end_path_error_mm', math.nan):.3f}"
                     f" | {r.get('command_path_error_mm', math.nan):.3f}"
                     f" | {r['peak_torque_ratio']:.2f} | {zeta} |")
    return '\n'.join(lines)


# --- figures -------------------------------------------------------------------------------

def path_figures(out: Path, run: PathRun) -> None:
    """Write ``fig9_path.png`` (top view: reference and each method), ``fig10_corners.png``
    (the two far corners magnified), ``path_error.png`` (path error over time) and
    ``fig5_axis1_inertia.png`` (axis-1 load inertia against the pose)."""
    from .core.robot_model import plot_axis1_inertia
    from .figures import _plt
    plot_axis1_inertia(Path(out) / 'fig5_axis1_inertia.png')
    plt = _plt()
    reference = run.path.points(np.linspace(0.0, run.path.length, 4000))

    def draw(ax):
        ax.plot(reference[:, 1], reference[:, 0], 'k-', lw=2.5, label='reference')
        for method, tool in run.tool.items():
            ax.plot(tool[:, 1], tool[:, 0], lw=1.0, label=method)
        ax.set_xlabel('y [m]')
        ax.set_ylabel('x [m] (away from the robot)')
        ax.set_aspect('equal')
        ax.grid(True, alpha=0.3)

    fig, ax = plt.subplots(figsize=(6, 5))
    draw(ax)
    ax.set_title('Tool path, top view (cf. Fig. 9)')
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / 'fig9_path.png', dpi=120)
    plt.close(fig)

    fig, axes = plt.subplots(1, 2, figsize=(10, 5))
    window = 0.4 * run.path.radius
    for ax, corner in zip(axes, run.path.corners[[1, 2]]):   # the far corners (x max)
        nearest = reference[np.argmin(np.linalg.norm(reference - corner, axis=1))]
        draw(ax)
        ax.set_xlim(nearest[1] - window, nearest[1] + window)
        ax.set_ylim(nearest[0] - window, nearest[0] + window)
        ax.set_title(f'corner x={corner[0]:.2f} m, y={corner[1]:+.2f} m (cf. Fig. 10)')
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / 'fig10_corners.png', dpi=120)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(7, 3.5))
    for method, error in run.error.items():
        ax.plot(run.logs[method].t, 1e3 * error, label=method)
    ax.axvline(run.ref.duration, color='grey', lw=0.5)
    ax.set_xlabel('time [s]')
    ax.set_ylabel('path error [mm]')
    ax.set_title('Distance of the tool point to the reference path')
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / 'path_error.png', dpi=120)
    plt.close(fig)


# --- command line --------------------------------------------------------------------------

def main_path(argv: list[str] | None = None) -> int:
    """``fj-experiment path --out DIR``: run, print the table, write CSV and figures."""
    parser = argparse.ArgumentParser(prog='fj-experiment path',
                                     description='sec. 4.2: six-axis path following')
    parser.add_argument('--out', type=Path, default=Path('results'), help='output folder')
    parser.add_argument('--config', type=Path, default=None,
                        help='robot YAML (default config/robot.yaml)')
    parser.add_argument('--methods', nargs='+', default=list(PATH_METHODS),
                        choices=list(PATH_METHODS))
    parser.add_argument('--gravity', default='drive', choices=GRAVITY_MODES,
                        help='how gravity compensation is applied (see simulate_path)')
    parser.add_argument('--no-pose-gain', action='store_true',
                        help='keep the robust gains of the start pose (see simulate_path)')
    parser.add_argument('--redesign-ms', type=float, default=1e3 * REDESIGN_PERIOD,
                        help='design switching period of the *_posesched methods [ms]')
    parser.add_argument('--no-figures', action='store_true')
    args = parser.parse_args(argv)
    robot = load_robot(args.config)
    start = time.perf_counter()
    run = run_path(args.out, args.methods, robot, figures=not args.no_figures, details=True,
                   gravity=args.gravity, pose_gain=not args.no_pose_gain,
                   redesign_period=1e-3 * args.redesign_ms)
    elapsed = time.perf_counter() - start
    path = run.path
    print(f'# sec. 4.2 path: {path.size[0]:g} m x {path.size[1]:g} m rectangle, corner radius '
          f'{path.radius:g} m, centre {tuple(path.centre)} m, {path.length:.3f} m, '
          f'{run.ref.duration:.3f} s; gravity {args.gravity}\n')
    print(markdown_table(run.rows))
    print('\ndesign inertia M_ii(q0) / link_inertia: '
          + ', '.join(f'{r:.2f}' for r in run.ratios))
    print('M_ii along the path / M_ii(q0): '
          + ', '.join(f'{lo:.2f}-{hi:.2f}' for lo, hi in run.inertia_span.T))
    print('wall time per method [s]: '
          + ', '.join(f'{m} {t:.2f}' for m, t in run.elapsed.items()))
    print(f'{len(run.rows)} methods in {elapsed:.1f} s; table in {args.out / "path.csv"}')
    return 0


if __name__ == '__main__':
    sys.exit(main_path())
