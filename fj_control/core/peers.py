"""Peer methods for the comparison table: a P-PI servo with feedforward, and input shaping.

Both run on the same plant, encoder and torque limit as the paper's methods and are
designed, like them, from the *assumed* joint of the pose (inertia ratio x nominal).

``ppi_ff`` -- the common industrial servo (:class:`PPIController`)
-------------------------------------------------------------------
Position P loop on the motor angle against ``r th_d``; velocity PI loop on the motor
velocity, estimated by differencing the encoder angle and a first-order low-pass at
``w_f = 2000 rad/s`` (0.5 ms lag; enough against the 20-bit quantum, whose raw
difference is 6e-3 rad/s -> ~0.01 N m); velocity feedforward ``r w_d`` into the
velocity loop; torque feedforward of the *rigid* body reflected to the motor,
``(J_m r^2 + J_L)/r a_d + (B_m r + B_L/r) w_d`` (damping feedforward on; a Coulomb
feedforward ``F sign(w_d)`` is available but off, since the plant's friction is not a
controller parameter -- F = 0.3 N m, the plant's value, shortens the nominal
settling by 3 %, 181 -> 175 ms).
Torque limit with conditional-integration anti-windup, as in :class:`JointController`.

Tuning rule (:func:`tune_ppi`, run per pose on the assumed joint). Gains relative to
the two-mass mode: velocity-loop crossover ``omega_v = c_v w_a`` (``w_a = sqrt(K/J_L)``,
the anti-resonance), ``Kv = (J_m + J_L/r^2) omega_v``, ``Kp = omega_v/n_p``,
``Ki = omega_v/n_i``. Search ``c_v`` in 41 geometric steps over [0.3, 2], ``n_p`` in
{1.5, 2, 3, 4, 6, 8}, ``n_i`` in {1.5, 2, 3, 4, 6, 8, 12}; keep the sets whose
linearised loop (the probing of :func:`closed_loop.closed_loop_matrix`, batched in
:func:`ppi_loop_matrices`; true plant at the four corners J_L, K x (1 +- 0.2)) has
damping >= 0.3 everywhere, and take the one with the fastest worst-case decay
``min(-Re s)`` ("largest bandwidth", measured by the slowest mode, which is what the
feedback leaves to settle, so that a slow integrator pole counts as much as a low Kp).
Result (axis 1, 1 ms):

    J/J_nom  w_a    c_v    n_p  n_i  Kv [N m s/rad]  Kp [1/s]  Ki [1/s]  zeta_min  decay [1/s]
    0.2      111.8  0.982  6    3    1.427           18.30     36.59     0.300     16.2
    0.5      70.7   0.982  4    4    1.423           17.36     17.36     0.311     12.1
    1.0      50.0   0.936  4    4    1.545           11.71     11.71     0.326      8.2
    1.5      40.8   0.936  4    4    1.739            9.56      9.56     0.319      6.6
    2.0      35.4   0.936  4    4    1.920            8.28      8.28     0.316      5.7

zeta_min is also the minimum over a 9 x 9 grid inside the +-20 % box; between these
poses (e.g. 0.36x) the search gives c_v = 0.89, n_p = 3. So the rule comes out as
"velocity loop just below the anti-resonance (c_v = 0.89-0.98), position loop and PI
zero about a quarter of that". The damping constraint binds: motor-velocity feedback
can damp the two-mass mode only to ~0.3 at 0.2x (motor heavier than load,
R = J_L/(r^2 J_m) = 0.63) and ~0.75 at 2x (with c_v ~ 0.6 and a slow loop). In the
tuned loop the least damped pair is the link swinging on the spring against the
velocity-held motor, at 0.55-0.7 w_a from 0.5x up (33 rad/s, zeta 0.45 at the nominal
plant, 0.33 at the worst corner). The rigid feedforward removes the lag (servo delay
~0) but excites that pair at every jerk phase: max error 0.25 deg and settling 181 ms
at the nominal pose. At 2x the rigid torque alone is 58 N m (68 N m with the +20 %
inertia); with the feedback on the ringing the drive reaches its 75 N m limit, and
that pose overshoots (0.55 deg).

``shaper_zv`` / ``shaper_zvd`` -- input shaping in front of the conventional loop
------------------------------------------------------------------------------------
The link reference (position, velocity, acceleration, jerk alike) is convolved with
impulses (:func:`shape_reference`, exact delays through the profile's evaluator, no
rounding to the period) and fed to the unchanged conventional state feedback.

Which mode rings. The conventional loop at its nominal plant has exactly the placed
poles: real 0.8 w_a, pairs (0.5 w_a, zeta 0.7) and (1.4 w_a, zeta 0.8), and the observer
poles (not excited by the reference). The anti-resonance ``w_a`` is not a pole of this
loop. Decomposing the link's step response into modes (:func:`closed_loop_modes`), the
(0.5 w_a, 0.7) pair carries amplitude 2.94 (x step), the (1.4 w_a, 0.8) pair 0.28, at
every pose; the overshoot of the conventional response (0.075 deg nominal) is that slow
pair. So the shaper is tuned to the dominant closed-loop pair (:func:`dominant_mode`),
computed from the assumed inertia at the pose -- it scales with ``w_a ~ 1/sqrt(J_L)``.
For zeta = 0.7, K = exp(-zeta pi/sqrt(1-zeta^2)) = 0.046:

    ZV:  amplitudes 0.956, 0.044        at 0, pi/w_d
    ZVD: amplitudes 0.914, 0.084, 0.002 at 0, pi/w_d, 2 pi/w_d
    pi/w_d = 78.7 / 124.4 / 176.0 / 215.5 / 248.9 ms at 0.2 / 0.5 / 1 / 1.5 / 2 x

Checked against the alternatives on the sec. 4.1 grid (nominal pose): ZV on the
dominant pair cuts overshoot 0.075 -> 0.0006 deg and settling 247 -> 174 ms for +5 ms
delay; ZV on ``w_a`` (passive spring damping) costs +30 ms delay and settles in 290 ms;
ZV on the (1.4 w_a) pair changes nothing. ZVD adds +10 ms and, because its last 0.2 %
impulse arrives 352 ms after the start, settles later (265 ms). Input shaping cannot
remove the conventional loop's lag: it is lag-limited, not vibration-limited. Delays and
settling are measured against the original, unshaped command.

Integration with the batched experiment: :func:`build_ppi` (one batched P-PI of the
cases' poses), :func:`shaped_references` (per-case (steps, cases) references; shaped
cases use the conventional controller), :data:`PEER_METHODS`. With the six-axis path
(``experiments.path``): :func:`build_ppi_axes` (one P-PI over the axes, each tuned by
:func:`tune_ppi_reachable` at its own inertia) and :func:`axis_shaper` (cached
:func:`scheduled_shaper` per axis).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import NamedTuple, Sequence

import numpy as np

from .closed_loop import closed_loop_matrix
from .joint_controller import JointController, design_joint
from .model import plant_matrices, zoh
from .params import ControllerParams, JointParams
from .reference import Reference, sample

PEER_METHODS = ('ppi_ff', 'shaper_zv', 'shaper_zvd')
SHAPER_KINDS = {'shaper_zv': 'zv', 'shaper_zvd': 'zvd'}

# P-PI tuning rule (module docstring): omega_v = c_v w_a, Kv = J_rigid omega_v,
# Kp = omega_v / n_p, Ki = omega_v / n_i; searched per pose over this grid.
VELOCITY_RATIOS = tuple(float(c) for c in np.geomspace(0.3, 2.0, 41))   # c_v
POSITION_DIVISORS = (1.5, 2.0, 3.0, 4.0, 6.0, 8.0)                      # n_p
INTEGRAL_DIVISORS = (1.5, 2.0, 3.0, 4.0, 6.0, 8.0, 12.0)                # n_i
FILTER_BANDWIDTH = 2000.0    # velocity-estimate low-pass [rad/s] (0.5 ms lag)
MIN_DAMPING = 0.3            # worst-case loop damping the tuning must keep
FRICTION_SMOOTHING = 1e-3    # [rad/s] motor speed over which the friction feedforward ramps in


# --------------------------------------------------------------------------------------
# P-PI cascade with feedforward
# --------------------------------------------------------------------------------------

@dataclass(frozen=True)
class PPIGains:
    """Gains of one joint's P-PI cascade, motor side.

    ``w_mr = Kp (r th_d - th_m) + r w_d``; ``e = w_mr - w^_m``;
    ``tau = Kv (e + Ki int e dt) + tau_ff``; ``w^_m`` is the encoder difference
    through a first-order low-pass of bandwidth ``filter``.
    """

    position: float     # Kp [1/s]
    velocity: float     # Kv [N m s/rad]
    integral: float     # Ki [1/s] (PI zero)
    filter: float       # velocity-estimate bandwidth [rad/s]


def rigid_inertia(joint: JointParams) -> float:
    """Rigid-body inertia reflected to the motor, ``J_m + J_L / r^2`` [kg m^2]."""
    return joint.motor_inertia + joint.link_inertia / joint.gear_ratio ** 2


def ppi_rule(joint: JointParams, velocity_ratio: float, position_divisor: float,
             integral_divisor: float, filter_bandwidth: float = FILTER_BANDWIDTH) -> PPIGains:
    """P-PI gains of the tuning rule for ``joint`` (its ``link_inertia`` is the assumed one).

    ``omega_v = c_v w_a``, ``Kv = J_rigid omega_v``, ``Kp = omega_v / n_p``,
    ``Ki = omega_v / n_i``, with ``w_a = sqrt(K/J_L)``.
    """
    omega_v = velocity_ratio * joint.anti_resonance
    return PPIGains(position=omega_v / position_divisor, velocity=rigid_inertia(joint) * omega_v,
                    integral=omega_v / integral_divisor, filter=float(filter_bandwidth))


class PPIController:
    """P-PI cascade with velocity and rigid-body acceleration feedforward, N joints at once.

    Per tick, for every joint (arrays of shape (N,)):

    1. velocity estimate: encoder difference ``(th_m - th_m,prev)/T`` through a
       first-order low-pass ``w^ += a (raw - w^)``, ``a = 1 - exp(-w_f T)``;
    2. position P loop on the motor angle against ``r th_d``, plus velocity feedforward
       ``r w_d``: ``w_mr = Kp (r th_d - th_m) + r w_d``;
    3. velocity PI loop: ``tau = Kv (e + Ki iota) + ff tau_ff + tau_offset``, ``e = w_mr - w^``,
       ``iota = int e dt`` (conditional integration: frozen while the torque is clipped
       and ``e`` would drive it further into the limit);
    4. feedforward of the rigid body reflected to the motor:
       ``tau_ff = (J_m r^2 + J_L)/r a_d + (B_m r + B_L/r) w_d + F sign(w_d)``
       (``F``, the friction feedforward, is 0 unless given: the plant's Coulomb
       friction is not a controller parameter).

    ``step`` never returns NaN or a torque beyond ``limit``; a non-finite result zeroes
    that joint's torque, leaves its state untouched and latches ``fault`` (the torque
    stays 0 until ``fault`` is cleared).
    """

    def __init__(self, joints_assumed: Sequence[JointParams], period: float,
                 gains: Sequence[PPIGains] | None = None,
                 feedforward: Sequence[float] | float = 1.0,
                 friction: Sequence[float] | float = 0.0):
        joints_assumed = tuple(joints_assumed)
        if not joints_assumed:
            raise ValueError('PPIController needs at least one joint')
        if not (math.isfinite(period) and period > 0):
            raise ValueError(f'period must be positive, got {period!r}')
        if gains is None:
            gains = [_default_tuning(j, float(period)).gains for j in joints_assumed]
        gains = tuple(gains)
        if len(gains) != len(joints_assumed):
            raise ValueError(f'{len(joints_assumed)} joints but {len(gains)} gain sets')
        self.n = len(joints_assumed)
        self.period = float(period)
        self.joints = joints_assumed
        self.gains = gains
        self.r = np.array([j.gear_ratio for j in joints_assumed])
        self.inertia_ff = np.array([rigid_inertia(j) * j.gear_ratio for j in joints_assumed])
        self.damping_ff = np.array([j.motor_damping * j.gear_ratio + j.link_damping / j.gear_ratio
                                    for j in joints_assumed])
        self.limit = np.array([j.torque_limit for j in joints_assumed])
        self.kp = np.array([g.position for g in gains])
        self.kv = np.array([g.velocity for g in gains])
        self.ki = np.array([g.integral for g in gains])
        self.alpha = 1.0 - np.exp(-np.array([g.filter for g in gains]) * self.period)
        self.feedforward = np.broadcast_to(np.asarray(feedforward, dtype=float), (self.n,)).copy()
        self.friction = np.broadcast_to(np.asarray(friction, dtype=float), (self.n,)).copy()
        self.fault = np.zeros(self.n, dtype=bool)
        self.reset(np.zeros(self.n))

    def reset(self, motor_angle: np.ndarray) -> None:
        """Start at rest at ``motor_angle``: velocity estimate 0, integrator empty."""
        motor_angle = np.broadcast_to(np.asarray(motor_angle, dtype=float), (self.n,))
        self.previous = motor_angle.copy()
        self.velocity = np.zeros(self.n)
        self.iota = np.zeros(self.n)
        self.torque = np.zeros(self.n)
        self.theta_m0 = motor_angle.copy()   # kept for the JointController interface; unused

    def get_state(self) -> np.ndarray:
        """Dynamic state per joint as rows ``[th_m,prev, w^_m, iota]`` (N, 3)."""
        return np.column_stack([self.previous, self.velocity, self.iota])

    def set_state(self, state: np.ndarray) -> None:
        """Inverse of :meth:`get_state`."""
        state = np.asarray(state, dtype=float)
        self.previous = state[:, 0].copy()
        self.velocity = state[:, 1].copy()
        self.iota = state[:, 2].copy()

    def step(self, motor_angle: np.ndarray, ref_position: np.ndarray, ref_velocity: np.ndarray,
             ref_acceleration: np.ndarray, ref_jerk: np.ndarray | float = 0.0,
             torque_offset: np.ndarray | float = 0.0) -> np.ndarray:
        """One control tick; returns the motor torques (N,) [N m].

        Same signature as :meth:`JointController.step`; ``ref_jerk`` is not used (a
        rigid-body feedforward needs none).
        """
        motor_angle = np.asarray(motor_angle, dtype=float)
        raw = (motor_angle - self.previous) / self.period
        velocity = self.velocity + self.alpha * (raw - self.velocity)
        w_mr = self.kp * (self.r * ref_position - motor_angle) + self.r * ref_velocity
        error = w_mr - velocity
        coulomb = self.friction * np.clip(self.r * ref_velocity / FRICTION_SMOOTHING, -1.0, 1.0)
        tau_ff = self.inertia_ff * ref_acceleration + self.damping_ff * ref_velocity + coulomb
        tau = self.kv * (error + self.ki * self.iota) + self.feedforward * tau_ff + torque_offset
        clipped = np.clip(tau, -self.limit, self.limit)
        # anti-windup: +Kv Ki T e is the torque change the increment causes
        winding = (clipped != tau) & (np.sign(error) == np.sign(tau))
        iota = self.iota + np.where(winding, 0.0, self.period * error)
        bad = self.fault | ~(np.isfinite(tau) & np.isfinite(velocity) & np.isfinite(iota))
        self.fault = bad
        self.previous = np.where(bad, self.previous, motor_angle)
        self.velocity = np.where(bad, self.velocity, velocity)
        self.iota = np.where(bad, self.iota, iota)
        self.torque = np.where(bad, 0.0, clipped)
        return self.torque.copy()


@dataclass(frozen=True)
class PPITuning:
    """Result of :func:`tune_ppi` at one pose: the gains, the rule numbers, what they achieve."""

    gains: PPIGains
    velocity_ratio: float      # c_v = omega_v / w_a
    position_divisor: float    # n_p = omega_v / Kp
    integral_divisor: float    # n_i = omega_v / Ki
    damping: float             # worst-case damping ratio over the corners
    decay: float               # worst-case decay rate min(-Re s) over the corners [1/s]


def ppi_loop_matrices(joint_assumed: JointParams, gains: Sequence[PPIGains],
                      true_joint: JointParams, period: float) -> np.ndarray:
    """Closed-loop matrices ``M`` (len(gains), 7, 7) of many gain sets on one true plant.

    The same probing as :func:`closed_loop_matrix` (state ``[x_plant (4), th_m,prev, w^_m,
    iota]``), done once for a batched controller; equal to it for every gain set.
    """
    phi_p, gam_p = zoh(*plant_matrices(true_joint), period)
    ctrl = PPIController([joint_assumed] * len(gains), period, gains)
    ctrl.limit = np.full(ctrl.n, np.inf)
    n, zero = 7, np.zeros(ctrl.n)
    m = np.zeros((ctrl.n, n, n))
    for i in range(n):
        x = np.zeros((ctrl.n, n))
        x[:, i] = 1.0
        ctrl.set_state(x[:, 4:])
        tau = ctrl.step(x[:, 0], zero, zero, zero)
        m[:, :4, i] = x[:, :4] @ phi_p.T + gam_p[:, 0] * tau[:, None]
        m[:, 4:, i] = ctrl.get_state()
    return m


def _damping_and_decay(m: np.ndarray, period: float) -> tuple[np.ndarray, np.ndarray]:
    """Per matrix of a stack: smallest damping ratio and smallest decay rate ``-Re(s)``."""
    z = np.linalg.eigvals(m)
    s = np.log(np.where(np.abs(z) > 1e-9, z, 1.0).astype(complex)) / period
    keep = np.abs(z) > 1e-9
    wn = np.abs(s)
    zeta = np.where(keep & (wn > 0), -s.real / np.maximum(wn, 1e-300), np.inf)
    decay = np.where(keep, -s.real, np.inf)
    return zeta.min(axis=1), decay.min(axis=1)


def tune_ppi(joint_assumed: JointParams, period: float, min_damping: float = MIN_DAMPING,
             uncertainty: float = 0.2, velocity_ratios: Sequence[float] = VELOCITY_RATIOS,
             position_divisors: Sequence[float] = POSITION_DIVISORS,
             integral_divisors: Sequence[float] = INTEGRAL_DIVISORS,
             filter_bandwidth: float = FILTER_BANDWIDTH) -> PPITuning:
    """The P-PI tuning rule at one pose (``joint_assumed`` carries the assumed inertia).

    Over the grid ``c_v x n_p x n_i`` of :func:`ppi_rule`, keep the gain sets whose loop
    has damping >= ``min_damping`` at all four corners (true inertia and stiffness each
    ``1 +- uncertainty`` times assumed) and return the one with the fastest worst-case
    decay ``min(-Re s)`` (the slowest mode sets how fast the loop removes an error).
    Raises ValueError when no gain set of the grid reaches ``min_damping``.
    """
    combos = [(c, p, i) for c in velocity_ratios for p in position_divisors
              for i in integral_divisors]
    gains = [ppi_rule(joint_assumed, c, p, i, filter_bandwidth) for c, p, i in combos]
    zeta = np.full(len(gains), np.inf)
    decay = np.full(len(gains), np.inf)
    for di in (-uncertainty, uncertainty):
        for dk in (-uncertainty, uncertainty):
            true = joint_assumed.scaled(1.0 + di, 1.0 + dk)
            m = ppi_loop_matrices(joint_assumed, gains, true, period)
            z, d = _damping_and_decay(m, period)
            zeta, decay = np.minimum(zeta, z), np.minimum(decay, d)
    ok = np.flatnonzero(zeta >= min_damping)
    if ok.size == 0:
        raise ValueError(f'tune_ppi: no gain set reaches damping {min_damping} over '
                         f'+-{uncertainty:.0%} (best {zeta.max():.3f})')
    best = int(ok[np.argmax(decay[ok])])
    c, p, i = combos[best]
    return PPITuning(gains=gains[best], velocity_ratio=c, position_divisor=p, integral_divisor=i,
                     damping=float(zeta[best]), decay=float(decay[best]))


# --------------------------------------------------------------------------------------
# Input shaping
# --------------------------------------------------------------------------------------

def _shaper_basics(omega: float, zeta: float) -> tuple[float, float]:
    """Damped frequency ``w_d`` and the ratio ``K = exp(-zeta pi / sqrt(1 - zeta^2))``."""
    if not (math.isfinite(omega) and omega > 0):
        raise ValueError(f'shaper: omega must be a positive frequency [rad/s], got {omega!r}')
    if not (math.isfinite(zeta) and 0.0 <= zeta < 1.0):
        raise ValueError(f'shaper: zeta must be in [0, 1), got {zeta!r}')
    root = math.sqrt(1.0 - zeta * zeta)
    return omega * root, math.exp(-zeta * math.pi / root)


def zv_shaper(omega: float, zeta: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Zero-vibration shaper for a mode of natural frequency ``omega`` [rad/s], damping ``zeta``.

    Impulses at ``t = 0, pi/w_d`` with amplitudes ``1/(1+K), K/(1+K)``,
    ``w_d = omega sqrt(1 - zeta^2)``, ``K = exp(-zeta pi / sqrt(1 - zeta^2))``
    (Singer & Seering 1990). Returns ``(times [s], amplitudes)``.
    """
    wd, k = _shaper_basics(omega, zeta)
    return np.array([0.0, math.pi / wd]), np.array([1.0, k]) / (1.0 + k)


def zvd_shaper(omega: float, zeta: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Zero-vibration-and-derivative shaper: impulses ``1 : 2K : K^2`` (normalised) at
    ``t = 0, pi/w_d, 2 pi/w_d``; robust to frequency error, one half-period slower than ZV."""
    wd, k = _shaper_basics(omega, zeta)
    return (np.array([0.0, math.pi / wd, 2.0 * math.pi / wd]),
            np.array([1.0, 2.0 * k, k * k]) / (1.0 + k) ** 2)


def shape_reference(ref: Reference, times: np.ndarray, amplitudes: np.ndarray) -> Reference:
    """Convolve ``ref`` with impulses: ``q(t) = sum_i A_i q_ref(t - t_i)`` for all four series.

    The delays are exact, not rounded to the period: each delayed copy is evaluated with
    :func:`reference.sample`, which uses the profile's exact evaluator (ruckig, the
    polynomial, the bang-bang closed form) -- only a reference without an evaluator is
    interpolated linearly between samples. Because the same convolution is applied to
    position, velocity, acceleration and jerk, they stay each other's derivatives; the
    final position is kept (amplitudes must sum to 1); with positive amplitudes no
    derivative exceeds the original's peak, so the limits still hold. The shaped move
    ends ``max(times)`` later; the time grid is the same when it still fits, otherwise it
    is extended by whole periods so that the original hold after the move is kept.
    The returned reference has an exact evaluator as well.
    """
    times = np.asarray(times, dtype=float).ravel()
    amplitudes = np.asarray(amplitudes, dtype=float).ravel()
    if times.shape != amplitudes.shape or times.size == 0:
        raise ValueError(f'shape_reference: {times.size} times but {amplitudes.size} amplitudes')
    if not (np.all(np.isfinite(times)) and np.all(times >= 0.0)
            and np.all(np.isfinite(amplitudes))):
        raise ValueError('shape_reference: times must be finite and >= 0, amplitudes finite')
    if not math.isclose(float(amplitudes.sum()), 1.0, rel_tol=0.0, abs_tol=1e-9):
        raise ValueError(f'shape_reference: amplitudes sum to {amplitudes.sum()!r}, not 1 '
                         '(the final position would move)')
    period = ref.period
    delay = float(times.max())
    duration = ref.duration + delay
    n = len(ref.t)
    if duration > ref.t[-1]:
        n += math.ceil(delay / period - 1e-9)
    t = np.arange(n) * period
    goal = ref.goal

    def evaluate(when: np.ndarray):
        when = np.asarray(when, dtype=float)
        out = [np.zeros_like(when) for _ in range(4)]
        for ti, ai in zip(times, amplitudes):
            for acc, part in zip(out, sample(ref, when - ti)):
                acc += ai * part
        return tuple(out)

    position, velocity, acceleration, jerk = evaluate(t)
    after = t >= duration
    position[after], velocity[after], acceleration[after], jerk[after] = goal, 0.0, 0.0, 0.0
    return Reference(t=t, position=position, velocity=velocity, acceleration=acceleration,
                     jerk=jerk, duration=duration, evaluator=evaluate)


class Mode(NamedTuple):
    """A closed-loop mode: natural frequency [rad/s], damping ratio, step amplitude in the link."""

    frequency: float
    damping: float
    amplitude: float


def conventional_controller(joint_assumed: JointParams, controller: ControllerParams
                            ) -> JointController:
    """The conventional state feedback (``modification = 0``, ``feedforward = 0``) of one pose."""
    return JointController([design_joint(joint_assumed, controller)], [0.0], [0.0], 0.0)


def closed_loop_modes(joint_assumed: JointParams, controller: ControllerParams,
                      true_joint: JointParams | None = None) -> list[Mode]:
    """Oscillatory modes of the conventional loop, largest share of the link's step response first.

    With ``M`` from :func:`closed_loop_matrix` and ``b`` the loop's response to a unit
    step of the link reference (probed from ``step``), the link angle's step response is
    ``y[k] = sum_i c v_i w_i (1 - z_i^k)/(1 - z_i)`` with ``M = V diag(z) V^-1``,
    ``w = V^-1 b``; the amplitude of mode i is ``|c v_i w_i / (1 - z_i)|`` (one of each
    complex pair is listed, with twice that amplitude). ``true_joint`` defaults to the
    assumed one (the nominal loop the shaper is designed on).
    """
    true_joint = true_joint or joint_assumed
    period = controller.period
    ctrl = conventional_controller(joint_assumed, controller)
    rest = ctrl.get_state()

    def fresh():
        ctrl.set_state(rest)
        return ctrl
    m = closed_loop_matrix(fresh, true_joint, period)
    phi_p, gam_p = zoh(*plant_matrices(true_joint), period)
    ctrl.set_state(np.zeros_like(rest))
    ctrl.theta_m0 = np.zeros(1)
    tau = ctrl.step(np.zeros(1), np.ones(1), np.zeros(1), np.zeros(1))
    b = np.concatenate([gam_p[:, 0] * tau[0], ctrl.get_state()[0]])
    z, v = np.linalg.eig(m)
    weights = (v[2, :]) * np.linalg.solve(v, b)
    modes = []
    for zi, wi in zip(z, weights):
        if abs(zi) < 1e-9 or zi.imag <= 0.0:
            continue
        s = complex(np.log(zi)) / period
        modes.append(Mode(frequency=abs(s), damping=-s.real / abs(s),
                          amplitude=float(2.0 * abs(wi / (1.0 - zi)))))
    return sorted(modes, key=lambda mode: -mode.amplitude)


def dominant_mode(joint_assumed: JointParams, controller: ControllerParams) -> Mode:
    """The oscillatory mode of the nominal conventional loop carrying most of the link's step."""
    modes = closed_loop_modes(joint_assumed, controller)
    if not modes:
        raise ValueError('dominant_mode: the loop has no oscillatory mode to shape')
    return modes[0]


def scheduled_shaper(joint_assumed: JointParams, controller: ControllerParams,
                     kind: str) -> tuple[np.ndarray, np.ndarray]:
    """ZV or ZVD shaper (``kind`` 'zv' / 'zvd') on the dominant mode of the pose's nominal loop.

    Frequency and damping follow the assumed inertia through the conventional design at
    that inertia (its poles scale with ``w_a = sqrt(K/J_L)``), i.e. the shaper is
    scheduled with the pose exactly like the feedback.
    """
    shapers = {'zv': zv_shaper, 'zvd': zvd_shaper}
    if kind not in shapers:
        raise ValueError(f'scheduled_shaper: kind must be one of {sorted(shapers)}, got {kind!r}')
    mode = dominant_mode(joint_assumed, controller)
    return shapers[kind](mode.frequency, mode.damping)


# --------------------------------------------------------------------------------------
# Integration with the batched sec. 4.1 experiment
# --------------------------------------------------------------------------------------

class ReferenceBatch(NamedTuple):
    """Per-case link references, each of shape (steps, cases)."""

    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    jerk: np.ndarray


def build_ppi(cases, joint: JointParams, controller: ControllerParams) -> PPIController:
    """One batched P-PI+FF controller: per case, the gains tuned at its assumed inertia.

    ``cases`` need only ``inertia_ratio`` (e.g. ``experiment.Case``); the tuning is done
    once per distinct pose and cached, so a one-case controller (for ``zeta_min``) is cheap.
    """
    assumed = [joint.at_inertia(float(case.inertia_ratio)) for case in cases]
    gains = [_default_tuning(pose, controller.period).gains for pose in assumed]
    return PPIController(assumed, controller.period, gains)


@lru_cache(maxsize=256)
def _default_tuning(joint_assumed: JointParams, period: float) -> PPITuning:
    """:func:`tune_ppi` with the default rule, cached per (frozen) joint and period."""
    return tune_ppi(joint_assumed, period)


def shaped_references(cases, joint: JointParams, controller: ControllerParams, ref: Reference,
                      kind: str | None = None) -> ReferenceBatch:
    """Per-case references (steps, cases) on ``ref``'s own time grid.

    ``kind`` 'zv' or 'zvd' shapes every case; ``None`` takes it from ``case.method``
    ('shaper_zv', 'shaper_zvd'; any other method gets ``ref`` unshaped), so one batch can
    mix shaped and unshaped cases. The shaper of a case is scheduled on its assumed
    inertia. Raises ValueError if a shaped move does not end within ``ref``'s record.
    """
    columns: list[tuple[np.ndarray, ...]] = []
    cache: dict[tuple[float, str], tuple[np.ndarray, ...]] = {}
    plain = (ref.position, ref.velocity, ref.acceleration, ref.jerk)
    for case in cases:
        which = kind if kind is not None else SHAPER_KINDS.get(case.method)
        if which is None:
            columns.append(plain)
            continue
        key = (float(case.inertia_ratio), which)
        if key not in cache:
            times, amps = scheduled_shaper(joint.at_inertia(key[0]), controller, which)
            shaped = shape_reference(ref, times, amps)
            if len(shaped.t) != len(ref.t):
                raise ValueError(f'shaped_references: the {which} shaper delays the move by '
                                 f'{times.max():.3f} s, past the end of the record')
            cache[key] = (shaped.position, shaped.velocity, shaped.acceleration, shaped.jerk)
        columns.append(cache[key])
    return ReferenceBatch(*(np.column_stack([c[k] for c in columns]) for k in range(4)))


# --------------------------------------------------------------------------------------
# Integration with the six-axis path (sec. 4.2, ``experiments.path``)
# --------------------------------------------------------------------------------------

class PPIGrid(NamedTuple):
    """Every gain set of the tuning grid with its worst-case damping and decay rate."""

    combos: list[tuple[float, float, float]]   # (c_v, n_p, n_i) per gain set
    gains: list[PPIGains]
    damping: np.ndarray                        # worst over the four corners
    decay: np.ndarray                          # worst min(-Re s) over the four corners [1/s]


def ppi_grid(joint_assumed: JointParams, period: float, uncertainty: float = 0.2,
             velocity_ratios: Sequence[float] = VELOCITY_RATIOS,
             position_divisors: Sequence[float] = POSITION_DIVISORS,
             integral_divisors: Sequence[float] = INTEGRAL_DIVISORS,
             filter_bandwidth: float = FILTER_BANDWIDTH) -> PPIGrid:
    """The grid :func:`tune_ppi` searches, evaluated: worst damping and decay of every gain set
    over the corners (true inertia and stiffness each ``1 +- uncertainty`` times assumed)."""
    combos = [(c, p, i) for c in velocity_ratios for p in position_divisors
              for i in integral_divisors]
    gains = [ppi_rule(joint_assumed, c, p, i, filter_bandwidth) for c, p, i in combos]
    zeta = np.full(len(gains), np.inf)
    decay = np.full(len(gains), np.inf)
    for di in (-uncertainty, uncertainty):
        for dk in (-uncertainty, uncertainty):
            true = joint_assumed.scaled(1.0 + di, 1.0 + dk)
            m = ppi_loop_matrices(joint_assumed, gains, true, period)
            z, d = _damping_and_decay(m, period)
            zeta, decay = np.minimum(zeta, z), np.minimum(decay, d)
    return PPIGrid(combos, gains, zeta, decay)


def tune_ppi_reachable(joint_assumed: JointParams, period: float,
                       min_damping: float = MIN_DAMPING, resolution: float = 0.01,
                       **grid_options) -> PPITuning:
    """:func:`tune_ppi`, with the damping floor lowered where the grid cannot reach it.

    The floor is ``min_damping`` if some gain set reaches it (then the result is exactly
    :func:`tune_ppi`'s), else the best worst-case damping of the grid rounded down to
    ``resolution``; among the sets at or above the floor the fastest worst-case decay wins.
    Needed on the path for axis 6 at its design inertia: its motor is twice as heavy as its
    load (``r^2 J_m = 10`` against ``J_L = 5.2 kg m^2``), and motor-velocity feedback then
    damps the two-mass mode to 0.260 at best over the +-20 % box; its floor is 0.26.
    """
    grid = ppi_grid(joint_assumed, period, **grid_options)
    best = float(grid.damping.max())
    floor = min_damping if best >= min_damping else math.floor(best / resolution) * resolution
    ok = np.flatnonzero(grid.damping >= floor)
    chosen = int(ok[np.argmax(grid.decay[ok])])
    c, p, i = grid.combos[chosen]
    return PPITuning(gains=grid.gains[chosen], velocity_ratio=c, position_divisor=p,
                     integral_divisor=i, damping=float(grid.damping[chosen]),
                     decay=float(grid.decay[chosen]))


@lru_cache(maxsize=64)
def _reachable_tuning(joint_assumed: JointParams, period: float) -> PPITuning:
    return tune_ppi_reachable(joint_assumed, period)


def build_ppi_axes(joints_assumed: Sequence[JointParams], period: float) -> PPIController:
    """One P-PI+FF controller over several axes, each tuned (:func:`tune_ppi_reachable`,
    cached per joint) at its own assumed joint -- e.g. the six axes of a path at their
    design inertias."""
    joints_assumed = tuple(joints_assumed)
    gains = [_reachable_tuning(j, float(period)).gains for j in joints_assumed]
    return PPIController(joints_assumed, period, gains)


@lru_cache(maxsize=256)
def axis_shaper(joint_assumed: JointParams, controller: ControllerParams,
                kind: str) -> tuple[np.ndarray, np.ndarray]:
    """:func:`scheduled_shaper` cached per (frozen) joint, controller and kind; the arrays
    returned are read-only (they are shared)."""
    times, amplitudes = scheduled_shaper(joint_assumed, controller, kind)
    times.flags.writeable = amplitudes.flags.writeable = False
    return times, amplitudes
