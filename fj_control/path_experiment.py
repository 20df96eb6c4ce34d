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
   (peak s'') / 10 ms), and finally stretched uniformly in time if the filtered motion
   exceeds a limit anywhere (so the limits hold exactly on the sampled reference).
4. **Control**: each method decentralised per axis (``JointController``, one batch of six
   joints), designed at the model's load inertia at the start pose,
   ``joint.at_inertia(M_ii(q_0) / joint.link_inertia)`` -- the configured nominal
   ``link_inertia`` is not the model's ``M_ii`` for every axis (axis 2: 1500 vs 755 at pose
   iii, axis 5: 15 vs 34), and the plant is the model. Gains: as in the sec. 4.1
   experiment (``SETUPS``/``GainBook``), at that ratio. The design is not rescheduled along
   the path: the robust gain k is inertia-independent (see ``schedule``) and the observer
   and state feedback would need a redesign; the inertia the path visits is reported
   (axes 1, 2, 4 reach 1.4-1.6 x the design at the far side). The coupling the
   decentralised design ignores (off-diagonal ``M_ij`` up to ``M_35 = 90`` against
   ``M_55 = 34``) costs damping: :func:`coupled_loop_damping` reports the least-damped mode
   of the linearised coupled loop (conventional: 0.17 at 35 Hz, against the 0.70 placed).
5. **Gravity** (:func:`simulate_path`): ``g(q_d)/r`` on axes 2 and 3 (the model's gravity
   at the reference pose through the gear), by default added at the drive with the link
   reference shifted by the spring twist ``g(q_d)/K`` (deflection compensation), so that
   the observers, which know no gravity, see their own model; ``gravity='offset'`` passes
   it as the controller's ``torque_offset`` instead. The plant starts in static equilibrium.
6. **Metric**: the distance of the tool point at the *true* link angles (forward
   kinematics) to the nearest point of the reference path, max and RMS [mm] over the run.
"""
from __future__ import annotations

import argparse
import csv
import dataclasses
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np
from scipy.interpolate import make_interp_spline
from scipy.spatial import cKDTree

from .core.joint_controller import JointController, design_joint
from .core.params import JointParams, RobotConfig, load_robot
from .core.robot_model import POSES, RobotModel
from .experiment import SETUPS, GainBook
from fj_plant_sim.coupled_plant import GRAVITY_AXES, CoupledRobotPlant

PATH_METHODS = ('conventional', 'robust', 'robust_ff')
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

    The polyline has vertices every ``spacing`` of arc length; a query takes the nearest
    vertex (k-d tree) and the distance to the two segments next to it. With 0.2 mm
    spacing the polyline departs from the curve by ``spacing^2 kappa / 8`` < 0.1 um.
    """

    def __init__(self, path: RoundedRectangle, spacing: float = 2e-4):
        count = int(math.ceil(path.length / spacing)) + 1
        self.vertices = path.points(np.linspace(0.0, path.length, count))
        self._tree = cKDTree(self.vertices)

    def __call__(self, points) -> np.ndarray:
        """Distances (n,) [m] of ``points`` (n, 3) to the path."""
        points = np.atleast_2d(np.asarray(points, dtype=float))
        _, nearest = self._tree.query(points)
        last = len(self.vertices) - 1
        best = np.full(len(points), np.inf)
        for a, b in ((nearest - 1, nearest), (nearest, nearest + 1)):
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


@dataclass(frozen=True, eq=False)
class PathTrajectory:
    """The joint reference of the path, sampled at the control period.

    ``t`` (n,), path parameter ``s`` and its derivatives (n,), joint reference ``q``,
    ``qd``, ``qdd``, ``qddd`` (n, 6); ``duration`` the end of the motion (the rest is hold).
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
    sd = np.where(moving, sd_grid[k] + u[k] * tau, 0.0)
    sdd = np.where(moving, u[k], 0.0)
    for count in counts:
        s, sd, sdd = (_moving_average(y, count) for y in (s, sd, sdd))
    s = np.clip(s, 0.0, path.length)
    sddd = np.gradient(sdd, FINE)

    def joint_reference(s, sd, sdd, sddd):
        q1, q2, q3 = d1(s), d2(s), d3(s)
        return (spline(s), q1 * sd[:, None], q1 * sdd[:, None] + q2 * (sd ** 2)[:, None],
                q1 * sddd[:, None] + 3.0 * q2 * (sd * sdd)[:, None] + q3 * (sd ** 3)[:, None])

    _, qd, qdd, _ = joint_reference(s, sd, sdd, sddd)
    stretch = max(1.0, float(np.max(np.abs(qd) / v_max)),
                  math.sqrt(float(np.max(np.abs(qdd) / a_max))))
    stretch *= 1.0 + 1e-9
    duration = t_fine[-1] * stretch
    n = int(math.ceil((duration + hold) / period)) + 1
    t = np.arange(n) * period
    tf = np.minimum(t / stretch, t_fine[-1])
    s_c = np.interp(tf, t_fine, s)
    sd_c = np.interp(tf, t_fine, sd) / stretch
    sdd_c = np.interp(tf, t_fine, sdd) / stretch ** 2
    sddd_c = np.interp(tf, t_fine, sddd) / stretch ** 3
    q, qd, qdd, qddd = joint_reference(s_c, sd_c, sdd_c, sddd_c)
    # the reference has come to rest by the end of the filters: clean the hold
    done = t >= duration
    qd[done] = qdd[done] = qddd[done] = 0.0
    return PathTrajectory(t=t, s=s_c, sd=sd_c, sdd=sdd_c, q=q, qd=qd, qdd=qdd, qddd=qddd,
                          duration=float(duration), stretch=float(stretch))


# --- controllers and simulation --------------------------------------------------------------

def design_ratios(model: RobotModel, joints: Sequence[JointParams], q) -> np.ndarray:
    """``M_ii(q) / link_inertia`` per axis: the ``at_inertia`` ratio that puts the design on
    the model's inertia at ``q``."""
    return model.load_inertia(q) / np.array([j.link_inertia for j in joints])


def build_path_controller(method: str, joints: Sequence[JointParams], robot: RobotConfig,
                          ratios, books: Sequence[GainBook]) -> JointController:
    """One decentralised controller for all axes with ``method``, each axis designed at its
    ratio (as ``experiment.build_controller``: robust_ff uses ``ControllerParams.tracking``)."""
    setup = SETUPS[method]
    design = robot.controller.tracking() if setup.feedforward else robot.controller
    designs, gains = [], []
    for joint, ratio, book in zip(joints, ratios, books):
        designs.append(design_joint(joint.at_inertia(float(ratio)), design,
                                    disturbance=bool(setup.feedforward)))
        gains.append(book.gain(setup.gain, float(ratio)))
    n = len(designs)
    return JointController(designs, [setup.modification] * n, gains, [setup.feedforward] * n)


GRAVITY_MODES = ('drive', 'offset', 'none')


def deflection_reference(ref: PathTrajectory, twist: np.ndarray, period: float
                         ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The link reference shifted by the static spring twist ``g(q_d)/K`` (n, 6), and its
    first three time derivatives (central differences of the smooth twist)."""
    d1 = np.gradient(twist, period, axis=0)
    d2 = np.gradient(d1, period, axis=0)
    d3 = np.gradient(d2, period, axis=0)
    return ref.q + twist, ref.qd + d1, ref.qdd + d2, ref.qddd + d3


def simulate_path(method: str, ref: PathTrajectory, model: RobotModel, joints, robot: RobotConfig,
                  ratios, books, gravity_axes=GRAVITY_AXES, gravity: str = 'drive',
                  coupling: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Run one method along ``ref`` on the coupled plant; link angles and torques (n, 6).

    ``gravity`` says how the motor torque ``g(q_d)/r`` on ``gravity_axes`` is applied:

    * ``'drive'`` (default): added at the drive, after the controller, and the link
      reference handed to the controller is shifted by the spring twist ``g(q_d)/K`` that
      carries gravity (deflection compensation). The controllers' observers know no
      gravity; seen from them the plant is then exactly their model in deviation
      variables (torsion ``th_s - g/K``), and the link settles on ``q_d``.
    * ``'offset'``: passed as the controller's ``torque_offset``. The observers then see a
      torque their model says accelerates the link; the 4-state observer is biased, and
      ``robust_ff``'s disturbance estimate takes it for a motor disturbance, so its link
      estimate is off by ``g/K`` (and the offset is cancelled twice, transiently).
    * ``'none'``: no compensation (the integrators carry gravity).
    """
    if gravity not in GRAVITY_MODES:
        raise ValueError(f'gravity must be one of {GRAVITY_MODES}, got {gravity!r}')
    ctrl = build_path_controller(method, joints, robot, ratios, books)
    period = robot.controller.period
    plant = CoupledRobotPlant(joints, model, period, coupling=coupling)
    plant.reset(ref.q[0], preload=True)
    ctrl.reset(plant.measured_motor_angle)
    offset = np.array([plant.gravity_compensation(q, gravity_axes) for q in ref.q])
    position, velocity, acceleration, jerk = ref.q, ref.qd, ref.qdd, ref.qddd
    if gravity == 'drive':
        twist = offset * plant.r / plant.k          # g/r * r / K = g/K on the compensated axes
        position, velocity, acceleration, jerk = deflection_reference(ref, twist, period)
    elif gravity == 'none':
        offset = np.zeros_like(offset)
    inside = offset if gravity == 'offset' else np.zeros_like(offset)
    outside = offset - inside
    link = np.empty_like(ref.q)
    torque = np.empty_like(ref.q)
    for i in range(len(ref.t)):
        tau = ctrl.step(plant.measured_motor_angle, position[i], velocity[i], acceleration[i],
                        jerk[i], torque_offset=inside[i])
        plant.step(tau + outside[i])
        link[i] = plant.link_angle
        torque[i] = plant.applied_torque
    return link, torque


def coupled_loop_damping(method: str, q, model: RobotModel, joints, robot: RobotConfig,
                         ratios, books, gravity_axes=GRAVITY_AXES, eps: float = 1e-7
                         ) -> tuple[float, float]:
    """Smallest damping ratio and its frequency [Hz] of the linearised closed loop at rest at ``q``.

    The loop is the coupled plant (no friction, no quantisation, no torque limit) with the
    method's six decentralised controllers, gravity applied the ``'drive'`` way, holding
    ``q``. Its one-period map is linearised by central differences of the actual ``step``
    code around the equilibrium (66 states: plant 24, controllers 6 x 7); the damping
    follows from its eigenvalues as in ``closed_loop.damping_ratios``. For comparison,
    the decoupled design loop of each axis has the damping its poles were placed for.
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
    offset = plant.gravity_compensation(q, gravity_axes)
    target = q + offset * plant.r / plant.k
    theta_m0 = ctrl.theta_m0.copy()
    zero = np.zeros(plant.n)
    n_plant = plant.x.size

    def advance(state):
        plant.x = state[:n_plant].reshape(plant.x.shape).copy()
        ctrl.set_state(state[n_plant:].reshape(ctrl.n, -1))
        ctrl.theta_m0 = theta_m0.copy()
        plant.step(ctrl.step(plant.motor_angle, target, zero, zero, zero) + offset)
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


def run_path(out_dir: Path | str | None = None, methods: Sequence[str] = PATH_METHODS,
             robot: RobotConfig | None = None, model: RobotModel | None = None,
             path: RoundedRectangle | None = None, figures: bool = True,
             details: bool = False, gravity: str = 'drive', damping: bool = True,
             **trajectory_options):
    """Run the sec. 4.2 path for each method; one row per method (CSV/figures in ``out_dir``).

    Rows: ``method``, ``max_path_error_mm``, ``rms_path_error_mm``, ``duration_s`` (the
    motion, without the hold), plus ``end_path_error_mm`` (at the end of the hold),
    ``peak_torque_ratio`` (largest |tau| / limit) and, with ``damping``, ``zeta_min`` and
    ``zeta_hz`` (:func:`coupled_loop_damping` at the start pose). ``gravity``: see
    :func:`simulate_path`. With ``details`` returns a :class:`PathRun` instead of the rows.
    """
    robot = robot or load_robot()
    model = model or RobotModel()
    path = path or RoundedRectangle()
    joints = robot.joints
    ref = path_trajectory(model, joints, path, robot.controller.period, **trajectory_options)
    ratios = design_ratios(model, joints, ref.q[0])
    visited = np.array([model.load_inertia(q) for q in ref.q[::20]]) / model.load_inertia(ref.q[0])
    books = [GainBook(j, robot.controller) for j in joints]
    distance = PathDistance(path)
    run = PathRun(path, ref, ratios, np.array([visited.min(0), visited.max(0)]), {}, {}, {}, [])
    limits = np.array([j.torque_limit for j in joints])
    for method in methods:
        link, torque = simulate_path(method, ref, model, joints, robot, ratios, books,
                                     gravity=gravity)
        tool = tool_points(model, link)
        error = distance(tool)
        run.tool[method], run.error[method], run.torque[method] = tool, error, torque
        row = {'method': method, 'max_path_error_mm': 1e3 * float(error.max()),
               'rms_path_error_mm': 1e3 * float(np.sqrt(np.mean(error ** 2))),
               'duration_s': ref.duration, 'end_path_error_mm': 1e3 * float(error[-1]),
               'peak_torque_ratio': float(np.max(np.abs(torque) / limits))}
        if damping:
            row['zeta_min'], row['zeta_hz'] = coupled_loop_damping(
                method, ref.q[0], model, joints, robot, ratios, books)
        run.rows.append(row)
    if out_dir is not None:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        write_csv(out / 'path.csv', run.rows)
        if figures:
            path_figures(out, run)
    return run if details else run.rows


def write_csv(path: Path, rows: list[dict]) -> None:
    with open(path, 'w', newline='', encoding='utf-8') as stream:
        writer = csv.DictWriter(stream, fieldnames=CSV_COLUMNS, extrasaction='ignore')
        writer.writeheader()
        for row in rows:
            writer.writerow({k: (f'{v:.6g}' if isinstance(v, float) else v) for k, v in row.items()})


def markdown_table(rows: list[dict]) -> str:
    """One line per method: path errors, motion duration, peak torque, coupled-loop damping."""
    head = ['method', 'max path error [mm]', 'RMS path error [mm]', 'duration [s]',
            'error at end of hold [mm]', 'peak torque / limit', 'coupled loop zeta_min (at Hz)']
    lines = ['| ' + ' | '.join(head) + ' |', '|' + '---|' * len(head)]
    for r in rows:
        zeta = (f"{r['zeta_min']:.3f} ({r['zeta_hz']:.1f})" if 'zeta_min' in r else '-')
        lines.append(f"| {r['method']} | {r['max_path_error_mm']:.3f} | {r['rms_path_error_mm']:.3f}"
                     f" | {r['duration_s']:.3f} | {r.get('end_path_error_mm', math.nan):.3f}"
                     f" | {r['peak_torque_ratio']:.2f} | {zeta} |")
    return '\n'.join(lines)


# --- figures -------------------------------------------------------------------------------

def path_figures(out: Path, run: PathRun) -> None:
    """Write ``fig9_path.png`` (top view: reference and each method), ``fig10_corners.png``
    (the two far corners magnified) and ``path_error.png`` (path error over time)."""
    from .figures import _plt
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
        ax.plot(run.ref.t, 1e3 * error, label=method)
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
    parser.add_argument('--methods', nargs='+', default=list(PATH_METHODS), choices=list(SETUPS))
    parser.add_argument('--gravity', default='drive', choices=GRAVITY_MODES,
                        help='how gravity compensation is applied (see simulate_path)')
    parser.add_argument('--no-figures', action='store_true')
    args = parser.parse_args(argv)
    robot = load_robot(args.config)
    start = time.perf_counter()
    run = run_path(args.out, args.methods, robot, figures=not args.no_figures, details=True,
                   gravity=args.gravity)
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
    print(f'{len(run.rows)} methods in {elapsed:.1f} s; table in {args.out / "path.csv"}')
    return 0


if __name__ == '__main__':
    sys.exit(main_path())
