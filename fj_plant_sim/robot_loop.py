"""The offline closed loop of the six-axis robot: gravity feedforward, controller, coupled
plant, fast.

:func:`run_robot_loop` runs, for the joint reference rows ``position[t]``, ...::

    for t in range(steps):
        g = feedforward.reference(position[t], velocity[t], acceleration[t], jerk[t])
        tau = ctrl.step(plant.measured_motor_angle, g.position, g.velocity,
                        g.acceleration, g.jerk, torque_offset=g.torque)
        plant.step(tau)
        link[t], motor[t], applied[t] = (plant.link_angle, plant.motor_angle,
                                         plant.applied_torque)

(the controller node's gravity compensation, ``core.gravity``, on a ``JointController``
and a ``CoupledRobotPlant``). ``compiled=True`` (default) runs it as one compiled call
(``rigid_body_kernels.robot_loop``: gravity by RNEA and the plant's ``aba`` compiled over
the models' arrays, the controller tick of ``_numba_kernels``); ``compiled=False`` runs
the loop above, the reference, with whatever the plant's own ``rigid_body`` is
(``'pinocchio'`` by default). The two agree to rounding: 1e-9 rad over a path
(``test/test_rigid_body_kernels.py``).
"""
from __future__ import annotations

import numpy as np

from fj_control.core.gravity import GravityFeedforward
from fj_control.core.joint_controller import JointController
from fj_plant_sim.closed_loop import compiled_ready, references
from fj_plant_sim.coupled_plant import RIGID_BODY_KERNELS, CoupledRobotPlant


def run_robot_loop(ctrl: JointController, plant: CoupledRobotPlant,
                   feedforward: GravityFeedforward, position, velocity, acceleration,
                   jerk=0.0, compiled: bool = True
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Run ``len(position)`` ticks; returns ``(link_angle, motor_angle, applied_torque)``
    after each tick, (steps, N) each. ``position``, ``velocity``, ``acceleration`` are the
    link references (steps, N) before the feedforward's shift; ``jerk`` (steps, N), (N,)
    or a scalar. Controller and plant end in the state the loop leaves them in."""
    refs = references(ctrl, plant, position, velocity, acceleration, jerk)
    steps, n = refs[0].shape
    link, motor, applied = (np.empty((steps, n)) for _ in range(3))
    if not (compiled and _compiled(ctrl, plant, feedforward, refs, link, motor, applied)):
        for t in range(steps):
            g = feedforward.reference(*(r[t] for r in refs))
            plant.step(ctrl.step(plant.measured_motor_angle, g.position, g.velocity,
                                 g.acceleration, g.jerk, torque_offset=g.torque))
            link[t], motor[t], applied[t] = (plant.link_angle, plant.motor_angle,
                                             plant.applied_torque)
    return link, motor, applied


def _feedforward_args(feedforward: GravityFeedforward, chain_arrays) -> tuple:
    """The feedforward's model and constants as ``rigid_body_kernels.robot_loop`` takes
    them: its chain, ``1/r`` and ``1/K`` masks, the Taylor coefficients ``(tau, tau^2/2,
    tau^3/6)`` at ``h, -h, 2h, -2h`` and ``2h``, ``h^2``, ``2h^3`` (as ``reference``)."""
    h = feedforward.step
    taus = np.array([[tau, 0.5 * tau * tau, tau ** 3 / 6.0] for tau in (h, -h, 2 * h, -2 * h)])
    return (tuple(chain_arrays(feedforward._pin)), np.ascontiguousarray(feedforward._per_r),
            np.ascontiguousarray(feedforward._per_k), taus, 2.0 * h, h * h, 2.0 * h ** 3)


def _compiled(ctrl, plant, feedforward, refs, link, motor, applied) -> bool:
    if type(ctrl) is not JointController or type(plant) is not CoupledRobotPlant:
        return False
    rb = RIGID_BODY_KERNELS.get(wait=True)
    if rb is None:
        return False
    if not compiled_ready(ctrl, plant):
        return False
    x = plant.x
    steps = link.shape[0]
    state = np.ascontiguousarray(x.T)
    theta_m0 = np.ascontiguousarray(ctrl.theta_m0, dtype=float)
    if steps:
        rb.robot_loop(ctrl._derived.buffer, ctrl.period, ctrl.transport_delay,
                      *ctrl._owned[:4], theta_m0, *ctrl._owned[4:],
                      *_feedforward_args(feedforward, rb.chain_arrays), *refs, state,
                      plant.period, plant.substeps, plant.coupling, plant.limit, plant.k,
                      plant.r, plant.ds, plant.bl, plant.bm, plant.jm, plant.jl,
                      plant.friction, bool(plant.quantise),
                      np.ascontiguousarray(plant.step_size, dtype=float),
                      tuple(plant.chain()), link, motor, applied)
        plant.applied_torque = applied[-1].copy()
    plant.x = state.T.copy()
    plant.time += steps * plant.period
    return True
