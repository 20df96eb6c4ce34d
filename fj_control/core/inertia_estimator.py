"""Online estimate of the load inertia for ``robust_ff`` (``robust_ff_adaptive``).

Why: ``robust_ff`` designs its observer, gains and feedforward at the *assumed* inertia
``J_a`` of the pose. When the true load is ``J = J_a (1 + e)``, the observer's torque
disturbance ``d^`` absorbs the difference, but it does so through the (slow) disturbance
pole, so in the deceleration the feedforward still assumes too little inertia. Here the
inertia is estimated from the same ``d^`` while the joint accelerates, and the controller's
design follows the estimate.

Regression (rigid-body limit, below the two-mass resonance). With the observer's model at
``J_m`` (the inertia the controller currently uses) the motor sees the extra torque of the
mismatch and the Coulomb friction ``F`` as a disturbance::

    d = -(J - J_m) a / r - F sign(w)                    (a, w: link acceleration, velocity)

The observer's estimate is ``d^ = G[d]``, ``G`` the (linear, control-independent) map of its
error dynamics ``e[k] = (I - L C)(Phi e[k-1] + e_5 (d[k] - d[k-1]))``, ``d^ = d - e_5``.
Filtering the regressors through the same ``G`` (a "shadow" copy of the error dynamics,
driven by the reference acceleration ``a_d`` and ``sign(w_d)``) removes the observer's lag
from the regression exactly, so it holds during the jerk transients too::

    y = J_m g_a - r d^ = J g_a + r F g_s = phi^T theta,   theta = [J, F],
    g_a = G[a_d],  g_s = G[sign(w_d)],  phi = [g_a, r g_s]

Estimator: recursive least squares with forgetting factor ``lam`` and a Gaussian prior
``theta_0 = [J_a, 0]``, ``P_0 = diag((s_J J_a)^2, s_F^2) / sigma^2`` (``sigma``: the residual's
standard deviation), per tick when excited::

    K     = P phi / (lam + phi^T P phi)
    theta = Proj(theta + K (y - phi^T theta))
    P     = (P - K phi^T P) / lam,     trace P <= trace P_0   (no covariance wind-up)

* **excitation gate**: no update while ``|g_a| < a_min`` or ``|a_d| < a_min`` (at rest, in a
  cruise, or on a non-finite input): ``theta`` and ``P`` are kept, so zero excitation
  leaves the estimate where it was (and never divides by zero);
* **projection**: the estimate handed out is ``J`` projected onto the joint's
  ``inertia_range`` (times its nominal inertia) and ``F`` onto ``[0, F_max]``; the recursion
  itself runs on the unprojected least-squares estimate (clipping inside the recursion,
  with the two regressors nearly collinear in a constant acceleration, lets the clipped
  direction's error flow into ``F``: ``F`` ran to ``F_max`` at the 0.2 pose, whose true
  inertia sits on the range's edge);
* **bounded rate**: the inertia the controller uses, ``J_u``, moves towards ``J^`` by at most
  ``rate J_u T`` per tick; the design is switched when ``J_u`` has moved by ``quantum``
  relative to the design in use.

Design switch (``AdaptiveInertia``): the observer/feedback design at ``J_u`` is interpolated
(linearly in ``log J``) from a table of exact designs over the inertia range
(:class:`DesignTable`), the robust gain is the schedule's at ``J_u / J_nominal``, and the
observer state is carried over bumplessly: with the model inertia changed by ``delta`` the
disturbance the mismatch leaves is smaller by ``delta g_a / r``, so ``d^ += delta g_a / r``
(which keeps ``y`` unchanged across the switch, as it must: the load did not change).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from .params import ControllerParams, JointParams


@dataclass(frozen=True)
class EstimatorParams:
    """Tuning of the inertia estimate (defaults chosen on the sec. 4.1 grid, docs/method.md)."""

    forgetting: float = 0.998          # lam per tick: memory ~ T / (1 - lam) = 0.5 s at 1 kHz
    noise: float = 2.0                 # sigma [N m link side]: residual std weighting the prior
    prior_inertia: float = 0.3         # s_J: prior std of J relative to the assumed inertia
    prior_friction: float = 0.5        # s_F: prior std of F [N m motor side]
    max_friction: float = 5.0          # F_max [N m motor side]
    min_acceleration: float = 0.5      # a_min [rad/s^2]: excitation gate
    rate: float = 4.0                  # max relative change of J_u per second [1/s]
    quantum: float = 0.002             # relative change of J_u that switches the design

    def __post_init__(self) -> None:
        if not (0.9 <= self.forgetting <= 1.0):
            raise ValueError(f'forgetting must be in [0.9, 1], got {self.forgetting!r}')
        for name in ('noise', 'prior_inertia', 'prior_friction', 'rate', 'quantum'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f'{name} must be positive and finite, got {value!r}')
        for name in ('max_friction', 'min_acceleration'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f'{name} must be >= 0 and finite, got {value!r}')


class InertiaRLS:
    """Recursive least squares for ``theta = [J, F]`` of N joints (module docstring).

    ``bounds`` (N, 2): the inertia interval [kg m^2] each joint's estimate is projected onto.
    """

    def __init__(self, assumed: Sequence[float], bounds: np.ndarray,
                 params: EstimatorParams = EstimatorParams()):
        assumed = np.asarray(assumed, dtype=float)
        bounds = np.asarray(bounds, dtype=float).reshape(-1, 2)
        if assumed.ndim != 1 or bounds.shape != (assumed.size, 2):
            raise ValueError('assumed must be (N,) and bounds (N, 2)')
        if not (np.all(np.isfinite(bounds)) and np.all(bounds[:, 0] > 0)
                and np.all(bounds[:, 0] <= bounds[:, 1])):
            raise ValueError(f'bounds must be finite with 0 < low <= high, got {bounds!r}')
        if not (np.all(np.isfinite(assumed)) and np.all(assumed > 0)):
            raise ValueError(f'assumed inertias must be positive and finite, got {assumed!r}')
        self.params = params
        self.bounds = bounds.copy()
        self.n = assumed.size
        self.reset(assumed)

    def reset(self, assumed: Sequence[float]) -> None:
        """Back to the prior ``[J_a, 0]`` with covariance ``P_0``."""
        p = self.params
        assumed = np.clip(np.asarray(assumed, dtype=float), self.bounds[:, 0], self.bounds[:, 1])
        self.theta = np.column_stack([assumed, np.zeros(self.n)])
        self.p0 = np.zeros((self.n, 2, 2))
        self.p0[:, 0, 0] = (p.prior_inertia * assumed / p.noise) ** 2
        self.p0[:, 1, 1] = (p.prior_friction / p.noise) ** 2
        self.cov = self.p0.copy()
        self.updates = np.zeros(self.n, dtype=int)

    @property
    def inertia(self) -> np.ndarray:
        """The estimate ``J^`` (N,) [kg m^2], projected onto the bounds."""
        return np.clip(self.theta[:, 0], self.bounds[:, 0], self.bounds[:, 1])

    @property
    def friction(self) -> np.ndarray:
        """The estimate ``F^`` (N,) [N m motor side], projected onto ``[0, F_max]``."""
        return np.clip(self.theta[:, 1], 0.0, self.params.max_friction)

    def update(self, y: np.ndarray, phi: np.ndarray, excited: np.ndarray) -> np.ndarray:
        """One RLS step for the joints where ``excited`` (and ``y``, ``phi`` finite); returns J^."""
        y = np.asarray(y, dtype=float)
        phi = np.asarray(phi, dtype=float).reshape(self.n, 2)
        ok = np.asarray(excited, dtype=bool) & np.isfinite(y) & np.isfinite(phi).all(axis=1)
        if not ok.any():
            return self.inertia
        lam = self.params.forgetting
        p, th, f = self.cov[ok], self.theta[ok], phi[ok]
        pf = np.einsum('nij,nj->ni', p, f)
        gain = pf / (lam + np.einsum('ni,ni->n', f, pf))[:, None]
        th = th + gain * (y[ok] - np.einsum('ni,ni->n', f, th))[:, None]
        p = (p - gain[:, :, None] * pf[:, None, :]) / lam
        p = 0.5 * (p + np.swapaxes(p, 1, 2))
        limit = np.trace(self.p0[ok], axis1=1, axis2=2)
        trace = np.trace(p, axis1=1, axis2=2)
        p *= np.minimum(1.0, limit / trace)[:, None, None]
        self.theta[ok], self.cov[ok] = th, p
        self.updates[ok] += 1
        return self.inertia


def rate_limited(used: np.ndarray, target: np.ndarray, rate: float, period: float) -> np.ndarray:
    """``used`` moved towards ``target`` by at most ``rate |used| period`` (elementwise)."""
    step = rate * np.abs(used) * period
    return used + np.clip(target - used, -step, step)


class DesignTable:
    """robust_ff's observer/feedback design on a geometric grid of inertia ratios, interpolated.

    ``at(ratio)`` returns ``(phi, gamma, observer_gain, feedback)`` for each ratio (arrays of
    shape (N, 5, 5), (N, 5), (N, 5), (N, 5)), linear in ``log ratio`` between grid points,
    the end designs held outside the grid.
    """

    def __init__(self, joint: JointParams, controller: ControllerParams, points: int = 65):
        from .joint_controller import design_joint
        lo, hi = joint.inertia_range
        if points < 2:
            raise ValueError(f'points must be >= 2, got {points!r}')
        self.joint, self.controller = joint, controller
        self.ratios = np.geomspace(lo, hi, points)
        self.log_ratios = np.log(self.ratios)
        designs = [design_joint(joint.at_inertia(float(r)), controller, disturbance=True)
                   for r in self.ratios]
        self.phi = np.stack([d.phi for d in designs])
        self.gamma = np.stack([d.gamma for d in designs])
        self.observer_gain = np.stack([d.observer_gain for d in designs])
        self.feedback = np.stack([d.feedback for d in designs])

    def at(self, ratio: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Interpolated design arrays at ``ratio`` (N,)."""
        x = np.clip(np.log(np.asarray(ratio, dtype=float)), self.log_ratios[0], self.log_ratios[-1])
        i = np.clip(np.searchsorted(self.log_ratios, x) - 1, 0, len(self.ratios) - 2)
        w = (x - self.log_ratios[i]) / (self.log_ratios[i + 1] - self.log_ratios[i])

        def mix(table):
            shape = (-1,) + (1,) * (table.ndim - 1)
            return (1.0 - w).reshape(shape) * table[i] + w.reshape(shape) * table[i + 1]
        return mix(self.phi), mix(self.gamma), mix(self.observer_gain), mix(self.feedback)


class AdaptiveInertia:
    """A :class:`JointController` whose joints in ``active`` run with the online estimate.

    ``step`` has the controller's signature: it runs the controller's tick, then feeds the
    estimator (module docstring) and, when the rate-limited estimate ``J_u`` has moved by
    ``quantum``, switches those joints' design (observer, gains, feedforward inertia and
    robust gain) to ``J_u``. Joints not in ``active`` are the controller's, unchanged.

    ``nominal`` (N,) is each joint's nominal inertia (ratio 1), ``tables`` one
    :class:`DesignTable` per joint (None where inactive), ``robust_gain(j, ratio)`` the
    scheduled k of joint ``j`` at an inertia ratio.
    """

    def __init__(self, ctrl, tables: Sequence[DesignTable | None], nominal: Sequence[float],
                 robust_gain: Callable[[int, float], float] | None = None,
                 active: Sequence[bool] | None = None, params: EstimatorParams = EstimatorParams()):
        self.ctrl, self.params = ctrl, params
        n = ctrl.n
        self.active = np.ones(n, dtype=bool) if active is None else np.asarray(active, dtype=bool)
        if self.active.shape != (n,) or len(tables) != n:
            raise ValueError(f'active and tables need one entry per joint ({n})')
        if any(a and (t is None) for a, t in zip(self.active, tables)):
            raise ValueError('every active joint needs a DesignTable')
        if np.any(self.active & (ctrl.feedforward != 1.0)) or \
                np.any(self.active & (ctrl.disturbance != 1.0)):
            raise ValueError('the inertia estimate runs on robust_ff joints only '
                             '(feedforward = 1 and a disturbance observer)')
        self.tables = list(tables)
        self.nominal = np.asarray(nominal, dtype=float)
        self.robust_gain = robust_gain
        bounds = np.array([(t.ratios[0], t.ratios[-1]) if t is not None else (1.0, 1.0)
                           for t in tables]) * self.nominal[:, None]
        assumed = np.where(self.active, ctrl.inertia, self.nominal)
        self.rls = InertiaRLS(assumed, bounds, params)
        self.used = assumed.copy()          # J_u, the rate-limited estimate
        self.model = ctrl.inertia.copy()    # J_m, the inertia of the design in use
        self.shadow = np.zeros((n, 2, 5))   # G's error states for [a_d, sign(w_d)]
        self.last_input = np.zeros((n, 2))
        self.regressor = np.zeros((n, 2))   # [g_a, g_s] of the last tick
        self.switches = np.zeros(n, dtype=int)
        self.visited = np.column_stack([self.model, self.model])   # min, max of J_m

    _OWN = frozenset(('ctrl', 'params', 'active', 'tables', 'nominal', 'robust_gain', 'rls',
                      'used', 'model', 'shadow', 'last_input', 'regressor', 'switches', 'visited'))

    def __getattr__(self, name):            # the controller's state and arrays read through
        if name == 'ctrl':
            raise AttributeError(name)
        return getattr(self.ctrl, name)

    def __setattr__(self, name, value):     # ... and are written through
        if name in self._OWN:
            object.__setattr__(self, name, value)
        else:
            setattr(self.ctrl, name, value)

    def get_state(self) -> np.ndarray:
        return self.ctrl.get_state()

    def set_state(self, state: np.ndarray) -> None:
        self.ctrl.set_state(state)

    def freeze_at(self, inertia: Sequence[float]) -> None:
        """Switch the active joints' design to ``inertia`` (N,) [kg m^2] now, as the
        estimator would (projected onto the range, no rate limit): for the linearised loop
        with the estimate frozen at a given value."""
        inertia = np.clip(np.asarray(inertia, dtype=float), self.rls.bounds[:, 0],
                          self.rls.bounds[:, 1])
        self.used = np.where(self.active, inertia, self.used)
        self.rls.theta[:, 0] = np.where(self.active, inertia, self.rls.theta[:, 0])
        joints = np.flatnonzero(self.active)
        if joints.size:
            self._switch(joints, np.zeros(self.ctrl.n))

    def reset(self, motor_angle: np.ndarray) -> None:
        """The controller's reset; the estimate (a property of the load) is kept."""
        self.ctrl.reset(motor_angle)
        self.shadow[:] = 0.0
        self.last_input[:] = 0.0

    @property
    def inertia_estimate(self) -> np.ndarray:
        """The rate-limited estimate the design follows, ``J_u`` (N,) [kg m^2]."""
        return self.used.copy()

    def step(self, motor_angle, ref_position, ref_velocity, ref_acceleration,
             ref_jerk=0.0, torque_offset=0.0) -> np.ndarray:
        """One control tick (``JointController.step``), then one estimator tick."""
        tau = self.ctrl.step(motor_angle, ref_position, ref_velocity, ref_acceleration,
                             ref_jerk, torque_offset)
        self._estimate(np.broadcast_to(np.asarray(ref_velocity, dtype=float), (self.ctrl.n,)),
                       np.broadcast_to(np.asarray(ref_acceleration, dtype=float), (self.ctrl.n,)))
        return tau

    def _estimate(self, ref_velocity: np.ndarray, ref_acceleration: np.ndarray) -> None:
        ctrl, p = self.ctrl, self.params
        act = self.active
        inputs = np.column_stack([ref_acceleration, np.sign(ref_velocity)])
        inputs = np.where(np.isfinite(inputs), inputs, self.last_input)
        # shadow error dynamics: z = (I - L C)(Phi z + e5 (u - u_prev)), g = u - z_5
        z = np.einsum('nij,nsj->nsi', ctrl.phi, self.shadow)
        z[:, :, 4] += inputs - self.last_input
        z -= ctrl.obs_gain[:, None, :] * z[:, :, 0:1]
        self.shadow, self.last_input = z, inputs
        g = inputs - z[:, :, 4]
        self.regressor = g
        r = ctrl.r
        y = self.model * g[:, 0] - r * ctrl.x_hat[:, 4]
        phi = np.column_stack([g[:, 0], r * g[:, 1]])
        excited = act & (np.abs(g[:, 0]) >= p.min_acceleration) & \
            (np.abs(ref_acceleration) >= p.min_acceleration)
        self.rls.update(y, phi, excited)
        self.used = np.where(act, rate_limited(self.used, self.rls.inertia, p.rate, ctrl.period),
                             self.used)
        switch = act & (np.abs(self.used - self.model) >= p.quantum * self.model)
        if switch.any():
            self._switch(np.flatnonzero(switch), g[:, 0])

    def _switch(self, joints: np.ndarray, g_a: np.ndarray) -> None:
        """Design of ``joints`` to ``J_u``; bumpless ``d^ += delta g_a / r``."""
        ctrl = self.ctrl
        new = self.used[joints]
        delta = new - self.model[joints]
        x_hat = ctrl.x_hat.copy()
        x_hat[joints, 4] += delta * g_a[joints] / ctrl.r[joints]
        ctrl.x_hat = x_hat
        for j, inertia, in zip(joints, new):
            ratio = inertia / self.nominal[j]
            phi, gamma, gain, feedback = self.tables[j].at(np.array([ratio]))
            ctrl.phi[j], ctrl.gamma[j], ctrl.obs_gain[j], ctrl.k[j] = phi[0], gamma[0], gain[0], feedback[0]
            ctrl.inertia[j] = inertia
            if self.robust_gain is not None:
                ctrl.robust_gain[j] = self.robust_gain(int(j), float(ratio))
        self.model[joints] = new
        self.visited[joints, 0] = np.minimum(self.visited[joints, 0], new)
        self.visited[joints, 1] = np.maximum(self.visited[joints, 1], new)
        self.switches[joints] += 1


_TABLES: dict[tuple[JointParams, ControllerParams, int], DesignTable] = {}


def design_table(joint: JointParams, controller: ControllerParams, points: int = 65) -> DesignTable:
    """:class:`DesignTable` of ``joint`` (nominal) and ``controller``, built once per process."""
    key = (joint, controller, points)
    if key not in _TABLES:
        _TABLES[key] = DesignTable(joint, controller, points)
    return _TABLES[key]


def wrap_adaptive(ctrl, active: Sequence[bool], joints: Sequence[JointParams],
                  controller: ControllerParams,
                  robust_gain: Callable[[int, float], float] | None = None,
                  params: EstimatorParams = EstimatorParams()):
    """``ctrl`` itself when no joint is ``active``, else an :class:`AdaptiveInertia` over it.

    ``joints`` (one per controller joint) at their nominal inertia; ``controller`` the
    design the active joints run (robust_ff's: ``ControllerParams.tracking()``);
    ``robust_gain(j, ratio)`` the scheduled k of joint ``j`` at an inertia ratio.
    """
    active = np.asarray(active, dtype=bool)
    if not active.any():
        return ctrl
    tables = [design_table(j, controller) if a else None for j, a in zip(joints, active)]
    nominal = [j.link_inertia for j in joints]
    return AdaptiveInertia(ctrl, tables, nominal, robust_gain, active, params)
