"""Simulated CiA 402 torque drives on a python-can bus, stepping a plant on every SYNC.

:class:`SimulatedDriveBus` owns N drives (one node id each) on one bus and a plant
with ``step(torque (N,))`` (one control period), ``measured_motor_angle`` (N,) and
``motor_velocity`` (N,) — e.g. ``fj_plant_sim.joint_plant.JointPlant``. Per drive:

- NMT: boot-up message, then PRE_OPERATIONAL; START / STOP / ENTER_PRE_OPERATIONAL /
  RESET_NODE / RESET_COMMUNICATION; heartbeat every ``heartbeat_period``;
- SDO server (expedited): 0x6060 modes of operation (rw, 0 or 10), 0x6061 display (ro),
  0x6041 statusword (ro), 0x1000 device type (ro); abort codes for the rest;
- RPDO1 (controlword, target torque ‰) taken as synchronous: latched on receipt,
  applied at the next SYNC; the state machine is :func:`cia402.drive_transition`;
- on SYNC, in this order: apply the latched RPDO; send TPDO1 (statusword, position
  counts) and TPDO2 (velocity counts/s) sampled from the plant now; step the plant
  with the torques of the drives in OPERATION_ENABLED and CST (others give 0).
  A drive outside NMT OPERATIONAL neither takes RPDOs nor sends TPDOs and gives 0.
  Quick stop gives torque 0 (a real drive would brake on its quick-stop ramp).

Two ways to run it: a thread (:meth:`start` / :meth:`stop`) that polls the bus, or
explicit :meth:`poll` calls. :meth:`lockstep` wraps the bridge's bus so that every
receive on it first polls the drives: one thread then runs both ends, in order and
without sleeping (the virtual bus delivers a frame when it is sent).

Fault injection (by joint name or index): :meth:`stop_heartbeat`,
:meth:`start_heartbeat`, :meth:`send_emcy` (optionally entering FAULT),
:meth:`set_fault` (fault bit, no EMCY), :meth:`clear_fault`, :meth:`drop_tpdos`,
:meth:`delay_tpdos` (by N SYNCs), :meth:`refuse_enable` (stays in SWITCH_ON_DISABLED).
"""
from __future__ import annotations

import threading
import time
from collections import deque
from typing import Callable, Protocol, Sequence

import can
import numpy as np

from fj_control.can import codec
from fj_control.can.cia402 import State, drive_transition, encode_statusword
from fj_control.can.codec import NmtCommand, NmtState, SdoKind

DEVICE_TYPE_SERVO = 0x00020192   # CiA 402, servo drive
_MODES = {0, codec.CYCLIC_SYNCHRONOUS_TORQUE}


class Plant(Protocol):
    """What the drives need of a plant (vectorised over the N joints)."""

    measured_motor_angle: np.ndarray   # (N,) [rad], quantised by the encoder
    motor_velocity: np.ndarray         # (N,) [rad/s]

    def step(self, torque: np.ndarray) -> None:
        """Advance one control period with motor torques (N,) [N·m]."""


class SimulatedDrive:
    """One drive's state; fault-injection flags are set through SimulatedDriveBus."""

    def __init__(self, joint, heartbeat_period: float) -> None:
        self.name: str = joint.name
        self.node_id: int = joint.node_id
        self.counts_per_rev: int = joint.counts_per_rev
        self.rated_torque: float = joint.rated_torque
        self.direction: int = joint.direction
        self.heartbeat_period = heartbeat_period
        self.heartbeat = True          # produce heartbeats
        self.refuse_enable = False     # ignore SHUTDOWN: stay in SWITCH_ON_DISABLED
        self.fault_persistent = False  # fault reset does not clear the fault
        self.warning = False
        self.drop = 0                  # TPDO sets still to drop; -1: all
        self.delay = 0                 # TPDOs leave this many SYNCs late
        self.delayed: deque[tuple[int, list[can.Message]]] = deque()
        self.emcy_active = False
        self.boot()

    def boot(self) -> None:
        """Power-on / reset-node defaults: NMT boot-up, 402 state after self test."""
        self.nmt = NmtState.BOOT_UP
        self.state = drive_transition(State.NOT_READY_TO_SWITCH_ON, 0)   # transition 1
        self.mode = 0
        self.controlword = 0
        self.pending: tuple[int, int] | None = None
        self.target_permille = 0
        self.next_heartbeat: float | None = None

    @property
    def statusword(self) -> int:
        """The statusword 0x6041 of the current state."""
        return encode_statusword(self.state, self.warning)

    @property
    def torque(self) -> float:
        """Motor torque the drive applies [N·m, joint sense]."""
        if (self.nmt is NmtState.OPERATIONAL and self.state is State.OPERATION_ENABLED
                and self.mode == codec.CYCLIC_SYNCHRONOUS_TORQUE):
            return float(codec.permille_to_torque(self.target_permille, self.rated_torque,
                                                  self.direction))
        return 0.0


class SimulatedDriveBus:
    """N simulated CiA 402 drives and their plant on one python-can bus.

    ``joints``: objects with ``name, node_id, counts_per_rev, rated_torque, direction``
    (e.g. ``fj_control.can.bridge_core.JointConfig``). ``clock`` gives the time [s] for
    heartbeats (use the bridge's fake clock in tests).
    """

    def __init__(self, bus: can.BusABC, joints: Sequence, plant: Plant,
                 clock: Callable[[], float] = time.monotonic,
                 heartbeat_period: float = 0.01) -> None:
        self._bus = bus
        self._plant = plant
        self._clock = clock
        self.drives = tuple(SimulatedDrive(j, heartbeat_period) for j in joints)
        self._by_node = {d.node_id: d for d in self.drives}
        self._by_name = {d.name: d for d in self.drives}
        self._outbox: list[can.Message] = [self._msg(codec.HEARTBEAT_BASE + d.node_id,
                                                     codec.pack_heartbeat(NmtState.BOOT_UP))
                                           for d in self.drives]
        for d in self.drives:
            d.nmt = NmtState.PRE_OPERATIONAL
        self.applied_torque = np.zeros(len(self.drives))
        self.sync_count = 0
        self.send_errors = 0
        self._lock = threading.RLock()
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()

    # -- running --------------------------------------------------------------------
    def poll(self, timeout: float = 0.0) -> int:
        """Send due frames (injected EMCYs, heartbeats), then handle every frame on the
        bus, waiting up to ``timeout`` [s] for the first. Returns how many were handled."""
        with self._lock:
            self._flush(self._clock())
        handled = 0
        msg = self._bus.recv(timeout)
        while msg is not None:
            with self._lock:
                self._handle(msg)
            handled += 1
            msg = self._bus.recv(0.0)
        return handled

    def start(self, poll_timeout: float = 0.001) -> None:
        """Run :meth:`poll` in a daemon thread until :meth:`stop`."""
        if self._thread is not None:
            return
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, args=(poll_timeout,),
                                        name='cia402-sim', daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Stop the polling thread (if running) and wait for it."""
        if self._thread is not None:
            self._stop.set()
            self._thread.join()
            self._thread = None

    def _run(self, poll_timeout: float) -> None:
        while not self._stop.is_set():
            try:
                self.poll(poll_timeout)
            except can.CanError:
                self.send_errors += 1
                time.sleep(poll_timeout)

    def lockstep(self, bus: can.BusABC) -> 'LockstepBus':
        """Wrap the bridge's ``bus`` so that each receive on it polls these drives first."""
        return LockstepBus(bus, self)

    # -- fault injection ------------------------------------------------------------
    def drive(self, key: str | int) -> SimulatedDrive:
        """The drive of joint ``key`` (name or index)."""
        return self.drives[key] if isinstance(key, int) else self._by_name[key]

    def stop_heartbeat(self, key: str | int) -> None:
        """The drive stops producing heartbeats (everything else goes on)."""
        with self._lock:
            self.drive(key).heartbeat = False

    def start_heartbeat(self, key: str | int) -> None:
        """Heartbeats again, the first at the next poll."""
        with self._lock:
            d = self.drive(key)
            d.heartbeat, d.next_heartbeat = True, None

    def send_emcy(self, key: str | int, code: int, register: int = 0x01,
                  manufacturer: bytes = b'', fault: bool = False) -> None:
        """Queue an EMCY (sent at the next poll); with ``fault`` also enter FAULT."""
        with self._lock:
            d = self.drive(key)
            self._outbox.append(self._msg(codec.EMCY_BASE + d.node_id,
                                          codec.pack_emcy(code, register, manufacturer)))
            d.emcy_active = True
            if fault:
                d.state = State.FAULT_REACTION_ACTIVE   # transition 13

    def set_fault(self, key: str | int, persistent: bool = False) -> None:
        """Enter FAULT without an EMCY; ``persistent``: fault reset fails until clear_fault."""
        with self._lock:
            d = self.drive(key)
            d.state = State.FAULT_REACTION_ACTIVE
            d.fault_persistent = persistent

    def clear_fault(self, key: str | int) -> None:
        """The fault cause is gone: the next fault reset succeeds."""
        with self._lock:
            self.drive(key).fault_persistent = False

    def drop_tpdos(self, key: str | int, syncs: int | None) -> None:
        """Drop the TPDOs of the next ``syncs`` SYNCs (None: until called with 0)."""
        with self._lock:
            self.drive(key).drop = -1 if syncs is None else syncs

    def delay_tpdos(self, key: str | int, syncs: int) -> None:
        """Send each TPDO pair ``syncs`` SYNCs late."""
        with self._lock:
            self.drive(key).delay = syncs

    def refuse_enable(self, key: str | int, refuse: bool = True) -> None:
        """The drive ignores SHUTDOWN and stays in SWITCH_ON_DISABLED."""
        with self._lock:
            self.drive(key).refuse_enable = refuse

    # -- protocol -------------------------------------------------------------------
    @staticmethod
    def _msg(cob: int, data: bytes) -> can.Message:
        return can.Message(arbitration_id=cob, data=data, is_extended_id=False)

    def _send(self, msg: can.Message) -> None:
        try:
            self._bus.send(msg)
        except can.CanError:
            self.send_errors += 1

    def _flush(self, now: float) -> None:
        outbox, self._outbox = self._outbox, []
        for msg in outbox:
            self._send(msg)
        for d in self.drives:
            if not d.heartbeat:
                continue
            if d.next_heartbeat is None or now >= d.next_heartbeat:
                self._send(self._msg(codec.HEARTBEAT_BASE + d.node_id,
                                     codec.pack_heartbeat(d.nmt)))
                base = now if d.next_heartbeat is None else d.next_heartbeat
                d.next_heartbeat = max(base + d.heartbeat_period, now)

    def _handle(self, msg: can.Message) -> None:
        if msg.is_error_frame or msg.is_extended_id or msg.is_remote_frame:
            return
        cob, data = msg.arbitration_id, bytes(msg.data)
        if cob == codec.NMT_COB_ID:
            self._on_nmt(data)
        elif cob == codec.SYNC_COB_ID:
            self._on_sync()
        else:
            base, node = codec.split_cob_id(cob)
            d = self._by_node.get(node)
            if d is None:
                return
            if base == codec.RPDO1_BASE and d.nmt is NmtState.OPERATIONAL:
                self._on_rpdo1(d, data)
            elif cob == codec.SDO_REQUEST_BASE + node and d.nmt in (
                    NmtState.PRE_OPERATIONAL, NmtState.OPERATIONAL):
                self._on_sdo(d, data)

    def _on_nmt(self, data: bytes) -> None:
        try:
            command, node = codec.unpack_nmt(data)
        except codec.FrameError:
            return
        for d in self.drives if node == 0 else [self._by_node.get(node)]:
            if d is None:
                continue
            if command is NmtCommand.START:
                d.nmt = NmtState.OPERATIONAL
            elif command is NmtCommand.STOP:
                d.nmt = NmtState.STOPPED
            elif command is NmtCommand.ENTER_PRE_OPERATIONAL:
                d.nmt = NmtState.PRE_OPERATIONAL
            else:
                if command is NmtCommand.RESET_NODE:
                    d.boot()
                self._send(self._msg(codec.HEARTBEAT_BASE + d.node_id,
                                     codec.pack_heartbeat(NmtState.BOOT_UP)))
                d.nmt = NmtState.PRE_OPERATIONAL
            if d.nmt is not NmtState.OPERATIONAL:
                d.pending, d.target_permille = None, 0

    def _on_rpdo1(self, d: SimulatedDrive, data: bytes) -> None:
        try:
            d.pending = codec.unpack_rpdo1(data)
        except codec.FrameError:
            self._send(self._msg(codec.EMCY_BASE + d.node_id,
                                 codec.pack_emcy(0x8210, 0x11)))  # PDO length error

    def _on_sdo(self, d: SimulatedDrive, data: bytes) -> None:
        try:
            request = codec.unpack_sdo_request(data)
        except codec.FrameError:
            return
        index, sub = request.index, request.subindex
        if request.kind is SdoKind.ABORT:
            return
        if request.kind is SdoKind.UNSUPPORTED:
            reply = codec.pack_sdo_abort(index, sub, codec.ABORT_UNKNOWN_COMMAND)
        elif request.kind is SdoKind.UPLOAD:
            reply = self._sdo_read(d, index, sub)
        else:
            reply = self._sdo_write(d, index, sub, request)
        self._send(self._msg(codec.SDO_RESPONSE_BASE + d.node_id, reply))

    @staticmethod
    def _sdo_read(d: SimulatedDrive, index: int, sub: int) -> bytes:
        objects = {codec.MODES_OF_OPERATION: (d.mode, 1, True),
                   codec.MODES_OF_OPERATION_DISPLAY: (d.mode, 1, True),
                   codec.STATUSWORD: (d.statusword, 2, False),
                   codec.DEVICE_TYPE: (DEVICE_TYPE_SERVO, 4, False)}
        if index not in objects:
            return codec.pack_sdo_abort(index, sub, codec.ABORT_NOT_IN_DICTIONARY)
        if sub != 0:
            return codec.pack_sdo_abort(index, sub, codec.ABORT_NO_SUBINDEX)
        value, size, signed = objects[index]
        return codec.pack_sdo_upload_response(index, sub, value, size, signed)

    @staticmethod
    def _sdo_write(d: SimulatedDrive, index: int, sub: int, request: codec.Sdo) -> bytes:
        if index in (codec.MODES_OF_OPERATION_DISPLAY, codec.STATUSWORD, codec.DEVICE_TYPE):
            return codec.pack_sdo_abort(index, sub, codec.ABORT_WRITE_READ_ONLY)
        if index != codec.MODES_OF_OPERATION:
            return codec.pack_sdo_abort(index, sub, codec.ABORT_NOT_IN_DICTIONARY)
        if sub != 0:
            return codec.pack_sdo_abort(index, sub, codec.ABORT_NO_SUBINDEX)
        if len(request.data) != 1:
            return codec.pack_sdo_abort(index, sub, codec.ABORT_LENGTH_MISMATCH)
        mode = request.value(signed=True)
        if mode not in _MODES:
            return codec.pack_sdo_abort(index, sub, codec.ABORT_VALUE_RANGE)
        d.mode = mode
        return codec.pack_sdo_download_response(index, sub)

    def _on_sync(self) -> None:
        self.sync_count += 1
        angle = np.asarray(self._plant.measured_motor_angle, dtype=float)
        velocity = np.asarray(self._plant.motor_velocity, dtype=float)
        torque = np.zeros(len(self.drives))
        for i, d in enumerate(self.drives):
            if d.nmt is not NmtState.OPERATIONAL:
                continue
            self._apply_controlword(d)
            torque[i] = d.torque
            self._send_tpdos(d, [
                self._msg(codec.TPDO1_BASE + d.node_id, codec.pack_tpdo1(
                    d.statusword, int(codec.rad_to_counts(angle[i], d.counts_per_rev,
                                                          d.direction)))),
                self._msg(codec.TPDO2_BASE + d.node_id, codec.pack_tpdo2(
                    int(codec.rad_to_counts(velocity[i], d.counts_per_rev, d.direction))))])
        self.applied_torque = torque
        self._plant.step(torque)

    def _apply_controlword(self, d: SimulatedDrive) -> None:
        controlword = d.controlword
        if d.pending is not None:
            controlword, d.target_permille = d.pending
            d.pending = None
        new = drive_transition(d.state, controlword, d.controlword)
        if d.refuse_enable and d.state is State.SWITCH_ON_DISABLED:
            new = d.state
        if d.state is State.FAULT and new is not State.FAULT:
            if d.fault_persistent:
                new = d.state
            elif d.emcy_active:
                d.emcy_active = False
                self._send(self._msg(codec.EMCY_BASE + d.node_id, codec.pack_emcy(0x0000)))
        d.state, d.controlword = new, controlword

    def _send_tpdos(self, d: SimulatedDrive, frames: list[can.Message]) -> None:
        if d.drop:
            if d.drop > 0:
                d.drop -= 1
            return
        d.delayed.append((self.sync_count + d.delay, frames))
        while d.delayed and d.delayed[0][0] <= self.sync_count:
            for msg in d.delayed.popleft()[1]:
                self._send(msg)


class LockstepBus(can.BusABC):
    """The bridge's bus, but every receive first polls the simulated drives.

    With a python-can ``virtual`` bus this makes one thread deterministic: the bridge
    sends RPDOs and SYNC, its next ``recv`` lets the drives handle them and emit their
    TPDOs, which are then already queued for the bridge. The inner bus is not shut
    down by this wrapper.
    """

    def __init__(self, bus: can.BusABC, drives: SimulatedDriveBus) -> None:
        self._inner = bus
        self._drives = drives
        super().__init__(channel=getattr(bus, 'channel_info', 'lockstep'))
        self.channel_info = f'lockstep over {getattr(bus, "channel_info", bus)}'

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Send on the inner bus."""
        self._inner.send(msg, timeout)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        self._drives.poll(0.0)
        return self._inner.recv(timeout), False
