"""The sec. 4.2 closed loop on the coupled plant: the per-method reference (shapers), gravity
compensation, the simulation and the coupled-loop damping (steps 4-5 of
``fj_control.experiments.path``).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from ...core import peers
from ...core.params import JointParams, RobotConfig
from ...core.gravity import GRAVITY_AXES, GravityFeedforward
from ...core.robot_model import RobotModel
from fj_plant_sim.coupled_plant import CoupledRobotPlant
from .control import (DesignGrid, GRID_POINTS, POSE_SCHEDULED, PoseSchedule, REDESIGN_PERIOD,
                      build_path_controller, method_setup, pose_ratios)
from .reference import PathTrajectory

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
                  bumpless: bool | None = None, log: SimulationLog | None = None,
                  rigid_body: str = 'compiled') -> tuple[np.ndarray, np.ndarray]:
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

    ``rigid_body``: the plant's rigid-body dynamics, ``'compiled'`` (default: the period
    in one compiled call, ``CoupledRobotPlant(rigid_body='compiled')``) or
    ``'pinocchio'``, the reference (``test_rigid_body_kernels``). The gravity feedforward
    stays on pinocchio either way: the controllers whose compensator is unstable on its
    own (robust_ff) amplify a rounding-level difference in their reference, unseen while
    the encoder counts agree, by ~1e9 in 0.25 s.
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
    plant = CoupledRobotPlant(joints, model, period, coupling=coupling, rigid_body=rigid_body)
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
    from ...core.closed_loop import damping_ratios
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
