"""The sec. 4.2 reference: joint path ``q(s)`` by IK and near-time-optimal, jerk-limited ``s(t)``
(steps 2-3 of ``fj_control.experiments.path``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, NamedTuple, Sequence

import numpy as np
from scipy.interpolate import make_interp_spline

from ...core.params import JointParams
from ...core.robot_model import POSES, RobotModel
from .geometry import PATH_STEP, RoundedRectangle

FILTERS = (0.025, 0.010)      # s: moving averages that make s(t) jerk-limited

HOLD = 0.3                    # s recorded after the path ends

FINE = 1e-4                   # s: time grid of the scaling and filtering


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
