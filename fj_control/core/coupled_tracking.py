"""``robust_ff_coupled``: robust_ff's tracking loop fed the coupled (six-axis) inverse model.

robust_ff (``joint_controller``) builds its motor reference and torque feedforward per axis
from the decoupled two-inertia model, ``th_s,ref = (J^_L a_d + B^_L w_d)/K^``, so the
coupling torques ``M_ij q_j''``, Coriolis and the pose-dependent inertia reach the loop as
disturbances. Here the motor-side reference and the torque feedforward come from
:class:`~fj_control.core.flat_feedforward.FlatFeedforward` (RNEA of the reference + the
elastic-joint flat output), per tick, as a :class:`ControllerReference`::

    e       = th_L^ - q_d,c                  (q_d,c = q_d + g/K: the observer's variables)
    s       = (w_L^ - w_d,c) + lambda e
    th_mr   = th_m,d + r c (e - (J^_L lambda / K^) e' - (B^_L lambda / K^) e - k s)
    tau     = tau_ff - d^ - k . [iota, th_m - th_mr, w_m - w_m,d, th_s^ - th_s,d, w_L^ - w_d,c]

with ``iota = int (th_mr - th_m) dt`` and ``g(q_d)/r`` added as the torque offset. The
bracket is robust_ff's input modification (``core.input_modification``) minus its
feedforward part (``th_f = th_m,ref + r (...)`` there): ``c = 1`` keeps robust_ff's link
loop (the sliding variable ``s`` through the motor reference), ``c = 0`` drops it and the
loop tracks the motor reference alone (the link then follows through the exact inverse
model; its error is left to model mismatch). :class:`CoupledDesign` holds ``lambda``,
``k``, ``c`` and the feedback poles of the method.

The observer (robust_ff's, with the motor-torque disturbance ``d``) models each link as
``J^_L w_L' = K^ th_s + D_s w_s - B^_L w_L``; on the coupled robot the link feels in
addition ``-(tau_s,dyn - J^_L q'' - B^_L q')``, the coupling, Coriolis and inertia error.
With ``observer_input`` that torque, evaluated on the reference, is a known input of the
observer's prediction (``x^ += Gamma_L c``, ``Gamma_L`` the ZOH column of ``-1/J^_L`` on
``w_L``), so its torsion and link-velocity estimates are not biased by the coupling and
``d^`` is left with what the model does not know (friction).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .flat_feedforward import ControllerReference
from .joint_controller import JointController, _Derived
from .model import observer_matrices, zoh


@dataclass(frozen=True)
class CoupledDesign:
    """The numbers ``robust_ff_coupled`` adds to a tracking design.

    ``slope`` lambda [1/s] and ``robust_gain`` k of the link loop, ``link_loop`` c (0 or 1,
    see the module docstring); ``feedback_poles`` the state-feedback poles (as
    ``ControllerParams.feedback_poles``; None: robust_ff's).
    """

    slope: float = 20.0
    robust_gain: float = 0.0
    link_loop: float = 0.0
    feedback_poles: tuple[tuple[float, float], ...] | None = None
    observer_input: bool = True

    def __post_init__(self) -> None:
        if not (np.isfinite(self.slope) and self.slope >= 0 and np.isfinite(self.robust_gain)
                and self.robust_gain >= 0 and self.link_loop in (0.0, 1.0)):
            raise ValueError(f'coupled design needs slope >= 0, robust_gain >= 0 and '
                             f'link_loop 0 or 1, got {self!r}')


class CoupledTrackingController(JointController):
    """:class:`JointController` whose tracking reference and feedforward are given per tick.

    Built like any JointController (its designs with the disturbance observer); call
    :meth:`track` instead of ``step``. ``slope``, ``robust_gain`` and ``link_loop`` are per
    axis (N,). Torque limit, anti-windup, fault handling and the observer's input (the
    applied torque net of the offset) are ``JointController``'s. No transport delay.
    """

    def __init__(self, designs, coupled: CoupledDesign, kernel: str | None = 'numpy'):
        n = len(designs)
        super().__init__(designs, [1.0] * n, [coupled.robust_gain] * n, [1.0] * n,
                         transport_delay=0, kernel=kernel)
        self.link_loop = np.full(n, float(coupled.link_loop))
        self.slope = np.full(n, float(coupled.slope))
        self.observer_input = bool(coupled.observer_input)
        columns = []
        for d in designs:
            a, _, _ = observer_matrices(d.joint, disturbance=True)
            b_link = np.zeros((5, 1))
            b_link[3, 0] = -1.0 / d.joint.link_inertia
            columns.append(zoh(a, b_link, d.period)[1][:, 0])
        self.gamma_link = np.array(columns)

    def coupling_torque(self, ref: ControllerReference) -> np.ndarray:
        """Link torque the decoupled observer model lacks, on the reference (N,) [N m]:
        ``tau_s,dyn - J^_L q_d'' - B^_L w_d``."""
        return (ref.spring_torque - self.inertia * ref.link_acceleration
                - self.damping * ref.link_velocity)

    def track(self, motor_angle: np.ndarray, ref: ControllerReference) -> np.ndarray:
        """One tick with the coupled reference ``ref``; returns the motor torques (N,)."""
        if not self._derived.current(self):
            self._derived = _Derived(self)
        motor_angle = np.asarray(motor_angle, dtype=float)
        pred = np.einsum('nij,nj->ni', self.phi, self.x_hat) + self.gamma * self.torque[:, None]
        if self.observer_input:
            pred += self.gamma_link * self.coupling_torque(ref)[:, None]
        pred += self.obs_gain * (motor_angle - pred[:, 0])[:, None]
        theta_l = pred[:, 0] / self.r - pred[:, 2]
        error = theta_l - ref.link_position
        error_rate = pred[:, 3] - ref.link_velocity
        s = error_rate + self.slope * error
        lam_k = self.slope / self.stiffness
        correction = (error - self.inertia * lam_k * error_rate - self.damping * lam_k * error
                      - self.robust_gain * s)
        theta_mr = ref.theta_m + self.r * self.link_loop * correction
        k = self._derived.k
        tau = (ref.torque - self.disturbance * pred[:, 4]
               - (k[0] * self.iota + k[1] * (motor_angle - theta_mr)
                  + k[2] * (pred[:, 1] - ref.omega_m) + k[3] * (pred[:, 2] - ref.theta_s)
                  + k[4] * (pred[:, 3] - ref.link_velocity)))
        return self._finish(pred, theta_mr, s, tau, motor_angle, ref.offset)
