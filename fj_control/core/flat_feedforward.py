"""Coupled feedforward for the elastic-joint robot: rigid-body inverse dynamics + flat output.

The flexible-joint (Spong) robot of ``fj_plant_sim.coupled_plant``, per axis ``i``::

    M(q) q'' + C(q, q') q' + g(q) + B_L q' = K th_s + D_s th_s',     th_s = th_m/r - q
    J_m th_m'' + B_m th_m' + (K th_s + D_s th_s')/r = tau

Given a link reference ``q_d(t)`` with derivatives up to the fourth, the motor motion and
torque that make the link follow it exactly are (the flat-output construction; with
``D_s = 0`` the link angle is a flat output):

1. spring torque the link needs (RNEA of the reference plus the link friction)::

       tau_s = M(q_d) q_d'' + C(q_d, q_d') q_d' + g(q_d) + B_L q_d'

   and its first two time derivatives ``tau_s'``, ``tau_s''``;
2. torsion from ``K th_s + D_s th_s' = tau_s``. With ``D_s = 0`` it is ``u = tau_s/K``. With
   spring damping the equation is a first-order lag of corner ``a = K/D_s`` (1250-2000 rad/s
   on this robot, far above the path's content): its bounded solution is the series
   ``th_s = u - u'/a + u''/a^2 - ...``, used here to that order, with
   ``th_s' = u' - u''/a`` and ``th_s'' = u''``. Then ``K th_s + D_s th_s' = tau_s`` exactly;
   the only terms dropped (``u'''/a^2`` in ``th_s'``, ``u'''/a`` in ``th_s''``) need the fifth
   derivative of ``q_d``;
3. motor reference ``th_m = r (q_d + th_s)``, ``th_m' = r (q_d' + th_s')``,
   ``th_m'' = r (q_d'' + th_s'')``; motor torque
   ``tau_m = J_m th_m'' + B_m th_m' + tau_s / r``.

Signs and gear convention as ``core.model`` and ``coupled_plant``: ``r`` = motor angle /
link angle, ``K``, ``D_s``, ``B_L`` link side, ``J_m``, ``B_m`` motor side, ``th_s`` the
link-side torsion (positive when the motor leads).

Time derivatives of ``tau_s``: RNEA evaluated along the reference's local Taylor polynomial
``q(t + tau) = q + q' tau + q'' tau^2/2 + q''' tau^3/6 + q'''' tau^4/24`` (its velocity and
acceleration the polynomial's derivatives) at ``tau = 0, +-h, +-2h``, and five-point
central differences: truncation ``O(h^4)``. The polynomial has the reference's derivatives
up to the fourth at ``tau = 0``, which is all ``tau_s'`` and ``tau_s''`` depend on; so the
numbers come from the five inputs alone (offline sample or a trajectory's interpolation).

Gravity is split off (``gravity_*`` fields): the decentralised controllers take
``g(q_d)/r`` as their torque offset and work in deviation variables (torsion net of
``g/K``), as ``core.gravity`` does; :meth:`FlatFeedforward.controller_reference` gives that
split. Pure core: numpy and pinocchio only.
"""
from __future__ import annotations

import math
from typing import NamedTuple, Sequence

import numpy as np
import pinocchio

from .params import JointParams

DIFFERENCE_STEP = 2e-3   # s: h of the five-point differences along the Taylor polynomial


class FlatReference(NamedTuple):
    """One tick of the coupled inverse model, per axis (N,), absolute (gravity included).

    ``theta_m``, ``omega_m``, ``alpha_m``: motor angle reference [motor rad] and its
    derivatives; ``theta_s``, ``omega_s``: torsion and its rate (link side);
    ``spring_torque`` ``tau_s`` and its two derivatives; ``torque``: the motor torque
    ``tau_m``; ``gravity``: ``g(q_d)`` (link side) and ``gravity_rate`` its time derivative.
    """

    theta_m: np.ndarray
    omega_m: np.ndarray
    alpha_m: np.ndarray
    theta_s: np.ndarray
    omega_s: np.ndarray
    spring_torque: np.ndarray
    spring_torque_rate: np.ndarray
    spring_torque_acceleration: np.ndarray
    torque: np.ndarray
    gravity: np.ndarray
    gravity_rate: np.ndarray


class ControllerReference(NamedTuple):
    """What a tracking controller in gravity-deviation variables takes (per axis, (N,)).

    ``theta_m``, ``omega_m``: motor reference (absolute: the encoder measures it);
    ``theta_s``, ``omega_s``: torsion reference net of the gravity twist ``g/K`` (what a
    gravity-free observer estimates); ``link_position``, ``link_velocity``: ``q_d + g/K``
    and its rate (the observer's link angle ``th_m/r - th_s^`` in those variables);
    ``torque``: motor torque feedforward net of
    ``offset = g(q_d)/r``, which is passed as the torque offset; ``spring_torque``:
    ``tau_s - g`` (link side, what the spring carries beyond gravity) and
    ``link_acceleration`` ``q_d''``, from which the controller's observer takes the link
    torque its decoupled model lacks.
    """

    theta_m: np.ndarray
    omega_m: np.ndarray
    theta_s: np.ndarray
    omega_s: np.ndarray
    link_position: np.ndarray
    link_velocity: np.ndarray
    torque: np.ndarray
    offset: np.ndarray
    spring_torque: np.ndarray
    link_acceleration: np.ndarray


def _pinocchio_model(model) -> pinocchio.Model:
    return model.model if hasattr(model, 'model') and isinstance(model.model, pinocchio.Model) \
        else model


class FlatFeedforward:
    """The coupled inverse model (module docstring) for a rigid-body model and its joints.

    Parameters
    ----------
    model : RobotModel or pinocchio.Model
        The rigid-body model (``nv`` joints, one per entry of ``joints``).
    joints : JointParams per axis
        ``r``, ``K``, ``D_s``, ``B_L``, ``J_m``, ``B_m`` (the controller's nominal ones).
    gravity : bool
        Whether ``g(q)`` is part of ``tau_s`` (False: a zero-gravity copy of the model).
    step : float
        ``h`` of the differences [s].
    """

    def __init__(self, model, joints: Sequence[JointParams], gravity: bool = True,
                 step: float = DIFFERENCE_STEP):
        base = _pinocchio_model(model)
        if len(joints) != base.nv:
            raise ValueError(f'expected {base.nv} joints, got {len(joints)}')
        if not step > 0:
            raise ValueError(f'difference step must be > 0, got {step!r}')
        self._model = pinocchio.Model(base)
        if not gravity:
            self._model.gravity = pinocchio.Motion.Zero()
        self._data = self._model.createData()
        self.step = float(step)
        self._offsets = np.array([n * self.step for n in (-2, -1, 0, 1, 2)])[:, None]

        def column(name):
            return np.array([getattr(j, name) for j in joints], dtype=float)
        self.r = column('gear_ratio')
        self.k = column('stiffness')
        self.ds = column('spring_damping')
        self.bl = column('link_damping')
        self.jm = column('motor_inertia')
        self.bm = column('motor_damping')

    # --- rigid body ------------------------------------------------------------------------

    def link_torque(self, q, qd, qdd) -> np.ndarray:
        """RNEA ``M(q) q'' + C(q, q') q' + g(q)`` (N,) [N m, link side]."""
        return pinocchio.rnea(self._model, self._data, np.asarray(q, float),
                              np.asarray(qd, float), np.asarray(qdd, float)).copy()

    def gravity(self, q) -> np.ndarray:
        """``g(q)`` (N,) [N m, link side] (zero for a zero-gravity model)."""
        return pinocchio.computeGeneralizedGravity(self._model, self._data,
                                                   np.asarray(q, float)).copy()

    def _along(self, q, v, a, j, s):
        """``tau_s`` and ``g`` (5, N) at ``tau = -2h, -h, 0, h, 2h`` along the Taylor
        polynomial (the five points at once; pinocchio called on each row)."""
        t = self._offsets
        qt = q + t * (v + t * (a / 2 + t * (j / 6 + t * s / 24)))
        vt = v + t * (a + t * (j / 2 + t * s / 6))
        at = a + t * (j + t * s / 2)
        spring, grav = np.empty_like(qt), np.empty_like(qt)
        model, data = self._model, self._data
        for n in range(len(t)):
            spring[n] = pinocchio.rnea(model, data, qt[n], vt[n], at[n])
            grav[n] = pinocchio.computeGeneralizedGravity(model, data, qt[n])
        return spring + self.bl * vt, grav

    def _derivatives(self, f):
        """Five-point value, first and second derivative of samples at -2h..2h."""
        h = self.step
        d1 = (f[0] - 8.0 * f[1] + 8.0 * f[3] - f[4]) / (12.0 * h)
        d2 = (-f[0] + 16.0 * f[1] - 30.0 * f[2] + 16.0 * f[3] - f[4]) / (12.0 * h * h)
        return f[2], d1, d2

    # --- flat output -----------------------------------------------------------------------

    def reference(self, q, qd, qdd, qddd, qdddd) -> FlatReference:
        """Motor reference and torque that make the link follow ``q_d`` (module docstring)."""
        q, v, a, j, s = (np.asarray(x, dtype=float) for x in (q, qd, qdd, qddd, qdddd))
        shape = self.r.shape
        if not (q.shape == v.shape == a.shape == j.shape == s.shape == shape
                and math.isfinite(q.sum() + v.sum() + a.sum() + j.sum() + s.sum())):
            for x in (q, v, a, j, s):       # the slow check only when the quick one fails
                if x.shape != shape or not np.all(np.isfinite(x)):
                    raise ValueError(f'reference needs {len(self.r)} finite values per '
                                     f'derivative, got {x!r}')
        spring, gravity = self._along(q, v, a, j, s)
        tau, tau1, tau2 = self._derivatives(spring)
        g, g1, _ = self._derivatives(gravity)
        u, u1, u2 = tau / self.k, tau1 / self.k, tau2 / self.k
        inv_a = self.ds / self.k                       # 1/a = D_s/K (0 without damping)
        theta_s = u - inv_a * u1 + inv_a * inv_a * u2
        omega_s = u1 - inv_a * u2
        alpha_s = u2
        theta_m = self.r * (q + theta_s)
        omega_m = self.r * (v + omega_s)
        alpha_m = self.r * (a + alpha_s)
        torque = self.jm * alpha_m + self.bm * omega_m + tau / self.r
        return FlatReference(theta_m, omega_m, alpha_m, theta_s, omega_s, tau, tau1, tau2,
                             torque, g, g1)

    def controller_reference(self, q, qd, qdd, qddd, qdddd) -> ControllerReference:
        """:meth:`reference` split for a gravity-free tracking controller (see
        :class:`ControllerReference`): the gravity twist ``g/K`` taken out of the torsion,
        ``g/r`` out of the torque (it goes in as the torque offset)."""
        ref = self.reference(q, qd, qdd, qddd, qdddd)
        twist, twist_rate = ref.gravity / self.k, ref.gravity_rate / self.k
        offset = ref.gravity / self.r
        return ControllerReference(ref.theta_m, ref.omega_m, ref.theta_s - twist,
                                   ref.omega_s - twist_rate, np.asarray(q, float) + twist,
                                   np.asarray(qd, float) + twist_rate,
                                   ref.torque - offset, offset, ref.spring_torque - ref.gravity,
                                   np.asarray(qdd, float).copy())
