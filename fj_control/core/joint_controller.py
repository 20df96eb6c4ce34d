"""One controller for N elastic joints, vectorised over joints.

Per control tick, for every joint (arrays of shape (N,)):

1. observer (Eq. 3, current form): predict with the last applied torque, correct with
   the encoder angle -> ``[th_m, w_m, th_s, w_L]^``, link estimate ``th_L = th_m/r - th_s``;
2. motor reference: ``th_mr = r th_d`` (conventional) or the modified ``th_f`` (Eq. 5);
3. state feedback with integral action and position loop (Eq. 4, Fig. 3), torque limit,
   conditional-integration anti-windup; the applied (clipped) torque feeds the observer.

Methods differ only in numbers per joint, so one object can run a batch of cases:
``modification`` is 0 (conventional) or 1, ``robust_gain`` is the k of ``th_fr = -k s``
(0 for the model-based modification alone), and ``feedforward`` is 0 (the paper's motor
loop, reference through the integrator only) or 1 (``robust_ff``, below).

``robust_ff`` (beyond the paper) makes the motor follow ``th_f``: the same five gains act
on the *tracking error* ``z - z_ref`` instead of ``z``, with the position loop closed on
``th_m - th_f`` (so ``iota`` integrates the error to ``th_f`` and needs to store nothing
in steady motion), and a torque feedforward from the flexible-joint inverse model of the
link reference::

    th_s,ref = (J^_L a_d + B^_L w_d) / K^                       (torsion the link needs)
    w_s,ref  = (J^_L j_d + B^_L a_d) / K^                       (j_d: reference jerk)
    w_m,ref  = r (w_d + w_s,ref),   a_m,ref = r a_d
    tau_ff   = J_m a_m,ref + B_m w_m,ref + (K^/r) th_s,ref + (D_s/r) w_s,ref
    tau      = tau_ff - k . [iota, th_m - th_f, w_m - w_m,ref, th_s - th_s,ref, w_L - w_d]

``transport_delay=1`` is for drives that apply a torque one period after it was computed
(CiA 402 CST: the torque sent after SYNC k acts from SYNC k + 1). The observer then
predicts with the torque the drive actually applied, and the control law acts on the state
predicted to when the new torque takes effect, ``x(k+1|k) = Phi x(k|k) + Gamma u(k-1)``
(a discrete Smith predictor), with the reference of that time (the caller samples it one
period ahead). On the exact model the loop is then the undelayed one, tick for tick.
"""
from __future__ import annotations

import math
import operator
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from . import kernels
from .input_modification import modified_reference
from .model import observer_matrices, zoh
from .params import ControllerParams, JointParams

METHODS = ('conventional', 'modified', 'robust', 'robust_scheduled', 'robust_ff')


@dataclass(frozen=True)
class JointDesign:
    """All numbers one joint's controller needs, designed for an assumed load inertia."""

    joint: JointParams          # the assumed (nominal) joint at this pose
    phi: np.ndarray             # (5, 5) observer-model ZOH transition (5th state: disturbance)
    gamma: np.ndarray           # (5,) torque input column
    observer_gain: np.ndarray   # (5,); last entry 0 when the disturbance is not estimated
    feedback: np.ndarray        # (5,) k = [k_iota, k_th, k_wm, k_ths, k_wL]
    period: float
    slope: float


def design_joint(joint: JointParams, controller: ControllerParams,
                 disturbance: bool = False) -> JointDesign:
    """Observer and feedback design for ``joint`` (whose ``link_inertia`` is the assumed one).

    The observer always carries five states; without ``disturbance`` the fifth (a motor
    torque disturbance) is neither corrected nor fed back, so it stays zero and the
    observer is exactly the four-state one of Eq. (3).
    """
    # imported here: scipy.signal (pole placement) is slow to import, and a process that
    # only runs designs it was given (e.g. the gain server) never needs it
    from .observer import discrete_poles, observer_gain, poles_from_spec
    from .state_feedback import feedback_design
    a, b, c = observer_matrices(joint, disturbance=True)
    phi, gamma = zoh(a, b, controller.period)
    spec = controller.observer_poles + (((controller.disturbance_pole, 1.0),) if disturbance else ())
    poles = discrete_poles(poles_from_spec(spec, joint.resonance), controller.period)
    if disturbance:
        gain = observer_gain(phi, c, poles)
    else:
        gain = np.append(observer_gain(phi[:4, :4], c[:, :4], poles), 0.0)
    fb = feedback_design(joint, controller)
    return JointDesign(joint=joint, phi=phi, gamma=gamma[:, 0], observer_gain=gain,
                       feedback=fb.k, period=controller.period, slope=controller.slope)


#: The per-joint design arrays of :class:`JointController` a tick reads, with their
#: trailing shapes.
DESIGN_FIELDS = (('phi', (5, 5)), ('gamma', (5,)), ('obs_gain', (5,)), ('k', (5,)), ('r', ()),
                 ('stiffness', ()), ('inertia', ()), ('damping', ()), ('motor_inertia', ()),
                 ('motor_damping', ()), ('spring_damping', ()), ('feedforward', ()),
                 ('disturbance', ()), ('slope', ()), ('modification', ()), ('robust_gain', ()),
                 ('limit', ()))
_get_design = operator.attrgetter(*(name for name, _ in DESIGN_FIELDS))
#: The state arrays the compiled tick updates in place.
_STATE = ('x_hat', 'torque', 'pending', 'iota', 'theta_f', 's', 'fault')
_get_state_arrays = operator.attrgetter(*_STATE)


class _Derived:
    """Numbers derived from a controller's design arrays, and a cheap check they still hold.

    The design arrays are copied into one buffer and the controller's attributes rebound
    to views of it, so a change in place (``ctrl.k[0, 1] = ...``) shows in the buffer and
    a new array (``ctrl.slope = ...``) breaks the identity; :meth:`current` sees either in
    about a microsecond. Every derived number is computed exactly as the step's formulas
    would compute it (left to right), so using it changes no result.
    """

    def __init__(self, ctrl: 'JointController'):
        n = ctrl.n
        widths = [int(np.prod(shape)) for _, shape in DESIGN_FIELDS]
        self.buffer = np.empty((n, sum(widths)))
        views, col = [], 0
        for (name, shape), width in zip(DESIGN_FIELDS, widths):
            value = np.broadcast_to(np.asarray(getattr(ctrl, name), dtype=float), (n,) + shape)
            view = self.buffer[:, col:col + width].reshape((n,) + shape)
            view[...] = value
            setattr(ctrl, name, view)
            views.append(view)
            col += width
        self.views = tuple(views)
        self.snapshot = self.buffer.tobytes()
        r, m, ff = ctrl.r, ctrl.modification, ctrl.feedforward
        self.k = tuple(ctrl.k[:, i].copy() for i in range(5))
        self.reference_gain = (1.0 - m) * r                    # of (1 - m) r th_d
        self.motor_inertia_r = ctrl.motor_inertia * r          # of J_m r a_d
        self.lower = -ctrl.limit
        # structure of the batch: which multiplications by exactly 0 or 1 can be skipped
        finite = all(np.isfinite(view).all() for (name, _), view in zip(DESIGN_FIELDS, views)
                     if name != 'limit')          # an infinite limit is fine (no limit)
        self.plain = not ff.any() and finite
        self.tracking = bool((ff == 1.0).all())
        self.modified = bool((m == 1.0).all())
        self.conventional = not m.any()

    def current(self, ctrl: 'JointController') -> bool:
        """Whether the design arrays still hold the numbers these were derived from."""
        return not any(map(operator.is_not, _get_design(ctrl), self.views)) \
            and self.buffer.tobytes() == self.snapshot


class JointController:
    """Observer + state feedback + input modification for N joints at once.

    ``step`` takes the measured motor angles and the link reference at this tick and
    returns the motor torques; it never returns NaN or a torque beyond the limit
    (a non-finite result zeroes that joint's torque and sets ``fault``).

    The per-joint design arrays (``DESIGN_FIELDS``: ``phi``, ``k``, ``r``, ...,
    ``modification``, ``robust_gain``, ``feedforward``, ``slope``, ``limit``) may be changed
    in place or replaced at any time; the next ``step`` uses the new numbers. (From then on
    they are views of one buffer: an array assigned to one is copied, not aliased.)

    ``kernel`` (``'numba'`` or ``'numpy'``; default ``$FJ_KERNEL``, else numba when
    present, :func:`kernels.choose_kernel`) picks the implementation of the tick: the
    compiled `_numba_kernels.controller_tick` or the numpy code here, the reference (the
    two agree to 1e-9 rad, ``test_kernels``). The compiled tick updates the state arrays
    (``x_hat``, ``torque``, ``iota``, ...) in place where the numpy tick rebinds them to
    new arrays; an array assigned to one of them is copied first, never written to.
    """

    def __init__(self, designs: Sequence[JointDesign], modification: Sequence[float],
                 robust_gain: Sequence[float], feedforward: Sequence[float] | float = 0.0,
                 transport_delay: int = 0, kernel: str | None = None):
        self.kernel = kernels.choose_kernel(kernel)
        self.n = len(designs)
        self.period = designs[0].period
        if transport_delay not in (0, 1):
            raise ValueError(f'transport_delay must be 0 or 1 periods, got {transport_delay!r}')
        self.transport_delay = int(transport_delay)
        self.phi = np.stack([d.phi for d in designs])
        self.gamma = np.stack([d.gamma for d in designs])
        self.obs_gain = np.stack([d.observer_gain for d in designs])
        self.k = np.stack([d.feedback for d in designs])
        self.r = np.array([d.joint.gear_ratio for d in designs])
        self.stiffness = np.array([d.joint.stiffness for d in designs])
        self.inertia = np.array([d.joint.link_inertia for d in designs])
        self.damping = np.array([d.joint.link_damping for d in designs])
        self.limit = np.array([d.joint.torque_limit for d in designs])
        self.motor_inertia = np.array([d.joint.motor_inertia for d in designs])
        self.motor_damping = np.array([d.joint.motor_damping for d in designs])
        self.spring_damping = np.array([d.joint.spring_damping for d in designs])
        self.feedforward = np.broadcast_to(np.asarray(feedforward, dtype=float), (self.n,)).copy()
        self.disturbance = np.array([float(d.observer_gain[4] != 0.0) for d in designs])
        self.slope = np.array([d.slope for d in designs])
        self.modification = np.asarray(modification, dtype=float)
        self.robust_gain = np.asarray(robust_gain, dtype=float)
        self.fault = np.zeros(self.n, dtype=bool)
        self.reset(np.zeros(self.n))
        self._derived = _Derived(self)
        self._owned: tuple = ()
        if self.kernel == 'numba':
            kernels.CONTROLLER_TICK.start()     # compiled in the background; numpy until then

    def set_robust_gain(self, gain: np.ndarray) -> None:
        """Replace the robust gains k (all joints at once)."""
        gain = np.asarray(gain, dtype=float)
        if gain.shape != (self.n,) or not np.all(np.isfinite(gain)) or np.any(gain < 0):
            raise ValueError(f'robust gains must be {self.n} finite values >= 0, got {gain!r}')
        self.robust_gain = gain.copy()

    def reset(self, motor_angle: np.ndarray) -> None:
        """Start at rest at ``motor_angle``: estimate at rest, integrator empty."""
        motor_angle = np.asarray(motor_angle, dtype=float)
        self.x_hat = np.zeros((self.n, 5))
        self.x_hat[:, 0] = motor_angle
        self.iota = np.zeros(self.n)
        self.theta_m0 = motor_angle.copy()
        self.torque = np.zeros(self.n)
        self.pending = np.zeros(self.n)
        self.theta_f = motor_angle.copy()
        self.s = np.zeros(self.n)

    def get_state(self) -> np.ndarray:
        """Dynamic state per joint as rows ``[x_hat (5), torque, iota]`` (N, 7), with a
        transport delay ``[..., pending]`` (N, 8)."""
        columns = [self.x_hat, self.torque, self.iota]
        if self.transport_delay:
            columns.append(self.pending)
        return np.column_stack(columns)

    def set_state(self, state: np.ndarray) -> None:
        """Inverse of :meth:`get_state`."""
        state = np.asarray(state, dtype=float)
        self.x_hat = state[:, :5].copy()
        self.torque = state[:, 5].copy()
        self.iota = state[:, 6].copy()
        if self.transport_delay:
            self.pending = state[:, 7].copy()

    @property
    def link_angle(self) -> np.ndarray:
        """Estimated link angle ``th_m/r - th_s`` [rad]."""
        return self.x_hat[:, 0] / self.r - self.x_hat[:, 2]

    @property
    def link_velocity(self) -> np.ndarray:
        """Estimated link velocity [rad/s]."""
        return self.x_hat[:, 3]

    def step(self, motor_angle: np.ndarray, ref_position: np.ndarray, ref_velocity: np.ndarray,
             ref_acceleration: np.ndarray, ref_jerk: np.ndarray | float = 0.0,
             torque_offset: np.ndarray | float = 0.0) -> np.ndarray:
        """One control tick; returns the motor torques (N,) [N m].

        ``motor_angle`` is the encoder reading; the reference is the link's desired
        position, velocity, acceleration (and jerk, used by ``robust_ff`` only);
        ``torque_offset`` is added before the limit (e.g. gravity compensation ``g(q_d)/r``);
        the observer is fed the clipped torque minus the offset.

        Cost (numpy calls dominate at small N): a batch without ``robust_ff`` joints takes
        :meth:`_plain_tick`, which leaves out the tracking terms (multiplied by
        ``feedforward = 0``); everything else :meth:`_full_tick`. Both give the same
        floating-point numbers as the formulas in the module docstring.
        """
        derived = self._derived
        if not derived.current(self):
            derived = self._derived = _Derived(self)
        if self.kernel == 'numba' and kernels.CONTROLLER_TICK.get() is not None:
            out = self._compiled_tick(derived, motor_angle, ref_position, ref_velocity,
                                      ref_acceleration, ref_jerk, torque_offset)
            if out is not None:
                return out
        if self.transport_delay:
            return self._delayed_tick(derived, motor_angle, ref_position, ref_velocity,
                                      ref_acceleration, ref_jerk, torque_offset)
        if derived.plain:
            out = self._plain_tick(derived, motor_angle, ref_position, ref_velocity,
                                   ref_acceleration, ref_jerk, torque_offset)
            if out is not None:
                return out
        return self._full_tick(derived, motor_angle, ref_position, ref_velocity,
                               ref_acceleration, ref_jerk, torque_offset)

    _STATE = _STATE

    def _own_state(self) -> bool:
        """Copy the state arrays into fresh C-ordered arrays of this controller's own (the
        compiled tick writes to them); False if one has the wrong shape."""
        n, owned = self.n, []
        for name, value in zip(self._STATE, _get_state_arrays(self)):
            shape, dtype = ((n, 5), float) if name == 'x_hat' else \
                ((n,), bool) if name == 'fault' else ((n,), float)
            value = np.array(value, dtype=dtype, order='C')
            if value.shape != shape:
                return False
            setattr(self, name, value)
            owned.append(value)
        self._owned = tuple(owned)
        return True

    def _compiled_tick(self, derived, motor_angle, ref_position, ref_velocity,
                       ref_acceleration, ref_jerk, torque_offset):
        """`_numba_kernels.controller_tick`; None (nothing changed) to take the numpy path:
        inputs that are not scalars or 1-D, or widths that do not broadcast."""
        if any(map(operator.is_not, _get_state_arrays(self), self._owned)) or \
                len(self._owned) != len(self._STATE):
            if not self._own_state():
                return None
        arg = kernels.kernel_argument
        inputs = (arg(motor_angle), arg(ref_position), arg(ref_velocity),
                  arg(ref_acceleration), arg(ref_jerk), arg(torque_offset))
        if any(v is None for v in inputs) or np.shape(self.theta_m0) != (self.n,):
            return None
        out = np.empty(self.n)
        tick = kernels.CONTROLLER_TICK.get()
        if not tick(derived.buffer, self.period, self.transport_delay, *self._owned[:4],
                    self.theta_m0, *self._owned[4:], *inputs, out):
            return None
        return out

    def _observe(self, motor_angle):
        """Step 1: predict with the applied torque, correct with the encoder angle."""
        pred = np.einsum('nij,nj->ni', self.phi, self.x_hat) + self.gamma * self.torque[:, None]
        pred += self.obs_gain * (motor_angle - pred[:, 0])[:, None]
        theta_l = pred[:, 0] / self.r - pred[:, 2]
        return pred, theta_l

    def _full_tick(self, derived, motor_angle, ref_position, ref_velocity, ref_acceleration,
                   ref_jerk, torque_offset):
        """Steps 1-3 as written (the general case: any mix of methods in the batch)."""
        pred, theta_l = self._observe(motor_angle)
        return self._control(derived, pred, theta_l, motor_angle, ref_position, ref_velocity,
                             ref_acceleration, ref_jerk, torque_offset)

    def _delayed_tick(self, derived, motor_angle, ref_position, ref_velocity, ref_acceleration,
                      ref_jerk, torque_offset):
        """Steps 1-3 for a drive that applies each torque one period after it was computed.

        Over the last period the drive applied the command of two ticks ago (``torque``),
        and over the next it applies the previous one (``pending``); the new command acts
        from the next tick on. So: observe with the applied torque, ``x(k|k)``; predict to
        when the new command takes effect, ``x(k+1|k) = Phi x(k|k) + Gamma pending``; and
        run the control law on that prediction (its motor angle in the position loop too)
        with the reference of that time, which the caller samples one period ahead. On the
        exact model this is the undelayed loop, tick for tick (``test_transport_delay``).
        """
        filtered, _ = self._observe(motor_angle)
        ahead = np.einsum('nij,nj->ni', self.phi, filtered) + self.gamma * self.pending[:, None]
        theta_l = ahead[:, 0] / self.r - ahead[:, 2]
        out = self._control(derived, ahead, theta_l, ahead[:, 0], ref_position, ref_velocity,
                            ref_acceleration, ref_jerk, torque_offset)
        # _finish stored the prediction and the new command: keep x(k|k) for the next
        # observer step; the new command waits one period behind the pending one
        self.x_hat = filtered
        self.torque, self.pending = self.pending, self.torque
        return out

    def _control(self, derived, pred, theta_l, motor_angle, ref_position, ref_velocity,
                 ref_acceleration, ref_jerk, torque_offset):
        """Steps 2-3 on the estimate ``pred`` (link angle ``theta_l``) and ``motor_angle``."""
        # 2. motor reference
        theta_f, s = modified_reference(theta_l, pred[:, 3], ref_position, ref_velocity,
                                        ref_acceleration, self.r, self.stiffness, self.inertia,
                                        self.damping, self.slope, self.robust_gain)
        theta_mr = self.modification * theta_f + derived.reference_gain * ref_position
        # 3. state feedback with integral action (tracking form when feedforward = 1)
        k, ff = derived.k, self.feedforward
        ths_ref = (self.inertia * ref_acceleration + self.damping * ref_velocity) / self.stiffness
        ws_ref = (self.inertia * ref_jerk + self.damping * ref_acceleration) / self.stiffness
        wm_ref = self.r * (ref_velocity + ws_ref)
        tau_ff = (derived.motor_inertia_r * ref_acceleration + self.motor_damping * wm_ref
                  + (self.stiffness * ths_ref + self.spring_damping * ws_ref) / self.r)
        tau_ff = tau_ff - self.disturbance * pred[:, 4]   # cancel the estimated disturbance
        if derived.tracking:        # feedforward = 1 everywhere: 1.0 * x == x, exactly
            position_ref = self.theta_m0 + (theta_mr - self.theta_m0)
            tau = tau_ff - (k[0] * self.iota + k[1] * (motor_angle - position_ref)
                            + k[2] * (pred[:, 1] - wm_ref)
                            + k[3] * (pred[:, 2] - ths_ref)
                            + k[4] * (pred[:, 3] - ref_velocity))
        else:
            position_ref = self.theta_m0 + ff * (theta_mr - self.theta_m0)
            tau = ff * tau_ff - (k[0] * self.iota + k[1] * (motor_angle - position_ref)
                                 + k[2] * (pred[:, 1] - ff * wm_ref)
                                 + k[3] * (pred[:, 2] - ff * ths_ref)
                                 + k[4] * (pred[:, 3] - ff * ref_velocity))
        return self._finish(pred, theta_mr, s, tau, motor_angle, torque_offset)

    def _plain_tick(self, derived, motor_angle, ref_position, ref_velocity, ref_acceleration,
                    ref_jerk, torque_offset):
        """Steps 1-3 when ``feedforward`` is 0 for every joint; None to take the full tick.

        Then ``position_ref = th_m0 + 0 (th_mr - th_m0)`` is ``th_m0`` and every tracking
        term is ``0 x = 0``, so they are left out and the numbers are those of
        :meth:`_full_tick` (up to the sign of a zero) -- provided the left-out terms are
        finite (``0 x inf`` would be NaN there and fault the joint). That is checked on
        their inputs: a non-finite reference, estimate or motor reference sends the tick
        to :meth:`_full_tick`, as do non-finite design numbers (see ``_Derived.plain``).
        (Finite inputs so large that the tracking terms overflow, |values| ~ 1e300, are
        not caught.)
        """
        pred, theta_l = self._observe(motor_angle)
        theta_f, s = modified_reference(theta_l, pred[:, 3], ref_position, ref_velocity,
                                        ref_acceleration, self.r, self.stiffness, self.inertia,
                                        self.damping, self.slope, self.robust_gain)
        if derived.modified:        # 1 th_f + 0 th_d == th_f
            theta_mr = theta_f
        elif derived.conventional:  # 0 th_f + r th_d == r th_d
            theta_mr = derived.reference_gain * ref_position
        else:
            theta_mr = self.modification * theta_f + derived.reference_gain * ref_position
        theta_m0 = self.theta_m0
        # every value that a left-out term (or a skipped 0 x th_f, 0 x th_d) multiplies by 0
        left_out = (theta_f + ref_position + (theta_mr - theta_m0) + ref_velocity
                    + ref_acceleration + ref_jerk + pred[:, 4])
        if not math.isfinite(left_out.sum()):
            return None
        k = derived.k
        tau = 0.0 - (k[0] * self.iota + k[1] * (motor_angle - theta_m0) + k[2] * pred[:, 1]
                     + k[3] * pred[:, 2] + k[4] * pred[:, 3])
        return self._finish(pred, theta_mr, s, tau, motor_angle, torque_offset)

    def _finish(self, pred, theta_mr, s, tau, motor_angle, torque_offset):
        """Torque limit, anti-windup, fault; stores the tick's state; returns the torques."""
        self.x_hat = pred
        self.theta_f, self.s = theta_mr, s
        tau = tau + torque_offset
        clipped = np.minimum(np.maximum(tau, self._derived.lower), self.limit)   # np.clip(...)
        increment = self.period * (theta_mr - motor_angle)
        # anti-windup: integrate only when unsaturated or when it pulls out of saturation
        # (-k_iota * increment has the sign of the torque change it causes)
        saturated = clipped != tau
        if saturated.any():
            winding = saturated & (np.sign(-self.k[:, 0] * increment) == np.sign(tau))
            increment = np.where(winding, 0.0, increment)
        self.iota = self.iota + increment
        if not math.isfinite(clipped.sum()):   # a finite sum: every torque is finite
            bad = ~np.isfinite(clipped)
            self.fault |= bad
            clipped = np.where(bad, 0.0, clipped)
        # the observer's model has no load torque: it sees the torque net of the offset that
        # compensates one (e.g. gravity), so a compensated load does not bias its estimates
        self.torque = clipped - torque_offset
        return clipped
