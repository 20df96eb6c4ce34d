"""The offline closed loop of a :class:`JointController` on a :class:`JointPlant`, fast.

:func:`run_closed_loop` is the loop every offline experiment runs (``experiment.simulate``)::

    for t in range(steps):
        tau = ctrl.step(plant.measured_motor_angle, position[t], velocity[t],
                        acceleration[t], jerk[t], torque_offset[t])
        plant.step(tau)
        link[t], torque[t] = plant.link_angle, plant.applied_torque

With ``kernel='numba'`` (the default when numba is present, as ``kernels.choose_kernel``)
the whole loop is one compiled call (``plant_kernels.closed_loop``), bit for bit the loop
above (``test_kernels``); ``'numpy'`` runs the loop above.
"""
from __future__ import annotations

import numpy as np

from fj_control.core.joint_controller import JointController, _Derived
from fj_control.core.kernels import choose_kernel
from fj_plant_sim.joint_plant import JointPlant


def _rows(value, steps: int, n: int) -> np.ndarray:
    """``value`` broadcast to (steps, N) float64, C order (a scalar, (N,) or (steps, N))."""
    out = np.asarray(value, dtype=float)
    if out.ndim == 1 and out.shape[0] == steps and steps != n and n != 1:
        raise ValueError(f'a (steps,) reference is ambiguous; give (steps, {n})')
    return np.ascontiguousarray(np.broadcast_to(out, (steps, n)))


def references(ctrl, plant, position, *others) -> list[np.ndarray]:
    """``position`` (steps, N) and ``others`` broadcast to (steps, N) C-ordered float64,
    after checking that controller and plant have the same N joints as ``position``."""
    if ctrl.n != plant.n:
        raise ValueError(f'controller has {ctrl.n} joints, plant {plant.n}')
    position = np.asarray(position, dtype=float)
    if position.ndim != 2 or position.shape[1] != ctrl.n:
        raise ValueError(f'position must be (steps, {ctrl.n}), got shape {position.shape}')
    steps, n = position.shape
    return [_rows(v, steps, n) for v in (position, *others)]


def run_closed_loop(ctrl: JointController, plant: JointPlant, position, velocity, acceleration,
                    jerk=0.0, torque_offset=0.0, kernel: str | None = None
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Run ``len(position)`` ticks; returns ``(link_angle, applied_torque)``, (steps, N) each.

    ``position``, ``velocity``, ``acceleration`` are (steps, N); ``jerk`` and
    ``torque_offset`` (steps, N), (N,) or scalars. Controller and plant end in the state
    the loop leaves them in (plant time advanced by ``steps`` periods).
    """
    refs = references(ctrl, plant, position, velocity, acceleration, jerk, torque_offset)
    steps, n = refs[0].shape
    link, applied = np.empty((steps, n)), np.empty((steps, n))
    if choose_kernel(kernel) == 'numpy' or not _compiled(ctrl, plant, refs, link, applied):
        for t in range(steps):
            plant.step(ctrl.step(plant.measured_motor_angle, *(r[t] for r in refs)))
            link[t], applied[t] = plant.link_angle, plant.applied_torque
    return link, applied


def compiled_ready(ctrl: JointController, plant) -> bool:
    """Can a compiled loop run ``ctrl`` on ``plant``: the controller's derived numbers
    rebuilt if stale, its state in arrays of its own, the plant state (N, 4) float64."""
    if not ctrl._derived.current(ctrl):
        ctrl._derived = _Derived(ctrl)
    x = plant.x
    return (type(x) is np.ndarray and x.shape == (plant.n, 4) and x.dtype == np.float64
            and np.shape(ctrl.theta_m0) == (ctrl.n,) and ctrl._own_state())


def _compiled(ctrl, plant, refs, link, applied) -> bool:
    from fj_plant_sim.plant_kernels import closed_loop
    steps = link.shape[0]
    if not compiled_ready(ctrl, plant):
        return False
    x = plant.x
    x = x.copy()
    theta_m0 = np.ascontiguousarray(ctrl.theta_m0, dtype=float)
    if steps:
        closed_loop(ctrl._derived.buffer, ctrl.period, ctrl.transport_delay, *ctrl._owned[:4],
                    theta_m0, *ctrl._owned[4:], *refs, x, plant.phi, plant.gam,
                    plant._stop_gain, plant.friction, plant.limit, plant.substeps,
                    bool(plant.quantise), np.ascontiguousarray(plant.step_size, dtype=float),
                    link, applied)
        plant.applied_torque = applied[-1].copy()
    plant.x = x
    plant.time += steps * plant.period
    return True
