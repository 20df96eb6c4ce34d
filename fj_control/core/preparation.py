"""Message work off the control tick: a worker thread that prepares trajectories and gains.

The control tick (encoder in -> torque out) must never wait for message work: decoding
a large trajectory, validating it, preparing its segments (``PreparedTrajectory``) and
designing new gains are O(message) and run here, in one daemon thread. Finished results
go into a queue that the owner drains on its own thread (the node's executor: after a
tick, or from a timer; ``notify`` is called too) and applies in O(1) (``Servo.submit`` of
a prepared plan, ``Servo.set_gains`` with the designs already cached). No lock is held
while work is done; the hand-over is a ``collections.deque`` (append / popleft are atomic
in CPython) and a condition variable that only the worker waits on.

* Trajectories are queued in arrival order, at most ``max_queue`` messages and
  ``max_queue_bytes`` bytes; a message that does not fit is dropped and counted.
* Gains are coalesced: only the newest message waits (an overwritten one is counted), and
  one is prepared at most every ``gains_interval`` seconds (monotonic), so a flood costs
  the tick nothing but the subscription callback.

Pure: threading and callables only, no rclpy; the node injects the preparation functions.
"""
from __future__ import annotations

import threading
import time
from collections import deque
from dataclasses import dataclass
from typing import Any, Callable

TRAJECTORY, GAINS = 'trajectory', 'gains'


@dataclass(frozen=True)
class Result:
    """One finished piece of work: ``kind`` (TRAJECTORY or GAINS), the prepared ``value``
    (None when rejected), the ``reason`` ('' when accepted) and its ``size`` [bytes]."""

    kind: str
    value: Any
    reason: str
    size: int = 0


class PreparationWorker:
    """A daemon thread running ``prepare_trajectory(message)`` and ``prepare_gains(message)``.

    Both callables return ``(value, reason)`` and must not raise (an exception is caught
    and becomes the reason anyway). ``notify()`` is called from the worker thread after
    each result (e.g. an rclpy guard condition's ``trigger``).
    """

    def __init__(self, prepare_trajectory: Callable[[Any], tuple], prepare_gains: Callable[
            [Any], tuple], notify: Callable[[], None], max_queue: int = 128,
            max_queue_bytes: int = 256 * 2 ** 20, gains_interval: float = 0.01):
        self._prepare = {TRAJECTORY: prepare_trajectory, GAINS: prepare_gains}
        self._notify = notify
        self.max_queue = int(max_queue)
        self.max_queue_bytes = int(max_queue_bytes)
        self.gains_interval = float(gains_interval)
        self._trajectories: deque = deque()
        self._queued_bytes = 0
        self._gains: Any = None
        self._last_gains = -float('inf')
        self._results: deque[Result] = deque()
        self._wake = threading.Condition()
        self._stop = False
        self._busy = False
        self.counters = dict(trajectories_queued=0, trajectories_dropped_queue_full=0,
                             gains_coalesced=0, prepared=0)
        self._thread = threading.Thread(target=self._run, name='fj-preparation', daemon=True)
        self._thread.start()

    # --- producer side (subscription callbacks) --------------------------------------

    def submit_trajectory(self, message, size: int) -> str:
        """Queue a trajectory message of ``size`` bytes; '' or why it was dropped."""
        with self._wake:
            if (len(self._trajectories) >= self.max_queue
                    or self._queued_bytes + size > self.max_queue_bytes):
                self.counters['trajectories_dropped_queue_full'] += 1
                return (f'preparation queue full ({len(self._trajectories)} messages, '
                        f'{self._queued_bytes} bytes queued)')
            self._trajectories.append((message, size))
            self._queued_bytes += size
            self.counters['trajectories_queued'] += 1
            self._wake.notify()
        return ''

    def submit_gains(self, message) -> None:
        """Hold ``message`` as the newest gains (overwriting, and counting, an older one)."""
        with self._wake:
            if self._gains is not None:
                self.counters['gains_coalesced'] += 1
            self._gains = message
            self._wake.notify()

    # --- consumer side (the owner's thread) ------------------------------------------

    def take(self) -> list[Result]:
        """Every finished result so far, oldest first (never blocks)."""
        out = []
        while self._results:
            out.append(self._results.popleft())
        return out

    @property
    def has_results(self) -> bool:
        """A finished result waits to be taken."""
        return bool(self._results)

    @property
    def idle(self) -> bool:
        """Nothing queued, nothing in work, no result waiting."""
        with self._wake:
            return (not self._trajectories and self._gains is None and not self._busy
                    and not self._results)

    def stop(self, timeout: float = 1.0) -> None:
        with self._wake:
            self._stop = True
            self._wake.notify()
        self._thread.join(timeout)

    # --- the thread -------------------------------------------------------------------

    def _next(self) -> tuple[str, Any, int] | None:
        """The next job, or None after stop (called with the condition held)."""
        while not self._stop:
            wait = None
            if self._gains is not None:
                due = self._last_gains + self.gains_interval - time.monotonic()
                if due <= 0:
                    message, self._gains = self._gains, None
                    self._last_gains = time.monotonic()
                    self._busy = True
                    return GAINS, message, 0
                wait = due
            if self._trajectories:
                message, size = self._trajectories.popleft()
                self._queued_bytes -= size
                self._busy = True
                return TRAJECTORY, message, size
            self._wake.wait(wait)
        return None

    def _run(self) -> None:
        while True:
            with self._wake:
                job = self._next()        # sets _busy with the job, under the lock
                if job is None:
                    return
            kind, message, size = job
            try:
                value, reason = self._prepare[kind](message)
            except Exception as exc:  # noqa: BLE001 - a bad message must not end the worker
                value, reason = None, f'preparation failed: {type(exc).__name__}: {exc}'
            with self._wake:
                self._results.append(Result(kind, value, reason, size))
                self.counters['prepared'] += 1
                self._busy = False
            try:
                self._notify()
            except Exception:  # noqa: BLE001 - the owner is shutting down
                pass
