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
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from .input_modification import modified_reference
from .model import observer_matrices, zoh
from .observer import discrete_poles, observer_gain, poles_from_spec
from .params import ControllerParams, JointParams
from .state_feedback import feedback_design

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


class JointController:
    """Observer + state feedback + input modification for N joints at once.

    ``step`` takes the measured motor angles and the link reference at this tick and
    returns the motor torques; it never returns NaN or a torque beyond the limit
    (a non-finite result zeroes that joint's torque and sets ``fault``).
    """

    def __init__(self, designs: Sequence[JointDesign], modification: Sequence[float],
                 robust_gain: Sequence[float], feedforward: Sequence[float] | float = 0.0):
        self.n = len(designs)
        self.period = designs[0].period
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
        self.theta_f = motor_angle.copy()
        self.s = np.zeros(self.n)

    def get_state(self) -> np.ndarray:
        """Dynamic state per joint as rows ``[x_hat (5), torque, iota]`` (N, 7)."""
        return np.column_stack([self.x_hat, self.torque, self.iota])

    def set_state(self, state: np.ndarray) -> None:
        """Inverse of :meth:`get_state`."""
        state = np.asarray(state, dtype=float)
        self.x_hat = state[:, :5].copy()
        self.torque = state[:, 5].copy()
        self.iota = state[:, 6].copy()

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
        """
        # 1. observer: predict with the applied torque, correct with the encoder angle
        pred = np.einsum('nij,nj->ni', self.phi, self.x_hat) + self.gamma * self.torque[:, None]
        pred += self.obs_gain * (motor_angle - pred[:, 0])[:, None]
        self.x_hat = pred
        theta_l = pred[:, 0] / self.r - pred[:, 2]
        # 2. motor reference
        theta_f, s = modified_reference(theta_l, pred[:, 3], ref_position, ref_velocity,
                                        ref_acceleration, self.r, self.stiffness, self.inertia,
                                        self.damping, self.slope, self.robust_gain)
        m = self.modification
        theta_mr = m * theta_f + (1.0 - m) * self.r * ref_position
        self.theta_f, self.s = theta_mr, s
        # 3. state feedback with integral action (tracking form when feedforward = 1)
        k, ff = self.k, self.feedforward
        ths_ref = (self.inertia * ref_acceleration + self.damping * ref_velocity) / self.stiffness
        ws_ref = (self.inertia * ref_jerk + self.damping * ref_acceleration) / self.stiffness
        wm_ref = self.r * (ref_velocity + ws_ref)
        tau_ff = (self.motor_inertia * self.r * ref_acceleration + self.motor_damping * wm_ref
                  + (self.stiffness * ths_ref + self.spring_damping * ws_ref) / self.r)
        position_ref = self.theta_m0 + ff * (theta_mr - self.theta_m0)
        tau_ff = tau_ff - self.disturbance * pred[:, 4]   # cancel the estimated disturbance
        tau = ff * tau_ff - (k[:, 0] * self.iota + k[:, 1] * (motor_angle - position_ref)
                             + k[:, 2] * (pred[:, 1] - ff * wm_ref)
                             + k[:, 3] * (pred[:, 2] - ff * ths_ref)
                             + k[:, 4] * (pred[:, 3] - ff * ref_velocity))
        tau = tau + torque_offset
        clipped = np.clip(tau, -self.limit, self.limit)
        increment = self.period * (theta_mr - motor_angle)
        # anti-windup: integrate only when unsaturated or when it pulls out of saturation
        # (-k_iota * increment has the sign of the torque change it causes)
        winding = (clipped != tau) & (np.sign(-k[:, 0] * increment) == np.sign(tau))
        self.iota = self.iota + np.where(winding, 0.0, increment)
        bad = ~np.isfinite(clipped)
        if bad.any():
            self.fault |= bad
            clipped = np.where(bad, 0.0, clipped)
        # the observer's model has no load torque: it sees the torque net of the offset that
        # compensates one (e.g. gravity), so a compensated load does not bias its estimates
        self.torque = clipped - torque_offset
        return clipped
