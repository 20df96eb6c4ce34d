"""``robust_ff_coupled`` on the sec. 4.2 path: the coupling fed forward, and a C^4 reference.

``robust_ff_coupled`` (``core.coupled_tracking``) runs robust_ff's tracking loop on the motor
reference and torque of the coupled inverse model (``core.flat_feedforward``: RNEA of the
joint reference plus the elastic-joint flat output). That model needs the reference to the
fourth derivative. The path's quintic reference (``reference.path_trajectory``: two
moving averages, 25 and 10 ms, of a bang-bang ``s''``, then quintic splines) has a
continuous jerk, but the snap of its time law steps at the filters' kinks, by up to
(peak jerk) / 10 ms = 4e4 rad/s^4 on axis 1 (through ``J_m r M_11 q'''' / K`` about 25 N m
of motor torque). :func:`smooth_path_trajectory` is the smoother option: three moving
averages (:data:`C4_FILTERS`; ``s(t)`` is then C^4, its snap about (peak jerk) / 30 ms) and
septic (degree 7) splines for ``q(s)`` and ``s(t)``, whose fourth derivatives are exact.
The geometry is shared with every row and left as it is: its turns' heading follows the
quintic smooth step, whose third derivative is not zero at the ends, so the path's fourth
derivative in arc length, hence ``q''''``, still steps at the eight turn ends (bounded:
36e3 rad/s^4 peak on axis 3 on the short test path). A septic smooth step for the turns
would remove that; it would change the path of every row.
Today's quintic reference stays the default of
every existing row.

:func:`simulate_coupled` runs the method on the coupled plant as
``simulation.simulate_path`` runs the others (start in static equilibrium, gravity
``g(q_d)/r`` as the torque offset, the link sampled at ``t_i`` before the step), each axis
designed at ``M_ii(q_0)`` with robust_ff's tracking design and disturbance observer.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np
from scipy.interpolate import make_interp_spline

from ...core.closed_loop import damping_ratios
from ...core.coupled_tracking import CoupledDesign, CoupledTrackingController
from ...core.flat_feedforward import FlatFeedforward
from ...core.joint_controller import design_joint
from ...core.params import JointParams, RobotConfig
from ...core.robot_model import RobotModel
from ...core.trajectory import TrajectoryPoints, TrajectorySampler
from fj_plant_sim.coupled_plant import CoupledRobotPlant
from .geometry import PATH_STEP, PathDistance, RoundedRectangle
from .reference import (FINE, HOLD, PathSample, PathTrajectory, _moving_average, joint_path,
                        time_optimal_scaling)
from .simulation import tool_points

#: s: the three moving averages of the C^4 time law (its snap continuous)
C4_FILTERS = (0.030, 0.030, 0.030)
SEPTIC = 7
#: robust_ff_coupled as shipped: motor tracking of the flat reference, no link loop, the
#: coupling torque as the observer's known input, robust_ff's poles
COUPLED_DESIGN = CoupledDesign(slope=20.0, robust_gain=0.0, link_loop=0.0, observer_input=True)
SNAP_STEP = 1e-4   # s: central difference of the jerk, for a reference without snap
#: the path method's name (rows, --methods)
COUPLED_METHOD = 'robust_ff_coupled'


@dataclass(frozen=True, eq=False)
class SmoothPathTrajectory(PathTrajectory):
    """A :class:`PathTrajectory` with the fourth derivative ``qdddd`` (n, 6) of the joint
    reference on its grid (the C^4 reference of :func:`smooth_path_trajectory`)."""

    qdddd: np.ndarray | None = None


def smooth_path_trajectory(model: RobotModel, joints: Sequence[JointParams],
                           path: RoundedRectangle, period: float = 1e-3,
                           filters: Sequence[float] = C4_FILTERS, hold: float = HOLD,
                           step: float = PATH_STEP) -> SmoothPathTrajectory:
    """The path reference, C^4: IK and time scaling as ``path_trajectory``; ``len(filters)``
    causal moving averages of ``s(t)`` (three: ``s''''`` continuous); septic
    splines of ``q(s)`` and ``s(t)`` (at rest at both ends to the third derivative); the
    joint reference's derivatives to the fourth by the chain rule
    ``q'''' = q_s s'''' + q_ss (4 s' s''' + 3 s''^2) + 6 q_sss s'^2 s'' + q_ssss s'^4``;
    a uniform time stretch if a velocity or acceleration limit is exceeded."""
    s_grid, q_grid = joint_path(model, path, step)
    spline = make_interp_spline(s_grid, q_grid, k=SEPTIC)
    dq = [spline.derivative(n) for n in (1, 2, 3, 4)]
    v_max = np.array([j.max_velocity for j in joints])
    a_max = np.array([j.max_acceleration for j in joints])
    ds = s_grid[1] - s_grid[0]
    x = time_optimal_scaling(ds, dq[0](s_grid), dq[1](s_grid), v_max, a_max)
    sd_grid = np.sqrt(x)
    dt = 2.0 * ds / np.maximum(sd_grid[:-1] + sd_grid[1:], 1e-12)
    t_grid = np.concatenate([[0.0], np.cumsum(dt)])
    u = (x[1:] - x[:-1]) / (2.0 * ds)
    counts = [max(1, int(round(f / FINE))) for f in filters]
    t_end = t_grid[-1] + (sum(counts) + len(counts)) * FINE
    t_fine = np.arange(0.0, t_end + FINE, FINE)
    k = np.clip(np.searchsorted(t_grid, t_fine, side='right') - 1, 0, len(u) - 1)
    tau = t_fine - t_grid[k]
    s = np.where(t_fine < t_grid[-1], s_grid[k] + sd_grid[k] * tau + 0.5 * u[k] * tau ** 2,
                 path.length)
    for count in counts:
        s = _moving_average(s, count)
    at_rest = [(1, 0.0), (2, 0.0), (3, 0.0)]
    s_of_t = make_interp_spline(t_fine, np.clip(s, 0.0, path.length), k=SEPTIC,
                                bc_type=(at_rest, at_rest))
    s_derivatives = [s_of_t.derivative(n) for n in (1, 2, 3, 4)]

    def joint_reference(s, s1, s2, s3, s4):
        q1, q2, q3, q4 = (d(s) for d in dq)
        c = lambda y: y[:, None]   # noqa: E731  (per-sample factor)
        return (spline(s), q1 * c(s1), q1 * c(s2) + q2 * c(s1 ** 2),
                q1 * c(s3) + 3.0 * q2 * c(s1 * s2) + q3 * c(s1 ** 3),
                q1 * c(s4) + q2 * c(4.0 * s1 * s3 + 3.0 * s2 ** 2) + 6.0 * q3 * c(s1 ** 2 * s2)
                + q4 * c(s1 ** 4))

    fine = joint_reference(s_of_t(t_fine), *(d(t_fine) for d in s_derivatives))
    stretch = max(1.0, float(np.max(np.abs(fine[1]) / v_max)),
                  math.sqrt(float(np.max(np.abs(fine[2]) / a_max))))
    stretch *= 1.0 + 1e-9
    duration = t_fine[-1] * stretch

    def evaluate(when: np.ndarray):
        tf = np.clip(when / stretch, 0.0, t_fine[-1])
        s_c = s_of_t(tf)
        rates = [d(tf) / stretch ** (n + 1) for n, d in enumerate(s_derivatives)]
        out = joint_reference(s_c, *rates)
        rest = (when < 0.0) | (when >= duration)
        for y in out[1:]:
            y[rest] = 0.0
        return s_c, rates, out

    n = int(math.ceil((duration + hold) / period)) + 1
    t = np.arange(n) * period
    s_c, rates, (q, qd, qdd, qddd, qdddd) = evaluate(t)

    def sample(when):
        s_c, rates, out = evaluate(np.atleast_1d(np.asarray(when, dtype=float)))
        return PathSample(s_c, rates[0], rates[1], *out[:4])

    return SmoothPathTrajectory(t=t, s=s_c, sd=rates[0], sdd=rates[1], q=q, qd=qd, qdd=qdd,
                                qddd=qddd, duration=float(duration), stretch=float(stretch),
                                evaluator=sample, qdddd=qdddd)


def reference_snap(ref: PathTrajectory) -> np.ndarray:
    """``q''''`` (n, 6) on the grid: the C^4 reference's own, else central differences of the
    jerk, ``(q'''(t + h) - q'''(t - h)) / 2h`` with ``h`` = :data:`SNAP_STEP` (for the
    quintic reference: its splines' snap, which steps at the filters' kinks)."""
    snap = getattr(ref, 'qdddd', None)
    if snap is not None:
        return snap
    return (ref.sample(ref.t + SNAP_STEP).qddd - ref.sample(ref.t - SNAP_STEP).qddd) / (
        2.0 * SNAP_STEP)


DERIVATIVES = ('exact', 'trajectory')


def move_points(ref: PathTrajectory) -> TrajectoryPoints:
    """The reference as dense trajectory points every period (p, v, a) up to the first sample
    at rest: what ``fj-sim path`` sends the controller node (``bringup.sim.path_message``)."""
    n_move = max(1, math.ceil(ref.duration / ref.period - 1e-9))
    k = np.arange(min(n_move + 1, len(ref.t)))
    return TrajectoryPoints(ref.t[k], ref.q[k], ref.qd[k], ref.qdd[k])


def trajectory_reference(ref: PathTrajectory) -> SmoothPathTrajectory:
    """``ref`` as the controller node sees it: :func:`move_points` joined by the quintic
    segments of ``core.trajectory`` (``TrajectorySampler``, the code the node runs), sampled
    at ``ref.t``: position, velocity and acceleration are the points' own on the grid, jerk
    and snap those of the segment polynomials (``core.coupled_servo``)."""
    sampler = TrajectorySampler(move_points(ref), 0.0, ref.q[0])
    q, qd, qdd, qddd, qdddd = (np.empty_like(ref.q) for _ in range(5))
    for i, t in enumerate(ref.t):
        q[i], qd[i], qdd[i] = sampler.sample(t)
        qddd[i], qdddd[i] = sampler.jerk(t), sampler.snap(t)
    return SmoothPathTrajectory(t=ref.t, s=ref.s, sd=ref.sd, sdd=ref.sdd, q=q, qd=qd, qdd=qdd,
                                qddd=qddd, duration=ref.duration, stretch=ref.stretch,
                                evaluator=None, qdddd=qdddd)


def coupled_controller(joints: Sequence[JointParams], robot: RobotConfig, ratios,
                       design: CoupledDesign = COUPLED_DESIGN) -> CoupledTrackingController:
    """robust_ff's tracking design with the disturbance observer per axis at ``ratios``
    (its feedback poles replaced by ``design.feedback_poles`` if given)."""
    base = robot.controller.tracking()
    if design.feedback_poles is not None:
        base = dataclasses.replace(base, feedback_poles=design.feedback_poles)
    designs = [design_joint(j.at_inertia(float(r)), base, disturbance=True)
               for j, r in zip(joints, ratios)]
    return CoupledTrackingController(designs, design)


def simulate_coupled(ref: PathTrajectory, model: RobotModel, joints, robot: RobotConfig,
                     ratios, design: CoupledDesign = COUPLED_DESIGN, derivatives: str = 'exact',
                     rigid_body: str = 'compiled') -> tuple[np.ndarray, np.ndarray]:
    """robust_ff_coupled along ``ref`` on the coupled plant; link angles and torques (n, 6).

    ``derivatives``: ``'exact'`` the reference's own (jerk, and snap by
    :func:`reference_snap`), or ``'trajectory'`` those the controller node takes from the
    quintic segments of the reference's dense points (:func:`trajectory_reference`).
    ``rigid_body``: the plant's (``CoupledRobotPlant``), compiled by default."""
    if derivatives not in DERIVATIVES:
        raise ValueError(f'derivatives must be one of {DERIVATIVES}, got {derivatives!r}')
    if derivatives == 'trajectory':
        ref = trajectory_reference(ref)
    ctrl = coupled_controller(joints, robot, ratios, design)
    feedforward = FlatFeedforward(model, joints)
    plant = CoupledRobotPlant(joints, model, robot.controller.period, rigid_body=rigid_body)
    plant.reset(ref.q[0], preload=True)
    ctrl.reset(plant.measured_motor_angle)
    snap = reference_snap(ref)
    link = np.empty_like(ref.q)
    torque = np.empty_like(ref.q)
    for i in range(len(ref.t)):
        target = feedforward.controller_reference(ref.q[i], ref.qd[i], ref.qdd[i], ref.qddd[i],
                                                  snap[i])
        link[i] = plant.link_angle
        plant.step(ctrl.track(plant.measured_motor_angle, target))
        torque[i] = plant.applied_torque
    return link, torque


def coupled_damping(q, model: RobotModel, joints, robot: RobotConfig, ratios,
                    design: CoupledDesign = COUPLED_DESIGN, eps: float = 1e-7):
    """Damping ratios and frequencies [Hz] of the linearised closed loop at rest at ``q``
    (as ``simulation.coupled_loop_damping``: coupled plant without friction,
    quantisation or torque limit, one-period map by central differences)."""
    smooth = [dataclasses.replace(j, coulomb_friction=0.0) for j in joints]
    ctrl = coupled_controller(joints, robot, ratios, design)
    plant = CoupledRobotPlant(smooth, model, robot.controller.period, quantise=False)
    q = np.asarray(q, dtype=float)
    plant.reset(q, preload=True)
    ctrl.reset(plant.motor_angle)
    ctrl.limit = np.full(ctrl.n, np.inf)
    plant.limit = np.full(plant.n, np.inf)
    zero = np.zeros(plant.n)
    target = FlatFeedforward(model, joints).controller_reference(q, zero, zero, zero, zero)
    n_plant = plant.x.size

    def advance(state):
        plant.x = state[:n_plant].reshape(plant.x.shape).copy()
        ctrl.set_state(state[n_plant:].reshape(ctrl.n, -1))
        plant.step(ctrl.track(plant.motor_angle, target))
        return np.concatenate([plant.x.ravel(), ctrl.get_state().ravel()])

    rest = np.concatenate([plant.x.ravel(), ctrl.get_state().ravel()])
    jacobian = np.empty((rest.size, rest.size))
    for i in range(rest.size):
        delta = np.zeros(rest.size)
        delta[i] = eps
        jacobian[:, i] = (advance(rest + delta) - advance(rest - delta)) / (2.0 * eps)
    zeta, wn = damping_ratios(jacobian, robot.controller.period)
    return zeta, wn / (2.0 * math.pi)


def path_row(method: str, ref, link, torque, model, joints, distance) -> dict:
    """One row: max/RMS path error over motion and hold, ``hold_error_mm`` (tool error at the
    end of the hold), ``peak_torque_ratio`` (largest |tau| / limit), motion duration."""
    error = distance(tool_points(model, link))
    limits = np.array([j.torque_limit for j in joints])
    return {'method': method, 'max_path_error_mm': 1e3 * float(error.max()),
            'rms_path_error_mm': 1e3 * float(np.sqrt(np.mean(error ** 2))),
            'duration_s': float(ref.duration), 'hold_error_mm': 1e3 * float(error[-1]),
            'peak_torque_ratio': float(np.max(np.abs(torque) / limits))}
