"""Gravity feedforward at the drive, with deflection compensation of the link reference.

The decentralised joint controllers and their observers model no gravity. On an axis that
carries gravity (axes 2 and 3 of the robot, and the wrist axes with the payload unless the
flange points straight down), in static equilibrium the spring holds the
link, ``K th_s = g(q)``, which takes the motor torque ``g(q)/r``. :class:`GravityFeedforward`
supplies both halves of that from the *reference* pose ``q_d`` (known ahead, noise-free):

* the motor torque ``u_g = g(q_d)/r``, added to the controller's torque as its
  ``torque_offset`` (inside the torque limit; the observer sees the torque net of it);
* the link reference handed to the controller, shifted by the spring twist
  ``w = g(q_d)/K`` that carries it (deflection compensation), with its time derivatives.

Seen from the controller the plant is then its own gravity-free model in deviation
variables (torsion ``th_s - w``), and the link settles on ``q_d``. The derivatives follow
the chain rule along the reference; instead of gravity Hessians they come from central
differences of ``w`` along the reference's local Taylor polynomial
``q(tau) = q_d + q_d' tau + q_d'' tau^2/2 + q_d''' tau^3/6`` at ``tau = 0, +-h, +-2h``
(``h`` = :data:`DIFFERENCE_STEP`): the same numbers from the same four inputs whatever
produced them (an offline sample or a ROS trajectory interpolation), with truncation error
``O(h^2)``: at ``h`` = 5 ms, for joints swinging 0.5 rad at 2 rad/s, under 1e-4 of ``w'`` and
``w''`` and 3e-3 of ``w'''`` (``test/test_gravity.py``) -- and ``w`` itself is ~2 mrad.

Used by ``fj_control.experiments.path`` offline and by the controller node
(``fj_control.core.servo``), so both run the same compensation.
"""
from __future__ import annotations

from typing import NamedTuple, Sequence

import numpy as np
import pinocchio

from .params import JointParams
from .robot_model import JOINTS, RobotModel

DIFFERENCE_STEP = 0.005   # s: step h of the central differences along the Taylor polynomial
#: Compensated by default: every axis (g is zero on one that carries no gravity, as axis 1;
#: axes 4-6 carry the payload's whenever the flange is not vertical).
GRAVITY_AXES = JOINTS


class GravityCompensatedReference(NamedTuple):
    """One tick's gravity feedforward: motor torque (N,) and the shifted link reference (N,)."""

    torque: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    jerk: np.ndarray


class GravityFeedforward:
    """``g(q_d)/r`` at the drive and ``q_d + g(q_d)/K`` to the controller, on ``axes``.

    Parameters
    ----------
    model : RobotModel
        The rigid-body model whose gravity is compensated (joints axis1..axis6).
    joints : six JointParams
        Gear ratio ``r`` and stiffness ``K`` per axis (the controller's nominal ones).
    axes : joint names
        The axes compensated; the others get zero torque and no shift.
    step : float
        ``h`` of the central differences [s].
    """

    def __init__(self, model: RobotModel, joints: Sequence[JointParams],
                 axes: Sequence[str] = GRAVITY_AXES, step: float = DIFFERENCE_STEP):
        names = tuple(j.name for j in joints)
        if names != JOINTS:
            raise ValueError(f'gravity compensation needs the joints {list(JOINTS)} of the '
                             f'robot model in that order, got {list(names)}')
        unknown = [a for a in axes if a not in JOINTS]
        if unknown:
            raise ValueError(f'gravity axes {unknown} are not joints of the model '
                             f'({list(JOINTS)})')
        if not step > 0:
            raise ValueError(f'difference step must be > 0, got {step!r}')
        self.model = model
        self.axes = tuple(axes)
        self.mask = np.array([name in self.axes for name in JOINTS])
        self.r = np.array([j.gear_ratio for j in joints], dtype=float)
        self.k = np.array([j.stiffness for j in joints], dtype=float)
        self.step = float(step)
        # the 1 kHz path: pinocchio directly on its own data (no per-call checks), masks as
        # factors (1/r, 1/K on the compensated axes, 0 elsewhere)
        self._pin, self._data = model.model, model.model.createData()
        self._per_r = np.where(self.mask, 1.0 / self.r, 0.0)
        self._per_k = np.where(self.mask, 1.0 / self.k, 0.0)

    def _gravity(self, q: np.ndarray) -> np.ndarray:
        return pinocchio.computeGeneralizedGravity(self._pin, self._data, q)

    def link_torque(self, q) -> np.ndarray:
        """Link-side gravity torque ``g(q)`` on the compensated axes, 0 elsewhere (6,) [N m]."""
        return np.where(self.mask, self.model.gravity(q), 0.0)

    def torque(self, q) -> np.ndarray:
        """Motor torque ``g(q)/r`` on the compensated axes (6,) [N m]."""
        return self._gravity(np.asarray(q, dtype=float)) * self._per_r

    def twist(self, q) -> np.ndarray:
        """Static spring twist ``g(q)/K`` on the compensated axes (6,) [rad]."""
        return self._gravity(np.asarray(q, dtype=float)) * self._per_k

    def reference(self, position, velocity, acceleration, jerk) -> GravityCompensatedReference:
        """The feedforward torque and the shifted reference ``q_d + w`` with ``w'``, ``w''``, ``w'''``.

        ``w(tau)`` is the twist along the Taylor polynomial of the reference;
        ``w' = (w_1 - w_-1)/2h``, ``w'' = (w_1 - 2 w_0 + w_-1)/h^2``,
        ``w''' = (w_2 - 2 w_1 + 2 w_-1 - w_-2)/2h^3``. At rest (all derivatives zero) the
        shift is ``w_0`` alone.
        """
        q = np.asarray(position, dtype=float)
        v, a, j = (np.asarray(x, dtype=float) for x in (velocity, acceleration, jerk))
        g = self._gravity(q)
        w0 = g * self._per_k
        if not (v.any() or a.any() or j.any()):
            zero = np.zeros_like(q)
            return GravityCompensatedReference(g * self._per_r, q + w0, v.copy(), zero,
                                               zero.copy())
        h = self.step
        per_k, gravity = self._per_k, self._gravity

        def w(tau):
            return gravity(q + v * tau + a * (0.5 * tau * tau) + j * (tau ** 3 / 6.0)) * per_k

        wp1, wm1, wp2, wm2 = w(h), w(-h), w(2 * h), w(-2 * h)
        return GravityCompensatedReference(
            g * self._per_r, q + w0,
            v + (wp1 - wm1) / (2.0 * h),
            a + (wp1 - 2.0 * w0 + wm1) / (h * h),
            j + (wp2 - 2.0 * wp1 + 2.0 * wm1 - wm2) / (2.0 * h ** 3))

    def link_from_motor(self, motor_over_ratio, iterations: int = 6) -> np.ndarray:
        """The link angle ``q`` whose compensated reference is ``th_m / r``: ``q + w(q) = th_m/r``.

        Fixed-point iteration ``q <- th_m/r - w(q)``; it contracts by about ``|dg/dq| / K``
        (< 1e-2 here), so six iterations reach rounding. Used to hold still at the start
        without a jump: the controller's reference ``q + w(q)`` is then the motor position.
        """
        target = np.asarray(motor_over_ratio, dtype=float)
        q = target.copy()
        for _ in range(int(iterations)):
            q = target - self.twist(q)
        return q
