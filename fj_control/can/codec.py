"""CANopen (CiA 301) and CiA 402 frames of the torque bridge: pure pack/unpack, no I/O.

Every function maps numbers to the data bytes of one frame or back; none touches a
bus, a clock or a logger. COB-IDs follow the CiA 301 predefined connection set:

=========  =================  ==========================================================
COB-ID     frame              data (little endian)
=========  =================  ==========================================================
0x000      NMT command        command specifier u8, node id u8 (0 = all nodes)
0x080      SYNC               empty
0x080+id   EMCY               error code u16, error register u8, manufacturer 5 bytes
0x180+id   TPDO1              statusword 0x6041 u16, position actual 0x6064 i32 [counts]
0x200+id   RPDO1              controlword 0x6040 u16, target torque 0x6071 i16 [‰ rated]
0x280+id   TPDO2              velocity actual 0x606C i32 [counts/s]
0x580+id   SDO response       command u8, index u16, subindex u8, data 4 bytes
0x600+id   SDO request        command u8, index u16, subindex u8, data 4 bytes
0x700+id   heartbeat          NMT state u8
=========  =================  ==========================================================

Only expedited SDO transfers (at most 4 data bytes) are encoded; that is all the
bridge needs (0x6060 modes of operation, 0x6061 its display).

Unit conversions (vectorised: scalars or arrays broadcast, results are ndarrays):
``direction`` (+1 or -1) maps the drive's positive sense to the joint's and applies to
torque, position and velocity alike, so a positive joint torque always accelerates
towards a positive measured angle.

The EMCY class names come from ``canopen.emcy.EmcyError.DESCRIPTIONS`` (the CiA 301
classes by high nibble or byte) and the SDO abort texts from
``canopen.sdo.exceptions.SdoAbortedError.CODES``; the subclasses (0x21..0x82) and the
communication codes 0x81xx/0x82xx that canopen does not list are in this module.
"""
from __future__ import annotations

import enum
import math
import struct
from dataclasses import dataclass

import numpy as np
from canopen.emcy import EmcyError
from canopen.sdo.exceptions import SdoAbortedError

# -- COB-ID function codes (CiA 301 predefined connection set) -------------------------
NMT_COB_ID = 0x000
SYNC_COB_ID = 0x080
EMCY_BASE = 0x080
TPDO1_BASE = 0x180
RPDO1_BASE = 0x200
TPDO2_BASE = 0x280
SDO_RESPONSE_BASE = 0x580   # server (drive) -> client (bridge)
SDO_REQUEST_BASE = 0x600    # client (bridge) -> server (drive)
HEARTBEAT_BASE = 0x700

# -- CiA 402 objects ------------------------------------------------------------------
CONTROLWORD = 0x6040
STATUSWORD = 0x6041
MODES_OF_OPERATION = 0x6060
MODES_OF_OPERATION_DISPLAY = 0x6061
POSITION_ACTUAL = 0x6064
VELOCITY_ACTUAL = 0x606C
TARGET_TORQUE = 0x6071
ABORT_CONNECTION_OPTION = 0x6007   # i16: reaction to a lost connection (heartbeat, RPDO)
QUICK_STOP_OPTION = 0x605A         # i16: what quick stop does (CiA 402)
MAX_TORQUE = 0x6072                # u16 [‰ of rated torque]
MOTOR_RATED_TORQUE = 0x6076        # u32 [mN·m], the 1000 ‰ of 0x6071
DEVICE_TYPE = 0x1000
CYCLIC_SYNCHRONOUS_TORQUE = 10   # value of 0x6060 / 0x6061 for CST

# -- CiA 301 communication objects ----------------------------------------------------
CONSUMER_HEARTBEAT_TIME = 0x1016   # :01.. u32 = node id << 16 | time [ms]
PRODUCER_HEARTBEAT_TIME = 0x1017   # u16 [ms]
RPDO1_COMMUNICATION = 0x1400       # :01 COB-ID u32, :02 transmission type u8,
                                   # :05 event timer u16 [ms] (RPDO: deadline)
RPDO1_MAPPING = 0x1600             # :00 count u8, :01.. entries u32
TPDO1_COMMUNICATION = 0x1800
TPDO2_COMMUNICATION = 0x1801
TPDO1_MAPPING = 0x1A00
TPDO2_MAPPING = 0x1A01
PDO_COB_ID, PDO_TRANSMISSION_TYPE, PDO_EVENT_TIMER = 1, 2, 5
PDO_INVALID = 1 << 31              # COB-ID bit 31: the PDO does not exist (disabled)
SYNCHRONOUS_MAX = 240              # transmission types 1..240: every n-th SYNC (0: acyclic)

# 0x6007 abort connection option codes (CiA 402)
ABORT_NO_ACTION, ABORT_FAULT, ABORT_DISABLE_VOLTAGE, ABORT_QUICK_STOP = 0, 1, 2, 3

I16_MIN, I16_MAX = -2 ** 15, 2 ** 15 - 1
I32_MIN, I32_MAX = -2 ** 31, 2 ** 31 - 1

_NMT = struct.Struct('<BB')
_HEARTBEAT = struct.Struct('<B')
_EMCY = struct.Struct('<HB5s')
_SDO = struct.Struct('<BHB4s')
_RPDO1 = struct.Struct('<Hh')
_TPDO1 = struct.Struct('<Hi')
_TPDO2 = struct.Struct('<i')


class FrameError(ValueError):
    """Data bytes that are not a valid frame of the expected type."""


def _unpack(layout: struct.Struct, data: bytes, what: str) -> tuple:
    if len(data) != layout.size:
        raise FrameError(f'{what} needs {layout.size} data bytes, got {len(data)}')
    return layout.unpack(data)


def cob_id(base: int, node_id: int) -> int:
    """COB-ID of function ``base`` (e.g. ``RPDO1_BASE``) for node ``node_id`` (1..127)."""
    return base + node_id


def split_cob_id(cob: int) -> tuple[int, int]:
    """``(function base, node id)`` of an 11-bit COB-ID; SYNC is ``(0x080, 0)``."""
    return cob & 0x780, cob & 0x07F


# -- NMT, SYNC, heartbeat -------------------------------------------------------------
class NmtCommand(enum.IntEnum):
    """NMT command specifiers (COB-ID 0x000, byte 0)."""

    START = 0x01
    STOP = 0x02
    ENTER_PRE_OPERATIONAL = 0x80
    RESET_NODE = 0x81
    RESET_COMMUNICATION = 0x82


class NmtState(enum.IntEnum):
    """NMT states as a heartbeat reports them (COB-ID 0x700+id, bits 0..6)."""

    BOOT_UP = 0x00
    STOPPED = 0x04
    OPERATIONAL = 0x05
    PRE_OPERATIONAL = 0x7F


def pack_nmt(command: NmtCommand, node_id: int = 0) -> bytes:
    """NMT command to ``node_id`` (0 addresses every node)."""
    return _NMT.pack(command, node_id)


def unpack_nmt(data: bytes) -> tuple[NmtCommand, int]:
    """``(command, node id)`` of an NMT frame; unknown commands raise FrameError."""
    command, node_id = _unpack(_NMT, data, 'NMT')
    try:
        return NmtCommand(command), node_id
    except ValueError:
        raise FrameError(f'unknown NMT command 0x{command:02X}') from None


def pack_sync() -> bytes:
    """SYNC without counter: no data bytes."""
    return b''


def pack_heartbeat(state: NmtState) -> bytes:
    """Heartbeat carrying NMT ``state`` (the toggle bit 7 is 0 for heartbeats)."""
    return _HEARTBEAT.pack(state)


def unpack_heartbeat(data: bytes) -> NmtState:
    """NMT state of a heartbeat (bit 7, the node-guarding toggle, is ignored)."""
    (value,) = _unpack(_HEARTBEAT, data, 'heartbeat')
    try:
        return NmtState(value & 0x7F)
    except ValueError:
        raise FrameError(f'unknown NMT state 0x{value & 0x7F:02X} in heartbeat') from None


# -- EMCY -----------------------------------------------------------------------------
_EMCY_SUBCLASSES = {
    0x21: 'device input side', 0x22: 'inside the device', 0x23: 'device output side',
    0x31: 'mains voltage', 0x32: 'voltage inside the device', 0x33: 'output voltage',
    0x41: 'ambient temperature', 0x42: 'device temperature',
    0x61: 'internal software', 0x62: 'user software', 0x63: 'data set',
    0x81: 'communication', 0x82: 'protocol error',
}
_EMCY_CODES = {
    0x8110: 'CAN overrun (objects lost)',
    0x8120: 'CAN in error passive mode',
    0x8130: 'life guard or heartbeat error',
    0x8140: 'recovered from bus off',
    0x8150: 'CAN-ID collision',
    0x8210: 'PDO not processed due to length error',
    0x8220: 'PDO length exceeded',
    0x8240: 'unexpected SYNC data length',
    0x8250: 'RPDO timeout',
}


def emcy_class(code: int) -> str:
    """CiA 301 error class of EMCY error ``code``, e.g. 0x2310 -> 'Current: device output side'.

    The class is canopen's (``EmcyError.DESCRIPTIONS``, by high nibble or byte); the
    subclass of the high byte (0x21..0x23, 0x31..0x33, 0x41..0x42, 0x61..0x63,
    0x81..0x82) is appended where CiA 301 defines one.
    """
    for value, mask, text in EmcyError.DESCRIPTIONS:
        if code & mask == value:
            sub = _EMCY_SUBCLASSES.get(code >> 8)
            return f'{text}: {sub}' if sub else text
    return 'Unknown error class'


def describe_emcy(code: int) -> str:
    """One line for a diagnostic: class, the specific meaning where known, the code."""
    specific = _EMCY_CODES.get(code)
    text = emcy_class(code) + (f', {specific}' if specific else '')
    return f'{text} (0x{code:04X})'


@dataclass(frozen=True)
class Emcy:
    """A decoded emergency message."""

    code: int               # error code (CiA 301 / CiA 402)
    register: int           # error register 0x1001 (bit 0 generic, 1 current, 2 voltage, ...)
    manufacturer: bytes     # 5 manufacturer-specific bytes

    @property
    def is_reset(self) -> bool:
        """True for 'error reset / no error' (high byte 0x00): the device is fault free."""
        return self.code & 0xFF00 == 0

    @property
    def error_class(self) -> str:
        """CiA 301 error class name (see :func:`emcy_class`)."""
        return emcy_class(self.code)

    @property
    def description(self) -> str:
        """Class, specific meaning and code (see :func:`describe_emcy`)."""
        return describe_emcy(self.code)


def pack_emcy(code: int, register: int = 0, manufacturer: bytes = b'') -> bytes:
    """EMCY data; ``manufacturer`` is zero padded (or cut) to 5 bytes."""
    return _EMCY.pack(code, register, manufacturer)


def unpack_emcy(data: bytes) -> Emcy:
    """Decode an EMCY frame's 8 data bytes."""
    return Emcy(*_unpack(_EMCY, data, 'EMCY'))


# -- SDO (expedited only) -------------------------------------------------------------
class SdoKind(enum.Enum):
    """What an SDO frame is, by its command specifier (bits 5..7 of byte 0)."""

    DOWNLOAD = 'download'        # request: write; response: write confirmed
    UPLOAD = 'upload'            # request: read; response: the value
    ABORT = 'abort'              # transfer aborted, abort code in bytes 4..7
    UNSUPPORTED = 'unsupported'  # segmented or block transfer, not handled here


# Command specifiers (CiA 301): request ccs and response scs in bits 5..7.
_CCS_DOWNLOAD, _CCS_UPLOAD = 1, 2
_SCS_UPLOAD, _SCS_DOWNLOAD = 2, 3
_CS_ABORT = 4
_EXPEDITED, _SIZE_SET = 0x02, 0x01

ABORT_UNKNOWN_COMMAND = 0x05040001
ABORT_WRITE_READ_ONLY = 0x06010002
ABORT_NOT_IN_DICTIONARY = 0x06020000
ABORT_LENGTH_MISMATCH = 0x06070010
ABORT_NO_SUBINDEX = 0x06090011
ABORT_VALUE_RANGE = 0x06090030


@dataclass(frozen=True)
class Sdo:
    """A decoded SDO request or response."""

    kind: SdoKind
    index: int
    subindex: int
    data: bytes = b''        # the value bytes (size as indicated, else all 4)
    abort_code: int = 0

    def value(self, signed: bool = False) -> int:
        """The value bytes as a little-endian integer."""
        return int.from_bytes(self.data, 'little', signed=signed)


def _expedited(cs: int, index: int, subindex: int, value: int, size: int,
               signed: bool) -> bytes:
    if size not in (1, 2, 3, 4):
        raise ValueError(f'expedited SDO carries 1..4 bytes, not {size}')
    payload = int(value).to_bytes(size, 'little', signed=signed).ljust(4, b'\x00')
    command = cs << 5 | (4 - size) << 2 | _EXPEDITED | _SIZE_SET
    return _SDO.pack(command, index, subindex, payload)


def pack_sdo_download(index: int, subindex: int, value: int, size: int,
                      signed: bool = False) -> bytes:
    """Client request: write ``value`` (``size`` bytes) to object ``index:subindex``."""
    return _expedited(_CCS_DOWNLOAD, index, subindex, value, size, signed)


def pack_sdo_upload(index: int, subindex: int) -> bytes:
    """Client request: read object ``index:subindex``."""
    return _SDO.pack(_CCS_UPLOAD << 5, index, subindex, b'\x00' * 4)


def pack_sdo_download_response(index: int, subindex: int) -> bytes:
    """Server response: the write of ``index:subindex`` succeeded."""
    return _SDO.pack(_SCS_DOWNLOAD << 5, index, subindex, b'\x00' * 4)


def pack_sdo_upload_response(index: int, subindex: int, value: int, size: int,
                             signed: bool = False) -> bytes:
    """Server response: ``index:subindex`` holds ``value`` (``size`` bytes)."""
    return _expedited(_SCS_UPLOAD, index, subindex, value, size, signed)


def pack_sdo_abort(index: int, subindex: int, abort_code: int) -> bytes:
    """Abort of the transfer of ``index:subindex`` with a CiA 301 abort code."""
    return _SDO.pack(_CS_ABORT << 5, index, subindex, abort_code.to_bytes(4, 'little'))


def _unpack_sdo(data: bytes, what: str, plain: tuple[int, SdoKind],
                valued: tuple[int, SdoKind]) -> Sdo:
    """``plain``: (cs, kind) of the frame without a value; ``valued``: the one with a value."""
    command, index, subindex, payload = _unpack(_SDO, data, what)
    cs = command >> 5
    if cs == _CS_ABORT:
        return Sdo(SdoKind.ABORT, index, subindex, abort_code=int.from_bytes(payload, 'little'))
    if cs == plain[0]:
        return Sdo(plain[1], index, subindex)
    if cs == valued[0] and command & _EXPEDITED:
        size = 4 - (command >> 2 & 0x3) if command & _SIZE_SET else 4
        return Sdo(valued[1], index, subindex, payload[:size])
    return Sdo(SdoKind.UNSUPPORTED, index, subindex, payload)


def unpack_sdo_request(data: bytes) -> Sdo:
    """Decode a client request (server side): upload, expedited download or abort."""
    return _unpack_sdo(data, 'SDO request', (_CCS_UPLOAD, SdoKind.UPLOAD),
                       (_CCS_DOWNLOAD, SdoKind.DOWNLOAD))


def unpack_sdo_response(data: bytes) -> Sdo:
    """Decode a server response (client side): download confirmed, expedited upload or abort."""
    return _unpack_sdo(data, 'SDO response', (_SCS_DOWNLOAD, SdoKind.DOWNLOAD),
                       (_SCS_UPLOAD, SdoKind.UPLOAD))


def describe_sdo_abort(code: int) -> str:
    """'0x06020000 Object does not exist' (texts from canopen's SdoAbortedError.CODES)."""
    return f'0x{code:08X} {SdoAbortedError.CODES.get(code, "unknown abort code")}'


# -- PDOs -----------------------------------------------------------------------------
def pack_rpdo1(controlword: int, torque_permille: int) -> bytes:
    """RPDO1: controlword and target torque [‰ of rated torque, i16]."""
    return _RPDO1.pack(controlword, torque_permille)


def unpack_rpdo1(data: bytes) -> tuple[int, int]:
    """``(controlword, target torque ‰)`` of an RPDO1."""
    return _unpack(_RPDO1, data, 'RPDO1')


def pack_tpdo1(statusword: int, position_counts: int) -> bytes:
    """TPDO1: statusword and position actual [counts, i32]."""
    return _TPDO1.pack(statusword, position_counts)


def unpack_tpdo1(data: bytes) -> tuple[int, int]:
    """``(statusword, position counts)`` of a TPDO1."""
    return _unpack(_TPDO1, data, 'TPDO1')


def mapping_entry(index: int, subindex: int, bits: int) -> int:
    """A PDO mapping entry (0x16xx / 0x1Axx sub 1..8): index << 16 | subindex << 8 | bits."""
    return (index & 0xFFFF) << 16 | (subindex & 0xFF) << 8 | (bits & 0xFF)


def split_mapping_entry(entry: int) -> tuple[int, int, int]:
    """``(index, subindex, bits)`` of a PDO mapping entry."""
    return entry >> 16 & 0xFFFF, entry >> 8 & 0xFF, entry & 0xFF


def heartbeat_consumer_entry(node_id: int, time_ms: int) -> int:
    """A 0x1016 sub-entry: monitor node ``node_id``'s heartbeat, ``time_ms`` consumer time
    (bits 16..23 node id, bits 0..15 time in ms; 0 ms or node 0 disables the entry)."""
    if not 0 <= time_ms <= 0xFFFF or not 0 <= node_id <= 127:
        raise ValueError(f'heartbeat consumer entry: node {node_id}, {time_ms} ms out of range')
    return node_id << 16 | time_ms


def split_heartbeat_consumer_entry(entry: int) -> tuple[int, int]:
    """``(node id, time [ms])`` of a 0x1016 sub-entry."""
    return entry >> 16 & 0xFF, entry & 0xFFFF


RPDO1_LAYOUT = (mapping_entry(CONTROLWORD, 0, 16), mapping_entry(TARGET_TORQUE, 0, 16))
TPDO1_LAYOUT = (mapping_entry(STATUSWORD, 0, 16), mapping_entry(POSITION_ACTUAL, 0, 32))
TPDO2_LAYOUT = (mapping_entry(VELOCITY_ACTUAL, 0, 32),)
"""The mappings the frame layouts above assume (the bridge checks or writes them)."""


def pack_tpdo2(velocity_counts: int) -> bytes:
    """TPDO2: velocity actual [counts/s, i32]."""
    return _TPDO2.pack(velocity_counts)


def unpack_tpdo2(data: bytes) -> int:
    """Velocity actual [counts/s] of a TPDO2."""
    return _unpack(_TPDO2, data, 'TPDO2')[0]


# -- Unit conversions -----------------------------------------------------------------
def _round_half_away(x: np.ndarray) -> np.ndarray:
    return np.copysign(np.floor(np.abs(x) + 0.5), x)


def torque_to_permille(torque, rated_torque, torque_limit, direction=1) -> np.ndarray:
    """Joint torque [N·m] -> drive target torque 0x6071 [‰ of rated torque], int64.

    ``torque`` is first clamped to ``±torque_limit``, then scaled by
    ``1000 * direction / rated_torque``, rounded to the nearest integer with ties away
    from zero (so the map is odd: ``f(-t) == -f(t)``), and clamped to the i16 range
    [-32768, 32767]. One step is ``rated_torque / 1000``; the rounding error is at most
    half a step. A non-finite torque raises ValueError.
    """
    t = np.asarray(torque, dtype=float)
    if not np.all(np.isfinite(t)):
        raise ValueError(f'torque must be finite, got {torque!r}')
    limited = np.clip(t, -np.asarray(torque_limit), np.asarray(torque_limit))
    scaled = limited * (1000.0 * np.asarray(direction) / np.asarray(rated_torque))
    return np.clip(_round_half_away(scaled), I16_MIN, I16_MAX).astype(np.int64)


def permille_to_torque(permille, rated_torque, direction=1) -> np.ndarray:
    """Drive torque [‰ of rated torque] -> joint torque [N·m]."""
    return np.asarray(permille, dtype=float) * (np.asarray(direction) *
                                                np.asarray(rated_torque) / 1000.0)


def counts_to_rad(counts, counts_per_rev, direction=1) -> np.ndarray:
    """Encoder counts (or counts/s) -> motor angle [rad] (or rad/s) in the joint's sense."""
    return np.asarray(counts, dtype=float) * (np.asarray(direction) * 2.0 * math.pi /
                                              np.asarray(counts_per_rev))


def rad_to_counts(angle, counts_per_rev, direction=1) -> np.ndarray:
    """Motor angle [rad] (or rad/s) -> encoder counts (or counts/s), int64.

    Rounded to the nearest count (ties away from zero) and wrapped into the i32 range
    as a drive's 0x6064 / 0x606C would be.
    """
    scaled = np.asarray(angle, dtype=float) * (np.asarray(direction) *
                                               np.asarray(counts_per_rev) / (2.0 * math.pi))
    counts = _round_half_away(scaled).astype(np.int64)
    return (counts - I32_MIN) % 2 ** 32 + I32_MIN


# -- Error frames (SocketCAN, linux/can/error.h) ------------------------------------
_ERROR_CLASSES = ((0x001, 'TX timeout'), (0x002, 'lost arbitration'),
                  (0x004, 'controller problem'), (0x008, 'protocol violation'),
                  (0x010, 'transceiver status'), (0x020, 'no ACK'), (0x040, 'bus off'),
                  (0x080, 'bus error'), (0x100, 'controller restarted'))
_CRTL_RX_PASSIVE, _CRTL_TX_PASSIVE = 0x10, 0x20
_CRTL_WARNING = 0x04 | 0x08


def classify_error_frame(error_class: int, data: bytes) -> tuple[str, bool]:
    """``(kind, fatal)`` of an error frame: ``error_class`` is its CAN ID (the error class
    bits), data[1] the controller status. Fatal: bus off, or the controller error
    passive (RX or TX): the node no longer takes part in the bus reliably. Everything
    else (a bus error, a lost arbitration, an error warning ...) is a single event."""
    status = data[1] if len(data) > 1 else 0
    if error_class & 0x040:
        return 'bus off', True
    if error_class & 0x004 and status & (_CRTL_RX_PASSIVE | _CRTL_TX_PASSIVE):
        side = 'RX' if status & _CRTL_RX_PASSIVE else 'TX'
        return f'error passive ({side})', True
    if error_class & 0x004 and status & _CRTL_WARNING:
        return 'error warning', False
    names = [text for bit, text in _ERROR_CLASSES if error_class & bit]
    return (' + '.join(names) if names else f'class 0x{error_class:X}'), False


# -- Bus load -------------------------------------------------------------------------
def frame_bits(data_length: int, worst_case: bool = False) -> int:
    """Bits on the wire of a standard (11-bit) CAN 2.0 data frame, interframe space included.

    47 + 8 n without stuffing; ``worst_case`` adds the maximum stuff bits
    floor((34 + 8 n - 1) / 4) (Davis et al., Real-Time Systems 35, 2007).
    """
    bits = 47 + 8 * data_length
    return bits + ((34 + 8 * data_length - 1) // 4 if worst_case else 0)


def _crc15(bits: list[int]) -> int:
    """CAN CRC-15 (polynomial 0x4599) of a bit sequence."""
    crc = 0
    for bit in bits:
        top = (crc >> 14) & 1
        crc = (crc << 1) & 0x7FFF
        if bit ^ top:
            crc ^= 0x4599
    return crc


def stuffed_frame_bits(cob: int, data: bytes) -> int:
    """Exact bits on the wire of a standard data frame with these contents, interframe
    space included: the stuffed part (SOF .. CRC, a stuff bit after five equal bits) plus
    CRC delimiter, ACK slot and delimiter, 7 EOF and 3 IFS bits."""
    n = len(data)
    bits = [0] + [(cob >> (10 - i)) & 1 for i in range(11)] + [0, 0, 0] + \
        [(n >> (3 - i)) & 1 for i in range(4)] + \
        [(byte >> (7 - i)) & 1 for byte in data for i in range(8)]
    crc = _crc15(bits)
    bits += [(crc >> (14 - i)) & 1 for i in range(15)]
    stuffed, run, last = 0, 0, None
    for bit in bits:
        run = run + 1 if bit == last else 1
        last = bit
        if run == 5:
            stuffed += 1
            last, run = 1 - bit, 1     # the stuff bit starts a new run
    return len(bits) + stuffed + 13


def cycle_bus_load(n_drives: int, period: float, bitrate: float,
                   worst_case: bool = False) -> float:
    """Fraction of the bus the bridge's cyclic traffic takes (1.0 = saturated).

    Per period: one SYNC and, per drive, RPDO1 (4 bytes), TPDO1 (6) and TPDO2 (4).
    Heartbeats and EMCYs are left out (a few frames every ~10 ms).
    """
    per_drive = frame_bits(4, worst_case) + frame_bits(6, worst_case) + frame_bits(4, worst_case)
    bits = frame_bits(0, worst_case) + n_drives * per_drive
    return bits / (bitrate * period)


def cycle_wire_time(n_drives: int, bitrate: float, latency: float = 0.0,
                    worst_case: bool = True) -> float:
    """Time [s] from the bridge queuing its cycle (n RPDO1 + SYNC) until the last TPDO of
    that SYNC is received, when nothing else is on the bus: the n RPDO1 and the SYNC on
    the wire, the drives' ``latency`` after the SYNC, then n TPDO1 + n TPDO2 back to back.
    ``worst_case``: every frame with the maximum stuff bits (an upper bound); else none.
    """
    out = n_drives * frame_bits(4, worst_case) + frame_bits(0, worst_case)
    back = n_drives * (frame_bits(6, worst_case) + frame_bits(4, worst_case))
    return (out + back) / bitrate + latency


def drives_that_fit(period: float, bitrate: float, latency: float = 0.0,
                    worst_case: bool = True) -> int:
    """The most drives whose :func:`cycle_wire_time` fits in ``period``."""
    n = 0
    while cycle_wire_time(n + 1, bitrate, latency, worst_case) <= period:
        n += 1
    return n
