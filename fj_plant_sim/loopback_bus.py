"""An in-process CAN channel for the simulated drives, cheaper than python-can's ``virtual``.

python-can's ``virtual`` interface deep-copies every frame once per receiver and queues it
through ``queue.Queue``; with six simulated drives on two channels that was ~40 % of the
CAN bridge's 1 kHz cycle in ``bench.can_loop`` (cProfile: ``copy.deepcopy``,
``queue.get``, ``BusABC.recv``'s log call). :class:`LoopbackChannel` hands the SAME
:class:`can.Message` object to every other endpoint's ``collections.deque``: frames are
treated as immutable here (nothing in the bridge, the drives or the tap writes to a
received frame), and no timestamp is stamped on them.

Semantics kept from ``virtual``: a frame reaches every endpoint of the channel but the
sender, in the order sent; ``recv(timeout)`` waits up to ``timeout`` s (None: forever) for
a frame sent from another thread; a shut-down endpoint raises
:class:`can.CanOperationError` on ``send`` and receives nothing more. Filters, if set,
go through python-can's own :meth:`can.BusABC.recv`.
"""
from __future__ import annotations

import threading
from collections import deque

import can


class LoopbackChannel:
    """One CAN channel inside this process; :meth:`open` gives an endpoint (a bus)."""

    def __init__(self, name: str = 'loopback') -> None:
        self.name = name
        self._ends: list[LoopbackBus] = []
        self._ready = threading.Condition()

    def open(self) -> 'LoopbackBus':
        """A new endpoint: it receives every frame the other endpoints send from now on."""
        bus = LoopbackBus(self)
        with self._ready:
            self._ends = self._ends + [bus]       # copy on write: send iterates lock-free
        return bus

    def _deliver(self, sender: 'LoopbackBus', msg: can.Message) -> None:
        for end in self._ends:
            if end is not sender:
                end._queue.append(msg)
        with self._ready:
            self._ready.notify_all()

    def _close(self, bus: 'LoopbackBus') -> None:
        with self._ready:
            self._ends = [end for end in self._ends if end is not bus]


class LoopbackBus(can.BusABC):
    """An endpoint of a :class:`LoopbackChannel` (python-can bus interface)."""

    def __init__(self, channel: LoopbackChannel, **kwargs) -> None:
        self._channel = channel
        self._queue: deque[can.Message] = deque()
        self.channel_info = f'loopback {channel.name}'
        super().__init__(channel=channel.name, **kwargs)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Queue ``msg`` (the object itself) at every other endpoint."""
        if self._is_shutdown:
            raise can.CanOperationError('the loopback bus is shut down')
        self._channel._deliver(self, msg)

    def pending(self) -> int:
        """How many frames are queued for this endpoint."""
        return len(self._queue)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        queue = self._queue
        if queue:
            return queue.popleft(), False
        if timeout is not None and timeout <= 0.0:
            return None, False
        with self._channel._ready:
            self._channel._ready.wait_for(lambda: bool(queue) or self._is_shutdown, timeout)
        return (queue.popleft() if queue else None), False

    def recv(self, timeout: float | None = None) -> can.Message | None:
        """The next frame, waiting up to ``timeout`` s; without filters in one step (python-can's
        loop and its per-frame log call are skipped), else through :meth:`can.BusABC.recv`."""
        if self._filters:
            return super().recv(timeout)
        return self._recv_internal(timeout)[0]

    def shutdown(self) -> None:
        """Leave the channel; queued frames are dropped."""
        if not self._is_shutdown:
            self._channel._close(self)
            self._queue.clear()
        super().shutdown()
        with self._channel._ready:
            self._channel._ready.notify_all()
