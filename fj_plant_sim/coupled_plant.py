"""Six coupled elastic joints: the flexible-joint (Spong) robot model on the rigid-body model.

Link side (rigid-body dynamics of ``urdf/fj165.urdf`` from :class:`RobotModel`)::

    M(q) q'' + C(q, q') q' + g(q) = K th_s + D_s w_s - B_L q',   th_s = th_m/r - q,
                                                                   w_s  = w_m/r - q'

motor side, one per axis::

    J_m w_m' = tau - B_m w_m - (K/r) th_s - (D_s/r) w_s - F_c sign(w_m)

``K``, ``D_s``, ``B_L``, ``J_m``, ``B_m``, ``r``, ``F_c`` are diagonal (per axis, from the
:class:`JointParams`). The link acceleration comes from ``pinocchio.aba`` (articulated
body algorithm: ``q'' = M^-1 (tau_L - C q' - g)`` in one O(n) pass, about 2 us), cheaper
than forming and solving with ``M``.

What the plant adds to the model, as :class:`JointPlant` does: torque saturation at the
drive, Coulomb friction implicit per fine step (the ``|f| <= F_c`` that stops the motor by
the end of the step if it can, else ``F_c`` against the motion), applied after the
frictionless RK4 step as the motor's response to ``f`` held over ``h`` (``-f h/J_m`` in
speed, ``-f h^2/(2 J_m)`` in angle; ``JointPlant`` has the exact response ``Gamma_h f``; a
motor at rest that stays stuck keeps its angle),
and encoder quantisation of the measured motor angle.

Integration: classical RK4 at the fine step ``h = T / substeps`` with the torque held
(ZOH) over the period. The fastest mode of the linearised coupled system (all six axes,
springs and dampers, over the flange-down workspace grid and the path of
``experiments.path``) is ``|lambda| = 751 rad/s`` (120 Hz), so the default ``h = 0.25 ms``
gives ``h |lambda| = 0.19``: far inside RK4's stability region (``|h lambda| < 2.8`` on
the imaginary axis), with amplitude error per step ``~ (h w)^6 / 144 ~ 3e-7`` and phase
error ``~ (h w)^5 / 120 ~ 2e-6`` rad. (Along the sec. 4.2 path, 16 substeps instead of 4
change the path error by < 0.001 mm.) One period costs about 0.2 ms (16 ``aba`` calls);
with ``rigid_body='compiled'`` (``rigid_body_kernels``) about 20 us.

``coupling=False`` replaces ``M(q)`` by ``diag(link_inertia)`` of the joints given (the
configured inertia, times whatever ratio the caller applied with ``at_inertia``) and drops
Coriolis and gravity: the plant is then N decoupled two-inertia joints, the same model as
:class:`JointPlant`, only integrated by RK4 instead of the exact transition.

State ``x`` (N, 4) per axis ``[th_m, w_m, th_L, w_L]``, as in :class:`JointPlant`, so the
controllers are plant-agnostic.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np
import pinocchio

from fj_control.core.kernels import BackgroundLoad, choose_kernel
from fj_control.core.params import JointParams
from fj_control.core.robot_model import RobotModel
from fj_plant_sim.joint_plant import PlantReadings


def _load_coupled_kernels():
    """Import ``coupled_kernels`` and run each kernel once (compile or cache load)."""
    from . import coupled_kernels as ck
    one, state, deriv = np.ones(1), np.zeros((4, 1)), np.zeros((4, 4, 1))
    ck.clip_torque(one, one, np.empty(1))
    ck.coupled_stage(state, deriv, 1, 0.5, one, one, one, one, one, one, one,
                     np.empty((4, 1)), np.empty(1))
    ck.coupled_finish(state, deriv, 1e-3, one, one)
    return ck


#: The compiled arithmetic of the coupled step, loaded in the background (numpy until then:
#: the same bits).
COUPLED_KERNELS = BackgroundLoad(_load_coupled_kernels, 'fj-kernel-coupled')

RIGID_BODY = ('pinocchio', 'compiled')


def load_rigid_body_kernels():
    """Import ``rigid_body_kernels`` and run :func:`coupled_step` once (compile or cache
    load, ~1 s from the cache); the module."""
    from . import rigid_body_kernels as rb
    chain = rb.chain_arrays(RobotModel().model)
    n = len(chain.parent)
    one = np.ones(n)
    rb.coupled_step(np.zeros((4, n)), one, np.empty(n), 1e-3, 1, True, one, one, one, one,
                    one, one, one, one, one, *chain, np.empty((4, 4, n)), np.empty((4, n)),
                    np.empty(n), rb.make_work(n))
    return rb


#: The compiled rigid-body step (``rigid_body='compiled'``), loaded on first use.
RIGID_BODY_KERNELS = BackgroundLoad(load_rigid_body_kernels, 'fj-kernel-rigid-body')


def gravity_compensation(model: RobotModel, q, gear_ratio, axes: Sequence[int] | None = None
                         ) -> np.ndarray:
    """Motor torque per axis that holds the link against gravity at ``q``: ``g(q) / r``.

    ``g(q)`` is the link-side gravity torque (``RobotModel.gravity``); through the gear it
    is ``g / r`` at the motor. ``axes`` (0-based) limits it to those axes, zero elsewhere
    (default: all). In static equilibrium the spring then carries ``K th_s = g(q)``.
    """
    tau = model.gravity(q) / np.asarray(gear_ratio, dtype=float)
    if axes is not None:
        mask = np.zeros(len(tau), dtype=bool)
        mask[list(axes)] = True
        tau = np.where(mask, tau, 0.0)
    return tau


class CoupledRobotPlant(PlantReadings):
    """Simulated robot; ``step(torque)`` advances one control period for all axes.

    Parameters
    ----------
    joints : sequence of 6 JointParams
        Transmission, motor, limits and friction per axis. ``link_inertia`` is used only
        with ``coupling=False``.
    model : RobotModel, optional
        Rigid-body model (default ``RobotModel()``: the URDF with its 165 kg payload).
    period : float
        Control period T [s].
    substeps : int
        RK4 steps per period (default 4: h = 0.25 ms at T = 1 ms).
    quantise : bool
        Floor the measured motor angle to the encoder count.
    coupling : bool
        True: ``M(q)``, Coriolis and (with ``gravity``) ``g(q)`` from the model.
        False: constant ``diag(link_inertia)``, no Coriolis, no gravity.
    gravity : bool
        With ``coupling``, whether gravity acts (False: a zero-gravity copy of the model).
    kernel : str, optional
        ``'numba'`` (default with numba present, or ``$FJ_KERNEL``): the arithmetic of the
        step compiled (``coupled_kernels``), ``aba`` called between; ``'numpy'``: the
        reference step. The two agree to the last bit (``test_coupled_kernels``).
    rigid_body : str
        ``'pinocchio'`` (default): ``pinocchio.aba`` per RK4 stage, between the kernels
        above. ``'compiled'``: the whole period in one compiled call
        (``rigid_body_kernels.coupled_step``: the same step with the articulated-body
        algorithm compiled over the model's arrays), equal to the pinocchio step to
        rounding, not to the bit (``test_rigid_body_kernels``). It waits for the compile
        (or cache load) on the first step, so a run does not switch paths midway.
    """

    def __init__(self, joints: Sequence[JointParams], model: RobotModel | None = None,
                 period: float = 1e-3, substeps: int = 4, quantise: bool = True,
                 coupling: bool = True, gravity: bool = True, kernel: str | None = None,
                 rigid_body: str = 'pinocchio'):
        self.kernel = choose_kernel(kernel)
        if rigid_body not in RIGID_BODY:
            raise ValueError(f'rigid_body must be one of {RIGID_BODY}, got {rigid_body!r}')
        self.rigid_body = rigid_body
        if self.kernel == 'numba':
            COUPLED_KERNELS.start()
        if rigid_body == 'compiled':
            RIGID_BODY_KERNELS.start()
        self.n = len(joints)
        self.robot = model if model is not None else RobotModel()
        if self.n != self.robot.model.nv:
            raise ValueError(f'expected {self.robot.model.nv} joints, got {self.n}')
        if not (period > 0 and int(substeps) >= 1):
            raise ValueError(f'need period > 0 and substeps >= 1, got {period!r}, {substeps!r}')
        self.period = float(period)
        self.substeps = int(substeps)
        self.quantise = quantise
        self.coupling = bool(coupling)
        self.gravity_on = bool(gravity) and self.coupling
        self._model = pinocchio.Model(self.robot.model)
        if not self.gravity_on:
            self._model.gravity = pinocchio.Motion.Zero()
        self._data = self._model.createData()
        self._chain = None
        self._take(joints)
        self.reset()

    def chain(self):
        """The plant's model as ``rigid_body_kernels.RigidBodyChain`` (its gravity: zero
        without), taken once."""
        if self._chain is None:
            from .rigid_body_kernels import chain_arrays
            self._chain = chain_arrays(self._model)
        return self._chain

    def _take(self, joints: Sequence[JointParams]) -> None:
        self.joints = tuple(joints)

        def column(name):
            return np.array([getattr(j, name) for j in self.joints], dtype=float)
        self.r = column('gear_ratio')
        self.jm = column('motor_inertia')
        self.bm = column('motor_damping')
        self.k = column('stiffness')
        self.ds = column('spring_damping')
        self.bl = column('link_damping')
        self.jl = column('link_inertia')
        self.limit = column('torque_limit')
        self.friction = column('coulomb_friction')
        self.step_size = np.array([j.encoder_step for j in self.joints])

    def set_joints(self, joints: Sequence[JointParams]) -> None:
        """Change the per-axis parameters (e.g. a stiffness error), keeping the state, as
        :meth:`JointPlant.set_joints`. The rigid-body model stays."""
        if len(joints) != self.n:
            raise ValueError(f'expected {self.n} joints, got {len(joints)}')
        self._take(joints)

    # --- state --------------------------------------------------------------------------

    def reset(self, link_angle: np.ndarray | None = None, preload: bool = False) -> None:
        """At rest at ``link_angle`` (default 0).

        ``preload=False``: spring unloaded (as :class:`JointPlant`; the arm then sags under
        gravity). ``preload=True``: static equilibrium, the spring twisted by ``g(q)/K`` so
        that it carries gravity; the motor then needs ``g(q)/r`` to stay
        (:meth:`gravity_compensation`).
        """
        q = np.zeros(self.n) if link_angle is None else np.asarray(link_angle, dtype=float)
        if q.shape != (self.n,):
            raise ValueError(f'link_angle must have {self.n} values, got shape {q.shape}')
        twist = self.gravity_torque(q) / self.k if preload else np.zeros(self.n)
        self.x = np.zeros((self.n, 4))
        self.x[:, 0] = self.r * (q + twist)
        self.x[:, 2] = q
        self.applied_torque = np.zeros(self.n)
        self.time = 0.0

    def gravity_torque(self, q) -> np.ndarray:
        """Link-side gravity torque ``g(q)`` (N,) the plant feels (zero without gravity)."""
        if not self.gravity_on:
            return np.zeros(self.n)
        return pinocchio.computeGeneralizedGravity(self._model, self._data,
                                                   np.asarray(q, dtype=float)).copy()

    def gravity_compensation(self, q, axes: Sequence[int] | None = None) -> np.ndarray:
        """Motor torque ``g(q)/r`` on ``axes`` (0-based; None: all), zero elsewhere."""
        tau = self.gravity_torque(q) / self.r
        if axes is not None:
            mask = np.zeros(self.n, dtype=bool)
            mask[list(axes)] = True
            tau = np.where(mask, tau, 0.0)
        return tau

    def energy(self) -> float:
        """Kinetic plus spring energy [J] (gravity potential not included).

        ``0.5 q'^T M q' + 0.5 sum J_m w_m^2 + 0.5 sum K th_s^2``; with ``coupling=False``
        ``M = diag(link_inertia)``.
        """
        th_m, w_m, q, qd = self.x.T
        if self.coupling:
            mass = self.robot.mass_matrix(q)
            kinetic = 0.5 * qd @ mass @ qd
        else:
            kinetic = 0.5 * np.sum(self.jl * qd ** 2)
        th_s = th_m / self.r - q
        return float(kinetic + 0.5 * np.sum(self.jm * w_m ** 2) + 0.5 * np.sum(self.k * th_s ** 2))

    # --- dynamics -----------------------------------------------------------------------

    def _derivative(self, th_m, w_m, q, qd, u):
        spring = self.k * (th_m / self.r - q) + self.ds * (w_m / self.r - qd)
        link_torque = spring - self.bl * qd
        if self.coupling:
            qdd = pinocchio.aba(self._model, self._data, q, qd, link_torque)
        else:
            qdd = link_torque / self.jl
        wm_dot = (u - self.bm * w_m - spring / self.r) / self.jm
        return w_m, wm_dot, qd, qdd

    def step(self, torque: np.ndarray) -> None:
        """Hold ``torque`` (clipped to the limit, NaN read as 0) for one period (RK4)."""
        if self.rigid_body == 'compiled' and self._rigid_body_step(torque):
            return
        if self.kernel == 'numba' and self._compiled_step(torque):
            return
        tau = np.clip(np.nan_to_num(np.asarray(torque, dtype=float)), -self.limit, self.limit)
        self.applied_torque = tau
        h = self.period / self.substeps
        th_m, w_m, q, qd = (self.x[:, i].copy() for i in range(4))
        f = self._derivative
        for _ in range(self.substeps):
            th_m0, at_rest = th_m, w_m == 0.0
            k1 = f(th_m, w_m, q, qd, tau)
            k2 = f(th_m + 0.5 * h * k1[0], w_m + 0.5 * h * k1[1], q + 0.5 * h * k1[2],
                   qd + 0.5 * h * k1[3], tau)
            k3 = f(th_m + 0.5 * h * k2[0], w_m + 0.5 * h * k2[1], q + 0.5 * h * k2[2],
                   qd + 0.5 * h * k2[3], tau)
            k4 = f(th_m + h * k3[0], w_m + h * k3[1], q + h * k3[2], qd + h * k3[3], tau)
            c = h / 6.0
            th_m = th_m + c * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0])
            w_m = w_m + c * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1])
            q = q + c * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2])
            qd = qd + c * (k1[3] + 2.0 * k2[3] + 2.0 * k3[3] + k4[3])
            # implicit Coulomb friction on the frictionless step (splitting): a torque f held
            # over h moves the motor by -f h/J_m in speed and -f h^2/(2 J_m) in angle (to
            # O(h^3)); |f| <= F_c stops it exactly if it can (stick), else F_c opposes it
            stop = w_m * self.jm / h
            friction = np.clip(stop, -self.friction, self.friction)
            stopped = (friction == stop) & (self.friction > 0)
            w_m = np.where(stopped, 0.0, w_m - friction * (h / self.jm))
            th_m = np.where(stopped & at_rest, th_m0,      # stuck at rest: it does not move
                            th_m - friction * (0.5 * h * h / self.jm))
        self.x = np.column_stack([th_m, w_m, q, qd])
        self.time += self.period

    # measurements (motor_angle, measured_motor_angle, ...): PlantReadings, as JointPlant

    def _rigid_body_step(self, torque) -> bool:
        """:meth:`step` as one compiled call (``rigid_body_kernels.coupled_step``); False
        (nothing changed) for a torque that is not (N,)."""
        tau = np.asarray(torque, dtype=float)
        if tau.shape != (self.n,):
            return False
        rb = RIGID_BODY_KERNELS.get(wait=True)
        if rb is None:
            raise RuntimeError(f'compiled rigid-body step unavailable: '
                               f'{RIGID_BODY_KERNELS.error}')
        work = getattr(self, '_work', None)
        if work is None:
            n = self.n
            work = self._work = (np.empty((4, 4, n)), np.empty((4, n)), np.empty(n),
                                 rb.make_work(n))
        state = np.ascontiguousarray(self.x.T)
        applied = np.empty(self.n)
        rb.coupled_step(state, np.ascontiguousarray(tau), applied, self.period, self.substeps,
                        self.coupling, self.limit, self.k, self.r, self.ds, self.bl, self.bm,
                        self.jm, self.jl, self.friction, *self.chain(), *work)
        self.applied_torque = applied
        self.x = state.T.copy()
        self.time += self.period
        return True

    def _compiled_step(self, torque) -> bool:
        """:meth:`step` with the arithmetic in ``coupled_kernels`` (same operations, same
        order); False (nothing changed) while they load or for a torque that is not (N,)."""
        ck = COUPLED_KERNELS.get()
        if ck is None:
            return False
        tau = np.asarray(torque, dtype=float)
        if tau.shape != (self.n,):
            return False
        if not tau.flags.c_contiguous:
            tau = np.ascontiguousarray(tau)
        applied = np.empty(self.n)
        ck.clip_torque(tau, self.limit, applied)
        self.applied_torque = applied
        h = self.period / self.substeps
        state = np.ascontiguousarray(self.x.T)
        deriv = np.empty((4, 4, self.n))
        stage_state, link_torque = np.empty((4, self.n)), np.empty(self.n)
        offsets = (0.0, 0.5 * h, 0.5 * h, h)
        model, data = self._model, self._data
        for _ in range(self.substeps):
            for stage in range(4):
                ck.coupled_stage(state, deriv, stage, offsets[stage], applied, self.k, self.r,
                                 self.ds, self.bl, self.bm, self.jm, stage_state, link_torque)
                if self.coupling:
                    deriv[stage, 3] = pinocchio.aba(model, data, stage_state[2],
                                                    stage_state[3], link_torque)
                else:
                    np.divide(link_torque, self.jl, out=deriv[stage, 3])
            ck.coupled_finish(state, deriv, h, self.jm, self.friction)
        self.x = state.T.copy()
        self.time += self.period
        return True
