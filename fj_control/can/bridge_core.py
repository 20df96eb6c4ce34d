"""The CAN bridge between the torque controller and CiA 402 drives, pure of rclpy.

:class:`BridgeCore` talks to N drives in cyclic synchronous torque mode (CST, 0x6060
= 10) over a python-can bus that is passed in. It never starts a thread and reads no
clock in its logic: :meth:`BridgeCore.cycle` takes ``now``; the blocking
:meth:`BridgeCore.bring_up` and :meth:`BridgeCore.reset` use the injected ``clock``
and ``sleep``. The one other clock read is the deadline of the blocking receive in a
cycle (``rx_timeout`` on ``rx_clock``, the monotonic clock by default), which bounds real
waiting on the bus.

One control period, ``cycle(now)``:

1. the frames that came in since the last cycle; watchdogs at ``now``: age of the last
   torque command, age of each drive's heartbeat;
2. per drive an RPDO1 (controlword, target torque), then SYNC;
3. receive until every NMT-operational drive's TPDO1 and TPDO2 are in or ``rx_timeout``
   has passed; heartbeats, EMCYs and error frames are handled as they come;
4. statusword and feedback checks, the next bring-up step, the bridge's own heartbeat
   (COB-ID 0x700 + ``protection.node_id``) when due; return a :class:`CycleResult`.

Steps 1-2 are :meth:`BridgeCore.send_cycle`, 3-4 :meth:`BridgeCore.receive_cycle`: a
bridge with several buses sends on all of them before it receives on any.

Bring-up is carried out by these cycles too (:class:`Phase`), so SYNC and RPDOs run on
every bus from the first period: :meth:`BridgeCore.begin`, then per drive the SDO
transfers of :class:`DriveProtection` (watchdogs written and read back, settings and PDO
records checked), NMT start, the walk to SWITCHED_ON, READY; :meth:`BridgeCore.enable`
sends 0x0F with the caller's first torque. :func:`bring_up_all` / :func:`enable_all`
do that for several buses in one loop: no drive is enabled unless every drive on every
bus is SWITCHED_ON, and all are enabled in the same cycle.

Safe-state policy: every fault trips the whole bridge, latched. From the next RPDO on
(in the same cycle for the time-based watchdogs) every drive gets target torque 0 and
controlword QUICK_STOP (0x02): a drive in OPERATION_ENABLED goes to QUICK_STOP_ACTIVE (and
with 0x605A = 1..4 on to SWITCH_ON_DISABLED), a drive in FAULT stays there. All drives,
not only the faulty one: the axes are coupled through the arm, and one axis losing
torque while the others keep pushing is not a safe state. Only :meth:`BridgeCore.reset`
(on request) clears a trip.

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
error frame: bus off, error passive       trip
other error frames                        WARN per kind, counted; > error_frame_limit
                                          per error_frame_window: trip
two TPDO1 for one SYNC, heartbeats faster
than half the drive's 0x1017              trip (two devices answer as one node id)
statusword warning bit, malformed frame   WARN (malformed frames counted per drive)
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

from fj_control.can import codec
from fj_control.can.cia402 import (SW_FAULT, SW_WARNING, Command, State, decode_state,
                                   next_controlword)
from fj_control.can.codec import (CYCLIC_SYNCHRONOUS_TORQUE, EMCY_BASE, HEARTBEAT_BASE,
                                  I16_MAX, MODES_OF_OPERATION, MODES_OF_OPERATION_DISPLAY,
                                  NMT_COB_ID, RPDO1_BASE, SDO_REQUEST_BASE, SDO_RESPONSE_BASE,
                                  SYNC_COB_ID, TPDO1_BASE, TPDO2_BASE, FrameError, NmtCommand,
                                  NmtState, Sdo, SdoKind, counts_to_rad, describe_sdo_abort,
                                  pack_heartbeat, pack_nmt, pack_rpdo1, pack_sdo_download,
                                  pack_sdo_upload, pack_sync, permille_to_torque,
                                  torque_to_permille, unpack_emcy, unpack_heartbeat,
                                  unpack_sdo_response, unpack_tpdo1, unpack_tpdo2)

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
class DriveProtection:
    """What the bridge writes into each drive and checks at bring-up (CiA 301 / 402).

    The bridge is a heartbeat producer (COB-ID 0x700 + ``node_id``, every
    ``heartbeat_period`` s, from the start of a bring-up on); each drive's heartbeat
    consumer 0x1016:01 is set to watch it with ``consumer_time`` (bits 16..23 node id,
    bits 0..15 the time in ms), its RPDO1 deadline 0x1400:05 to ``rpdo_timeout`` (0: not
    written) and its abort connection option 0x6007 to ``abort_connection`` (3: quick
    stop). Every written value is read back. With ``check_settings`` the bridge reads
    0x6076 (must be the rated torque), 0x6072 (the torque limit), 0x605A (must be
    ``quick_stop_option``), 0x1017 (at most half the bridge's heartbeat_timeout) and the
    PDO records (COB-IDs, synchronous transmission, the mapping of codec.*_LAYOUT); with
    ``configure_pdos`` it first writes those records by the CiA 301 procedure.
    """

    node_id: int = 127
    heartbeat_period: float = 0.005
    consumer_time: float = 0.02
    rpdo_timeout: float = 0.01
    abort_connection: int = codec.ABORT_QUICK_STOP
    quick_stop_option: int = 2
    check_settings: bool = True
    configure_pdos: bool = False

    def __post_init__(self) -> None:
        error = validate_protection(self)
        if error:
            raise ValueError(error)


def validate_protection(p: DriveProtection) -> str:
    """Why ``p`` cannot protect the drives, or ''."""
    if not isinstance(p.node_id, int) or not 1 <= p.node_id <= 127:
        return f"heartbeat 'node_id' must be 1..127, got {p.node_id!r}"
    if not math.isfinite(p.heartbeat_period) or p.heartbeat_period <= 0.0:
        return f'heartbeat_period must be positive, got {p.heartbeat_period!r}'
    if not 2 * p.heartbeat_period <= p.consumer_time <= 65.535:
        return (f'drive consumer_time ({p.consumer_time:g} s) must cover two bridge '
                f'heartbeats ({2 * p.heartbeat_period:g} s) and fit 16 bits of ms')
    if not 0.0 <= p.rpdo_timeout <= 65.535:
        return f'rpdo_timeout must be 0 (off) .. 65.535 s, got {p.rpdo_timeout!r}'
    if p.abort_connection not in (codec.ABORT_FAULT, codec.ABORT_DISABLE_VOLTAGE,
                                  codec.ABORT_QUICK_STOP):
        return (f'abort_connection (0x6007) must be 1 (fault), 2 (disable voltage) or 3 '
                f'(quick stop), got {p.abort_connection!r}')
    if p.quick_stop_option not in (1, 2, 3, 4):
        return (f'quick_stop_option (0x605A) must be 1..4 (stop, then SWITCH_ON_DISABLED: '
                f'5..8 would let a controlword 0x0F re-enable a quick-stopped drive), got '
                f'{p.quick_stop_option!r}')
    return ''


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
    malformed: int = 0        # frames of this drive that did not decode, ever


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
        self.malformed = 0              # frames of this drive that did not decode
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
        self.jobs: deque[_Job] = deque()   # SDO transfers still to do at bring-up
        self.asked = False              # the first job's request is on the bus
        self.reached = False            # reported OPERATION_ENABLED since the enable
        self.producer_time = 0.0        # its 0x1017 [s], read at bring-up (0: unknown)
        self.beats: deque[float] = deque()  # times of its recent heartbeats


@dataclass(frozen=True)
class _Job:
    """One SDO transfer of the bring-up and what the reply must satisfy."""

    request: bytes
    index: int
    subindex: int
    text: str                                   # 'write 0x6060:00 (modes of operation) = 10'
    check: Callable[[Sdo], str] | None = None   # why the reply is wrong, '' if right


class Phase(enum.Enum):
    """Where a bridge is between :meth:`BridgeCore.begin` and torque on the drives."""

    IDLE = 'idle'            # never brought up, or a bring-up failed (then tripped)
    CONFIGURE = 'configure'  # SDO: protection written and read back, settings checked
    START = 'start'          # NMT start sent, waiting for OPERATIONAL heartbeats
    WALK = 'walk'            # controlwords towards SWITCHED_ON
    READY = 'ready'          # every drive SWITCHED_ON: waiting for enable(torque)
    ENABLING = 'enabling'    # 0x0F with the first torque sent, waiting for OPERATION_ENABLED
    ENABLED = 'enabled'      # every drive reported OPERATION_ENABLED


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
        Longest wait for a cycle's TPDOs [s] on ``rx_clock``; default ``period / 2``.
    rx_clock : callable, optional
        The clock of that wait (default ``time.monotonic``; a wire model's in tests).
    send_timeout : float, optional
        Timeout of one ``bus.send`` [s]; default ``period``.
    feedback_timeout_periods : int
        Trip after this many consecutive cycles without a drive's TPDOs.
    command_quick_stop_periods : int, optional
        Trip (quick stop) when the torque command is older than this; default
        ``2 * command_timeout_periods``.
    protection : DriveProtection, optional
        Heartbeat producer and what is written into / checked in the drives; default
        ``DriveProtection()``.
    error_frame_limit : int
        Error frames tolerated per ``error_frame_window`` s before a trip (counted and
        reported below that); error passive and bus off trip at once.
    """

    def __init__(self, bus: can.BusABC, joints: Sequence[JointConfig], period: float,
                 heartbeat_timeout: float, command_timeout_periods: int,
                 clock: Callable[[], float] = time.monotonic, *,
                 sleep: Callable[[float], None] = time.sleep,
                 rx_timeout: float | None = None, send_timeout: float | None = None,
                 rx_clock: Callable[[], float] = time.monotonic,
                 feedback_timeout_periods: int = 3,
                 command_quick_stop_periods: int | None = None,
                 protection: DriveProtection | None = None,
                 error_frame_limit: int = 10, error_frame_window: float = 1.0,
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
        self.protection = DriveProtection() if protection is None else protection
        if self.protection.node_id in {j.node_id for j in joints}:
            raise ValueError(f'the bridge heartbeat node id {self.protection.node_id} is a '
                             f'drive\'s node id')
        if error_frame_limit < 0 or not error_frame_window > 0.0:
            raise ValueError('error_frame_limit must be >= 0 and error_frame_window > 0')
        self.joints = joints
        self._bus = bus
        self._period = float(period)
        self._heartbeat_timeout = float(heartbeat_timeout)
        self._stale_after = command_timeout_periods * self._period
        self._stop_after = stop_periods * self._period
        self._eps = 1e-6 * self._period
        self._feedback_timeout = feedback_timeout_periods
        self._clock, self._sleep = clock, sleep
        self._rx_clock = rx_clock
        self._rx_timeout = self._period / 2 if rx_timeout is None else float(rx_timeout)
        self._send_timeout = self._period if send_timeout is None else float(send_timeout)
        self._max_rx = 32 + 8 * len(joints)
        self._error_limit, self._error_window = int(error_frame_limit), float(error_frame_window)
        self._error_times: deque[float] = deque()
        self.error_frames = 0           # every error frame seen
        self.error_kinds: dict[str, int] = {}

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
        self._phase = Phase.IDLE
        self._what = 'bring-up'
        self._start = self._deadline = 0.0
        self._clear_faults = False
        self._tripped = False
        self._trip_reason = ''
        self._active: set = set()       # conditions reported and not yet cleared
        self._diagnostics: deque[Diagnostic] = deque(maxlen=max_diagnostics)
        self._sent = False              # send_cycle put its SYNC on the bus
        self._next_heartbeat: float | None = None
        self.failure = ''               # why the last bring-up failed ('' if it did not)
        self.malformed_frames = 0

    # -- public API ---------------------------------------------------------------
    @property
    def period(self) -> float:
        """Control period [s]."""
        return self._period

    @property
    def _enabled(self) -> bool:
        return self._phase in (Phase.ENABLING, Phase.ENABLED)

    @property
    def phase(self) -> Phase:
        """Where the bring-up is (:class:`Phase`)."""
        return self._phase

    @property
    def ready(self) -> bool:
        """Every drive SWITCHED_ON and nothing tripped: :meth:`enable` may be called."""
        return self._phase is Phase.READY and not self._tripped

    @property
    def operational(self) -> bool:
        """True when enabled and not tripped: torque commands reach the drives."""
        return self._enabled and not self._tripped

    @property
    def tripped(self) -> bool:
        """True after a fault until a successful :meth:`reset`."""
        return self._tripped

    @property
    def fault(self) -> str:
        """The reason of the latched trip, '' if none."""
        return self._trip_reason

    @property
    def malformed_by_drive(self) -> dict[str, int]:
        """Frames that did not decode, per drive name (since construction)."""
        return {d.cfg.name: d.malformed for d in self._drives}

    def bring_up(self, timeout: float, clear_faults: bool = False, torque=None) -> None:
        """Configure, start and enable every drive, or raise BringUpError (blocking).

        :func:`bring_up_all` of this bridge alone, then :meth:`enable` with ``torque``
        (default 0 N·m: the caller asks for no holding torque) and cycles until every
        drive reports OPERATION_ENABLED. On error all drives get a quick stop and the
        message names the drive and where it stuck, e.g. 'axis3 (node 3) stuck in
        SWITCH_ON_DISABLED after 0.5 s'.
        """
        what = 'reset' if clear_faults else 'bring-up'
        bring_up_all([self], timeout, clear_faults, self._clock, self._sleep, what)
        enable_all([self], [np.zeros(len(self.joints)) if torque is None else torque],
                   self._clock(), self._sleep)

    def reset(self, timeout: float, torque=None) -> None:
        """Clear faults on request: torque 0, fault-reset edge, re-walk (drives that rebooted
        are reconfigured), enable with ``torque``. BringUpError if a drive does not come
        back."""
        self.bring_up(timeout, True, torque)

    def begin(self, what: str, now: float, timeout: float, clear_faults: bool) -> None:
        """Start a bring-up (``what``: 'bring-up' or 'reset') that the following cycles
        carry out: SDO configuration and checks, NMT start, walk to SWITCHED_ON, then
        :attr:`ready`. Torque is 0 and the trip is cleared; faults in the drives are
        reset only with ``clear_faults``. Past ``now + timeout`` without being enabled
        the bridge trips, naming each drive that held it up."""
        self._what, self._start, self._deadline = what, float(now), float(now) + timeout
        self._clear_faults = clear_faults
        self.failure = ''
        self._tripped = False
        self._trip_reason = ''
        self._active.clear()
        self._commanded = np.zeros_like(self._commanded)
        self._command_time = None
        self._phase = Phase.CONFIGURE
        for d in self._drives:
            if what == 'bring-up':
                d.forget()
            d.fault = ''
            d.missed = 0
            d.beats.clear()
            d.reached = False
            d.asked = False
            d.jobs = deque() if d.configured else deque(self._jobs(d))

    def enable(self, torques, now: float) -> None:
        """Enable every drive in the next cycle, with ``torques`` [N·m] (N,) in the same
        RPDO as controlword 0x0F: the holding torque the controller asked for. ValueError
        unless :attr:`ready` (or on a bad torque, see :meth:`set_torque`)."""
        if not self.ready:
            raise ValueError(f'enable needs every drive SWITCHED_ON (phase {self._phase.value}'
                             f'{", tripped: " + self._trip_reason if self._tripped else ""})')
        self.set_torque(torques, now)
        self._phase = Phase.ENABLING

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

        The controlword is state-aware: 0x0F (enable operation) only to a drive whose
        last statusword showed OPERATION_ENABLED, or in the enable cycle to one in
        SWITCHED_ON; every other drive gets the walk of the bring-up or, tripped, 0x02.
        """
        self._receive(now, False)
        self._watch_time(now)
        zero = np.zeros_like(self._commanded)
        if self._tripped or self._phase is Phase.IDLE:
            controlwords, torque = [Command.QUICK_STOP.value] * len(self._drives), zero
        elif self._enabled:
            fresh = self._command_age(now) <= self._stale_after + self._eps
            torque = self._commanded if fresh else zero
            controlwords = [self._cyclic_controlword(d) for d in self._drives]
        else:
            for d in self._drives:
                self._ask(d, now)
            controlwords = [self._walk_controlword(d) for d in self._drives]
            torque = zero
        self._sent = self._send_pdos(now, controlwords, torque)

    def receive_cycle(self, now: float) -> CycleResult:
        """Second half of :meth:`cycle`: the TPDOs of this SYNC, statusword checks, the
        next step of a bring-up, and the bridge's heartbeat when it is due."""
        self._receive(now, self._sent)
        self._sent = False
        self._watch_drives(now)
        self._advance(now)
        self._produce_heartbeat(now)     # after the TPDOs: not in their receive window
        return CycleResult(
            position=counts_to_rad(self._position_counts, self._cpr, self._direction),
            velocity=counts_to_rad(self._velocity_counts, self._cpr, self._direction),
            fresh=np.array([d.got1 and d.got2 for d in self._drives]),
            torque=self._torque.copy(), drives=self.status(),
            operational=self.operational, fault=self._trip_reason)

    def poll(self, now: float) -> None:
        """Handle the frames waiting on the bus (heartbeats, EMCYs) without sending a SYNC."""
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
                                   d.nmt, fresh, d.fault, d.malformed))
        return tuple(out)

    def drain_diagnostics(self) -> list[Diagnostic]:
        """The diagnostics recorded since the last call (oldest first), removed."""
        out = list(self._diagnostics)
        self._diagnostics.clear()
        return out

    # -- bring-up -----------------------------------------------------------------
    def _jobs(self, d: _Drive) -> list[_Job]:
        """The SDO transfers that configure and check drive ``d``, in order."""
        p, j, jobs = self.protection, d.cfg, []

        def read(index, sub, name, check):
            jobs.append(_Job(pack_sdo_upload(index, sub), index, sub,
                             f'read 0x{index:04X}:{sub:02X} ({name})', check))

        def write(index, sub, name, value, size, signed=False, verify=True):
            jobs.append(_Job(pack_sdo_download(index, sub, value, size, signed), index, sub,
                             f'write 0x{index:04X}:{sub:02X} ({name}) = {_hex(value, size)}'))
            if verify:
                read(index, sub, name, _equals(value, size, signed,
                                               f'0x{index:04X}:{sub:02X} ({name})', size == 4))

        if p.check_settings:
            rated = round(1000 * j.rated_torque)
            read(codec.MOTOR_RATED_TORQUE, 0, 'motor rated torque', _equals(
                rated, 4, False, f'0x6076 motor rated torque [mN·m] (rated_torque '
                f'{j.rated_torque:g} N·m)'))
            limit = round(1000 * j.torque_limit / j.rated_torque)
            read(codec.MAX_TORQUE, 0, 'max torque', _equals(
                limit, 2, False, f'0x6072 max torque [‰ of rated] (torque_limit '
                f'{j.torque_limit:g} N·m)'))
            read(codec.QUICK_STOP_OPTION, 0, 'quick stop option code', _equals(
                p.quick_stop_option, 2, True, '0x605A quick stop option code'))
            most = self._heartbeat_timeout / 2

            def producer(reply: Sdo) -> str:
                ms = reply.value()
                d.producer_time = ms / 1000.0
                return '' if 0 < ms <= round(most * 1000) else (
                    f'0x1017 producer heartbeat time is {ms} ms, expected 1..'
                    f'{round(most * 1000)} ms (half the bridge\'s heartbeat_timeout '
                    f'{self._heartbeat_timeout:g} s)')
            read(codec.PRODUCER_HEARTBEAT_TIME, 0, 'producer heartbeat time', producer)
        layouts = ((codec.RPDO1_COMMUNICATION, codec.RPDO1_MAPPING, RPDO1_BASE,
                    codec.RPDO1_LAYOUT, 'RPDO1'),
                   (codec.TPDO1_COMMUNICATION, codec.TPDO1_MAPPING, TPDO1_BASE,
                    codec.TPDO1_LAYOUT, 'TPDO1'),
                   (codec.TPDO2_COMMUNICATION, codec.TPDO2_MAPPING, TPDO2_BASE,
                    codec.TPDO2_LAYOUT, 'TPDO2'))
        for comm, mapping, base, layout, name in layouts:
            cob = base + j.node_id
            if p.configure_pdos:     # CiA 301: disable, count 0, entries, count, enable
                write(comm, 1, f'{name} COB-ID', cob | codec.PDO_INVALID, 4, verify=False)
                write(mapping, 0, f'{name} mapped objects', 0, 1, verify=False)
                for i, entry in enumerate(layout, 1):
                    write(mapping, i, f'{name} mapping {i}', entry, 4, verify=False)
                write(mapping, 0, f'{name} mapped objects', len(layout), 1, verify=False)
                write(comm, 2, f'{name} transmission type', 1, 1, verify=False)
                write(comm, 1, f'{name} COB-ID', cob, 4, verify=False)
            if p.check_settings or p.configure_pdos:
                read(comm, 1, f'{name} COB-ID', _equals(cob, 4, False, f'0x{comm:04X}:01 '
                                                        f'{name} COB-ID (valid)', True))
                rx = name.startswith('R')
                read(comm, 2, f'{name} transmission type', _sync_type(comm, name, rx))
                read(mapping, 0, f'{name} mapped objects', _equals(
                    len(layout), 1, False, f'0x{mapping:04X}:00 {name} number of mapped '
                    f'objects'))
                for i, entry in enumerate(layout, 1):
                    read(mapping, i, f'{name} mapping {i}', _equals(
                        entry, 4, False, f'0x{mapping:04X}:{i:02X} {name} mapped object', True))
        write(codec.CONSUMER_HEARTBEAT_TIME, 1, 'consumer heartbeat time',
              codec.heartbeat_consumer_entry(p.node_id, round(p.consumer_time * 1000)), 4)
        write(codec.ABORT_CONNECTION_OPTION, 0, 'abort connection option code',
              p.abort_connection, 2, signed=True)
        if p.rpdo_timeout > 0.0:
            write(codec.RPDO1_COMMUNICATION, codec.PDO_EVENT_TIMER, 'RPDO1 event timer',
                  round(p.rpdo_timeout * 1000), 2)
        jobs.append(_Job(pack_sdo_download(MODES_OF_OPERATION, 0, CYCLIC_SYNCHRONOUS_TORQUE,
                                           1, signed=True), MODES_OF_OPERATION, 0,
                         'write 0x6060:00 (modes of operation) = 10'))

        def cst(reply: Sdo) -> str:
            mode = reply.value(signed=True)
            return '' if mode == CYCLIC_SYNCHRONOUS_TORQUE else (
                f'modes of operation display 0x6061 is {mode}, expected 10 (cyclic '
                f'synchronous torque)')
        jobs.append(_Job(pack_sdo_upload(MODES_OF_OPERATION_DISPLAY, 0),
                         MODES_OF_OPERATION_DISPLAY, 0,
                         'read 0x6061:00 (modes of operation display)', cst))
        return jobs

    def _ask(self, d: _Drive, now: float) -> None:
        """Put ``d``'s next SDO request on the bus if none is outstanding."""
        if self._phase is Phase.CONFIGURE and d.jobs and not d.asked:
            d.sdo = None
            d.asked = self._send(SDO_REQUEST_BASE + d.cfg.node_id, d.jobs[0].request, now)

    def _on_sdo_reply(self, d: _Drive, now: float) -> None:
        """Check the reply to ``d``'s outstanding request; the next request follows."""
        job, reply = d.jobs[0], d.sdo
        d.sdo, d.asked = None, False
        if reply.kind is SdoKind.ABORT:
            self._fail(f'{d.cfg.label} SDO {job.text} aborted: '
                       f'{describe_sdo_abort(reply.abort_code)}', now)
            return
        expected = SdoKind.UPLOAD if job.request[0] >> 5 == 2 else SdoKind.DOWNLOAD
        if reply.kind is not expected or (reply.index, reply.subindex) != (job.index,
                                                                          job.subindex):
            self._fail(f'{d.cfg.label} SDO {job.text}: unexpected reply {reply}', now)
            return
        error = job.check(reply) if job.check is not None else ''
        if error:
            self._fail(f'{d.cfg.label} {error}', now)
            return
        d.jobs.popleft()
        if not d.jobs:
            d.configured = True
        self._ask(d, now)

    def _advance(self, now: float) -> None:
        """The next bring-up step once every drive has done the current one."""
        if self._tripped or self._phase in (Phase.IDLE, Phase.ENABLED):
            return
        phase = self._phase
        if phase is Phase.CONFIGURE and all(not d.jobs for d in self._drives):
            self._phase = phase = Phase.START
            for d in self._drives:
                if d.nmt is not NmtState.OPERATIONAL:
                    d.nmt = None    # unknown until a heartbeat after the command
                    self._send(NMT_COB_ID, pack_nmt(NmtCommand.START, d.cfg.node_id), now)
            return
        blocked = [(d, b) for d in self._drives if (b := self._blocker(d, now)) is not None]
        if not blocked:
            if phase is Phase.READY:
                self._deadline_check(now)
            elif phase is Phase.START:
                self._phase = Phase.WALK
            elif phase is Phase.WALK:
                self._phase = Phase.READY
            elif phase is Phase.ENABLING:
                self._phase = Phase.ENABLED
                self._report(Level.OK, BRIDGE, f'{self._what}: {len(self._drives)} drives in '
                             f'OPERATION_ENABLED (CST) after {now - self._start:.3g} s', now)
            return
        if phase is Phase.READY:       # a drive left SWITCHED_ON while waiting
            d, b = blocked[0]
            self._fail(f'{d.cfg.label} {b} while waiting to be enabled', now)
            return
        if now >= self._deadline - self._eps:
            faulted = any(d.state in (State.FAULT, State.FAULT_REACTION_ACTIVE)
                          for d, _ in blocked)
            hint = ' (reset() clears faults)' if faulted and not self._clear_faults else ''
            for d, b in blocked:       # each blocked drive gets its own ERROR
                d.fault = f'{d.cfg.label} {b} after {now - self._start:.3g} s'
                self._report(Level.ERROR, d.cfg.name, f'{self._what} failed: {d.fault}', now)
            self._fail('; '.join(f'{d.cfg.label} {b} after {now - self._start:.3g} s'
                                 for d, b in blocked) + hint, now)

    def fail(self, message: str, now: float) -> None:
        """End a bring-up with ``message`` (e.g. another bus failed): trip, none enabled."""
        self._fail(message, now)

    def _fail(self, message: str, now: float) -> None:
        self._phase = Phase.IDLE
        if not self._tripped:
            self.failure = message
        self._trip(BRIDGE, message, now)

    def failure_reason(self) -> str:
        """Why the last bring-up failed: its own message, or 'X aborted: <trip>'."""
        if self.failure:
            return self.failure
        return f'{self._what} aborted: {self._trip_reason}' if self._tripped else ''


    def _deadline_check(self, now: float) -> None:
        """READY is held only until the bring-up deadline: without a torque to enable with,
        the bring-up fails."""
        if self._phase is Phase.READY and not self._tripped and \
                now >= self._deadline - self._eps:
            self._fail(f'no torque command to enable with within '
                       f'{self._deadline - self._start:.3g} s of the {self._what}', now)

    @staticmethod
    def _nmt_blocker(d: _Drive) -> str:
        if d.nmt is None:     # nothing since the NMT start (or ever)
            return 'sent no heartbeat'
        return f'stuck in NMT {d.nmt.name}'

    def _blocker(self, d: _Drive, now: float) -> str | None:
        """Why ``d`` has not finished the current bring-up phase, or None."""
        if self._phase is Phase.CONFIGURE:
            return f'sent no SDO response to {d.jobs[0].text}' if d.jobs else None
        if d.last_heartbeat is None or (self._phase is Phase.START and d.nmt is None):
            return 'sent no heartbeat'
        age = now - d.last_heartbeat
        if age > self._heartbeat_timeout + self._eps:
            return f'lost its heartbeat (none for {age:.3g} s)'
        if d.nmt is not NmtState.OPERATIONAL:
            return self._nmt_blocker(d)
        if self._phase is Phase.START:
            return None
        target = State.OPERATION_ENABLED if self._phase is Phase.ENABLING else \
            State.SWITCHED_ON
        if d.state is None:
            return 'stuck in UNKNOWN (no TPDO1)'
        if d.state is not target:
            return f'stuck in {d.state.name}'
        return None

    def _walk_controlword(self, d: _Drive) -> int:
        """Towards SWITCHED_ON (FAULT only with clear_faults); QUICK_STOP before any TPDO1
        and while configuring."""
        if d.state is None or self._phase in (Phase.CONFIGURE, Phase.START):
            return Command.QUICK_STOP.value
        if d.state in (State.FAULT, State.FAULT_REACTION_ACTIVE) and not self._clear_faults:
            return Command.DISABLE_VOLTAGE.value
        return next_controlword(d.state, State.SWITCHED_ON, d.controlword)

    def _cyclic_controlword(self, d: _Drive) -> int:
        """0x0F only to a drive that showed OPERATION_ENABLED (or SWITCHED_ON while
        enabling); any other drive gets 0x02 and the trip follows in the receive."""
        if d.state is State.OPERATION_ENABLED or (
                self._phase is Phase.ENABLING and d.state is State.SWITCHED_ON):
            return Command.ENABLE_OPERATION.value
        return Command.QUICK_STOP.value

    def _produce_heartbeat(self, now: float) -> None:
        """The bridge's heartbeat (NMT OPERATIONAL) every protection.heartbeat_period."""
        if self._phase is Phase.IDLE and not self._tripped:
            return           # never brought up: nothing to protect yet
        if self._next_heartbeat is None or now >= self._next_heartbeat - self._eps:
            self._send(HEARTBEAT_BASE + self.protection.node_id,
                       pack_heartbeat(NmtState.OPERATIONAL), now)
            base = now if self._next_heartbeat is None else self._next_heartbeat
            self._next_heartbeat = max(base + self.protection.heartbeat_period, now)

    # -- bus I/O --------------------------------------------------------------------
    def _send(self, cob: int, data: bytes, now: float) -> bool:
        try:
            self._bus.send(can.Message(arbitration_id=cob, data=data, is_extended_id=False),
                           timeout=self._send_timeout)
        except can.CanError as error:
            self._trip(BUS, f'send of 0x{cob:03X} failed: {error!s}', now, key='send')
            return False
        return True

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
        deadline = self._rx_clock() + self._rx_timeout
        for _ in range(self._max_rx):
            pending = any(d.expected and not (d.got1 and d.got2) for d in self._drives)
            timeout = max(0.0, deadline - self._rx_clock()) if pending else 0.0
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
            self._on_error_frame(msg, now)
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
            d.malformed += 1
            self._raise(('malformed', d.index), Level.WARN, d.cfg.name,
                        f'{d.cfg.label} malformed frame 0x{msg.arbitration_id:03X} '
                        f'dropped: {error}', now)

    def _on_error_frame(self, msg: can.Message, now: float) -> None:
        """Bus off and error passive trip; other error frames are counted by kind and trip
        only above error_frame_limit per error_frame_window."""
        kind, fatal = codec.classify_error_frame(msg.arbitration_id, bytes(msg.data))
        self.error_frames += 1
        self.error_kinds[kind] = self.error_kinds.get(kind, 0) + 1
        text = (f'error frame on the bus (class 0x{msg.arbitration_id:X}, {kind}, '
                f'data {bytes(msg.data).hex()})')
        if fatal:
            self._trip(BUS, text, now, key='error_frame')
            return
        self._error_times.append(now)
        while self._error_times and self._error_times[0] <= now - self._error_window:
            self._error_times.popleft()
        if len(self._error_times) > self._error_limit:
            self._trip(BUS, f'{len(self._error_times)} error frames within '
                       f'{self._error_window:g} s (limit {self._error_limit}); last: {text}',
                       now, key='error_rate')
        else:
            self._raise(('error_kind', kind), Level.WARN, BUS, f'{text}: counted '
                        f'({self.error_kinds[kind]} so far)', now)

    def _on_tpdo1(self, d: _Drive, data: bytes, now: float) -> None:
        statusword, position = unpack_tpdo1(data)
        if d.got1 and d.expected:
            self._drive_fault(d, 'duplicate', f'sent two TPDO1 for one SYNC: two devices '
                              f'answer as node {d.cfg.node_id}', now)
        d.statusword, self._position_counts[d.index] = statusword, position
        d.got1 = True

    def _on_tpdo2(self, d: _Drive, data: bytes, now: float) -> None:
        self._velocity_counts[d.index] = unpack_tpdo2(data)
        d.got2 = True

    def _on_heartbeat(self, d: _Drive, data: bytes, now: float) -> None:
        nmt = unpack_heartbeat(data)
        if self._enabled and d.producer_time:
            # one producer sends <= window / 0x1017 + 1 heartbeats per window, two send twice
            # that; counted over 10 periods of 0x1017 so that frames handled in one batch
            # (a late cycle) do not look like a second source
            window = 10 * d.producer_time
            d.beats.append(now)
            while d.beats[0] <= now - window:
                d.beats.popleft()
            if len(d.beats) > 16:
                self._drive_fault(d, 'duplicate', f'{len(d.beats)} heartbeats within '
                                  f'{window * 1e3:.3g} ms, its 0x1017 is '
                                  f'{d.producer_time * 1e3:.3g} ms: two devices answer as '
                                  f'node {d.cfg.node_id}', now)
        d.nmt = nmt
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
        if d.asked and d.jobs:
            self._on_sdo_reply(d, now)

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
            elif d.got1 and d.state is State.OPERATION_ENABLED:
                d.reached = True
            elif d.got1 and self.operational and not (
                    self._phase is Phase.ENABLING and not d.reached
                    and d.state is State.SWITCHED_ON):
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


def _hex(value: int, size: int) -> str:
    return f'0x{value:0{2 * size}X}' if size == 4 else str(value)


def _equals(expected: int, size: int, signed: bool, what: str,
            hexadecimal: bool = False) -> Callable[[Sdo], str]:
    """A check that the read value is ``expected``: '<what> is X, expected Y'."""
    show = (lambda v: _hex(v, size)) if hexadecimal else str

    def check(reply: Sdo) -> str:
        value = reply.value(signed=signed)
        return '' if value == expected else f'{what} is {show(value)}, expected {show(expected)}'
    return check


def _sync_type(comm: int, name: str, rx: bool) -> Callable[[Sdo], str]:
    """RPDO: synchronous (0..240, applied at the next SYNC); TPDO: 1 (every SYNC)."""
    def check(reply: Sdo) -> str:
        value = reply.value()
        good = value <= codec.SYNCHRONOUS_MAX if rx else value == 1
        want = '0..240 (synchronous)' if rx else '1 (every SYNC)'
        return '' if good else (f'0x{comm:04X}:02 {name} transmission type is {value}, '
                                f'expected {want}')
    return check


def bring_up_all(cores: Sequence[BridgeCore], timeout: float, clear_faults: bool,
                 clock: Callable[[], float], sleep: Callable[[float], None],
                 what: str = 'bring-up') -> None:
    """Bring every bus to READY in ONE cycle loop, or raise BringUpError (blocking).

    Every period each bus gets its heartbeat, RPDOs and SYNC (all buses sent before any
    is received), from the first period on, so no drive waits without SYNC while another
    bus comes up. If one bus fails, every bus is stopped (quick stop in one more cycle)
    and none is enabled.
    """
    now = clock()
    for core in cores:
        core.begin(what, now, timeout, clear_faults)
    while True:
        _cycle_all(cores, now)
        failed = [c for c in cores if c.tripped]
        if failed:
            message = '; '.join(c.failure_reason() for c in failed)
            for core in cores:
                if not core.tripped:
                    core.fail(f'{what} failed on another bus: {message}', now)
            _cycle_all(cores, now)       # the quick stop
            raise BringUpError(message)
        if all(c.ready for c in cores):
            return
        sleep(cores[0].period)
        now = clock()


def enable_all(cores: Sequence[BridgeCore], torques: Sequence, now: float,
               sleep: Callable[[float], None] | None = None) -> None:
    """Enable every bus in the same cycle with its torques (the controller's first command).

    With ``sleep`` (blocking) the cycles run until every drive reports OPERATION_ENABLED,
    BringUpError if not before the bring-up deadline; without, the caller's cycles do it.
    """
    if not all(c.ready for c in cores):
        raise ValueError('enable needs every bus ready: ' + '; '.join(
            f'{c.phase.value} {c.fault}' for c in cores if not c.ready))
    for core, torque in zip(cores, torques):
        core.enable(torque, now)
    if sleep is None:
        return
    clock = cores[0]._clock
    while True:
        sleep(cores[0].period)
        now = clock()
        _cycle_all(cores, now)
        if any(c.tripped for c in cores):
            message = '; '.join(c.failure_reason() for c in cores if c.tripped)
            for core in cores:
                if not core.tripped:
                    core.fail(f'enable failed on another bus: {message}', now)
            raise BringUpError(message)
        if all(c.phase is Phase.ENABLED for c in cores):
            return


def _cycle_all(cores: Sequence[BridgeCore], now: float) -> list[CycleResult]:
    for core in cores:
        core.send_cycle(now)
    return [core.receive_cycle(now) for core in cores]
