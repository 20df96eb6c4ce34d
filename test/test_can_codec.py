"""Golden CANopen / CiA 402 frames, unit conversions and the EMCY / SDO abort tables."""
import math
import subprocess
import sys

import numpy as np
import pytest
from canopen.emcy import EMCY_STRUCT
from canopen.nmt import NMT_COMMANDS, NMT_STATES
from canopen.profiles.p402 import OperationMode
from canopen.sdo import constants as sdo_constants

from fj_control.can import codec
from fj_control.can.codec import FrameError, NmtCommand, NmtState, SdoKind

# -- golden frames ----------------------------------------------------------------------


def test_nmt_start_node_3():
    assert codec.NMT_COB_ID == 0x000
    assert codec.pack_nmt(NmtCommand.START, 3) == bytes([
        0x01,   # command specifier 0x01: start remote node
        0x03,   # node id 3
    ])
    assert codec.unpack_nmt(bytes([0x01, 0x03])) == (NmtCommand.START, 3)


def test_nmt_reset_communication_all_nodes():
    assert codec.pack_nmt(NmtCommand.RESET_COMMUNICATION) == bytes([
        0x82,   # command specifier 0x82: reset communication
        0x00,   # node id 0: every node
    ])


def test_nmt_commands_agree_with_canopen():
    assert NmtCommand.START == NMT_COMMANDS['OPERATIONAL']
    assert NmtCommand.STOP == NMT_COMMANDS['STOPPED']
    assert NmtCommand.ENTER_PRE_OPERATIONAL == NMT_COMMANDS['PRE-OPERATIONAL']
    assert NmtCommand.RESET_NODE == NMT_COMMANDS['RESET']
    assert NmtCommand.RESET_COMMUNICATION == NMT_COMMANDS['RESET COMMUNICATION']
    with pytest.raises(FrameError, match='unknown NMT command 0x07'):
        codec.unpack_nmt(bytes([0x07, 0x01]))


def test_sync():
    assert codec.SYNC_COB_ID == 0x080
    assert codec.pack_sync() == bytes([])   # no counter: DLC 0
    assert codec.split_cob_id(0x080) == (0x080, 0)


def test_heartbeat():
    assert codec.cob_id(codec.HEARTBEAT_BASE, 5) == 0x705
    assert codec.pack_heartbeat(NmtState.OPERATIONAL) == bytes([
        0x05,   # NMT state 0x05: operational
    ])
    assert codec.unpack_heartbeat(bytes([0x7F])) is NmtState.PRE_OPERATIONAL   # 0x7F: pre-op
    assert codec.unpack_heartbeat(bytes([0x00])) is NmtState.BOOT_UP           # boot-up message
    assert codec.unpack_heartbeat(bytes([0x84])) is NmtState.STOPPED   # toggle bit 7 ignored
    for state in NmtState:
        assert NMT_STATES[state].replace('-', '_').replace('INITIALISING', 'BOOT_UP') == state.name
    with pytest.raises(FrameError, match='1 data bytes, got 2'):
        codec.unpack_heartbeat(bytes([0x05, 0x00]))


def test_emcy_heartbeat_error_node_2():
    assert codec.cob_id(codec.EMCY_BASE, 2) == 0x082
    data = bytes([
        0x30, 0x81,                     # error code 0x8130 (LE): life guard / heartbeat error
        0x11,                           # error register 0x11: generic (bit 0), communication (4)
        0x00, 0x00, 0x00, 0x00, 0x00,   # manufacturer-specific field, unused
    ])
    assert codec.pack_emcy(0x8130, 0x11) == data
    emcy = codec.unpack_emcy(data)
    assert (emcy.code, emcy.register, emcy.manufacturer) == (0x8130, 0x11, bytes(5))
    assert emcy.description == 'Monitoring: communication, life guard or heartbeat error (0x8130)'
    assert not emcy.is_reset
    assert EMCY_STRUCT.unpack(data) == (0x8130, 0x11, bytes(5))   # canopen's layout agrees


def test_emcy_reset_with_manufacturer_bytes():
    data = bytes([
        0x00, 0x00,                     # error code 0x0000: error reset / no error
        0x00,                           # error register 0: no error
        0x01, 0x02, 0x03, 0x04, 0x05,   # manufacturer-specific bytes 1..5
    ])
    emcy = codec.unpack_emcy(data)
    assert emcy.is_reset and emcy.manufacturer == bytes([1, 2, 3, 4, 5])
    assert codec.pack_emcy(0, 0, bytes([1, 2, 3, 4, 5])) == data
    with pytest.raises(FrameError, match='EMCY needs 8 data bytes, got 7'):
        codec.unpack_emcy(data[:7])


@pytest.mark.parametrize('code, text', [
    (0x0000, 'Error Reset / No Error'),
    (0x1000, 'Generic Error'),
    (0x2000, 'Current'),
    (0x2110, 'Current: device input side'),
    (0x2220, 'Current: inside the device'),
    (0x2310, 'Current: device output side'),
    (0x3110, 'Voltage: mains voltage'),
    (0x3210, 'Voltage: voltage inside the device'),
    (0x3310, 'Voltage: output voltage'),
    (0x4110, 'Temperature: ambient temperature'),
    (0x4210, 'Temperature: device temperature'),
    (0x5000, 'Device Hardware'),
    (0x6100, 'Device Software: internal software'),
    (0x6200, 'Device Software: user software'),
    (0x6300, 'Device Software: data set'),
    (0x7000, 'Additional Modules'),
    (0x8110, 'Monitoring: communication'),
    (0x8210, 'Monitoring: protocol error'),
    (0x9000, 'External Error'),
    (0xF000, 'Additional Functions'),
    (0xFF42, 'Device Specific'),
    (0xA000, 'Unknown error class'),
])
def test_emcy_classes(code, text):
    assert codec.emcy_class(code) == text


@pytest.mark.parametrize('code, meaning', [
    (0x8110, 'CAN overrun (objects lost)'),
    (0x8120, 'CAN in error passive mode'),
    (0x8130, 'life guard or heartbeat error'),
    (0x8140, 'recovered from bus off'),
])
def test_emcy_communication_codes(code, meaning):
    assert codec.describe_emcy(code) == f'Monitoring: communication, {meaning} (0x{code:04X})'


def test_sdo_download_modes_of_operation_cst():
    assert codec.cob_id(codec.SDO_REQUEST_BASE, 1) == 0x601
    data = bytes([
        0x2F,                 # ccs 1 (download initiate), n = 3 (1 byte), expedited, size set
        0x60, 0x60,           # index 0x6060 (LE): modes of operation
        0x00,                 # subindex 0
        0x0A,                 # value 10 (i8): cyclic synchronous torque
        0x00, 0x00, 0x00,     # unused
    ])
    assert codec.pack_sdo_download(0x6060, 0, 10, 1, signed=True) == data
    request = codec.unpack_sdo_request(data)
    assert (request.kind, request.index, request.subindex, request.data) == (
        SdoKind.DOWNLOAD, 0x6060, 0, bytes([0x0A]))
    assert data[0] == (sdo_constants.REQUEST_DOWNLOAD | 3 << 2 | sdo_constants.EXPEDITED
                       | sdo_constants.SIZE_SPECIFIED)
    assert codec.CYCLIC_SYNCHRONOUS_TORQUE == OperationMode.CYCLIC_SYNCHRONOUS_TORQUE


def test_sdo_download_negative_and_four_bytes():
    assert codec.pack_sdo_download(0x6060, 0, -1, 1, signed=True) == bytes([
        0x2F, 0x60, 0x60, 0x00,   # download 1 byte to 0x6060:00
        0xFF,                     # value -1 (i8)
        0x00, 0x00, 0x00,
    ])
    assert codec.pack_sdo_download(0x1017, 0, 100, 2) == bytes([
        0x2B,                     # ccs 1, n = 2 (2 bytes), expedited, size set
        0x17, 0x10, 0x00,         # index 0x1017 (producer heartbeat time), subindex 0
        0x64, 0x00,               # value 100 (u16) ms
        0x00, 0x00,
    ])
    assert codec.pack_sdo_download(0x60FF, 0, 0x12345678, 4)[0] == 0x23   # n = 0: 4 bytes


def test_sdo_download_response():
    assert codec.cob_id(codec.SDO_RESPONSE_BASE, 1) == 0x581
    data = bytes([
        0x60,                     # scs 3: download response
        0x60, 0x60,               # index 0x6060
        0x00,                     # subindex 0
        0x00, 0x00, 0x00, 0x00,   # reserved
    ])
    assert codec.pack_sdo_download_response(0x6060, 0) == data
    reply = codec.unpack_sdo_response(data)
    assert (reply.kind, reply.index, reply.subindex) == (SdoKind.DOWNLOAD, 0x6060, 0)
    assert data[0] == sdo_constants.RESPONSE_DOWNLOAD


def test_sdo_upload_request_and_response():
    request = bytes([
        0x40,                     # ccs 2: upload initiate
        0x61, 0x60,               # index 0x6061: modes of operation display
        0x00,                     # subindex 0
        0x00, 0x00, 0x00, 0x00,   # reserved
    ])
    assert codec.pack_sdo_upload(0x6061, 0) == request
    assert codec.unpack_sdo_request(request).kind is SdoKind.UPLOAD
    response = bytes([
        0x4F,                     # scs 2 (upload), n = 3 (1 byte), expedited, size set
        0x61, 0x60,               # index 0x6061
        0x00,                     # subindex 0
        0x0A,                     # value 10: cyclic synchronous torque
        0x00, 0x00, 0x00,         # unused
    ])
    assert codec.pack_sdo_upload_response(0x6061, 0, 10, 1, signed=True) == response
    reply = codec.unpack_sdo_response(response)
    assert (reply.kind, reply.index, reply.data, reply.value(signed=True)) == (
        SdoKind.UPLOAD, 0x6061, bytes([0x0A]), 10)
    assert codec.unpack_sdo_response(bytes([0x4F, 0x61, 0x60, 0, 0xFC, 0, 0, 0])).value(
        signed=True) == -4


def test_sdo_abort_object_does_not_exist():
    data = bytes([
        0x80,                     # cs 4: abort transfer
        0x00, 0x20,               # index 0x2000
        0x00,                     # subindex 0
        0x00, 0x00, 0x02, 0x06,   # abort code 0x06020000 (LE): object does not exist
    ])
    assert codec.pack_sdo_abort(0x2000, 0, codec.ABORT_NOT_IN_DICTIONARY) == data
    reply = codec.unpack_sdo_response(data)
    assert (reply.kind, reply.index, reply.abort_code) == (SdoKind.ABORT, 0x2000, 0x06020000)
    assert codec.describe_sdo_abort(reply.abort_code) == '0x06020000 Object does not exist'
    assert codec.describe_sdo_abort(0x06090030) == '0x06090030 Value range of parameter exceeded'
    assert codec.describe_sdo_abort(0x12345678) == '0x12345678 unknown abort code'


def test_sdo_abort_codes_agree_with_canopen():
    assert codec.ABORT_UNKNOWN_COMMAND == sdo_constants.ABORT_INVALID_COMMAND_SPECIFIER
    assert codec.ABORT_WRITE_READ_ONLY == sdo_constants.ABORT_WRITE_READONLY
    assert codec.ABORT_NOT_IN_DICTIONARY == sdo_constants.ABORT_NOT_IN_OD
    assert codec.ABORT_LENGTH_MISMATCH == sdo_constants.ABORT_LENGTH_NOT_MATCHED
    assert codec.ABORT_NO_SUBINDEX == sdo_constants.ABORT_NO_SUBINDEX
    assert codec.ABORT_VALUE_RANGE == sdo_constants.ABORT_INVALID_VALUE


def test_sdo_segmented_is_unsupported():
    # ccs 1, not expedited, size set: a segmented download initiate
    assert codec.unpack_sdo_request(bytes([0x21, 0x08, 0x10, 0, 20, 0, 0, 0])).kind is \
        SdoKind.UNSUPPORTED
    # scs 2, not expedited: a segmented upload response
    assert codec.unpack_sdo_response(bytes([0x41, 0x08, 0x10, 0, 20, 0, 0, 0])).kind is \
        SdoKind.UNSUPPORTED
    with pytest.raises(FrameError, match='SDO response needs 8 data bytes, got 4'):
        codec.unpack_sdo_response(bytes(4))


def test_rpdo1_enable_operation_rated_torque():
    assert codec.cob_id(codec.RPDO1_BASE, 1) == 0x201
    data = bytes([
        0x0F, 0x00,   # controlword 0x000F: enable operation
        0xE8, 0x03,   # target torque 0x03E8 = 1000 ‰: rated torque
    ])
    assert codec.pack_rpdo1(0x000F, 1000) == data
    assert codec.unpack_rpdo1(data) == (0x000F, 1000)


def test_rpdo1_quick_stop_negative_torque():
    data = bytes([
        0x02, 0x00,   # controlword 0x0002: quick stop
        0x0C, 0xFE,   # target torque 0xFE0C = -500 ‰ (i16)
    ])
    assert codec.pack_rpdo1(0x0002, -500) == data
    assert codec.unpack_rpdo1(data) == (0x0002, -500)
    with pytest.raises(FrameError, match='RPDO1 needs 4 data bytes, got 3'):
        codec.unpack_rpdo1(data[:3])


def test_tpdo1_operation_enabled_one_revolution():
    assert codec.cob_id(codec.TPDO1_BASE, 1) == 0x181
    data = bytes([
        0x37, 0x02,               # statusword 0x0237: operation enabled, voltage enabled, remote
        0x00, 0x00, 0x10, 0x00,   # position actual 0x00100000 = 1 048 576 counts: one revolution
    ])
    assert codec.pack_tpdo1(0x0237, 2 ** 20) == data
    assert codec.unpack_tpdo1(data) == (0x0237, 2 ** 20)


def test_tpdo1_fault_negative_position():
    data = bytes([
        0x08, 0x02,               # statusword 0x0208: fault, remote
        0xFF, 0xFF, 0xFF, 0xFF,   # position actual -1 count (i32)
    ])
    assert codec.unpack_tpdo1(data) == (0x0208, -1)


def test_tpdo2_half_revolution_per_second():
    assert codec.cob_id(codec.TPDO2_BASE, 6) == 0x286
    data = bytes([
        0x00, 0x00, 0x08, 0x00,   # velocity actual 0x00080000 = 524 288 counts/s: 0.5 rev/s
    ])
    assert codec.pack_tpdo2(2 ** 19) == data
    assert codec.unpack_tpdo2(data) == 2 ** 19
    assert codec.counts_to_rad(codec.unpack_tpdo2(data), 2 ** 20) == pytest.approx(math.pi)
    assert codec.unpack_tpdo2(bytes([0x00, 0x00, 0xF8, 0xFF])) == -2 ** 19   # -0.5 rev/s


# -- conversions ------------------------------------------------------------------------


def test_torque_to_permille_scales_limits_and_rounds():
    # axis1: rated 25 N·m (1000 ‰), limit 75 N·m (3000 ‰); one step = 0.025 N·m
    assert codec.torque_to_permille(25.0, 25.0, 75.0) == 1000
    assert codec.torque_to_permille(-12.5, 25.0, 75.0) == -500
    assert codec.torque_to_permille(100.0, 25.0, 75.0) == 3000     # clamped to the limit first
    assert codec.torque_to_permille(-100.0, 25.0, 75.0) == -3000
    assert codec.torque_to_permille(0.0125, 25.0, 75.0) == 1      # 0.5 ‰: tie away from zero
    assert codec.torque_to_permille(-0.0125, 25.0, 75.0) == -1
    assert codec.torque_to_permille(0.0124, 25.0, 75.0) == 0
    assert codec.torque_to_permille(25.0, 25.0, 75.0, direction=-1) == -1000
    # the i16 range clamps when rated torque is tiny against the limit
    assert codec.torque_to_permille([1.0, -1.0], 1e-5, 75.0).tolist() == [32767, -32768]
    with pytest.raises(ValueError, match='finite'):
        codec.torque_to_permille(float('nan'), 25.0, 75.0)


def test_torque_round_trip_within_half_a_step():
    rng = np.random.default_rng(3)
    rated = np.array([25.0, 40.0, 50 / 3, 20 / 3, 20 / 3, 10 / 3])
    limit = 3 * rated
    direction = np.array([1, -1, 1, 1, -1, 1])
    torque = rng.uniform(-1.2, 1.2, (200, 6)) * limit
    back = codec.permille_to_torque(codec.torque_to_permille(torque, rated, limit, direction),
                                    rated, direction)
    assert np.all(np.abs(back - np.clip(torque, -limit, limit)) <= rated / 2000 + 1e-12)


def test_counts_and_radians():
    assert codec.counts_to_rad(2 ** 20, 2 ** 20) == pytest.approx(2 * math.pi)
    assert codec.counts_to_rad(2 ** 18, 2 ** 20, -1) == pytest.approx(-math.pi / 2)
    assert codec.rad_to_counts(math.pi, 2 ** 20) == 2 ** 19
    assert codec.rad_to_counts(-math.pi, 2 ** 20, -1) == 2 ** 19
    step = 2 * math.pi / 2 ** 20
    assert codec.rad_to_counts(0.5 * step, 2 ** 20) == 1                # tie away from zero
    assert codec.rad_to_counts(2 ** 31 * step, 2 ** 20) == -2 ** 31     # wraps like an i32
    angles = np.array([0.0, 1e-3, -2.5, 600.0])
    counts = codec.rad_to_counts(angles, 2 ** 20)
    assert np.all(np.abs(codec.counts_to_rad(counts, 2 ** 20) - angles) <= step / 2)


def test_bus_load_of_six_drives_at_1_khz():
    # per drive RPDO1 (4 B) + TPDO1 (6 B) + TPDO2 (4 B) = 79 + 95 + 79 bits, plus one SYNC (47)
    assert codec.frame_bits(0) == 47 and codec.frame_bits(8) == 111
    assert codec.frame_bits(8, worst_case=True) == 111 + 24
    assert codec.cycle_bus_load(6, 1e-3, 1e6) == pytest.approx((47 + 6 * 253) / 1000)
    assert codec.cycle_bus_load(3, 1e-3, 1e6) == pytest.approx((47 + 3 * 253) / 1000)


def test_no_rclpy_import():
    code = ('import sys, fj_control.can.codec, fj_control.can.cia402, '
            'fj_control.can.bridge_core, fj_plant_sim.cia402_drive; '
            'assert "rclpy" not in sys.modules, "rclpy imported"')
    subprocess.run([sys.executable, '-c', code], check=True)


def test_heartbeat_consumer_entry_and_mapping_entry():
    assert codec.heartbeat_consumer_entry(127, 20) == 0x007F0014     # node bits 16..23
    assert codec.split_heartbeat_consumer_entry(0x007F0014) == (127, 20)
    with pytest.raises(ValueError):
        codec.heartbeat_consumer_entry(128, 20)
    assert codec.mapping_entry(0x6064, 0, 32) == 0x60640020
    assert codec.split_mapping_entry(0x60710010) == (0x6071, 0, 16)
    assert codec.RPDO1_LAYOUT == (0x60400010, 0x60710010)


@pytest.mark.parametrize('error_class, status, kind, fatal', [
    (0x040, 0, 'bus off', True),
    (0x004, 0x10, 'error passive (RX)', True),
    (0x004, 0x20, 'error passive (TX)', True),
    (0x004, 0x04, 'error warning', False),
    (0x088, 0, 'protocol violation + bus error', False),
    (0x020, 0, 'no ACK', False),
])
def test_error_frame_classes(error_class, status, kind, fatal):
    assert codec.classify_error_frame(error_class, bytes([0, status, 0, 0, 0, 0, 0, 0])) == \
        (kind, fatal)


def test_wire_time_of_three_drives():
    # 3 x 79 + 47 out, 3 x (95 + 79) back: 806 bits; worst case 3 x 95 + 55 + 3 x (115 + 95)
    assert codec.cycle_wire_time(3, 1e6, worst_case=False) == pytest.approx(806e-6)
    assert codec.cycle_wire_time(3, 1e6, 2e-5) == pytest.approx(990e-6)
