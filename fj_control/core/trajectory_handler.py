"""Trajectory bookkeeping of the controller, pure: which plan is active, which one is pending,
holding; the reference sampled at a tick (integer-ns tick time, see :mod:`.servo`).

Semantics as joint_trajectory_controller users expect (:class:`TrajectoryHandler`): a new
trajectory replaces the active one from the reference state held at its start time; stamp 0
starts at the current tick, a future stamp lets the active motion run until then, a past stamp
is rejected; without a trajectory the reference holds still. :func:`prepare_points` does the
O(points) work off the tick, so activation is O(1).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from fj_control.core.trajectory import (PreparedTrajectory, TrajectoryError, TrajectoryPoints,
                                        TrajectorySampler)

NS_PER_S = 1_000_000_000


# ------------------------------------------------------------------ reference ---

class ReferenceSample(NamedTuple):
    """Link reference at one tick, each (N,)."""

    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    jerk: np.ndarray


@dataclass(frozen=True)
class _Pending:
    plan: PreparedTrajectory
    start_ns: int | None      # None: start at the next tick


def prepare_points(points: TrajectoryPoints, n: int,
                   assumed_start=None) -> tuple[PreparedTrajectory | None, str]:
    """``(plan, '')`` or ``(None, reason)``: the O(points) work on a trajectory, off the tick.

    Validates ``points`` for ``n`` joints and builds the :class:`PreparedTrajectory`;
    ``assumed_start`` (position, velocity) is the start state the clamped spline is solved
    for (see ``TrajectoryHandler.predict_start``). Never raises on bad points.
    """
    try:
        if points.positions.ndim == 2 and points.positions.shape[1] != n:
            return None, (f'trajectory has {points.positions.shape[1]} joints, '
                          f'controller has {n}')
        position, velocity = assumed_start if assumed_start is not None else (None, None)
        return PreparedTrajectory(points, position, velocity), ''
    except (TrajectoryError, ValueError, TypeError) as exc:
        return None, str(exc)


class TrajectoryHandler:
    """Active trajectory, one pending (future) trajectory, and hold; on integer-ns tick time.

    Each trajectory samples on its own time origin (its start stamp): the sampler is
    built with ``start_time = 0`` and sampled at ``(t_ns - start_ns) / 1e9``, which for
    ticks on the points' grid is bit-identical to the points' own times, so dense points
    are reproduced exactly.

    Boundary cases:

    * before :meth:`reset` no position is known: :meth:`sample` raises;
    * :meth:`submit` with ``start_ns == 0``: start at the last tick (the reference state
      given there is the start state); before any tick, at the first tick;
    * ``start_ns`` before the last tick: rejected (the state there is gone);
    * a later submit replaces a pending one; at the first tick ``t >= start`` the pending
      trajectory becomes active, starting from the previous source's state *at its start
      time* (the active trajectory, or the hold with zero velocity and acceleration);
    * from the trajectory's last point on: hold its last position, no trajectory active.
    """

    def __init__(self, n: int):
        self.n = int(n)
        self._hold: np.ndarray | None = None
        self._active: TrajectorySampler | None = None
        self._active_start_ns = 0
        self._pending: _Pending | None = None
        self.last_tick_ns: int | None = None
        self.activation_errors: list[str] = []
        self.replaced = 0           # pending trajectories overwritten by a later one
        self.rebased = 0            # splines whose first segment was re-joined at activation

    # --- state ------------------------------------------------------------------------

    @property
    def holding(self) -> bool:
        """True when no trajectory is active or pending."""
        return self._active is None and self._pending is None

    @property
    def active(self) -> bool:
        return self._active is not None

    @property
    def pending(self) -> bool:
        return self._pending is not None

    @property
    def sampler(self) -> TrajectorySampler | None:
        """The active trajectory's sampler (its own time origin), or None."""
        return self._active

    @property
    def hold_position(self) -> np.ndarray | None:
        return None if self._hold is None else self._hold.copy()

    @property
    def end_ns(self) -> int | None:
        """Tick time at which the active trajectory ends (None when none is active)."""
        if self._active is None:
            return None
        return self._active_start_ns + round(self._active.end_time * NS_PER_S)

    def reset(self, position, keep_pending: bool = False) -> None:
        """Hold ``position`` (N,), dropping the active trajectory and (unless ``keep_pending``,
        used at the first tick) a pending one."""
        position = np.array(position, dtype=float)
        if position.shape != (self.n,) or not np.all(np.isfinite(position)):
            raise ValueError(f'hold position must be {self.n} finite values, got {position!r}')
        self._hold = position
        self._active = None
        if not keep_pending:
            self._pending = None

    # --- commands -----------------------------------------------------------------------

    def predict_start(self, start_ns: int = 0) -> tuple[np.ndarray, np.ndarray,
                                                         np.ndarray] | None:
        """The (position, velocity, acceleration) a trajectory submitted now for ``start_ns``
        would start from, as far as known now (None before the first tick). Safe to call
        from another thread: it reads a snapshot of immutable objects. Exact while holding,
        and for a future ``start_ns`` over the active trajectory unless that one is
        replaced first.
        """
        active, origin, hold = self._active, self._active_start_ns, self._hold
        tick = self.last_tick_ns
        if hold is None:
            return None
        start = int(start_ns) or tick
        if active is not None and start is not None:
            return active.sample((start - origin) / NS_PER_S)
        return hold.copy(), np.zeros(self.n), np.zeros(self.n)

    def submit(self, points: TrajectoryPoints | PreparedTrajectory, start_ns: int = 0) -> str:
        """Queue a trajectory to start at ``start_ns`` (0 = now); '' or why it was rejected.

        ``points`` is a :class:`PreparedTrajectory` (O(1) here: prepared off the tick by
        :func:`prepare_points`) or :class:`TrajectoryPoints` (prepared here, O(points)).
        A rejected trajectory changes nothing.
        """
        if isinstance(points, PreparedTrajectory):
            plan = points
            if plan.num_joints != self.n:
                return f'trajectory has {plan.num_joints} joints, controller has {self.n}'
        else:
            guess = self.predict_start(start_ns)
            plan, reason = prepare_points(points, self.n, None if guess is None else guess[:2])
            if reason:
                return reason
        start_ns = int(start_ns)
        if start_ns < 0:
            return f'start stamp must be >= 0, got {start_ns} ns'
        if start_ns == 0:
            start = self.last_tick_ns
        else:
            if self.last_tick_ns is not None and start_ns < self.last_tick_ns:
                return (f'start stamp {start_ns / NS_PER_S:.9f} s is before the current time '
                        f'{self.last_tick_ns / NS_PER_S:.9f} s (use 0 to start now)')
            start = start_ns
        if self._pending is not None:
            self.replaced += 1
        self._pending = _Pending(plan, start)
        return ''

    def _state_at(self, t_ns: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if self._active is not None:
            return self._active.sample((t_ns - self._active_start_ns) / NS_PER_S)
        return self._hold.copy(), np.zeros(self.n), np.zeros(self.n)

    def sample(self, t_ns: int) -> ReferenceSample:
        """Reference at tick ``t_ns``; activates a due pending trajectory, ends a finished one."""
        if self._hold is None:
            raise RuntimeError('TrajectoryHandler.sample before reset(): no hold position')
        t_ns = int(t_ns)
        pending = self._pending
        if pending is not None:
            start = t_ns if pending.start_ns is None else pending.start_ns
            if t_ns >= start:
                self._pending = None
                p, v, a = self._state_at(start)
                try:    # O(1): the plan was prepared off the tick
                    self._active = TrajectorySampler.from_prepared(pending.plan, 0.0, p, v, a)
                    self._active_start_ns = start
                    self.rebased += self._active.rebased
                except TrajectoryError as exc:   # validated on submit; kept for safety
                    self.activation_errors.append(str(exc))
        self.last_tick_ns = t_ns
        if self._active is not None:
            tau = (t_ns - self._active_start_ns) / NS_PER_S
            if self._active.is_done(tau):
                self._hold = self._active.sample(tau)[0].copy()
                self._active = None
            else:
                p, v, a = self._active.sample(tau)
                return ReferenceSample(p, v, a, self._active.jerk(tau))
        zero = np.zeros(self.n)
        return ReferenceSample(self._hold.copy(), zero, zero.copy(), zero.copy())

    def snap(self, t_ns: int) -> np.ndarray:
        """Snap (N,) of the active trajectory at tick ``t_ns`` (its segment polynomial's fourth
        derivative, ``TrajectorySampler.snap``), zero while holding. Call after
        :meth:`sample` for the same tick (which activates and ends trajectories)."""
        if self._active is None:
            return np.zeros(self.n)
        return self._active.snap((int(t_ns) - self._active_start_ns) / NS_PER_S)


# ------------------------------------------------------------------- watchdog ---
