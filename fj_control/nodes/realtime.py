"""Real-time options for a 1 kHz process: GC off the hot path, SCHED_FIFO, mlockall, CPUs.

Each option is applied once at start-up (after the nodes are built, before spinning) and
reports what happened; one the system refuses (no ``CAP_SYS_NICE`` / ``RLIMIT_RTPRIO``
for ``SCHED_FIFO``, ``RLIMIT_MEMLOCK`` for ``mlockall``, a CPU outside the allowed set)
is logged as a warning naming the cause and leaves the process as it was::

    options = RealtimeOptions(gc_freeze=True, fifo_priority=80, lock_memory=True, cpus=(1,))
    outcome = apply_realtime(options, node.get_logger())   # {'gc_freeze': 'applied', ...}

* ``gc_freeze``: ``gc.collect()`` then ``gc.freeze()``: everything allocated during
  start-up (modules, nodes, designs) moves to the permanent generation, so later
  collections scan only what the loop allocates (short passes);
* ``gc_threshold0``: the generation-0 threshold (default 700 allocations; 0 disables
  automatic collection, then call :func:`collect_young` between ticks);
* ``fifo_priority``: ``sched_setscheduler(SCHED_FIFO, priority)`` (1..99; 0 = off);
* ``lock_memory``: ``mlockall(MCL_CURRENT | MCL_FUTURE)`` (no page faults in the loop);
* ``cpus``: ``sched_setaffinity`` to these CPUs (empty = off);
* ``switch_interval``: ``sys.setswitchinterval`` [s] (None = Python's 5 ms): how long
  another thread (the preparation worker, a kernel compile) may hold the GIL before the
  executor thread gets it back.

No rclpy here: ``logger`` is anything with ``info`` and ``warning`` (an rclpy logger or a
``logging.Logger``).
"""
from __future__ import annotations

import ctypes
import ctypes.util
import gc
import os
import sys
from dataclasses import dataclass
from typing import Protocol

MCL_CURRENT, MCL_FUTURE = 1, 2      # <sys/mman.h> on Linux
APPLIED, OFF = 'applied', 'off'


class Logger(Protocol):
    def info(self, message: str) -> object: ...
    def warning(self, message: str) -> object: ...


@dataclass(frozen=True)
class RealtimeOptions:
    """What to apply; the defaults change nothing."""

    gc_freeze: bool = False
    gc_threshold0: int | None = None
    fifo_priority: int = 0
    lock_memory: bool = False
    cpus: tuple[int, ...] = ()
    switch_interval: float | None = None

    def __post_init__(self):
        if self.switch_interval is not None and not (
                isinstance(self.switch_interval, (int, float))
                and 1e-6 <= self.switch_interval <= 1.0):
            raise ValueError(f'switch_interval must be 1e-6..1 s (None = off), got '
                             f'{self.switch_interval!r}')
        if not (isinstance(self.fifo_priority, int) and 0 <= self.fifo_priority <= 99):
            raise ValueError(f'fifo_priority must be an integer 0..99 (0 = off), '
                             f'got {self.fifo_priority!r}')
        if self.gc_threshold0 is not None and not (
                isinstance(self.gc_threshold0, int) and self.gc_threshold0 >= 0):
            raise ValueError(f'gc_threshold0 must be an integer >= 0, got {self.gc_threshold0!r}')
        if not all(isinstance(c, int) and c >= 0 for c in self.cpus):
            raise ValueError(f'cpus must be CPU numbers >= 0, got {self.cpus!r}')


def freeze_gc() -> int:
    """Collect, then move every live object to the permanent generation; returns how many."""
    gc.collect()
    gc.freeze()
    return gc.get_freeze_count()


def collect_young() -> int:
    """A generation-0 pass (for a loop that runs with automatic collection off)."""
    return gc.collect(0)


def set_fifo(priority: int) -> None:
    """``SCHED_FIFO`` at ``priority`` for this process; raises OSError if refused."""
    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))


def lock_memory() -> None:
    """``mlockall(MCL_CURRENT | MCL_FUTURE)``; raises OSError if refused."""
    libc = ctypes.CDLL(ctypes.util.find_library('c') or 'libc.so.6', use_errno=True)
    if libc.mlockall(MCL_CURRENT | MCL_FUTURE) != 0:
        errno = ctypes.get_errno()
        raise OSError(errno, os.strerror(errno))


def unlock_memory() -> None:
    """``munlockall()`` (undo :func:`lock_memory`)."""
    libc = ctypes.CDLL(ctypes.util.find_library('c') or 'libc.so.6', use_errno=True)
    libc.munlockall()


_HINTS = {
    'fifo_priority': 'needs CAP_SYS_NICE or an rtprio limit (ulimit -r, '
                     '/etc/security/limits.conf)',
    'lock_memory': 'needs CAP_IPC_LOCK or a memlock limit above the process size (ulimit -l)',
    'cpus': 'CPUs allowed here: {allowed}',
}


def apply_realtime(options: RealtimeOptions, logger: Logger) -> dict[str, str]:
    """Apply ``options``; returns per option ``'applied'``, ``'off'`` or ``'refused: ...'``.

    Every applied option is logged at info, every refusal as a warning with its cause and
    a hint; a refused option changes nothing and the others still apply.
    """
    outcome: dict[str, str] = {}

    def attempt(name: str, wanted: bool, action, detail: str) -> None:
        if not wanted:
            outcome[name] = OFF
            return
        try:
            action()
        except (OSError, ValueError) as exc:
            hint = _HINTS.get(name, '').format(allowed=sorted(os.sched_getaffinity(0)))
            outcome[name] = f'refused: {exc}'
            logger.warning(f'real-time option {name} ({detail}) refused by the system: {exc}'
                           + (f'; {hint}' if hint else ''))
            return
        outcome[name] = APPLIED
        logger.info(f'real-time option {name} applied ({detail})')

    if options.gc_threshold0 is not None:
        _, g1, g2 = gc.get_threshold()
        attempt('gc_threshold0', True, lambda: gc.set_threshold(options.gc_threshold0, g1, g2),
                f'generation-0 threshold {options.gc_threshold0}')
    else:
        outcome['gc_threshold0'] = OFF
    attempt('gc_freeze', options.gc_freeze, freeze_gc, 'start-up objects frozen')
    attempt('switch_interval', options.switch_interval is not None,
            lambda: sys.setswitchinterval(options.switch_interval),
            f'sys.setswitchinterval({options.switch_interval})')
    attempt('fifo_priority', options.fifo_priority > 0,
            lambda: set_fifo(options.fifo_priority), f'SCHED_FIFO {options.fifo_priority}')
    attempt('lock_memory', options.lock_memory, lock_memory, 'mlockall current and future')
    attempt('cpus', bool(options.cpus), lambda: os.sched_setaffinity(0, set(options.cpus)),
            f'CPUs {sorted(options.cpus)}')
    return outcome
