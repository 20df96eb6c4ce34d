"""The CAN bridge between the torque controller and CiA 402 drives, pure of rclpy.

:class:`BridgeCore` talks to N drives in cyclic synchronous torque mode (CST, 0x6060
= 10) over a python-can bus that is passed in. It never starts a thread and reads no
clock in its logic: :meth:`BridgeCore.cycle` takes ``now``; the blocking
:meth:`BridgeCore.bring_up` and :meth:`BridgeCore.reset` use the injected ``clock``
and ``sleep``. The one wall-clock read is the deadline of the blocking receive in a
cycle (``rx_timeout``), which bounds real waiting on the bus.

One control period, ``cycle(now)``:

1. the frames that came in since the last cycle; watchdogs at ``now``: age of the last
   torque command, age of each drive's heartbeat;
2. per drive an RPDO1 (controlword, target torque), then SYNC;
3. receive until every NMT-operational drive's TPDO1 and TPDO2 are in or ``rx_timeout``
   has passed; heartbeats, EMCYs and error frames are handled as they come;
4. statusword and feedback checks; return a :class:`CycleResult`.

Steps 1-2 are :meth:`BridgeCore.send_cycle`, 3-4 :meth:`BridgeCore.receive_cycle`: a
bridge with several buses sends on all of them before it receives on any.

Safe-state policy: every fault trips the whole bridge, latched. From the next RPDO on
(in the same cycle for the time-based watchdogs) every drive gets target torque 0 and
controlword QUICK_STOP (0x02): a drive in OPERATION_ENABLED goes to QUICK_STOP_ACTIVE, a
drive in FAULT stays there. All drives, not only the faulty one: the axes are coupled
through the arm, and one axis losing torque while the others keep pushing is not a
safe state. Only :meth:`BridgeCore.reset` (on request) clears a trip.

=======================================  ==========================================
condition                                reaction
=======================================  ==========================================
no fresh torque > command_timeout_periods   torque 0 (WARN, not latched)
no fresh torque > command_quick_stop_periods trip
heartbeat older than heartbeat_timeout    trip
heartbeat NMT state not OPERATIONAL       trip (BOOT_UP: the drive is reconfigured at reset)
EMCY with an error code (not 'reset')     trip
statusword fault bit / left OPERATION_ENABLED  trip
no TPDO1+TPDO2 of a drive in a cycle      WARN; > feedback_timeout_periods cycles: trip
can.CanError on send or receive           trip (CanOperationError: e.g. TX buffer full)
error frame on the bus                    trip
statusword warning bit, malformed frame   WARN
=======================================  ==========================================

Each condition is reported once at its onset as a :class:`Diagnostic`
(:meth:`BridgeCore.drain_diagnostics`); the drive that caused a trip gets an ERROR, the
others a WARN 'quick stop: ...'. BridgeCore is not thread safe: call it from one thread.
"""
from __future__ import annotations

import enum
import math
import time
from collections import deque
from dataclasses import dataclass
from typing import Callable, Mapping, Sequence

import can
import numpy as np

from fj_control.can.cia402 import (SW_FAULT, SW_WARNING, Command, State, decode_state,
                                   next_controlword)
from fj_control.can.codec import (CYCLIC_SYNCHRONOUS_TORQUE, EMCY_BASE, HEARTBEAT_BASE,
                                  I16_MAX, MODES_OF_OPERATION, MODES_OF_OPERATION_DISPLAY,
                                  NMT_COB_ID, RPDO1_BASE, SDO_REQUEST_BASE, SDO_RESPONSE_BASE,
                                  SYNC_COB_ID, TPDO1_BASE, TPDO2_BASE, FrameError, NmtCommand,
                                  NmtState, Sdo, SdoKind, counts_to_rad, describe_sdo_abort,
                                  pack_nmt, pack_rpdo1, pack_sdo_download, pack_sdo_upload,
                                  pack_sync, permille_to_torque, torque_to_permille,
                                  unpack_emcy, unpack_heartbeat, unpack_sdo_response,
                                  unpack_tpdo1, unpack_tpdo2)

BRIDGE = 'can_bridge'        # diagnostic names that are not a drive
BUS = 'can_bus'
COMMAND = 'torque_command'


class Level(enum.IntEnum):
    """Diagnostic levels, equal to diagnostic_msgs/DiagnosticStatus OK/WARN/ERROR/STALE."""

    OK = 0
    WARN = 1
    ERROR = 2
    STALE = 3


@dataclass(frozen=True)
class Diagnostic:
    """One event for /diagnostics: ``name`` is a drive name, 'can_bus', 'torque_command'
    or 'can_bridge'; ``time`` is the bridge time [s] it was detected at."""

    level: Level
    name: str
    message: str
    time: float


class BringUpError(RuntimeError):
    """Bring-up or reset did not reach OPERATION_ENABLED on every drive (message says why)."""


@dataclass(frozen=True)
class JointConfig:
    """One drive on the bus. Torques in N·m at the motor, ``direction`` +1 or -1."""

    name: str
    node_id: int              # CANopen node id 1..127
    counts_per_rev: int       # encoder counts per motor revolution
    rated_torque: float       # [N·m], the 1000 ‰ of 0x6071
    direction: int            # drive sense -> joint sense, for torque, position and velocity
    torque_limit: float       # [N·m], commands are clamped to ±torque_limit

    def __post_init__(self) -> None:
        error = validate_joint_config(self)
        if error:
            raise ValueError(f'joint {self.name!r}: {error}')

    @property
    def label(self) -> str:
        """'axis3 (node 3)', how diagnostics and errors name the drive."""
        return f'{self.name} (node {self.node_id})'


def validate_joint_config(j: JointConfig) -> str:
    """Why ``j`` cannot describe a drive, or '' when it can."""
    if not isinstance(j.name, str) or not j.name:
        return 'name must be a non-empty string'
    if not isinstance(j.node_id, int) or not 1 <= j.node_id <= 127:
        return f'node_id must be an integer 1..127, got {j.node_id!r}'
    if not isinstance(j.counts_per_rev, int) or j.counts_per_rev <= 0:
        return f'counts_per_rev must be a positive integer, got {j.counts_per_rev!r}'
    if j.direction not in (1, -1):
        return f'direction must be 1 or -1, got {j.direction!r}'
    for label in ('rated_torque', 'torque_limit'):
        value = getattr(j, label)
        if not math.isfinite(value) or value <= 0.0:
            return f'{label} must be positive and finite, got {value!r}'
    if j.torque_limit / j.rated_torque * 1000.0 > I16_MAX:
        return (f'torque_limit {j.torque_limit} N·m exceeds what 0x6071 (i16 ‰) can carry '
                f'with rated_torque {j.rated_torque} N·m')
    return ''


def validate_joints(joints: Sequence[JointConfig]) -> str:
    """Why ``joints`` cannot share a bus (empty, duplicate name or node id), or ''."""
    if not joints:
        return 'at least one joint is needed'
    for label in ('name', 'node_id'):
        values = [getattr(j, label) for j in joints]
        duplicates = sorted({v for v in values if values.count(v) > 1}, key=str)
        if duplicates:
            return f'duplicate {label}: {", ".join(map(str, duplicates))}'
    return ''


_JOINT_KEYS = {'node_id': int, 'counts_per_rev': int, 'rated_torque': float,
               'direction': int, 'torque_limit': float}


def joints_from_parameters(params: Mapping) -> tuple[JointConfig, ...]:
    """JointConfigs from a ``ros__parameters`` mapping: ``joints: [names]`` and per name
    either a nested mapping or flattened ``'<name>.<key>'`` entries. ValueError names
    the missing or bad parameter."""
    names = params.get('joints')
    if not names or not all(isinstance(n, str) for n in names):
        raise ValueError("parameter 'joints' must be a non-empty list of joint names")
    joints = []
    for name in names:
        entry = params.get(name)
        if not isinstance(entry, Mapping):
            entry = {k[len(name) + 1:]: v for k, v in params.items()
                     if k.startswith(name + '.')}
        values = {}
        for key, kind in _JOINT_KEYS.items():
            if key not in entry:
                raise ValueError(f"parameter '{name}.{key}' is missing")
            values[key] = kind(entry[key])
        joints.append(JointConfig(name=name, **values))
    error = validate_joints(joints)
    if error:
        raise ValueError(f"parameter 'joints': {error}")
    return tuple(joints)


@dataclass(frozen=True)
class DriveStatus:
    """What the bridge knows of one drive after a cycle."""

    name: str
    node_id: int
    level: Level              # ERROR own fault; WARN stopped or stale feedback; STALE not up
    state: State | None       # from the last statusword; None before the first TPDO1
    statusword: int | None
    nmt_state: NmtState | None
    fresh: bool               # TPDO1 and TPDO2 received in the last cycle
    fault: str                # this drive's own latched fault, '' if none


@dataclass(frozen=True)
class CycleResult:
    """Outcome of one :meth:`BridgeCore.cycle`. Arrays have shape (N,), joint sense."""

    position: np.ndarray      # motor angle [rad], last received (held when not fresh)
    velocity: np.ndarray      # motor velocity [rad/s], last received
    fresh: np.ndarray         # bool: TPDO1 and TPDO2 of this cycle received
    torque: np.ndarray        # target torque put on the bus [N·m], after limit and quantisation
    drives: tuple[DriveStatus, ...]
    operational: bool         # brought up and not tripped: torque commands are applied
    fault: str                # the latched trip reason, '' if none


class _Drive:
    """Mutable per-drive bookkeeping (private)."""

    def __init__(self, index: int, cfg: JointConfig) -> None:
        self.index = index
        self.cfg = cfg
        self.forget()

    def forget(self) -> None:
        self.statusword: int | None = None
        self.state: State | None = None
        self.nmt: NmtState | None = None
        self.last_heartbeat: float | None = None
        self.configured = False         # 0x6060 = 10 written and confirmed since boot
        self.controlword = 0            # last sent
        self.got1 = self.got2 = False   # TPDOs of the current cycle
        self.expected = False
        self.missed = 0
        self.sdo: Sdo | None = None
        self.fault = ''


class BridgeCore:
    """The bridge logic; see the module docstring for the cycle and the safe-state policy.

    Parameters
    ----------
    bus : can.BusABC
        Open bus; the bridge does not shut it down.
    joints : sequence of JointConfig
    period : float
        Control period [s] (one SYNC per :meth:`cycle`; the bring-up step).
    heartbeat_timeout : float
        Heartbeat consumer time per drive [s].
    command_timeout_periods : int
        A torque command older than this many periods is replaced by 0.
    clock, sleep : callables
        Bridge time [s] and a way to wait, for :meth:`bring_up` / :meth:`reset`.
    rx_timeout : float, optional
        Longest wall-clock wait for a cycle's TPDOs [s]; default ``period / 2``.
    send_timeout : float, optional
        Timeout of one ``bus.send`` [s]; default ``period``.
    feedback_timeout_periods : int
        Trip after this many consecutive cycles without a drive's TPDOs.
    command_quick_stop_periods : int, optional
        Trip (quick stop) when the torque command is older than this; default
        ``2 * command_timeout_periods``.
    """

    def __init__(self, bus: can.BusABC, joints: Sequence[JointConfig], period: float,
                 heartbeat_timeout: float, command_timeout_periods: int,
                 clock: Callable[[], float] = time.monotonic, *,
                 sleep: Callable[[float], None] = time.sleep,
                 rx_timeout: float | None = None, send_timeout: float | None = None,
                 feedback_timeout_periods: int = 3,
                 command_quick_stop_periods: int | None = None,
                 max_diagnostics: int = 1000) -> None:
        joints = tuple(joints)
        error = validate_joints(joints)
        if error:
            raise ValueError(f'joints: {error}')
        stop_periods = (2 * command_timeout_periods if command_quick_stop_periods is None
                        else command_quick_stop_periods)
        if not period > 0.0 or not heartbeat_timeout > 0.0:
            raise ValueError('period and heartbeat_timeout must be positive')
        if not 1 <= command_timeout_periods <= stop_periods:
            raise ValueError('need 1 <= command_timeout_periods <= command_quick_stop_periods')
        if feedback_timeout_periods < 0:
            raise ValueError('feedback_timeout_periods must be >= 0')
        self.joints = joints
        self._bus = bus
        self._period = float(period)
        self._heartbeat_timeout = float(heartbeat_timeout)
        self._stale_after = command_timeout_periods * self._period
        self._stop_after = stop_periods * self._period
        self._eps = 1e-6 * self._period
        self._feedback_timeout = feedback_timeout_periods
        self._clock, self._sleep = clock, sleep
        self._rx_timeout = self._period / 2 if rx_timeout is None else float(rx_timeout)
        self._send_timeout = self._period if send_timeout is None else float(send_timeout)
        self._max_rx = 32 + 8 * len(joints)

        self._rated = np.array([j.rated_torque for j in joints])
        self._limit = np.array([j.torque_limit for j in joints])
        self._direction = np.array([j.direction for j in joints])
        self._cpr = np.array([j.counts_per_rev for j in joints])
        self._drives = [_Drive(i, j) for i, j in enumerate(joints)]
        self._rx: dict[int, tuple[Callable[[_Drive, bytes, float], None], _Drive]] = {}
        for d in self._drives:
            for base, handler in ((TPDO1_BASE, self._on_tpdo1), (TPDO2_BASE, self._on_tpdo2),
                                  (HEARTBEAT_BASE, self._on_heartbeat),
                                  (EMCY_BASE, self._on_emcy),
                                  (SDO_RESPONSE_BASE, self._on_sdo)):
                self._rx[base + d.cfg.node_id] = (handler, d)

        n = len(joints)
        self._position_counts = np.zeros(n, dtype=np.int64)
        self._velocity_counts = np.zeros(n, dtype=np.int64)
        self._torque = np.zeros(n)
        self._commanded = np.zeros(n)
        self._command_time: float | None = None
        self._enabled = False           # the last bring-up / reset succeeded
        self._tripped = False
        self._trip_reason = ''
        self._active: set = set()       # conditions reported and not yet cleared
        self._diagnostics: deque[Diagnostic] = deque(maxlen=max_diagnostics)
        self._sent = False              # send_cycle put its SYNC on the bus
        self.malformed_frames = 0

    # -- public API ---------------------------------------------------------------
    @property
    def period(self) -> float:
        """Control period [s]."""
        return self._period

    @property
    def operational(self) -> bool:
        """True when brought up and not tripped: torque commands reach the drives."""
        return self._enabled and not self._tripped

    @property
    def tripped(self) -> bool:
        """True after a fault until a successful :meth:`reset`."""
        return self._tripped

    @property
    def fault(self) -> str:
        """The reason of the latched trip, '' if none."""
        return self._trip_reason

    def bring_up(self, timeout: float, clear_faults: bool = False) -> None:
        """Start every drive and walk it to OPERATION_ENABLED in CST, or raise BringUpError.

        NMT start per node (confirmed by a heartbeat reporting OPERATIONAL); SDO write
        0x6060 = 10 and read back 0x6061; then RPDO/SYNC steps every ``period`` with
        torque 0 and the controlwords of :func:`next_controlword` until every drive
        reports OPERATION_ENABLED. A drive in FAULT is reset only if ``clear_faults``.
        On error all drives get a quick stop and the message names the drive and where
        it stuck, e.g. 'axis3 (node 3) stuck in SWITCH_ON_DISABLED after 0.5 s'.
        """
        for d in self._drives:
            d.forget()
        self._run('bring-up', timeout, clear_faults)

    def reset(self, timeout: float) -> None:
        """Clear faults on request: torque 0 first, fault-reset edge, re-walk to
        OPERATION_ENABLED (drives that rebooted are reconfigured). BringUpError if a
        drive does not come back."""
        self._run('reset', timeout, True)

    def stop(self, reason: str, now: float) -> None:
        """Trip on request (e.g. an e-stop service): the next cycle quick-stops all drives."""
        self._trip(BRIDGE, f'quick stop requested: {reason}', now)

    def set_torque(self, torques, now: float) -> None:
        """Store the joint torques [N·m] (N,) to send from the next cycle on.

        ValueError (and nothing changes) on a wrong shape or a non-finite value.
        Values beyond ±torque_limit are clamped when encoded.
        """
        t = np.asarray(torques, dtype=float)
        if t.shape != self._commanded.shape:
            raise ValueError(f'expected {len(self.joints)} torques, got shape {t.shape}')
        if not np.all(np.isfinite(t)):
            raise ValueError(f'torque command is not finite: {t.tolist()}')
        self._commanded = t.copy()
        self._command_time = float(now)

    def cycle(self, now: float) -> CycleResult:
        """One control period at bridge time ``now`` [s]: watchdogs, RPDOs + SYNC, TPDOs.

        The same as :meth:`send_cycle` then :meth:`receive_cycle`.
        """
        self.send_cycle(now)
        return self.receive_cycle(now)

    def send_cycle(self, now: float) -> None:
        """First half of :meth:`cycle`: watchdogs, then the RPDOs and the SYNC.

        A bridge with several buses sends on all of them before receiving on any, so
        every bus gets its SYNC at (nearly) the same instant. Frames that came in since
        the last cycle (heartbeats, EMCYs) are handled first, so a late cycle does not
        read as a lost heartbeat and an EMCY stops this cycle's RPDOs already.
        """
        self._receive(now, False)
        self._watch_time(now)
        if self.operational:
            controlword = Command.ENABLE_OPERATION.value
            torque = self._commanded if self._command_age(now) <= self._stale_after + self._eps \
                else np.zeros_like(self._commanded)
        else:
            controlword = Command.QUICK_STOP.value
            torque = np.zeros_like(self._commanded)
        self._sent = self._send_pdos(now, [controlword] * len(self._drives), torque)

    def receive_cycle(self, now: float) -> CycleResult:
        """Second half of :meth:`cycle`: the TPDOs of this SYNC, statusword checks."""
        self._receive(now, self._sent)
        self._sent = False
        self._watch_drives(now)
        return CycleResult(
            position=counts_to_rad(self._position_counts, self._cpr, self._direction),
            velocity=counts_to_rad(self._velocity_counts, self._cpr, self._direction),
            fresh=np.array([d.got1 and d.got2 for d in self._drives]),
            torque=self._torque.copy(), drives=self.status(),
            operational=self.operational, fault=self._trip_reason)

    def poll(self, now: float) -> None:
        """Handle the frames waiting on the bus (heartbeats, EMCYs) without sending a SYNC,
        e.g. after another bus's blocking bring-up."""
        self._receive(now, False)

    def status(self) -> tuple[DriveStatus, ...]:
        """Per-drive status for periodic /diagnostics."""
        out = []
        for d in self._drives:
            fresh = d.got1 and d.got2
            if d.fault:
                level = Level.ERROR
            elif not self._enabled and not self._tripped:
                level = Level.STALE
            elif self._tripped or not fresh:
                level = Level.WARN
            else:
                level = Level.OK
            out.append(DriveStatus(d.cfg.name, d.cfg.node_id, level, d.state, d.statusword,
                                   d.nmt, fresh, d.fault))
        return tuple(out)

    def drain_diagnostics(self) -> list[Diagnostic]:
        """The diagnostics recorded since the last call (oldest first), removed."""
        out = list(self._diagnostics)
        self._diagnostics.clear()
        return out

    # -- bring-up -----------------------------------------------------------------
    def _run(self, what: str, timeout: float, clear_faults: bool) -> None:
        start = self._clock()
        deadline = start + timeout
        self._enabled = self._tripped = False
        self._trip_reason = ''
        self._active.clear()
        self._commanded = np.zeros_like(self._commanded)
        self._command_time = None
        for d in self._drives:
            d.fault = ''
            d.missed = 0
        # Torque 0 with bit 7 low first: the fault-reset edge comes from the walk.
        self._exchange(start, [Command.QUICK_STOP.value] * len(self._drives), self._commanded)

        for d in self._drives:
            if d.nmt is not NmtState.OPERATIONAL:
                d.nmt = None    # unknown until a heartbeat after the command
                self._send(NMT_COB_ID, pack_nmt(NmtCommand.START, d.cfg.node_id), start)
        self._wait(what, start, deadline, lambda now: self._receive(now, False),
                   lambda now, d: None if d.nmt is NmtState.OPERATIONAL else self._nmt_blocker(d))

        for d in self._drives:
            if not d.configured:
                self._configure(what, d, start, deadline)

        def step(now: float) -> None:
            controlwords = [self._walk_controlword(d, clear_faults) for d in self._drives]
            self._exchange(now, controlwords, np.zeros_like(self._commanded))
            self._watch_drives(now)

        def hint() -> str:
            faulted = any(d.state in (State.FAULT, State.FAULT_REACTION_ACTIVE)
                          for d in self._drives)
            return ' (reset() clears faults)' if faulted and not clear_faults else ''

        self._wait(what, start, deadline, step,
                   lambda now, d: self._blocker(d, now), hint)
        now = self._clock()
        self._enabled = True
        self._command_time = now
        self._report(Level.OK, BRIDGE, f'{what}: {len(self._drives)} drives in '
                     f'OPERATION_ENABLED (CST) after {now - start:.3g} s', now)

    def _wait(self, what: str, start: float, deadline: float, step: Callable[[float], None],
              blocker: Callable[[float, _Drive], str | None],
              hint: Callable[[], str] = str) -> None:
        """Run ``step(now)`` every period until no drive has a blocker; raise on a trip or
        at the deadline, naming each blocked drive (then ``hint()``)."""
        while True:
            now = self._clock()
            step(now)
            if self._tripped:
                raise self._fail(f'{what} aborted: {self._trip_reason}', now)
            blocked = [(d, b) for d in self._drives if (b := blocker(now, d)) is not None]
            if not blocked:
                return
            if now >= deadline:
                for d, b in blocked:       # each blocked drive gets its own ERROR
                    d.fault = f'{d.cfg.label} {b} after {now - start:.3g} s'
                    self._report(Level.ERROR, d.cfg.name, f'{what} failed: {d.fault}', now)
                raise self._fail('; '.join(f'{d.cfg.label} {b} after {now - start:.3g} s'
                                           for d, b in blocked) + hint(), now)
            self._sleep(self._period)

    def _fail(self, message: str, now: float) -> BringUpError:
        self._enabled = False
        self._trip(BRIDGE, message, now)
        self._exchange(now, [Command.QUICK_STOP.value] * len(self._drives),
                       np.zeros_like(self._commanded))
        return BringUpError(message)

    def _configure(self, what: str, d: _Drive, start: float, deadline: float) -> None:
        """0x6060 := 10 (CST) by SDO, confirmed by reading 0x6061."""
        self._sdo(what, d, pack_sdo_download(MODES_OF_OPERATION, 0, CYCLIC_SYNCHRONOUS_TORQUE,
                                             1, signed=True),
                  MODES_OF_OPERATION, 'write 0x6060:00 (modes of operation) = 10',
                  start, deadline)
        reply = self._sdo(what, d, pack_sdo_upload(MODES_OF_OPERATION_DISPLAY, 0),
                          MODES_OF_OPERATION_DISPLAY,
                          'read 0x6061:00 (modes of operation display)', start, deadline)
        mode = reply.value(signed=True)
        if mode != CYCLIC_SYNCHRONOUS_TORQUE:
            raise self._fail(f'{d.cfg.label} modes of operation display 0x6061 is {mode}, '
                             f'expected 10 (cyclic synchronous torque)', self._clock())
        d.configured = True

    def _sdo(self, what: str, d: _Drive, request: bytes, index: int, text: str,
             start: float, deadline: float) -> Sdo:
        d.sdo = None
        self._send(SDO_REQUEST_BASE + d.cfg.node_id, request, self._clock())
        self._wait(what, start, deadline, lambda now: self._receive(now, False),
                   lambda now, e: None if e is not d or d.sdo is not None
                   else f'sent no SDO response to {text}')
        reply = d.sdo
        if reply.kind is SdoKind.ABORT:
            raise self._fail(f'{d.cfg.label} SDO {text} aborted: '
                             f'{describe_sdo_abort(reply.abort_code)}', self._clock())
        expected = SdoKind.UPLOAD if request[0] >> 5 == 2 else SdoKind.DOWNLOAD
        if reply.kind is not expected or (reply.index, reply.subindex) != (index, 0):
            raise self._fail(f'{d.cfg.label} SDO {text}: unexpected reply {reply}',
                             self._clock())
        return reply

    @staticmethod
    def _nmt_blocker(d: _Drive) -> str:
        if d.nmt is None:     # nothing since the NMT start (or ever)
            return 'sent no heartbeat'
        return f'stuck in NMT {d.nmt.name}'

    def _blocker(self, d: _Drive, now: float) -> str | None:
        """Why ``d`` is not ready for torque, or None."""
        if d.last_heartbeat is None:
            return 'sent no heartbeat'
        age = now - d.last_heartbeat
        if age > self._heartbeat_timeout + self._eps:
            return f'lost its heartbeat (none for {age:.3g} s)'
        if d.nmt is not NmtState.OPERATIONAL:
            return self._nmt_blocker(d)
        if d.state is None:
            return 'stuck in UNKNOWN (no TPDO1)'
        if d.state is not State.OPERATION_ENABLED:
            return f'stuck in {d.state.name}'
        return None

    @staticmethod
    def _walk_controlword(d: _Drive, clear_faults: bool) -> int:
        if d.state is None:
            return Command.QUICK_STOP.value
        if d.state in (State.FAULT, State.FAULT_REACTION_ACTIVE) and not clear_faults:
            return Command.DISABLE_VOLTAGE.value
        return next_controlword(d.state, State.OPERATION_ENABLED, d.controlword)

    # -- bus I/O --------------------------------------------------------------------
    def _send(self, cob: int, data: bytes, now: float) -> bool:
        try:
            self._bus.send(can.Message(arbitration_id=cob, data=data, is_extended_id=False),
                           timeout=self._send_timeout)
        except can.CanError as error:
            self._trip(BUS, f'send of 0x{cob:03X} failed: {error!s}', now, key='send')
            return False
        return True

    def _exchange(self, now: float, controlwords: Sequence[int], torque: np.ndarray) -> None:
        """RPDO1 to every drive, SYNC, then the TPDOs of this SYNC."""
        self._receive(now, self._send_pdos(now, controlwords, torque))

    def _send_pdos(self, now: float, controlwords: Sequence[int], torque: np.ndarray) -> bool:
        """RPDO1 to every drive, then SYNC; False if a send failed (the rest is skipped)."""
        permille = torque_to_permille(torque, self._rated, self._limit, self._direction)
        self._torque = permille_to_torque(permille, self._rated, self._direction)
        sent = True
        for d, controlword, value in zip(self._drives, controlwords, permille.tolist()):
            sent = self._send(RPDO1_BASE + d.cfg.node_id, pack_rpdo1(controlword, value), now)
            if not sent:
                break
            d.controlword = controlword
        return sent and self._send(SYNC_COB_ID, pack_sync(), now)

    def _receive(self, now: float, expect_pdos: bool) -> None:
        """Handle the frames on the bus; if ``expect_pdos``, wait up to ``rx_timeout`` for
        the TPDOs of every NMT-operational drive."""
        for d in self._drives:
            d.got1 = d.got2 = False
            d.expected = expect_pdos and d.nmt is NmtState.OPERATIONAL
        deadline = time.monotonic() + self._rx_timeout
        for _ in range(self._max_rx):
            pending = any(d.expected and not (d.got1 and d.got2) for d in self._drives)
            timeout = max(0.0, deadline - time.monotonic()) if pending else 0.0
            try:
                msg = self._bus.recv(timeout)
            except can.CanError as error:
                self._trip(BUS, f'receive failed: {error!s}', now, key='recv')
                return
            if msg is None:
                return
            self._dispatch(msg, now)

    def _dispatch(self, msg: can.Message, now: float) -> None:
        if msg.is_error_frame:
            self._trip(BUS, f'error frame on the bus (class 0x{msg.arbitration_id:X}, '
                       f'data {bytes(msg.data).hex()})', now, key='error_frame')
            return
        if msg.is_extended_id or msg.is_remote_frame:
            return
        entry = self._rx.get(msg.arbitration_id)
        if entry is None:
            return
        handler, d = entry
        try:
            handler(d, bytes(msg.data), now)
        except FrameError as error:
            self.malformed_frames += 1
            self._raise(('malformed', d.index), Level.WARN, d.cfg.name,
                        f'{d.cfg.label} malformed frame 0x{msg.arbitration_id:03X} '
                        f'dropped: {error}', now)

    def _on_tpdo1(self, d: _Drive, data: bytes, now: float) -> None:
        d.statusword, self._position_counts[d.index] = unpack_tpdo1(data)
        d.got1 = True

    def _on_tpdo2(self, d: _Drive, data: bytes, now: float) -> None:
        self._velocity_counts[d.index] = unpack_tpdo2(data)
        d.got2 = True

    def _on_heartbeat(self, d: _Drive, data: bytes, now: float) -> None:
        d.nmt = unpack_heartbeat(data)
        d.last_heartbeat = now
        if d.nmt is NmtState.BOOT_UP:
            d.configured = False
        if self._enabled and d.nmt is not NmtState.OPERATIONAL:
            rebooted = ': the drive rebooted' if d.nmt is NmtState.BOOT_UP else ''
            self._drive_fault(d, 'nmt', f'reports NMT {d.nmt.name}, expected OPERATIONAL'
                              f'{rebooted}', now)

    def _on_emcy(self, d: _Drive, data: bytes, now: float) -> None:
        emcy = unpack_emcy(data)
        if emcy.is_reset:
            self._report(Level.OK, d.cfg.name, f'{d.cfg.label} EMCY error reset', now)
        else:
            self._drive_fault(d, None, f'EMCY {emcy.description}, error register '
                              f'0x{emcy.register:02X}', now)

    def _on_sdo(self, d: _Drive, data: bytes, now: float) -> None:
        d.sdo = unpack_sdo_response(data)

    # -- watchdogs ------------------------------------------------------------------
    def _command_age(self, now: float) -> float:
        return math.inf if self._command_time is None else now - self._command_time

    def _watch_time(self, now: float) -> None:
        """Command watchdog and heartbeat consumer, before this cycle's RPDOs."""
        if not self._enabled:
            return
        for d in self._drives:
            age = now - d.last_heartbeat
            if age > self._heartbeat_timeout + self._eps:
                self._drive_fault(d, 'heartbeat', f'heartbeat lost: none for {age:.3g} s '
                                  f'(timeout {self._heartbeat_timeout:g} s)', now)
        if not self.operational:
            return
        age = self._command_age(now)
        if age > self._stop_after + self._eps:
            self._trip(COMMAND, f'no torque command for {age * 1e3:.3g} ms (quick stop after '
                       f'{self._stop_after * 1e3:.3g} ms)', now, key='command')
        elif age > self._stale_after + self._eps:
            self._raise('stale', Level.WARN, COMMAND, f'no fresh torque command for '
                        f'{age * 1e3:.3g} ms: torque 0', now)
        else:
            self._active.discard('stale')

    def _watch_drives(self, now: float) -> None:
        """Statusword and feedback checks, after this cycle's TPDOs."""
        for d in self._drives:
            if d.got1:
                try:
                    d.state = decode_state(d.statusword)
                except ValueError as error:
                    d.state = None
                    if self._enabled:
                        self._drive_fault(d, 'statusword', str(error), now)
                if d.statusword & SW_WARNING:
                    self._raise(('warning', d.index), Level.WARN, d.cfg.name,
                                f'{d.cfg.label} warning bit set (statusword '
                                f'0x{d.statusword:04X})', now)
                else:
                    self._active.discard(('warning', d.index))
            if not self._enabled:
                continue
            if d.got1 and d.statusword & SW_FAULT:
                name = d.state.name if d.state is not None else 'FAULT'
                self._drive_fault(d, 'fault', f'in {name} (statusword 0x{d.statusword:04X}, '
                                  f'fault bit set)', now)
            elif d.got1 and self.operational and d.state is not State.OPERATION_ENABLED:
                name = d.state.name if d.state is not None else 'UNKNOWN'
                self._drive_fault(d, 'state', f'left OPERATION_ENABLED: {name} (statusword '
                                  f'0x{d.statusword:04X})', now)
            if not d.expected:
                continue
            if d.got1 and d.got2:
                d.missed = 0
                self._active.discard(('feedback', d.index))
                continue
            d.missed += 1
            missing = ' and '.join(name for name, got in (('TPDO1', d.got1), ('TPDO2', d.got2))
                                   if not got)
            self._raise(('feedback', d.index), Level.WARN, d.cfg.name,
                        f'{d.cfg.label} no {missing} this cycle: feedback held', now)
            if d.missed > self._feedback_timeout:
                self._drive_fault(d, 'feedback_timeout', f'no {missing} for {d.missed} cycles',
                                  now)

    # -- diagnostics and trips ----------------------------------------------------
    def _report(self, level: Level, name: str, message: str, now: float) -> None:
        self._diagnostics.append(Diagnostic(level, name, message, float(now)))

    def _raise(self, key, level: Level, name: str, message: str, now: float) -> bool:
        """Report a condition at its onset only; True if it was new."""
        if key in self._active:
            return False
        self._active.add(key)
        self._report(level, name, message, now)
        return True

    def _trip(self, name: str, message: str, now: float, key=None) -> None:
        """ERROR for ``name`` and, on the first trip, a quick stop of every drive."""
        if key is not None and not self._raise(key, Level.ERROR, name, message, now):
            return
        if key is None:
            self._report(Level.ERROR, name, message, now)
        if self._tripped:
            return
        self._tripped = True
        self._trip_reason = message
        for d in self._drives:
            if d.cfg.name != name and not d.fault:
                self._report(Level.WARN, d.cfg.name, f'quick stop: {message}', now)

    def _drive_fault(self, d: _Drive, key: str | None, message: str, now: float) -> None:
        text = f'{d.cfg.label} {message}'
        if key is None or (key, d.index) not in self._active:
            d.fault = text
        self._trip(d.cfg.name, text, now, key=None if key is None else (key, d.index))
