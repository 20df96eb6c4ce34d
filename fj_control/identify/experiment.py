"""The identification run as pure code: hold loop, excitation schedule, limit pre-check, aborts.

One :class:`Run` drives every joint of the robot tick by tick (``step(motor_angles)`` ->
torques). All joints are held by a soft PD on the motor angle,

    tau = Kp (theta_ref - theta_m) - Kd (theta_m - theta_m_prev) / T (+ offset),

designed on the config's total inertia ``J_tot = J_m + J_L / r^2`` for a bandwidth
``w_h = hold_bandwidth * w_a`` (``Kp = J_tot w_h^2``, ``Kd = 2 zeta J_tot w_h``), well below
the anti-resonance so the loop cannot excite the spring. The identified joint gets, in
order: a settle phase, ``periods`` repetitions of the excitation (the first faded in over
its length and discarded as transient), a pause, and constant-speed segments out and back
at each of ``friction_speeds`` (the reference a ramp with cosine blends) for the Coulomb
friction. It ends holding where it started.

Before it starts, :func:`precheck` bounds the periodic steady state of torque, motor speed
and link excursion from the closed loop of the config model at the corners of
``J_L x [0.5, 2]``, ``K x [0.5, 1.5]`` (the exact periodic response ``irfft(R_k H(j w_k))``)
and refuses with a reason. During the run every tick is checked
(:meth:`Run.step`): a non-finite or missing encoder, a link excursion beyond the allowed
one or outside the position limits, a motor speed or a commanded torque above the limit
stop the excitation at once (abort: hold where the axis is, excitation zero).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Sequence

import numpy as np

from fj_control.core.model import plant_matrices, zoh
from fj_control.core.params import JointParams

from . import excitation as exc
from .fit import two_inertia_response

CORNERS = tuple((ji, ki) for ji in (0.5, 1.0, 2.0) for ki in (0.5, 1.0, 1.5))


class RefusedError(ValueError):
    """The experiment would exceed a limit: the reason and what to change."""


@dataclass(frozen=True)
class Settings:
    """What the run does; ``None`` fields are chosen from the joint's config (:func:`resolve`)."""

    joint: str
    kind: str = 'multisine'
    band: tuple[float, float] | None = None      # [Hz]; default (0.3 f_a, 4 f_r) of the config
    amplitude: float | None = None               # peak torque [N m]; default 15 % of the limit
    period_s: float = 2.0                        # one excitation period [s]
    periods: int = 8                             # repetitions, the first one transient
    settle_s: float = 0.5
    pause_s: float = 0.5
    friction_speeds: tuple[float, ...] = (0.01, 0.025)   # link speed [fraction of max_velocity]
    friction_hold_s: float = 1.2                 # constant-speed time per segment [s]
    blend_s: float = 0.3                         # speed ramp in and out of a segment [s]
    hold_bandwidth: float = 0.15                 # hold loop bandwidth / w_a (config)
    hold_damping: float = 0.8
    max_excursion: float = 0.1                  # link angle travel allowed [rad]
    torque_margin: float = 0.8                   # predicted peak torque <= margin * limit
    speed_margin: float = 0.5                    # predicted motor speed <= margin * limit
    hold_drift: float = 0.0                      # held axes' reference speed [rad/s motor]

    def __post_init__(self) -> None:
        if self.kind not in exc.KINDS:
            raise ValueError(f'excitation must be one of {exc.KINDS}, got {self.kind!r}')
        if not (isinstance(self.periods, int) and self.periods >= 3):
            raise ValueError(f'periods must be an integer >= 3 (one transient), got '
                             f'{self.periods!r}')
        for label in ('period_s', 'settle_s', 'friction_hold_s', 'blend_s', 'hold_bandwidth',
                      'hold_damping', 'max_excursion'):
            value = getattr(self, label)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f'{label} must be positive, got {value!r}')
        if self.amplitude is not None and not (math.isfinite(self.amplitude)
                                               and self.amplitude > 0):
            raise ValueError(f'amplitude must be positive, got {self.amplitude!r}')
        if not (math.isfinite(self.hold_drift) and self.hold_drift >= 0):
            raise ValueError(f'hold_drift must be >= 0, got {self.hold_drift!r}')
        if any(not (0 < s < 1) for s in self.friction_speeds):
            raise ValueError(f'friction_speeds are fractions of max_velocity in (0, 1), '
                             f'got {self.friction_speeds!r}')


def resolve(settings: Settings, joint: JointParams) -> Settings:
    """Fill the defaults from the joint's config."""
    fa, fr = joint.anti_resonance / (2 * math.pi), joint.resonance / (2 * math.pi)
    band = settings.band or (0.3 * fa, 4.0 * fr)
    amplitude = settings.amplitude or 0.15 * joint.torque_limit
    return replace(settings, band=(float(band[0]), float(band[1])), amplitude=float(amplitude))


@dataclass(frozen=True)
class HoldGains:
    kp: np.ndarray     # [N m / rad motor]
    kd: np.ndarray     # [N m s / rad motor]


def hold_gains(joints: Sequence[JointParams], bandwidth: float, damping: float) -> HoldGains:
    """Soft PD per joint on the motor angle (module docstring)."""
    j_total = np.array([j.motor_inertia + j.link_inertia / j.gear_ratio ** 2 for j in joints])
    w = bandwidth * np.array([j.anti_resonance for j in joints])
    return HoldGains(j_total * w * w, 2.0 * damping * j_total * w)


# ------------------------------------------------------------------ pre-check ---

def _loop_matrices(joint: JointParams, kp: float, kd: float, period: float):
    """Discrete closed loop of the ZOH plant and the PD, state [x (4), theta_m previous]."""
    phi, gam = zoh(*plant_matrices(joint), period)
    a = np.zeros((5, 5))
    a[:4, :4] = phi - gam @ np.array([[kp + kd / period, 0, 0, 0]])
    a[:4, 4] = gam[:, 0] * kd / period
    a[4, 0] = 1.0
    return a


def closed_loop_responses(joint: JointParams, kp: float, kd: float, period: float,
                          frequency: np.ndarray) -> dict:
    """From the excitation r to torque u, motor angle, link angle (motor_angle / r ... ) [Hz]."""
    z = np.exp(2j * np.pi * frequency * period)
    g = two_inertia_response(dict(motor_inertia=joint.motor_inertia,
                                  link_inertia=joint.link_inertia, stiffness=joint.stiffness,
                                  spring_damping=joint.spring_damping,
                                  motor_damping=joint.motor_damping,
                                  link_damping=joint.link_damping), joint.gear_ratio,
                             frequency, period)
    c = kp + kd * (1 - 1 / z) / period
    s = 1.0 / (1.0 + g * c)
    spring = joint.stiffness + joint.spring_damping * 2j * np.pi * frequency
    link_over_motor = (spring / joint.gear_ratio) / (
        joint.link_inertia * (2j * np.pi * frequency) ** 2
        + joint.link_damping * 2j * np.pi * frequency + spring)
    return {'torque': s, 'motor_angle': g * s, 'motor_speed': 2j * np.pi * frequency * g * s,
            'link_angle': g * s * link_over_motor}


@dataclass(frozen=True)
class Prediction:
    torque: float        # peak |u| [N m]
    motor_speed: float   # peak |w_m| [rad/s]
    link_angle: float    # peak |theta_L - theta_L0| [rad]
    stable: bool


def predict(joint: JointParams, excitation: exc.Excitation, gains: tuple[float, float]
            ) -> Prediction:
    """Worst case over :data:`CORNERS` of the peaks of the periodic steady state.

    The steady state of each output is exact: ``irfft(R_k H(j w_k))`` over one period, with
    ``R`` the excitation's DFT and ``H`` the closed loop from it (torque, motor speed, link
    angle). The first, faded-in period is a transient of smaller amplitude.
    """
    kp, kd = gains
    spectrum = excitation.spectrum()
    bins = np.arange(1, excitation.n // 2 + 1)
    freq = bins * excitation.base_frequency
    worst = dict(torque=0.0, motor_speed=0.0, link_angle=0.0)
    stable = True
    for ji, ki in CORNERS:
        corner = joint.scaled(ji, ki)
        radius = max(abs(np.linalg.eigvals(_loop_matrices(corner, kp, kd, excitation.period))))
        stable &= bool(radius < 1.0)
        h = closed_loop_responses(corner, kp, kd, excitation.period, freq)
        for key in worst:
            out = np.zeros(len(spectrum), dtype=complex)
            out[bins] = spectrum[bins] * h[key]
            worst[key] = max(worst[key], float(np.max(np.abs(np.fft.irfft(out, excitation.n)))))
    return Prediction(worst['torque'], worst['motor_speed'], worst['link_angle'], stable)


def friction_travel(settings: Settings, joint: JointParams) -> float:
    """Link travel of the longest constant-speed segment [rad]."""
    if not settings.friction_speeds:
        return 0.0
    v = max(settings.friction_speeds) * joint.max_velocity
    return v * (settings.friction_hold_s + settings.blend_s)


def drift_excursion(settings: Settings, joint: JointParams) -> float:
    """Link travel of a held axis under the mirrored drift: ``v T / (2 r)`` either way [rad]."""
    return settings.hold_drift * settings.period_s / (2 * joint.gear_ratio)


def precheck_held(settings: Settings, joints: Sequence[JointParams], index: int) -> None:
    """Refuse a hold drift that would take a held axis beyond ``max_excursion`` or half
    its speed limit."""
    if settings.hold_drift <= 0:
        return
    reasons = []
    for k, j in enumerate(joints):
        if k == index:
            continue
        travel = drift_excursion(settings, j)
        if travel > settings.max_excursion:
            reasons.append(f'{j.name}: hold drift travel {travel:.3g} rad exceeds max_excursion '
                           f'{settings.max_excursion:g} rad: lower hold_drift or the period')
        if settings.hold_drift > settings.speed_margin * j.max_velocity * j.gear_ratio:
            reasons.append(f'{j.name}: hold drift {settings.hold_drift:g} rad/s exceeds '
                           f'{settings.speed_margin:g} x the motor speed limit')
    if reasons:
        raise RefusedError('; '.join(reasons))


def precheck(settings: Settings, joint: JointParams, excitation: exc.Excitation,
             gains: tuple[float, float], start_angle: float | None = None) -> Prediction:
    """Raise :class:`RefusedError` (with the reason and the fix) if a limit could be reached."""
    p = predict(joint, excitation, gains)
    reasons = []
    if not p.stable:
        reasons.append('the hold loop is not stable at every corner J_L x [0.5, 2], '
                       'K x [0.5, 1.5]: lower hold_bandwidth')
    if p.torque > settings.torque_margin * joint.torque_limit:
        reasons.append(f'predicted peak torque {p.torque:.3g} N m exceeds '
                       f'{settings.torque_margin:g} x the limit {joint.torque_limit:g} N m: '
                       f'lower the amplitude')
    v_limit = settings.speed_margin * joint.max_velocity * joint.gear_ratio
    if p.motor_speed > v_limit:
        reasons.append(f'predicted peak motor speed {p.motor_speed:.3g} rad/s exceeds '
                       f'{v_limit:.3g} rad/s: lower the amplitude or raise the band\'s low end')
    travel = friction_travel(settings, joint)
    if max(p.link_angle, travel) > settings.max_excursion:
        reasons.append(f'predicted link excursion {max(p.link_angle, travel):.3g} rad exceeds '
                       f'max_excursion {settings.max_excursion:g} rad: lower the amplitude, '
                       f'raise the band\'s low end or shorten the friction segments')
    if start_angle is not None:
        lo, hi = joint.position_limits
        if not (lo + settings.max_excursion <= start_angle <= hi - settings.max_excursion):
            reasons.append(f'start angle {start_angle:.4g} rad is closer than max_excursion '
                           f'{settings.max_excursion:g} rad to the position limits '
                           f'[{lo:g}, {hi:g}]: move the axis')
    if reasons:
        raise RefusedError(f'{joint.name}: ' + '; '.join(reasons))
    return p


# ----------------------------------------------------------------- the run ---

@dataclass
class Record:
    """What the run keeps of the identified joint, one row per tick."""

    excitation: list = field(default_factory=list)
    torque: list = field(default_factory=list)
    motor_angle: list = field(default_factory=list)
    reference: list = field(default_factory=list)
    phase: list = field(default_factory=list)      # 0 settle, 1 excitation, 2 pause, 3+ segments
    motor_angles: list = field(default_factory=list)   # every joint (for the coupled fit)
    torques: list = field(default_factory=list)        # every joint, as commanded


def blend_profile(speed: float, hold: float, blend: float, period: float) -> np.ndarray:
    """Speed samples of a segment: cosine ramp up over ``blend``, ``hold`` at ``speed``, down."""
    nb, nh = max(1, round(blend / period)), max(1, round(hold / period))
    ramp = 0.5 * (1 - np.cos(np.pi * (np.arange(nb) + 0.5) / nb))
    return speed * np.concatenate([ramp, np.ones(nh), ramp[::-1]])


class Run:
    """The whole experiment for one joint; ``step`` once per control tick for every joint."""

    def __init__(self, joints: Sequence[JointParams], settings: Settings,
                 offset: np.ndarray | None = None):
        names = [j.name for j in joints]
        if settings.joint not in names:
            raise ValueError(f'joint {settings.joint!r} not among {names}')
        self.joints = tuple(joints)
        self.index = names.index(settings.joint)
        self.joint = self.joints[self.index]
        self.settings = resolve(settings, self.joint)
        self.period = 1e-3
        self.n_joints = len(joints)
        self.limit = np.array([j.torque_limit for j in joints])
        self.offset = np.zeros(self.n_joints) if offset is None else np.asarray(offset, float)
        self.record = Record()
        self.abort_reason = ''
        self.tick = 0
        self._ref = None
        self._prev = None
        self.drift_skipped: list[str] = []   # held axes too close to a limit to drift

    def prepare(self, period: float) -> Prediction:
        """Build the excitation and the schedule for ``period``; pre-check (may refuse)."""
        s = self.settings
        self.period = period
        n = max(16, round(s.period_s / period))
        self.excitation = exc.make(s.kind, n, period, s.band, s.amplitude)
        bw = hold_gains(self.joints, s.hold_bandwidth, s.hold_damping)
        self.gains = bw
        self.prediction = precheck(s, self.joint, self.excitation,
                                   (float(bw.kp[self.index]), float(bw.kd[self.index])))
        ne = self.excitation.n
        fade = np.ones(ne * s.periods)
        fade[:ne] = 0.5 * (1 - np.cos(np.pi * np.arange(ne) / ne))
        r = np.tile(self.excitation.samples, s.periods) * fade
        parts_r = [np.zeros(round(s.settle_s / period)), r, np.zeros(round(s.pause_s / period))]
        parts_v = [np.zeros(len(p)) for p in parts_r]
        phases = [np.zeros(len(parts_r[0])), np.ones(len(r)), np.full(len(parts_r[2]), 2)]
        vmax = self.joint.max_velocity * self.joint.gear_ratio
        for i, frac in enumerate(s.friction_speeds):
            for sign in (1.0, -1.0):
                v = blend_profile(sign * frac * vmax, s.friction_hold_s, s.blend_s, period)
                gap = round(s.pause_s / period)
                parts_v += [v, np.zeros(gap)]
                parts_r += [np.zeros(len(v)), np.zeros(gap)]
                code = 3 + 2 * i + (sign < 0)
                phases += [np.full(len(v), code), np.full(gap, 2)]
        self.schedule_r = np.concatenate(parts_r)
        self.schedule_v = np.concatenate(parts_v)   # motor reference speed [rad/s]
        self.schedule_phase = np.concatenate(phases).astype(int)
        self.excitation_start = len(parts_r[0])
        precheck_held(s, self.joints, self.index)
        self.schedule_held = self._held_drift(ne)
        return self.prediction

    def _held_drift(self, n: int) -> np.ndarray:
        """Reference speed of the held axes [rad/s motor] per tick (``Settings.hold_drift``):
        ``+v`` then ``-v`` over each excitation period, the sign alternating from period to
        period, so each held axis swings ``+-v T/2`` about its start and period ``p + 1``
        mirrors period ``p``. The motors keep moving (no stick), the friction's sign is
        constant over half periods, and everything odd in the drift (the friction's
        steps, the ramps, the first-order pose change) cancels in the average of a pair."""
        v = np.zeros((self.length, self.n_joints))
        if self.settings.hold_drift <= 0:
            return v
        held = np.arange(self.n_joints) != self.index
        half = np.concatenate([np.ones(n // 2), -np.ones(n - n // 2)])
        for p in range(self.settings.periods):
            a = self.excitation_start + p * n
            v[a:a + n, held] = ((-1.0) ** p * self.settings.hold_drift * half)[:, None]
        return v

    def _drift_within_limits(self, theta: np.ndarray) -> None:
        """At the first tick: a held axis whose start is closer than its drift travel to a
        position limit does not drift (its column of the schedule zeroed, its name in
        ``drift_skipped``)."""
        for k, j in enumerate(self.joints):
            if k == self.index or not np.any(self.schedule_held[:, k]):
                continue
            q0, travel = theta[k] / j.gear_ratio, drift_excursion(self.settings, j)
            lo, hi = j.position_limits
            if not lo + travel <= q0 <= hi - travel:
                self.schedule_held[:, k] = 0.0
                self.drift_skipped.append(j.name)

    @property
    def length(self) -> int:
        return len(self.schedule_r)

    @property
    def done(self) -> bool:
        return self.tick >= self.length

    @property
    def aborted(self) -> bool:
        return bool(self.abort_reason)

    def abort(self, reason: str, motor_angle: np.ndarray | None = None) -> None:
        """Excitation off for good; hold at the current angle (bumpless)."""
        if not self.abort_reason:
            self.abort_reason = reason
            if motor_angle is not None and self._ref is not None:
                good = np.isfinite(motor_angle)
                self._ref[good] = motor_angle[good]

    def _check(self, theta: np.ndarray, speed: np.ndarray, torque: float) -> str:
        j, i, s = self.joint, self.index, self.settings
        q = theta[i] / j.gear_ratio
        if abs(q - self._start[i] / j.gear_ratio) > s.max_excursion:
            return f'link excursion {q - self._start[i] / j.gear_ratio:.4g} rad beyond ' \
                   f'max_excursion {s.max_excursion:g}'
        lo, hi = j.position_limits
        if not lo <= q <= hi:
            return f'link angle {q:.4g} rad outside the position limits [{lo:g}, {hi:g}]'
        if abs(speed[i]) > j.max_velocity * j.gear_ratio:
            return f'motor speed {speed[i]:.4g} rad/s above the limit'
        if abs(torque) > j.torque_limit:
            return f'commanded torque {torque:.4g} N m above the limit {j.torque_limit:g}'
        return ''

    def step(self, motor_angle) -> np.ndarray:
        """Torques for this tick from the encoder angles (all joints, config order)."""
        theta = np.asarray(motor_angle, dtype=float)
        if theta.shape != (self.n_joints,) or not np.all(np.isfinite(theta)):
            self.abort('encoder lost (missing or non-finite angle)')
            theta = np.where(np.isfinite(theta), theta, self._prev) if (
                self._prev is not None and theta.shape == (self.n_joints,)) else self._prev
            if theta is None:
                return np.zeros(self.n_joints)
        if self._ref is None:
            self._ref = theta.copy()
            self._start = theta.copy()
            self._prev = theta.copy()
            lo, hi = self.joint.position_limits
            q0, margin = theta[self.index] / self.joint.gear_ratio, self.settings.max_excursion
            if not lo + margin <= q0 <= hi - margin:
                self.abort(f'refused: start angle {q0:.4g} rad is closer than max_excursion '
                           f'{margin:g} rad to the position limits [{lo:g}, {hi:g}]: move the '
                           f'axis')
            self._drift_within_limits(theta)
        speed = (theta - self._prev) / self.period
        k = self.tick
        r = 0.0
        if not self.aborted and k < self.length:
            r = float(self.schedule_r[k])
            self._ref[self.index] += self.schedule_v[k] * self.period
            self._ref += self.schedule_held[k] * self.period
        g = self.gains
        tau = g.kp * (self._ref - theta) - g.kd * speed + self.offset
        tau[self.index] += r
        if not self.aborted:
            reason = self._check(theta, speed, float(tau[self.index]))
            if reason:
                self.abort(reason, theta)
                tau = g.kp * (self._ref - theta) - g.kd * speed + self.offset
        tau = np.clip(tau, -self.limit, self.limit)
        if k < self.length:
            rec = self.record
            rec.excitation.append(r if not self.aborted else 0.0)
            rec.torque.append(float(tau[self.index]))
            rec.motor_angle.append(float(theta[self.index]))
            rec.reference.append(float(self._ref[self.index]))
            rec.phase.append(int(self.schedule_phase[k]))
            rec.motor_angles.append(theta.copy())
            rec.torques.append(tau.copy())
        self._prev = theta
        self.tick += 1
        return tau

    def arrays(self) -> dict:
        """The record as arrays (for the estimator and the .npz)."""
        rec = self.record
        return {'excitation': np.array(rec.excitation), 'torque': np.array(rec.torque),
                'motor_angle': np.array(rec.motor_angle), 'reference': np.array(rec.reference),
                'phase': np.array(rec.phase, dtype=int), 'period': self.period,
                'motor_angles': np.array(rec.motor_angles).reshape(-1, self.n_joints),
                'torques': np.array(rec.torques).reshape(-1, self.n_joints),
                'joint_index': self.index,
                'samples_per_period': self.excitation.n, 'periods': self.settings.periods,
                'excitation_start': self.excitation_start, 'lines': self.excitation.lines,
                'gear_ratio': self.joint.gear_ratio,
                'blend_samples': max(1, round(self.settings.blend_s / self.period)),
                'hold_samples': max(1, round(self.settings.friction_hold_s / self.period)),
                'hold_drift': self.settings.hold_drift,
                'abort_reason': self.abort_reason}
