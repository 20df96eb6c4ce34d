"""Simulated CiA 402 torque drives on a python-can bus, stepping a plant on every SYNC.

:class:`SimulatedDriveBus` owns N drives (one node id each) on one bus and a plant
with ``step(torque (N,))`` (one control period), ``measured_motor_angle`` (N,) and
``motor_velocity`` (N,) — e.g. ``fj_plant_sim.joint_plant.JointPlant``. Per drive:

- NMT: boot-up message, then PRE_OPERATIONAL; START / STOP / ENTER_PRE_OPERATIONAL /
  RESET_NODE / RESET_COMMUNICATION; heartbeat every ``heartbeat_period``;
- SDO server (expedited) over an object dictionary (:func:`factory_dictionary`):
  0x6060 modes of operation (rw, 0 or 10), 0x6061 display, 0x6041 statusword, 0x1000
  device type, 0x1016 heartbeat consumer, 0x1017 producer heartbeat time, 0x6007 abort
  connection option, 0x605A quick stop option, 0x6072 max torque, 0x6076 motor rated
  torque, the RPDO1 / TPDO1 / TPDO2 communication and mapping records (0x1400/0x1600,
  0x1800/0x1A00, 0x1801/0x1A01); mappings change only by the CiA 301 procedure (PDO
  disabled by COB-ID bit 31, count 0, entries, count); abort codes for the rest;
- PDOs follow the mapping records: RPDO1 (factory: controlword, target torque ‰) is
  taken as synchronous (transmission type 0..240): latched on receipt, applied at the
  next SYNC; TPDOs with type n = 1..240 go every n-th SYNC; a PDO whose COB-ID has bit
  31 set does not exist. The state machine is :func:`cia402.drive_transition`, with
  0x605A: quick stop options 0..4 end in SWITCH_ON_DISABLED once stopped, 5..8 stay in
  QUICK_STOP_ACTIVE, and only they allow transition 16 back to OPERATION_ENABLED;
- watchdogs (checked at every poll and SYNC): the heartbeat consumer (0x1016:01, node
  id in bits 16..23, time [ms] in bits 0..15; armed by the first heartbeat of that
  node, as CiA 301 says) and the RPDO1 deadline (0x1400:05 event timer [ms], armed by
  the first RPDO). On expiry: EMCY 0x8130 (heartbeat) or 0x8250 (RPDO timeout), then
  the 0x6007 reaction: 1 fault, 2 disable voltage, 3 quick stop, 0 none;
- on SYNC, in this order: apply the latched RPDO; send the TPDOs sampled from the
  plant now; step the plant with the torques of the drives in OPERATION_ENABLED and CST
  (others give 0). A drive outside NMT OPERATIONAL neither takes RPDOs nor sends TPDOs
  and gives 0. Quick stop gives torque 0 (a real drive would brake on its ramp).
- without SYNC (the bridge is dead or hung) :meth:`SimulatedDriveBus.free_step` runs a
  period of the drives' own loop: watchdogs, then the plant with the held torques.

Two ways to run it: a thread (:meth:`start` / :meth:`stop`) that polls the bus, or
explicit :meth:`poll` calls. :meth:`lockstep` wraps the bridge's bus so that every
receive on it first polls the drives: one thread then runs both ends, in order and
without sleeping (the virtual bus delivers a frame when it is sent).

The bus itself can be modelled (:class:`WireModel`): every frame occupies its exact
bit time at the bitrate (bit stuffing included), the drives answer a frame after a
latency, and frames queue behind each other in arbitration order.

Fault injection (by joint name or index): :meth:`quick_stop` (the drive stops by
itself), :meth:`set_factory` (a drive whose settings differ), :meth:`stop_heartbeat`,
:meth:`start_heartbeat`, :meth:`send_emcy` (optionally entering FAULT),
:meth:`set_fault` (fault bit, no EMCY), :meth:`clear_fault`, :meth:`drop_tpdos`,
:meth:`delay_tpdos` (by N SYNCs), :meth:`refuse_enable` (stays in SWITCH_ON_DISABLED).
"""
from __future__ import annotations

import math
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
ABORT_MAPPING = 0x06040041       # object cannot be mapped to the PDO
ABORT_PDO_LENGTH = 0x06040042    # number and length of the mapped objects exceed the PDO
ABORT_PARAMETER = 0x06040043     # general parameter incompatibility
ABORT_DEVICE_STATE = 0x08000022  # cannot be transferred in the present device state
EMCY_HEARTBEAT = 0x8130
EMCY_RPDO_TIMEOUT = 0x8250
_RX_MAPPABLE = {codec.CONTROLWORD: (2, False), codec.TARGET_TORQUE: (2, True)}
_TX_MAPPABLE = {codec.STATUSWORD: (2, False), codec.POSITION_ACTUAL: (4, True),
                codec.VELOCITY_ACTUAL: (4, True)}
# (communication, mapping, direction) of the PDOs the drive has
_PDOS = ((codec.RPDO1_COMMUNICATION, codec.RPDO1_MAPPING, 'rx'),
         (codec.TPDO1_COMMUNICATION, codec.TPDO1_MAPPING, 'tx'),
         (codec.TPDO2_COMMUNICATION, codec.TPDO2_MAPPING, 'tx'))
_MAPPING_OF = {comm: mapping for comm, mapping, _ in _PDOS}
_COMM_OF = {mapping: comm for comm, mapping, _ in _PDOS}
_DYNAMIC = {codec.MODES_OF_OPERATION, codec.MODES_OF_OPERATION_DISPLAY, codec.STATUSWORD}
_READ_ONLY = {codec.MODES_OF_OPERATION_DISPLAY, codec.STATUSWORD, codec.DEVICE_TYPE}


def _object_type(index: int, sub: int) -> tuple[int, bool] | None:
    """(size in bytes, signed) of object ``index:sub`` in the drive's dictionary."""
    if index in _MAPPING_OF or index in _COMM_OF:     # PDO records
        if sub == 0:
            return 1, False
        if index in _COMM_OF:
            return (4, False) if 1 <= sub <= 8 else None
        return {codec.PDO_COB_ID: (4, False), codec.PDO_TRANSMISSION_TYPE: (1, False),
                3: (2, False), codec.PDO_EVENT_TIMER: (2, False)}.get(sub)
    if index == codec.CONSUMER_HEARTBEAT_TIME:
        return {0: (1, False), 1: (4, False)}.get(sub)
    if sub != 0:
        return None
    return {codec.DEVICE_TYPE: (4, False), codec.PRODUCER_HEARTBEAT_TIME: (2, False),
            codec.ABORT_CONNECTION_OPTION: (2, True), codec.QUICK_STOP_OPTION: (2, True),
            codec.MAX_TORQUE: (2, False), codec.MOTOR_RATED_TORQUE: (4, False),
            codec.MODES_OF_OPERATION: (1, True), codec.MODES_OF_OPERATION_DISPLAY: (1, True),
            codec.STATUSWORD: (2, False)}.get(index)


def factory_dictionary(joint, heartbeat_period: float) -> dict[tuple[int, int], int]:
    """The drive's settings after power-on: the bridge's PDO layout (codec.*_LAYOUT),
    synchronous PDOs, no heartbeat consumer, no RPDO deadline, 0x6007 = 0 (no action),
    0x605A = 2 (quick stop ramp, then SWITCH_ON_DISABLED), 0x6076 = rated torque
    [mN·m], 0x6072 = the joint's torque limit [‰ of rated] (3 x rated if it has none)."""
    node = joint.node_id
    rated = float(joint.rated_torque)
    limit = float(getattr(joint, 'torque_limit', 3 * rated))
    od = {(codec.DEVICE_TYPE, 0): DEVICE_TYPE_SERVO,
          (codec.CONSUMER_HEARTBEAT_TIME, 0): 1, (codec.CONSUMER_HEARTBEAT_TIME, 1): 0,
          (codec.PRODUCER_HEARTBEAT_TIME, 0): round(heartbeat_period * 1000),
          (codec.ABORT_CONNECTION_OPTION, 0): codec.ABORT_NO_ACTION,
          (codec.QUICK_STOP_OPTION, 0): 2,
          (codec.MAX_TORQUE, 0): round(1000 * limit / rated),
          (codec.MOTOR_RATED_TORQUE, 0): round(1000 * rated)}
    for (comm, mapping, _), base, layout in zip(
            _PDOS, (codec.RPDO1_BASE, codec.TPDO1_BASE, codec.TPDO2_BASE),
            (codec.RPDO1_LAYOUT, codec.TPDO1_LAYOUT, codec.TPDO2_LAYOUT)):
        od.update({(comm, 0): 5, (comm, codec.PDO_COB_ID): base + node,
                   (comm, codec.PDO_TRANSMISSION_TYPE): 1, (comm, 3): 0,
                   (comm, codec.PDO_EVENT_TIMER): 0, (mapping, 0): len(layout)})
        od.update({(mapping, i): layout[i - 1] if i <= len(layout) else 0
                   for i in range(1, 9)})
    return od


class ObjectDictionary(dict):
    """A drive's object dictionary ``{(index, sub): value}``; :attr:`version` counts the
    writes, so what is derived from it (the PDO layouts, the watchdog times) is cached
    until the next write (the simulated cycle reads them ~50 times per SYNC)."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.version = 0

    def __setitem__(self, key, value) -> None:
        super().__setitem__(key, value)
        self.version += 1

    def __delitem__(self, key) -> None:
        super().__delitem__(key)
        self.version += 1

    def update(self, *args, **kwargs) -> None:
        super().update(*args, **kwargs)
        self.version += 1

    def pop(self, *args):
        self.version += 1
        return super().pop(*args)

    def setdefault(self, key, default=None):
        self.version += 1
        return super().setdefault(key, default)

    def clear(self) -> None:
        super().clear()
        self.version += 1


class Plant(Protocol):
    """What the drives need of a plant (vectorised over the N joints)."""

    measured_motor_angle: np.ndarray   # (N,) [rad], quantised by the encoder
    motor_velocity: np.ndarray         # (N,) [rad/s]

    def step(self, torque: np.ndarray) -> None:
        """Advance one control period with motor torques (N,) [N·m]."""


class SimulatedDrive:
    """One drive's state; fault-injection flags are set through SimulatedDriveBus."""

    def __init__(self, joint, heartbeat_period: float) -> None:
        self.od = ObjectDictionary()
        self._cache: dict = {}         # derived from od, valid for _cache_key
        self._cache_key: tuple = ()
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
        self.factory = factory_dictionary(joint, heartbeat_period)
        self.connection_lost: list[tuple[float, int]] = []   # (time, EMCY code) of each event
        self.boot()

    def boot(self) -> None:
        """Power-on / reset-node defaults: NMT boot-up, 402 state after self test, the
        object dictionary from :attr:`factory`, watchdogs disarmed."""
        self.nmt = NmtState.BOOT_UP
        self.state = drive_transition(State.NOT_READY_TO_SWITCH_ON, 0)   # transition 1
        self.mode = 0
        self.controlword = 0
        self.pending: tuple[int, int] | None = None
        self.target_permille = 0
        self.next_heartbeat: float | None = None
        self.od = ObjectDictionary(self.factory)
        self.consumer_seen: float | None = None    # last heartbeat of the monitored node
        self.rpdo_seen: float | None = None        # last RPDO1

    @property
    def heartbeat_period(self) -> float:
        """Producer heartbeat time 0x1017 [s] (0: no heartbeats)."""
        return self.od[(codec.PRODUCER_HEARTBEAT_TIME, 0)] / 1000.0

    @heartbeat_period.setter
    def heartbeat_period(self, value: float) -> None:
        if hasattr(self, 'od'):
            self.od[(codec.PRODUCER_HEARTBEAT_TIME, 0)] = round(value * 1000)

    def _derived(self) -> dict:
        """The cache of what is derived from :attr:`od`, emptied when it was written."""
        key = (id(self.od), self.od.version)
        if key != self._cache_key:
            self._cache, self._cache_key = {}, key
        return self._cache

    def pdo(self, comm: int) -> tuple[int | None, int, tuple[tuple[int, int, int], ...]]:
        """(COB-ID or None if disabled, transmission type, mapped (index, sub, bits))."""
        cache = self._derived()
        found = cache.get(comm)
        if found is None:
            cob = self.od[(comm, codec.PDO_COB_ID)]
            mapping = _MAPPING_OF[comm]
            entries = tuple(codec.split_mapping_entry(self.od[(mapping, i)])
                            for i in range(1, self.od[(mapping, 0)] + 1))
            found = cache[comm] = (None if cob & codec.PDO_INVALID else cob & 0x7FF,
                                   self.od[(comm, codec.PDO_TRANSMISSION_TYPE)], entries)
        return found

    def watchdog_times(self) -> tuple[float, float]:
        """(heartbeat consumer time, RPDO deadline 0x1400:5) [s]; 0: off."""
        cache = self._derived()
        found = cache.get('watchdogs')
        if found is None:
            _, consumer_ms = codec.split_heartbeat_consumer_entry(
                self.od[(codec.CONSUMER_HEARTBEAT_TIME, 1)])
            deadline_ms = self.od[(codec.RPDO1_COMMUNICATION, codec.PDO_EVENT_TIMER)]
            found = cache['watchdogs'] = (consumer_ms / 1000.0, deadline_ms / 1000.0)
        return found

    def read(self, index: int, sub: int) -> int:
        """The value of object ``index:sub`` (KeyError if the drive has none)."""
        if index in (codec.MODES_OF_OPERATION, codec.MODES_OF_OPERATION_DISPLAY) and sub == 0:
            return self.mode
        if index == codec.STATUSWORD and sub == 0:
            return self.statusword
        return self.od[(index, sub)]

    @property
    def statusword(self) -> int:
        """The statusword 0x6041 of the current state."""
        return encode_statusword(self.state, self.warning)

    @property
    def torque(self) -> float:
        """Motor torque the drive applies [N·m, joint sense]."""
        if (self.nmt is NmtState.OPERATIONAL and self.state is State.OPERATION_ENABLED
                and self.mode == codec.CYCLIC_SYNCHRONOUS_TORQUE):
            # codec.permille_to_torque's arithmetic on Python floats (the same IEEE
            # operations in the same order, without numpy's per-call cost)
            return float(self.target_permille) * (self.direction * float(self.rated_torque)
                                                  / 1000.0)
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
        self.free_steps = 0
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

    def lockstep(self, bus: can.BusABC, bitrate: float | None = None,
                 latency: float = 0.0) -> 'LockstepBus':
        """Wrap the bridge's ``bus`` so that each receive on it polls these drives first;
        with ``bitrate`` [bit/s] through a :class:`WireModel` (drive ``latency`` [s])."""
        wire = None if bitrate is None else WireModel(bitrate, latency, self._clock)
        return LockstepBus(bus, self, wire)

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

    def quick_stop(self, key: str | int) -> None:
        """The drive quick-stops by itself (e.g. its own limit switch or STO input)."""
        with self._lock:
            d = self.drive(key)
            d.state = drive_transition(d.state, 0x02, 0)

    def set_factory(self, key: str | int, index: int, subindex: int, value: int) -> None:
        """A drive whose setting ``index:subindex`` is ``value`` (now and after a reboot)."""
        with self._lock:
            d = self.drive(key)
            d.factory[(index, subindex)] = value
            d.od[(index, subindex)] = value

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
        for d in self.drives:
            self._watch(d, now)
        outbox, self._outbox = self._outbox, []
        for msg in outbox:
            self._send(msg)
        for d in self.drives:
            if not d.heartbeat or d.heartbeat_period <= 0.0:
                continue
            if d.next_heartbeat is None or now >= d.next_heartbeat:
                self._send(self._msg(codec.HEARTBEAT_BASE + d.node_id,
                                     codec.pack_heartbeat(d.nmt)))
                base = now if d.next_heartbeat is None else d.next_heartbeat
                d.next_heartbeat = max(base + d.heartbeat_period, now)

    def _watch(self, d: SimulatedDrive, now: float) -> None:
        """Heartbeat consumer and RPDO deadline of ``d`` at ``now``."""
        consumer, deadline = d.watchdog_times()
        if consumer and d.consumer_seen is not None and \
                now - d.consumer_seen > consumer + 1e-9:
            d.consumer_seen = None                  # re-armed by the next heartbeat
            self._connection_lost(d, EMCY_HEARTBEAT, now)
        if deadline and d.rpdo_seen is not None and d.nmt is NmtState.OPERATIONAL and \
                now - d.rpdo_seen > deadline + 1e-9:
            d.rpdo_seen = None
            self._connection_lost(d, EMCY_RPDO_TIMEOUT, now)

    def _connection_lost(self, d: SimulatedDrive, code: int, now: float) -> None:
        """EMCY ``code``, then the abort connection option 0x6007."""
        d.connection_lost.append((now, code))
        self._send(self._msg(codec.EMCY_BASE + d.node_id, codec.pack_emcy(code, 0x11)))
        d.emcy_active = True
        option = d.od[(codec.ABORT_CONNECTION_OPTION, 0)]
        if option == codec.ABORT_FAULT:
            d.state = State.FAULT_REACTION_ACTIVE
        elif option in (codec.ABORT_DISABLE_VOLTAGE, codec.ABORT_QUICK_STOP):
            command = 0x00 if option == codec.ABORT_DISABLE_VOLTAGE else 0x02
            d.state = drive_transition(d.state, command, 0)
        if d.state is not State.OPERATION_ENABLED:
            d.pending, d.target_permille = None, 0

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
            if base == codec.HEARTBEAT_BASE:
                self._on_heartbeat(node)
            for d in self.drives:
                if d.nmt is NmtState.OPERATIONAL and d.pdo(codec.RPDO1_COMMUNICATION)[0] == cob:
                    self._on_rpdo1(d, data)
            d = self._by_node.get(node)
            if d is not None and cob == codec.SDO_REQUEST_BASE + node and d.nmt in (
                    NmtState.PRE_OPERATIONAL, NmtState.OPERATIONAL):
                self._on_sdo(d, data)

    def _on_heartbeat(self, node: int) -> None:
        now = self._clock()
        for d in self.drives:
            watched, ms = codec.split_heartbeat_consumer_entry(
                d.od[(codec.CONSUMER_HEARTBEAT_TIME, 1)])
            if ms and watched == node and d.node_id != node:
                d.consumer_seen = now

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
                else:     # reset communication: the communication objects 0x1000..0x1FFF
                    d.od.update({k: v for k, v in d.factory.items() if k[0] < 0x2000})
                    d.consumer_seen = d.rpdo_seen = None
                self._send(self._msg(codec.HEARTBEAT_BASE + d.node_id,
                                     codec.pack_heartbeat(NmtState.BOOT_UP)))
                d.nmt = NmtState.PRE_OPERATIONAL
            if d.nmt is not NmtState.OPERATIONAL:
                d.pending, d.target_permille = None, 0

    def _on_rpdo1(self, d: SimulatedDrive, data: bytes) -> None:
        _, _, entries = d.pdo(codec.RPDO1_COMMUNICATION)
        if len(data) < sum(bits for _, _, bits in entries) // 8:
            self._send(self._msg(codec.EMCY_BASE + d.node_id,
                                 codec.pack_emcy(0x8210, 0x11)))  # PDO length error
            return
        values = {codec.CONTROLWORD: d.controlword, codec.TARGET_TORQUE: d.target_permille}
        offset = 0
        for index, _, bits in entries:
            size = bits // 8
            values[index] = int.from_bytes(data[offset:offset + size], 'little',
                                           signed=_RX_MAPPABLE[index][1])
            offset += size
        d.pending = values[codec.CONTROLWORD], values[codec.TARGET_TORQUE]
        d.rpdo_seen = self._clock()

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
        kind = _object_type(index, sub)
        if kind is None:
            known = any(_object_type(index, s) for s in range(9))
            return codec.pack_sdo_abort(index, sub, codec.ABORT_NO_SUBINDEX if known
                                        else codec.ABORT_NOT_IN_DICTIONARY)
        size, signed = kind
        return codec.pack_sdo_upload_response(index, sub, d.read(index, sub), size, signed)

    @staticmethod
    def _sdo_write(d: SimulatedDrive, index: int, sub: int, request: codec.Sdo) -> bytes:
        kind = _object_type(index, sub)
        if kind is None:
            known = any(_object_type(index, s) for s in range(9))
            return codec.pack_sdo_abort(index, sub, codec.ABORT_NO_SUBINDEX if known
                                        else codec.ABORT_NOT_IN_DICTIONARY)
        size, signed = kind
        if index in _READ_ONLY or (sub == 0 and (index in _MAPPING_OF or   # comm. records
                                                  index == codec.CONSUMER_HEARTBEAT_TIME)):
            return codec.pack_sdo_abort(index, sub, codec.ABORT_WRITE_READ_ONLY)
        if len(request.data) != size:
            return codec.pack_sdo_abort(index, sub, codec.ABORT_LENGTH_MISMATCH)
        value = request.value(signed=signed)
        code = SimulatedDriveBus._check_write(d, index, sub, value)
        if code:
            return codec.pack_sdo_abort(index, sub, code)
        if index == codec.MODES_OF_OPERATION:
            d.mode = value
        else:
            d.od[(index, sub)] = value
        if index == codec.CONSUMER_HEARTBEAT_TIME:
            d.consumer_seen = None
        return codec.pack_sdo_download_response(index, sub)

    @staticmethod
    def _check_write(d: SimulatedDrive, index: int, sub: int, value: int) -> int:
        """The abort code a write of ``value`` to ``index:sub`` gets, 0 if it is fine."""
        if index == codec.MODES_OF_OPERATION:
            return 0 if value in _MODES else codec.ABORT_VALUE_RANGE
        if index == codec.ABORT_CONNECTION_OPTION:
            return 0 if 0 <= value <= 3 else codec.ABORT_VALUE_RANGE
        if index == codec.QUICK_STOP_OPTION:
            return 0 if 0 <= value <= 8 else codec.ABORT_VALUE_RANGE
        if index in _MAPPING_OF:           # communication record
            enabled = not d.od[(index, codec.PDO_COB_ID)] & codec.PDO_INVALID
            if sub == codec.PDO_COB_ID and enabled and not value & codec.PDO_INVALID and \
                    value & 0x7FF != d.od[(index, sub)] & 0x7FF:
                return ABORT_PARAMETER     # a valid PDO's COB-ID cannot change
            if sub == codec.PDO_TRANSMISSION_TYPE and not (
                    value <= codec.SYNCHRONOUS_MAX or value >= 254):
                return codec.ABORT_VALUE_RANGE
            return 0
        if index in _COMM_OF:              # mapping record
            comm = _COMM_OF[index]
            if not d.od[(comm, codec.PDO_COB_ID)] & codec.PDO_INVALID:
                return ABORT_DEVICE_STATE  # CiA 301: disable the PDO first
            mappable = _RX_MAPPABLE if comm == codec.RPDO1_COMMUNICATION else _TX_MAPPABLE
            if sub == 0:
                if value > 8:
                    return codec.ABORT_VALUE_RANGE
                entries = [codec.split_mapping_entry(d.od[(index, i)])
                           for i in range(1, value + 1)]
                if any(e[0] not in mappable or e[1] != 0 or e[2] != 8 * mappable[e[0]][0]
                       for e in entries):
                    return ABORT_MAPPING
                return ABORT_PDO_LENGTH if sum(e[2] for e in entries) > 64 else 0
            if d.od[(index, 0)] != 0:
                return ABORT_DEVICE_STATE  # CiA 301: set the count to 0 first
            entry = codec.split_mapping_entry(value)
            if entry[0] not in mappable or entry[1] != 0 or entry[2] != 8 * mappable[entry[0]][0]:
                return ABORT_MAPPING
        return 0

    def _on_sync(self) -> None:
        self.sync_count += 1
        now = self._clock()
        angle = np.asarray(self._plant.measured_motor_angle, dtype=float)
        velocity = np.asarray(self._plant.motor_velocity, dtype=float)
        counts_per_rev = np.array([d.counts_per_rev for d in self.drives])
        direction = np.array([d.direction for d in self.drives])
        # all drives in one call each (elementwise: the same bits as one drive at a time)
        position_counts = codec.rad_to_counts(angle, counts_per_rev, direction).tolist()
        velocity_counts = codec.rad_to_counts(velocity, counts_per_rev, direction).tolist()
        torque = np.zeros(len(self.drives))
        for i, d in enumerate(self.drives):
            self._watch(d, now)
            if d.nmt is not NmtState.OPERATIONAL:
                continue
            self._apply_controlword(d)
            self._stop_complete(d)
            torque[i] = d.torque
            values = {codec.STATUSWORD: d.statusword,
                      codec.POSITION_ACTUAL: position_counts[i],
                      codec.VELOCITY_ACTUAL: velocity_counts[i]}
            frames = []
            for comm in (codec.TPDO1_COMMUNICATION, codec.TPDO2_COMMUNICATION):
                cob, kind, entries = d.pdo(comm)
                if cob is None or not 1 <= kind <= codec.SYNCHRONOUS_MAX or \
                        self.sync_count % kind:
                    continue
                data = b''.join(values[index].to_bytes(bits // 8, 'little',
                                                       signed=_TX_MAPPABLE[index][1])
                                for index, _, bits in entries)
                frames.append(self._msg(cob, data))
            self._send_tpdos(d, frames)
        self.applied_torque = torque
        self._plant.step(torque)

    def free_step(self) -> None:
        """One period of the drives' own loop without a SYNC (the bridge is gone): the
        watchdogs at the clock's time, the end of a finished quick stop, then the plant
        with the torque each drive holds (its last target torque while enabled)."""
        with self._lock:
            now = self._clock()
            for d in self.drives:
                self._watch(d, now)
                self._stop_complete(d)
            self._flush(now)
            torque = np.array([d.torque for d in self.drives])
            self.applied_torque = torque
            self.free_steps += 1
            self._plant.step(torque)

    @staticmethod
    def _stop_complete(d: SimulatedDrive) -> None:
        """Quick stop options 0..4 leave QUICK_STOP_ACTIVE for SWITCH_ON_DISABLED once the
        motor is stopped (here: at once, torque 0); 5..8 stay."""
        if d.state is State.QUICK_STOP_ACTIVE and d.od[(codec.QUICK_STOP_OPTION, 0)] <= 4:
            d.state = State.SWITCH_ON_DISABLED

    def _apply_controlword(self, d: SimulatedDrive) -> None:
        controlword = d.controlword
        if d.pending is not None:
            controlword, d.target_permille = d.pending
            d.pending = None
        new = drive_transition(d.state, controlword, d.controlword)
        if d.refuse_enable and d.state is State.SWITCH_ON_DISABLED:
            new = d.state
        if d.state is State.QUICK_STOP_ACTIVE and new is State.OPERATION_ENABLED and \
                not 5 <= d.od[(codec.QUICK_STOP_OPTION, 0)] <= 8:
            new = d.state                  # transition 16 needs 0x605A = 5..8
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


class WireModel:
    """Timing of one CAN bus for :class:`LockstepBus`, on a model time [s].

    Every frame occupies ``codec.stuffed_frame_bits`` (its exact bits, stuffing
    included) at ``bitrate``; the bus is one wire, a frame once started is not
    interrupted, and frames that are ready together go by arbitration (lowest COB-ID
    first). The bridge's frames go in the order sent (one TX queue), from its current
    model time. A drive's answers (TPDOs, SDO responses) are ready ``latency`` s after the
    end of the bridge's last frame; its time-triggered frames (heartbeats, EMCYs) are
    ready when produced and take the bus whenever it is idle: a frame of the bridge
    queued at the same instant wins, but one may slip into the gap before the TPDOs.
    The model time starts each cycle at ``clock()`` (the shared bridge clock) and
    advances with the bridge's receive waits; a frame reaches the bridge once its last
    bit is on the wire. :meth:`time` is the clock for the bridge's ``rx_timeout``.

    ``tpdo_done``: per SYNC, when its last TPDO was received, in s after the cycle started.
    """

    def __init__(self, bitrate: float, latency: float, clock: Callable[[], float]) -> None:
        if not bitrate > 0 or latency < 0:
            raise ValueError('bitrate must be positive and latency >= 0')
        self.bitrate, self.latency, self._clock = float(bitrate), float(latency), clock
        self.t = 0.0                 # model time
        self.free = 0.0              # the wire is idle from here
        self.bridge_end = 0.0        # end of the bridge's last frame
        self.cycle_start = 0.0
        self.arrivals: list[tuple[float, int, can.Message]] = []   # (end, seq, frame)
        self.deferred: list[tuple[float, can.Message]] = []        # time-triggered, waiting
        self.tpdo_done: list[float] = []
        self.busy = 0.0              # total wire time [s]
        self._seq = 0

    def time(self) -> float:
        """Model time now [s] (never behind the shared clock)."""
        self.t = max(self.t, self._clock())
        return self.t

    def _occupy(self, start: float, msg: can.Message) -> float:
        start = max(self.free, start)
        self.free = start + codec.stuffed_frame_bits(msg.arbitration_id, bytes(msg.data)) \
            / self.bitrate
        self.busy += self.free - start
        return self.free

    def _arrive(self, end: float, msg: can.Message) -> None:
        self._seq += 1
        self.arrivals.append((end, self._seq, msg))
        self.arrivals.sort(key=lambda a: (a[0], a[1]))
        if codec.split_cob_id(msg.arbitration_id)[0] in (codec.TPDO1_BASE, codec.TPDO2_BASE) \
                and self.tpdo_done:
            done, last = end - self.cycle_start, self.tpdo_done[-1]
            self.tpdo_done[-1] = done if math.isnan(last) else max(last, done)

    def _fill_idle(self, until: float) -> None:
        """Time-triggered drive frames that start on an idle bus before ``until``."""
        while self.deferred:
            ready, msg = min(self.deferred, key=lambda f: (max(f[0], self.free),
                                                          f[1].arbitration_id))
            start = max(ready, self.free)
            if start >= until:
                return
            self.deferred.remove((ready, msg))
            self._arrive(self._occupy(start, msg), msg)

    def bridge_sent(self, msg: can.Message) -> None:
        """A frame of the bridge is queued now (behind what is on the wire)."""
        now = self.time()
        if self._clock() > self.cycle_start:
            self.cycle_start = self._clock()
        if msg.arbitration_id == codec.SYNC_COB_ID:
            self.tpdo_done.append(math.nan)
        self._fill_idle(now)
        self.bridge_end = self._occupy(now, msg)

    def drives_sent(self, frames: list[can.Message]) -> None:
        """Frames the drives produced while handling the bridge's frames."""
        now = self.time()
        answers = []
        for msg in frames:
            if codec.split_cob_id(msg.arbitration_id)[0] in (codec.HEARTBEAT_BASE,
                                                             codec.EMCY_BASE):
                self.deferred.append((now, msg))
            else:
                answers.append(msg)
        ready = max(now, self.bridge_end) + self.latency
        self._fill_idle(ready)
        for msg in sorted(answers, key=lambda m: m.arbitration_id):
            self._arrive(self._occupy(ready, msg), msg)

    def take(self, timeout: float) -> can.Message | None:
        """The next frame that is on the wire within ``timeout`` s, advancing the time."""
        now = self.time()
        horizon = now + max(timeout or 0.0, 0.0)
        self._fill_idle(horizon)
        if self.arrivals and self.arrivals[0][0] <= horizon + 1e-12:
            end, _, msg = self.arrivals.pop(0)
            self.t = max(now, end)
            return msg
        self.t = horizon
        return None


class LockstepBus(can.BusABC):
    """The bridge's bus, but every receive first polls the simulated drives.

    With a python-can ``virtual`` bus this makes one thread deterministic: the bridge
    sends RPDOs and SYNC, its next ``recv`` lets the drives handle them and emit their
    TPDOs, which are then already queued for the bridge. With a :class:`WireModel` they
    arrive only when the modelled wire has carried them. The inner bus is not shut down
    by this wrapper.
    """

    def __init__(self, bus: can.BusABC, drives: SimulatedDriveBus,
                 wire: WireModel | None = None) -> None:
        self._inner = bus
        self._drives = drives
        self.wire = wire
        super().__init__(channel=getattr(bus, 'channel_info', 'lockstep'))
        self.channel_info = f'lockstep over {getattr(bus, "channel_info", bus)}'

    def _queued(self) -> int:
        """Frames waiting on the inner bus, where it can tell (a LoopbackBus), else 0."""
        pending = getattr(self._inner, 'pending', None)
        return pending() if pending is not None else 0

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Send on the inner bus."""
        self._inner.send(msg, timeout)
        if self.wire is not None:
            self.wire.bridge_sent(msg)

    def recv(self, timeout: float | None = None) -> can.Message | None:
        """The next frame for the bridge (the drives polled first); without filters in one
        step (python-can's loop and its per-frame log call skipped)."""
        if self._filters:
            return super().recv(timeout)
        return self._recv_internal(timeout)[0]

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if self.wire is None and self._queued():
            # a frame is already waiting: hand it over first; the drives are polled when
            # the queue is empty (what they send now would be queued behind it anyway)
            return self._inner.recv(0.0), False
        self._drives.poll(0.0)
        if self.wire is None:
            return self._inner.recv(timeout), False
        frames = []
        while (msg := self._inner.recv(0.0)) is not None:
            frames.append(msg)
        if frames:
            self.wire.drives_sent(frames)
        return self.wire.take(timeout or 0.0), False
