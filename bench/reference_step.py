"""The control and plant steps as they were before the benchmark issue, and a per-joint loop.

* :func:`previous_controller_step` / :func:`previous_plant_step`: ``JointController.step``
  and ``JointPlant.step`` of before the fast paths, verbatim, as functions of the objects
  (their attributes are unchanged). They are the timing reference for "before";
  :func:`previous_controller_step` is also an oracle: :func:`check_identical` asserts that
  today's controller step gives the same bits. (The plant's friction has since become
  implicit -- different maths, see ``fj_plant_sim.joint_plant`` -- so the old plant step is
  a timing reference only.)
* :func:`per_joint_baseline`: the straightforward implementation a reader would write
  first, one joint at a time in a Python loop (numpy for the 5-state observer, Python
  floats for the rest), with the same maths as ``JointController.step``: observer,
  modification (Eqs. 5-8), robust term, robust_ff's tracking form with its torque
  feedforward and disturbance cancellation, torque limit, anti-windup, fault on a
  non-finite torque. It omits only ``torque_offset`` (zero in every benchmark). The
  observer's 5x5 product is ``np.einsum`` per joint, which sums in the order the batched
  ``einsum`` does, so its torques equal the vectorised step's bit for bit in practice
  (checked to 1e-9 of the limit; ``phi @ x`` rounds differently, and the robust_ff
  observer carries such a difference up to ~1e-8 of the torque within a few ticks).
"""
from __future__ import annotations

import math

import numpy as np

from fj_control.core.input_modification import modified_reference

FRICTION_SMOOTHING = 1e-3   # [rad/s] the old plant's explicit friction band (timing reference)


def previous_controller_step(self, motor_angle, ref_position, ref_velocity, ref_acceleration,
                             ref_jerk=0.0, torque_offset=0.0):
    """``JointController.step`` before the benchmark issue (``self``: a JointController)."""
    pred = np.einsum('nij,nj->ni', self.phi, self.x_hat) + self.gamma * self.torque[:, None]
    pred += self.obs_gain * (motor_angle - pred[:, 0])[:, None]
    self.x_hat = pred
    theta_l = pred[:, 0] / self.r - pred[:, 2]
    theta_f, s = modified_reference(theta_l, pred[:, 3], ref_position, ref_velocity,
                                    ref_acceleration, self.r, self.stiffness, self.inertia,
                                    self.damping, self.slope, self.robust_gain)
    m = self.modification
    theta_mr = m * theta_f + (1.0 - m) * self.r * ref_position
    self.theta_f, self.s = theta_mr, s
    k, ff = self.k, self.feedforward
    ths_ref = (self.inertia * ref_acceleration + self.damping * ref_velocity) / self.stiffness
    ws_ref = (self.inertia * ref_jerk + self.damping * ref_acceleration) / self.stiffness
    wm_ref = self.r * (ref_velocity + ws_ref)
    tau_ff = (self.motor_inertia * self.r * ref_acceleration + self.motor_damping * wm_ref
              + (self.stiffness * ths_ref + self.spring_damping * ws_ref) / self.r)
    position_ref = self.theta_m0 + ff * (theta_mr - self.theta_m0)
    tau_ff = tau_ff - self.disturbance * pred[:, 4]
    tau = ff * tau_ff - (k[:, 0] * self.iota + k[:, 1] * (motor_angle - position_ref)
                         + k[:, 2] * (pred[:, 1] - ff * wm_ref)
                         + k[:, 3] * (pred[:, 2] - ff * ths_ref)
                         + k[:, 4] * (pred[:, 3] - ff * ref_velocity))
    tau = tau + torque_offset
    clipped = np.clip(tau, -self.limit, self.limit)
    increment = self.period * (theta_mr - motor_angle)
    winding = (clipped != tau) & (np.sign(-k[:, 0] * increment) == np.sign(tau))
    self.iota = self.iota + np.where(winding, 0.0, increment)
    bad = ~np.isfinite(clipped)
    if bad.any():
        self.fault |= bad
        clipped = np.where(bad, 0.0, clipped)
    self.torque = clipped - torque_offset
    return clipped


def previous_plant_step(self, torque) -> None:
    """``JointPlant.step`` before the benchmark issue (``self``: a JointPlant)."""
    tau = np.clip(np.nan_to_num(np.asarray(torque, dtype=float)), -self.limit, self.limit)
    self.applied_torque = tau
    x = self.x
    for _ in range(self.substeps):
        friction = self.friction * np.clip(x[:, 1] / FRICTION_SMOOTHING, -1.0, 1.0)
        u = tau - friction
        x = np.einsum('nij,nj->ni', self.phi, x) + self.gam * u[:, None]
    self.x = x
    self.time += self.period


def per_joint_baseline(ctrl):
    """A per-joint loop with the numbers of ``ctrl`` (a JointController); returns ``step``.

    ``step(motor_angle, p, v, a, j)`` (arrays (N,)) -> torques (N,); the state starts as
    ``ctrl``'s and is kept here.
    """
    n = ctrl.n
    joints = [dict(phi=ctrl.phi[i].copy(), gamma=ctrl.gamma[i].copy(),
                   gain=ctrl.obs_gain[i].copy(), k=[float(v) for v in ctrl.k[i]],
                   **{name: float(getattr(ctrl, name)[i]) for name in (
                       'r', 'stiffness', 'inertia', 'damping', 'motor_inertia', 'motor_damping',
                       'spring_damping', 'feedforward', 'disturbance', 'slope', 'modification',
                       'robust_gain', 'limit')}) for i in range(n)]
    state = [dict(x=ctrl.x_hat[i].copy(), tau=float(ctrl.torque[i]), iota=float(ctrl.iota[i]),
                  m0=float(ctrl.theta_m0[i])) for i in range(n)]
    period = ctrl.period

    def step(motor_angle, ref_p, ref_v, ref_a, ref_j):
        out = np.empty(n)
        for i in range(n):
            d, s = joints[i], state[i]
            y, p, v, a, jerk = motor_angle[i], ref_p[i], ref_v[i], ref_a[i], ref_j[i]
            r, kk, jl, bl, ff = d['r'], d['stiffness'], d['inertia'], d['damping'], d['feedforward']
            # observer (Eq. 3, current form)
            x = np.einsum('ij,j->i', d['phi'], s['x']) + d['gamma'] * s['tau']
            x = x + d['gain'] * (y - x[0])
            th_m, w_m, th_s, w_l, dist = x
            th_l = th_m / r - th_s
            # modification (Eqs. 5-8) with the robust term th_fr = -k s
            w_r = v - d['slope'] * (th_l - p)
            a_r = a - d['slope'] * (w_l - v)
            sl = w_l - w_r
            th_f = r * ((jl * a_r + bl * w_r) / kk + th_l) - r * d['robust_gain'] * sl
            m = d['modification']
            th_mr = m * th_f + (1.0 - m) * r * p
            # state feedback; robust_ff's tracking form when feedforward = 1
            ths_ref = (jl * a + bl * v) / kk
            ws_ref = (jl * jerk + bl * a) / kk
            wm_ref = r * (v + ws_ref)
            tau_ff = (d['motor_inertia'] * r * a + d['motor_damping'] * wm_ref
                      + (kk * ths_ref + d['spring_damping'] * ws_ref) / r
                      - d['disturbance'] * dist)
            pos_ref = s['m0'] + ff * (th_mr - s['m0'])
            k = d['k']
            tau = ff * tau_ff - (k[0] * s['iota'] + k[1] * (y - pos_ref)
                                 + k[2] * (w_m - ff * wm_ref) + k[3] * (th_s - ff * ths_ref)
                                 + k[4] * (w_l - ff * v))
            limit = d['limit']
            clipped = min(max(tau, -limit), limit)
            increment = period * (th_mr - y)
            if clipped != tau and np.sign(-k[0] * increment) == np.sign(tau):
                increment = 0.0            # anti-windup
            s['iota'] += increment
            if not math.isfinite(clipped):
                clipped = 0.0              # fault
            s['x'], s['tau'] = x, clipped
            out[i] = clipped
        return out
    return step


def check_identical(make_controller, make_plant, inputs) -> None:
    """Run today's and the previous controller step side by side, each in closed loop with
    its own copy of today's plant; assert equal bits (torques, plant and controller states).

    ``make_controller()`` / ``make_plant()`` build fresh objects; ``inputs`` is a list of
    ``(p, v, a, j)`` reference samples. Raises AssertionError at the first difference.
    """
    new_c, old_c = make_controller(), make_controller()
    new_p, old_p = make_plant(), make_plant()
    for i, (p, v, a, j) in enumerate(inputs):
        t_new = new_c.step(new_p.measured_motor_angle, p, v, a, j)
        t_old = previous_controller_step(old_c, old_p.measured_motor_angle, p, v, a, j)
        new_p.step(t_new)
        old_p.step(t_old)
        assert np.array_equal(t_new, t_old) and np.array_equal(new_p.x, old_p.x) and \
            np.array_equal(new_c.get_state(), old_c.get_state()), f'steps differ at tick {i}'


def check_baseline(ctrl_factory, plant_factory, inputs, tol: float = 1e-9) -> float:
    """Largest difference of the per-joint baseline's torques from the vectorised step's,
    relative to the torque limit; the vectorised step closes the loop on the plant, the
    baseline sees the same encoder angles."""
    ctrl, plant = ctrl_factory(), plant_factory()
    step = per_joint_baseline(ctrl)
    worst = 0.0
    for p, v, a, j in inputs:
        y = plant.measured_motor_angle
        t_vec = ctrl.step(y, p, v, a, j)
        t_loop = step(y, p, v, a, j)
        worst = max(worst, float(np.max(np.abs(t_loop - t_vec) / ctrl.limit)))
        plant.step(t_vec)
    assert worst < tol, f'per-joint baseline differs from JointController.step by {worst:g}'
    return worst
