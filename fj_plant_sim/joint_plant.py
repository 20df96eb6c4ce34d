"""N decoupled elastic joints, richer than the design model, stepped exactly at a fine step.

Each joint is Eq. (1) with motor damping, spring damping and link damping (state
``[th_m, w_m, th_L, w_L]``), plus what the controller's model leaves out:

- torque saturation at the drive (``|tau| <= torque_limit``);
- Coulomb friction on the motor, ``|f| <= F_c``, opposing motion, sticking at rest;
- 20-bit motor encoder quantisation of the measured angle (floor to the count).

Within one control period the torque is held (ZOH); the linear part is advanced by the
exact transition of the fine step ``h = T / substeps``: ``x+ = Phi_h x + Gamma_h (tau - f)``.

Friction is implicit in each fine step (the time-stepping of set-valued Coulomb friction,
e.g. Acary & Brogliato, *Numerical Methods for Nonsmooth Dynamical Systems*, 2008): ``f``
is held over the step and chosen against the motor speed at its *end*. With
``w_free`` the end speed without friction, ``f = clip(w_free / Gamma_h[w], -F_c, F_c)``:
if friction can stop the motor within the step it does, exactly (stick, ``w_m+ = 0``; a
motor already at rest that stays stuck keeps its angle), otherwise it is ``F_c`` against
the motion (slip). An explicit friction law smoothed over a
small speed band would be stiff here (``F_c h / (w_eps J_m)`` ~ 10 for these motors) and
chatter around zero speed.
"""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from fj_control.core.kernels import BackgroundLoad, choose_kernel
from fj_control.core.model import plant_matrices, zoh
from fj_control.core.params import JointParams

def _load_plant_step():
    """Import ``plant_kernels.joint_plant_step`` and run it once (compile or cache load)."""
    from .plant_kernels import joint_plant_step
    x, z = np.zeros((1, 4)), np.zeros(1)
    joint_plant_step(x, np.zeros((1, 4, 4)), x.copy(), np.ones(1), z, z, z.copy(), 1,
                     np.empty(1))
    return joint_plant_step


#: The compiled plant step, loaded in the background (numpy until it is ready).
PLANT_STEP = BackgroundLoad(_load_plant_step, 'fj-kernel-plant')


class PlantReadings:
    """What a plant shows, from its state rows ``x = [th_m, w_m, th_L, w_L]`` (N, 4).

    Shared by :class:`JointPlant` and the coupled six-axis plant; needs ``x``,
    ``quantise`` and ``step_size`` (the encoder quantum per joint).
    """

    @property
    def motor_angle(self) -> np.ndarray:
        return self.x[:, 0]

    @property
    def measured_motor_angle(self) -> np.ndarray:
        """Encoder reading: the motor angle floored to the encoder count."""
        if not self.quantise:
            return self.x[:, 0].copy()
        return np.floor(self.x[:, 0] / self.step_size) * self.step_size

    @property
    def motor_velocity(self) -> np.ndarray:
        return self.x[:, 1]

    @property
    def link_angle(self) -> np.ndarray:
        return self.x[:, 2]

    @property
    def link_velocity(self) -> np.ndarray:
        return self.x[:, 3]


class JointPlant(PlantReadings):
    """Simulated joints; ``step(torque)`` advances one control period for all of them.

    ``kernel`` (``'numba'``/``'numpy'``, default ``$FJ_KERNEL`` or numba when present)
    picks the compiled step (``plant_kernels.joint_plant_step``) or the numpy one here,
    the reference; the two agree to 1e-9 rad (``test_kernels``).
    """

    def __init__(self, joints: Sequence[JointParams], period: float = 1e-3, substeps: int = 4,
                 quantise: bool = True, kernel: str | None = None):
        self.kernel = choose_kernel(kernel)
        if self.kernel == 'numba':
            PLANT_STEP.start()
        self.n = len(joints)
        self.period = period
        self.substeps = int(substeps)
        self.quantise = quantise
        self._take(joints)
        self.reset()

    def _take(self, joints: Sequence[JointParams]) -> None:
        self.joints = tuple(joints)
        self.limit = np.array([j.torque_limit for j in self.joints])
        self.friction = np.array([j.coulomb_friction for j in self.joints])
        self.r = np.array([j.gear_ratio for j in self.joints])
        self.step_size = np.array([j.encoder_step for j in self.joints])
        self._discretise()

    def _discretise(self) -> None:
        h = self.period / self.substeps
        mats = [zoh(*plant_matrices(j), h) for j in self.joints]
        self.phi = np.stack([m[0] for m in mats])          # (N, 4, 4)
        self.gam = np.stack([m[1][:, 0] for m in mats])    # (N, 4)
        self._stop_gain = 1.0 / self.gam[:, 1]   # torque per end speed it cancels (~ J_m / h)
        self._has_friction = self.friction > 0

    def set_joints(self, joints: Sequence[JointParams]) -> None:
        """Change the true parameters (e.g. the load inertia of a new pose), keeping the state."""
        if len(joints) != self.n:
            raise ValueError(f'expected {self.n} joints, got {len(joints)}')
        self._take(joints)

    def reset(self, link_angle: np.ndarray | None = None) -> None:
        """At rest with the spring unloaded at ``link_angle`` (default 0)."""
        q = np.zeros(self.n) if link_angle is None else np.asarray(link_angle, dtype=float)
        self.x = np.zeros((self.n, 4))
        self.x[:, 0] = self.r * q
        self.x[:, 2] = q
        self.applied_torque = np.zeros(self.n)
        self.time = 0.0

    def step(self, torque: np.ndarray) -> None:
        """Hold ``torque`` (clipped to the limit, NaN read as 0) for one period, friction
        implicit per fine step (module docstring)."""
        if self.kernel == 'numba' and self._compiled_step(torque):
            return
        tau = np.asarray(torque, dtype=float)
        if not math.isfinite(tau.sum()):   # a finite sum: nothing to replace
            tau = np.nan_to_num(tau)
        tau = np.minimum(np.maximum(tau, -self.limit), self.limit)   # np.clip, cheaper
        self.applied_torque = tau
        x = self.x
        stop_gain, driven = self._stop_gain, self.gam * tau[:, None]
        for _ in range(self.substeps):
            free = np.einsum('nij,nj->ni', self.phi, x) + driven
            stop = free[:, 1] * stop_gain
            f = np.minimum(np.maximum(stop, -self.friction), self.friction)
            stopped = (f == stop) & self._has_friction
            held = stopped & (x[:, 1] == 0.0)        # at rest and staying: it does not move
            start = x
            x = free - self.gam * f[:, None]
            if stopped.any():
                x[stopped, 1] = 0.0
                x[held, 0] = start[held, 0]
        self.x = x
        self.time += self.period

    def _compiled_step(self, torque) -> bool:
        """The step by ``plant_kernels.joint_plant_step``; False (nothing changed) when the
        torque is not an (N,) array or the state is not the plain (N, 4) float array."""
        step = PLANT_STEP.get()
        if step is None:        # still compiling or loading: the numpy step meanwhile
            return False
        tau = np.asarray(torque, dtype=float)
        if tau.shape != (self.n,):
            if tau.size != 1 and tau.shape != (1,):
                return False
            tau = np.full(self.n, float(tau.reshape(-1)[0]))
        x = self.x
        if type(x) is not np.ndarray or x.shape != (self.n, 4) or x.dtype != np.float64:
            return False
        x = x.copy()     # the numpy step binds a new array too: nobody's x is written to
        applied = np.empty(self.n)
        step(x, self.phi, self.gam, self._stop_gain, self.friction, self.limit, tau,
             self.substeps, applied)
        self.x, self.applied_torque = x, applied
        self.time += self.period
        return True
