"""The controller node's logic, pure: trajectory handling, modes, gains, watchdog, sanitising.

The node only converts messages to arrays and calls :class:`Servo`; nothing here reads a
clock, logs or imports a message type. Time comes in two kinds, both passed in:

* **tick time** ``t_ns`` (int nanoseconds): the stamp of the encoder message. The drive
  cycle is the clock: one control step per encoder message, and every reference sample
  is taken at the tick's stamp (in lockstep that is ``/clock``; in real time the drive's
  sample time).
* **steady time** ``now_s`` (float seconds, monotonic wall clock) for the watchdog only.
  In lockstep ``/clock`` stops when the plant stops, so a staleness check on the node's
  (sim) clock would never fire; a steady clock keeps running whatever the time source.
  The timeout is ``watchdog_periods * period`` of steady time: in real time that is the
  number of missed drive cycles; in lockstep pick it larger than the slowest tick the
  machine can take (the bring-up uses 2 s), since sim time may run slower than real time.

Trajectory semantics (as joint_trajectory_controller users expect, see
:class:`TrajectoryHandler`): a new trajectory replaces the active one from the reference
state (position, velocity, acceleration) held at its start time, so the reference does
not jump unless the trajectory's first point is at ``time_from_start = 0`` (then that
point is taken, as in JTC); stamp 0 starts at the current tick; a future stamp lets the
active motion continue until then; a stamp before the current tick is rejected; without
a trajectory the reference holds still.

Modes map onto the batched controller exactly as the offline experiment's methods do
(``fj_control.core.methods.SETUPS``): ``robust`` is the experiment's ``robust_scheduled``
(k from the gain server's schedule, or the controller's own schedule until gains arrive)
and becomes the experiment's ``robust`` when ``robust_gain_override`` gives the exact
LMI gains. ``robust_ff`` needs the reference jerk, which a JointTrajectory does not carry:
it is the interpolating polynomial's (``TrajectorySampler.jerk``). For dense points of a
jerk-limited move this equals the planner's jerk except in the periods holding a phase
switch, so robust_ff through ROS is close to, not identical with, the offline run (sec.
4.1 when written: delay within 10 us, peak torque within 4 %; the settling time, a band
crossing, moves more); the other modes reproduce it bit for bit. A
mode change is accepted only while holding and re-initialises the loop there (the
modes differ in structure: robust_ff has its own observer and poles).

Load inertia: the gains carry each joint's inertia ratio; when it moves more than
``redesign_threshold`` (relative) from the ratio the joint's observer and feedback were
designed for, the joint is redesigned (``design_joint``, ~1 ms per distinct design,
cached) and swapped in bumplessly (estimated state kept, integrator rescaled so its
torque share is unchanged). The designs are computed off the tick (``prepare_gains``, in
the node's worker thread) into the cache, so ``set_gains`` on the tick's thread only
swaps. Ratios outside a joint's ``inertia_range`` are rejected, and any exception of a
redesign becomes a rejection that changes nothing.

Hostile input (docs/safety.md): an encoder reading outside the joint limits plus a margin,
or one that jumped further than the velocity limit allows, trips the fault in the same
tick; a stamp from the future (against the node's clock) is dropped; ``reset`` refuses a
hold position outside the limits. Trajectories arrive as a ``PreparedTrajectory`` (built
off the tick by :func:`prepare_points`), so activation is O(1).

Two jobs, two modules beside this one: the trajectory bookkeeping (accepting, holding and
switching plans) is :mod:`fj_control.core.trajectory_handler`; the settings, gain updates and
schedules are :mod:`fj_control.core.servo_settings`. This module is the per-tick step
(:class:`Servo`, :class:`Watchdog`, :func:`sanitise_torque`) and re-exports their names.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from fj_control.core.joint_controller import JointController, JointDesign, design_joint
from fj_control.core.params import JointParams, RobotConfig
from fj_control.core.servo_settings import (  # noqa: F401  (the settings' names, re-exported)
    GAIN_TABLE_FIELDS, MODES, SCHEDULE_SET_FORMAT, GainUpdate, ScheduleSet, ServoSettings,
    _anonymous, ff_controller, inertia_to_ratio, per_joint, validate_per_joint, validate_settings)
from fj_control.core.trajectory import TrajectoryPoints
from fj_control.core.trajectory_handler import (  # noqa: F401  (re-exported)
    NS_PER_S, ReferenceSample, TrajectoryHandler, prepare_points)

STATE_COLUMNS = ('reference', 'reference_velocity', 'modified_reference', 'link_angle_estimate',
                 'link_velocity_estimate', 's', 'torque')


class Watchdog:
    """Encoder staleness on steady time: ``waiting`` -> ``running`` -> ``fault`` -> (reset).

    ``feed(now)`` on every good encoder message; ``check(now)`` from a periodic timer
    returns True when it trips (no feed for more than ``timeout`` s while running).
    ``trip(reason)`` enters the fault from elsewhere (e.g. a non-finite torque). The
    fault is latched: only ``reset(now)`` leaves it, and only when encoders are fresh
    again (fed within ``timeout`` of ``now``); it returns '' or why it refused.
    """

    WAITING, RUNNING, FAULT = 'waiting', 'running', 'fault'

    def __init__(self, timeout: float):
        self.timeout = float(timeout)
        self.state = self.WAITING
        self.reason = ''
        self.last_feed: float | None = None
        self.trips = 0

    def feed(self, now: float) -> None:
        self.last_feed = float(now)
        if self.state == self.WAITING:
            self.state = self.RUNNING

    def check(self, now: float) -> bool:
        if self.state != self.RUNNING or self.last_feed is None:
            return False
        silent = float(now) - self.last_feed
        if silent > self.timeout:
            self.trip(f'no encoder message for {silent:.3f} s (timeout {self.timeout:.3f} s)')
            return True
        return False

    def trip(self, reason: str) -> None:
        if self.state != self.FAULT:
            self.trips += 1
        self.state, self.reason = self.FAULT, reason

    def reset(self, now: float, last_seen: float | None = None) -> str:
        """Leave the fault if encoders arrived within ``timeout`` (``last_seen``: the last
        well-formed message even if not fed, e.g. a restarted plant's older stamps)."""
        seen = self.last_feed if last_seen is None else last_seen
        if seen is None:
            return 'no encoder message received yet'
        silent = float(now) - seen
        if silent > self.timeout:
            return f'encoder messages still stale (last {silent:.3f} s ago)'
        self.last_feed = max(seen, self.last_feed or seen)
        self.state, self.reason = self.RUNNING, ''
        return ''


def _all_finite(values: np.ndarray) -> bool:
    """``np.isfinite(values).all()``, cheaper: a finite sum settles it (an overflow checks)."""
    return math.isfinite(values.sum()) or bool(np.isfinite(values).all())


def sanitise_torque(torque, limit) -> tuple[np.ndarray, np.ndarray]:
    """``(torque, bad)``: non-finite entries zeroed (``bad`` marks them), clipped to +-limit."""
    torque = np.asarray(torque, dtype=float)
    if math.isfinite(torque.sum()):     # a finite sum: every entry is finite (the usual case)
        bad = np.zeros(torque.shape, dtype=bool)
    else:
        bad = ~np.isfinite(torque)
        torque = np.where(bad, 0.0, torque)
    return np.minimum(np.maximum(torque, -limit), limit), bad   # np.clip, without its overhead


@dataclass(frozen=True)
class TickOutput:
    """What one encoder message produced: torques (N,) and the state table (N, 7)."""

    stamp_ns: int
    torque: np.ndarray
    state: np.ndarray
    repeated: bool = False      # same stamp as the previous tick: the previous answer again


class Servo:
    """N joints' observer + feedback + modification, driven by encoder ticks.

    Parameters
    ----------
    robot : the joints (nominal) and the controller design.
    settings : live settings (mode, slopes, override, thresholds); validated.
    schedules : the controller's own gain schedules (fallback until the gain server
        speaks); built on first need if not given.
    transport_delay : periods between a tick and the drive applying its torque (0, or 1 for
        CiA 402 CST over CAN, where the torque of SYNC k acts from SYNC k + 1). With 1 the
        controller predicts its state to that time (``JointController`` transport delay)
        and the reference is sampled one period after the tick's stamp (so the state
        table's reference columns are those of ``t + T``, its estimates those of ``t``). A
        trajectory stamped between the last tick and that time starts at it.
    gravity : optional ``fj_control.core.gravity.GravityFeedforward``: each tick passes its
        ``g(q_d)/r`` as the controller's ``torque_offset`` (inside the torque limit; the
        observer sees the torque net of it) and hands the controller the
        deflection-compensated reference; the hold position at start and
        after a reset is the link angle whose compensated reference is the motor angle.
    """

    def __init__(self, robot: RobotConfig, settings: ServoSettings | None = None,
                 schedules: ScheduleSet | None = None, gravity=None, transport_delay: int = 0):
        self.robot = robot
        self.joints = robot.joints
        self.names = robot.names
        self.n = len(self.joints)
        self.period = robot.controller.period
        self.period_ns = round(self.period * NS_PER_S)
        settings = settings or ServoSettings.from_controller(robot.controller)
        reason = validate_settings(settings, self.n)
        if reason:
            raise ValueError(reason)
        if transport_delay not in (0, 1):
            raise ValueError(f'transport_delay must be 0 or 1 periods, got {transport_delay!r}')
        self.transport_delay = int(transport_delay)
        self.settings = settings
        self.r = np.array([j.gear_ratio for j in self.joints])
        self.limit = np.array([j.torque_limit for j in self.joints])
        self.position_limits = np.array([j.position_limits for j in self.joints], dtype=float)
        self.inertia_range = np.array([j.inertia_range for j in self.joints], dtype=float)
        self._max_velocity = np.array([j.max_velocity for j in self.joints])
        self._counts = 4.0 * np.array([j.encoder_step for j in self.joints])
        self._bounds: tuple | None = None     # _plausibility_bounds for one settings object
        self._design_cache: dict[tuple, JointDesign] = {}
        self.design_ratio = np.ones(self.n)
        self.controller = self._new_controller(self.design_ratio, settings.mode)
        self.reference = TrajectoryHandler(self.n)
        self.watchdog = Watchdog(settings.watchdog_periods * self.period)
        self.gains: GainUpdate | None = None
        self.schedules = schedules
        self.gravity = gravity
        self.gain_source = 'none'
        self.measured: np.ndarray | None = None
        self._received: tuple[float, np.ndarray] | None = None   # steady time, angle
        self.last_stamp_ns: int | None = None
        self._last: TickOutput | None = None
        self.counters = dict(ticks=0, dropped=0, stale=0, repeated=0, future_stamps=0,
                             implausible_encoders=0, redesigns=0, rejected_trajectories=0,
                             rejected_gains=0, rejected_resets=0)
        self._ensure_schedules(settings)
        self._apply_mode()

    # --- designs and gains ---------------------------------------------------------------

    def _design(self, joint: JointParams, ratio: float, disturbance: bool) -> JointDesign:
        assumed = joint.at_inertia(float(ratio))
        key = (_anonymous(assumed), disturbance)
        if key not in self._design_cache:
            design = ff_controller(self.robot.controller) if disturbance else self.robot.controller
            self._design_cache[key] = design_joint(assumed, design, disturbance=disturbance)
        return self._design_cache[key]

    def _new_controller(self, ratio, mode: str) -> JointController:
        """A controller designed at ``ratio`` (N,) for ``mode``, at rest at zero.

        As ``experiment.build_controller``: robust_ff is designed with
        ``ff_controller(...)`` and estimates the torque disturbance.
        """
        disturbance = bool(MODES[mode].feedforward)
        designs = [self._design(j, rho, disturbance) for j, rho in zip(self.joints, ratio)]
        return JointController(designs, np.zeros(self.n), np.zeros(self.n),
                               transport_delay=self.transport_delay)

    def _needs_schedule(self, settings: ServoSettings) -> str | None:
        setup = MODES[settings.mode]
        if setup.gain == 'none' or settings.robust_gain_override:
            return None
        return setup.gain

    def _ensure_schedules(self, settings: ServoSettings) -> None:
        if self.schedules is None and self._needs_schedule(settings) is not None:
            self.schedules = ScheduleSet.build(self.robot)

    def robust_gains(self) -> np.ndarray:
        """The k in force per joint for the current mode (0 for non-robust modes)."""
        s = self.settings
        setup = MODES[s.mode]
        if setup.gain == 'none':
            self.gain_source = 'none'
            return np.zeros(self.n)
        if s.robust_gain_override:
            self.gain_source = 'override'
            return per_joint(s.robust_gain_override, self.n, 0.0, 'robust_gain_override')
        g = self.gains
        if g is not None and setup.gain == 'scheduled':
            self.gain_source = 'gain_server'
            return g.robust_gain_k.copy()
        if g is not None and setup.gain == 'scheduled_ff' and g.robust_gain_k_ff is not None:
            self.gain_source = 'gain_server'
            return g.robust_gain_k_ff.copy()
        self.gain_source = 'own_schedule'
        table = self.schedules.robust if setup.gain == 'scheduled' else self.schedules.robust_ff
        ratio = self.design_ratio if g is None else g.inertia_ratio
        return np.array([float(table[name].gain(float(rho)))
                         for name, rho in zip(self.names, ratio)])

    def _apply_mode(self) -> None:
        s, c = self.settings, self.controller
        setup = MODES[s.mode]
        c.modification = np.full(self.n, setup.modification)
        c.feedforward = np.full(self.n, setup.feedforward)
        c.slope = np.full(self.n, float(getattr(s, setup.slope_field)))
        c.set_robust_gain(self.robust_gains())

    def _redesign(self, ratio: np.ndarray) -> None:
        old = self.controller
        new = self._new_controller(ratio, self.settings.mode)
        k_old, k_new = old.k[:, 0], new.k[:, 0]
        scale = np.divide(k_old, k_new, out=np.ones(self.n), where=k_new != 0)
        new.x_hat, new.torque, new.pending = old.x_hat.copy(), old.torque.copy(), old.pending.copy()
        new.iota = old.iota * scale          # same integral torque: bumpless
        new.theta_m0 = old.theta_m0.copy()
        new.theta_f, new.s = old.theta_f.copy(), old.s.copy()
        new.fault = old.fault.copy()
        new.slope = old.slope.copy()
        self.controller = new
        self.design_ratio = np.asarray(ratio, dtype=float).copy()
        self.counters['redesigns'] += 1

    def check_gains(self, update: GainUpdate) -> str:
        """'' if ``update`` may be applied, else why not; never raises (pure, any thread).

        Every array must be N finite values, gains >= 0, and each inertia ratio inside its
        joint's ``inertia_range`` (inclusive): a ratio outside is rejected, not clamped
        (the gain server or the pose estimate is wrong; designing for it would be a guess).
        """
        try:
            arrays = {'inertia_ratio': update.inertia_ratio,
                      'robust_gain_k': update.robust_gain_k}
            if update.robust_gain_k_ff is not None:
                arrays['robust_gain_k_ff'] = update.robust_gain_k_ff
            for label, values in arrays.items():
                values = np.asarray(values, dtype=float)
                if values.shape != (self.n,) or not np.all(np.isfinite(values)):
                    return f'{label} must be {self.n} finite values, got {values!r}'
                if np.any(values < 0):
                    return f'{label} must be >= 0, got {values!r}'
            ratio = np.asarray(update.inertia_ratio, dtype=float)
            low, high = self.inertia_range[:, 0], self.inertia_range[:, 1]
            outside = (ratio < low) | (ratio > high)
            if outside.any():
                i = int(np.argmax(outside))
                return (f'inertia_ratio {ratio[i]:.6g} of joint {self.names[i]} outside its '
                        f'inertia_range [{low[i]:g}, {high[i]:g}]')
        except Exception as exc:  # noqa: BLE001 - a malformed update is a rejection
            return f'malformed gains: {type(exc).__name__}: {exc}'
        return ''

    def prepare_gains(self, update: GainUpdate) -> str:
        """Check ``update`` and design, off the tick, every joint :meth:`set_gains` will
        redesign (into the design cache, so the swap on the tick is cheap); '' or why not.
        Catches every exception of the design (it becomes the reason)."""
        reason = self.check_gains(update)
        if reason:
            return reason
        disturbance = bool(MODES[self.settings.mode].feedforward)
        try:
            for joint, rho in zip(self.joints, np.asarray(update.inertia_ratio, dtype=float)):
                self._design(joint, float(rho), disturbance)
        except Exception as exc:  # noqa: BLE001 - e.g. pole placement failing
            return f'redesign failed: {type(exc).__name__}: {exc}'
        return ''

    def set_gains(self, update: GainUpdate) -> str:
        """Take gains from the gain server; redesign joints whose ratio moved; '' or why not.

        A rejected update (see :meth:`check_gains`, or any exception of the redesign)
        changes nothing and is counted.
        """
        reason = self.check_gains(update)
        if not reason:
            ratio = np.array(update.inertia_ratio, dtype=float)
            gains = GainUpdate(ratio, np.array(update.robust_gain_k, dtype=float),
                               None if update.robust_gain_k_ff is None
                               else np.array(update.robust_gain_k_ff, dtype=float))
            moved = np.abs(ratio / self.design_ratio - 1.0) > self.settings.redesign_threshold
            old = (self.gains, self.controller, self.design_ratio, self.counters['redesigns'])
            try:
                self.gains = gains
                if moved.any():
                    self._redesign(np.where(moved, ratio, self.design_ratio))
                self._apply_mode()
            except Exception as exc:  # noqa: BLE001 - all or nothing
                self.gains, self.controller, self.design_ratio, self.counters['redesigns'] = old
                self._apply_mode()
                reason = f'redesign failed: {type(exc).__name__}: {exc}'
        if reason:
            self.counters['rejected_gains'] += 1
        return reason

    def _prepare(self, changes: Mapping[str, Any]) -> tuple[ServoSettings | None, str]:
        try:
            new = dataclasses.replace(self.settings, **changes)
        except TypeError as exc:
            return None, str(exc)
        if 'robust_gain_override' in changes:
            new = dataclasses.replace(new, robust_gain_override=tuple(
                float(v) for v in new.robust_gain_override))
        reason = validate_settings(new, self.n)
        if reason:
            return None, reason
        if new.mode != self.settings.mode and not self.reference.holding:
            return None, (f'mode can change only while holding; a trajectory is '
                          f'{"active" if self.reference.active else "pending"}')
        try:
            self._ensure_schedules(new)
        except Exception as exc:  # noqa: BLE001 - a failed LMI must not half-apply
            return None, f'cannot build the gain schedule for mode {new.mode!r}: {exc}'
        return new, ''

    def check_settings(self, **changes) -> str:
        """'' if :meth:`update_settings` would accept ``changes`` now, else the reason."""
        return self._prepare(changes)[1]

    def update_settings(self, **changes) -> str:
        """Change live settings atomically: all of ``changes`` or none; '' or the reason.

        A mode change is accepted only while holding (no active or pending trajectory)
        and re-initialises the controller at the measured position (the mode changes
        the loop's structure; the hold makes the switch bumpless).
        """
        new, reason = self._prepare(changes)
        if reason:
            return reason
        mode_changed = new.mode != self.settings.mode
        self.settings = new
        self.watchdog.timeout = new.watchdog_periods * self.period
        if mode_changed:   # robust_ff has its own observer (disturbance estimate)
            self.controller = self._new_controller(self.design_ratio, new.mode)
            if self.measured is not None:
                self.controller.reset(self.measured)
        self._apply_mode()
        return ''

    # --- commands ----------------------------------------------------------------------

    def submit(self, points: TrajectoryPoints, start_ns: int = 0) -> str:
        """Queue a trajectory (joints in configured order); '' or why it was rejected.

        With a transport delay the reference runs one period ahead of the tick stamps: a
        start stamp from the last tick on, but before the reference time, starts there.
        """
        ahead = self.reference.last_tick_ns
        if (self.transport_delay and start_ns and ahead is not None
                and self.last_stamp_ns is not None):
            if start_ns < self.last_stamp_ns:
                self.counters['rejected_trajectories'] += 1
                return (f'start stamp {start_ns / NS_PER_S:.9f} s is before the current time '
                        f'{self.last_stamp_ns / NS_PER_S:.9f} s (use 0 to start now)')
            start_ns = max(int(start_ns), ahead)
        reason = self.reference.submit(points, start_ns)
        if reason:
            self.counters['rejected_trajectories'] += 1
        return reason

    def reject(self) -> None:
        """Count a trajectory the node rejected before it got here (parse/limit checks)."""
        self.counters['rejected_trajectories'] += 1

    def reset(self, now: float) -> tuple[bool, str]:
        """The reset service: leave a fault and hold at the measured position.

        Needs a well-formed encoder message within the watchdog timeout whose hold position
        lies inside the joint limits (else refused, counted, nothing changes). The tick time
        base restarts too, so a restarted plant (stamps from 0 again) is followed.
        """
        if self._received is None:
            return False, 'no encoder message received yet'
        seen, angle = self._received
        hold = self._hold_position(angle)
        low, high = self.position_limits[:, 0], self.position_limits[:, 1]
        outside = ~((hold >= low) & (hold <= high))
        if outside.any():
            i = int(np.argmax(outside))
            reason = (f'hold position {hold[i]:.6g} rad of joint {self.names[i]} outside its '
                      f'limits [{low[i]:g}, {high[i]:g}]')
        else:
            reason = self.watchdog.reset(now, seen)
        if reason:
            self.counters['rejected_resets'] += 1
            return False, reason
        self.measured = angle.copy()
        self.controller.reset(self.measured)
        self.controller.fault[:] = False
        self.reference.reset(hold)
        self.reference.last_tick_ns = None
        self.last_stamp_ns = None
        self._last = None
        return True, f'holding at {np.round(hold, 6).tolist()} rad'

    def _hold_position(self, motor_angle: np.ndarray) -> np.ndarray:
        """Link angle to hold at, from the motor angle: ``th_m / r``, or with gravity the
        ``q`` with ``q + g(q)/K = th_m / r`` (so the held reference is where the motor is)."""
        if self.gravity is None:
            return motor_angle / self.r
        return self.gravity.link_from_motor(motor_angle / self.r)

    def check_watchdog(self, now: float) -> bool:
        """Periodic staleness check; True when the watchdog just tripped."""
        return self.watchdog.check(now)

    @property
    def faulted(self) -> bool:
        return self.watchdog.state == Watchdog.FAULT

    def zero_output(self, stamp_ns: int) -> TickOutput:
        """The fault answer: zero torque, the state table with the last estimates."""
        state = self._state(np.zeros(self.n), None)
        return TickOutput(int(stamp_ns), np.zeros(self.n), state)

    # --- the tick ---------------------------------------------------------------------

    def _state(self, torque: np.ndarray, ref: ReferenceSample | None) -> np.ndarray:
        c = self.controller
        if ref is None:
            hold = self.reference.hold_position
            position = hold if hold is not None else c.link_angle
            velocity = np.zeros(self.n)
        else:
            position, velocity = ref.position, ref.velocity
        columns = (position, velocity, c.theta_f, c.link_angle, c.link_velocity, c.s, torque)
        state = np.empty((self.n, len(columns)))     # as np.column_stack, with less overhead
        for i, column in enumerate(columns):
            state[:, i] = column
        return state

    def _implausible(self, angle: np.ndarray, stamp_ns: int, last: int | None) -> str:
        """Why the sample ``angle`` cannot be a real encoder reading, or ''.

        Outside the joint's ``position_limits`` widened by ``encoder_limit_margin`` (link
        side, ``angle / r``), or moved since the last tick further than
        ``encoder_velocity_margin * max_velocity * dt`` (link side, ``dt`` the stamp
        difference) plus four encoder counts.
        """
        low, high, rate = self._plausibility_bounds()
        link = angle / self.r
        outside = ~((link >= low) & (link <= high))
        if outside.any():
            i = int(np.argmax(outside))
            return (f'encoder of joint {self.names[i]} reads {link[i]:.6g} rad (link side), '
                    f'outside its limits [{low[i]:g}, {high[i]:g}] incl. the margin')
        if last is not None and self.measured is not None:
            dt = (stamp_ns - last) / NS_PER_S
            allowed = rate * dt + self._counts
            jump = np.abs(angle - self.measured)
            over = jump > allowed
            if over.any():
                i = int(np.argmax(over))
                return (f'encoder of joint {self.names[i]} jumped {jump[i] / self.r[i]:.6g} rad '
                        f'(link side) in {dt:.6f} s, more than the velocity limit allows '
                        f'({allowed[i] / self.r[i]:.6g} rad)')
        return ''

    def _plausibility_bounds(self) -> tuple:
        """``(low, high, rate)`` of :meth:`_implausible` for the current settings, computed
        once per settings object: ``low/high = position_limits -/+ encoder_limit_margin``,
        ``rate = encoder_velocity_margin * max_velocity * r`` (the same products in the same
        order as per tick before, so the same bits)."""
        s = self.settings
        bounds = self._bounds
        if bounds is None or bounds[0] is not s:
            bounds = self._bounds = (
                s, self.position_limits[:, 0] - s.encoder_limit_margin,
                self.position_limits[:, 1] + s.encoder_limit_margin,
                s.encoder_velocity_margin * self._max_velocity * self.r)
        return bounds[1:]

    def _control_step(self, angle: np.ndarray, ref: ReferenceSample, ref_ns: int) -> np.ndarray:
        """The controller's torque (N,) for the encoder ``angle`` and the reference ``ref``
        sampled at ``ref_ns`` (``core.coupled_servo`` replaces this)."""
        if self.gravity is None:
            return self.controller.step(angle, ref.position, ref.velocity, ref.acceleration,
                                        ref.jerk)
        # as experiments.path's gravity='drive': the total is limited, and the observer and
        # anti-windup see the controller's share of what was applied
        g = self.gravity.reference(ref.position, ref.velocity, ref.acceleration, ref.jerk)
        return self.controller.step(angle, g.position, g.velocity, g.acceleration, g.jerk,
                                    torque_offset=g.torque)

    def on_encoder(self, stamp_ns: int, motor_angle, now: float,
                   clock_ns: int | None = None) -> tuple[TickOutput | None, str]:
        """One control step for the encoder sample ``motor_angle`` (N,) stamped ``stamp_ns``.

        Returns ``(output, '')``, or ``(None, reason)`` for a dropped message (non-finite or
        wrong shape, older than the last tick, or stamped more than
        ``future_stamp_tolerance`` after ``clock_ns``, the node's clock, when given: such a
        stamp never becomes the last tick). A repeated stamp returns the previous answer
        (lockstep resend) without stepping. An implausible sample (:meth:`_implausible`)
        trips the fault. In the fault state the answer is zero torque. The torque is never
        NaN and never beyond the limit.
        """
        stamp_ns = int(stamp_ns)
        angle = np.asarray(motor_angle, dtype=float)
        if angle.shape != (self.n,) or not _all_finite(angle):
            self.counters['dropped'] += 1
            return None, f'encoder sample must be {self.n} finite angles, got {angle!r}'
        if clock_ns is not None and \
                stamp_ns - clock_ns > self.settings.future_stamp_tolerance * NS_PER_S:
            self.counters['future_stamps'] += 1
            return None, (f'encoder stamp {stamp_ns / NS_PER_S:.9f} s is '
                          f'{(stamp_ns - clock_ns) / NS_PER_S:.3f} s ahead of the clock '
                          f'(tolerance {self.settings.future_stamp_tolerance:g} s)')
        self._received = (float(now), angle.copy())
        last = self.last_stamp_ns
        if last is not None and stamp_ns < last:
            self.counters['stale'] += 1
            return None, f'encoder stamp {stamp_ns} ns is older than the last tick {last} ns'
        self.watchdog.feed(now)
        if last is not None and stamp_ns == last and self._last is not None:
            self.counters['repeated'] += 1
            return dataclasses.replace(self._last, repeated=True), ''
        if not self.faulted:
            reason = self._implausible(angle, stamp_ns, last)
            if reason:
                self.counters['implausible_encoders'] += 1
                self.watchdog.trip(reason)
        if self.faulted:
            self.measured = angle.copy()
            self.last_stamp_ns = stamp_ns
            self.counters['ticks'] += 1
            self._last = self.zero_output(stamp_ns)
            return self._last, ''
        if self.measured is None:          # first tick: start at rest, hold here
            self.controller.reset(angle)
            self.reference.reset(self._hold_position(angle), keep_pending=True)
        self.measured = angle.copy()
        self.last_stamp_ns = stamp_ns
        self.counters['ticks'] += 1
        # the reference at the time this tick's torque acts
        ref_ns = stamp_ns + self.transport_delay * self.period_ns
        ref = self.reference.sample(ref_ns)
        raw = self._control_step(angle, ref, ref_ns)
        torque, bad = sanitise_torque(raw, self.limit)
        if bad.any() or self.controller.fault.any():
            joints = [self.names[i] for i in np.flatnonzero(bad | self.controller.fault)]
            self.watchdog.trip(f'non-finite controller output for joints {joints}')
            torque = np.zeros(self.n)
        out = TickOutput(stamp_ns, torque, self._state(torque, ref))
        self._last = out
        return out, ''
