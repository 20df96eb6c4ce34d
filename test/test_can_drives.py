"""CiA 402 state machine; BridgeCore against simulated drives on a python-can virtual bus.

The bus tests run in one thread with a fake clock: the bridge's bus is wrapped by
SimulatedDriveBus.lockstep, so each receive of the bridge lets the drives handle what
was sent and answer first. No test sleeps on the wall clock (except the one threaded
smoke test); ``rx_timeout`` bounds the wait for TPDOs that a fault holds back.
"""
import itertools
import math
import time
import uuid
from pathlib import Path

import can
import numpy as np
import pytest
import yaml
from canopen.profiles.p402 import State402

from fj_control.can import codec
from fj_control.can.bridge_core import (BUS, COMMAND, BridgeCore, BringUpError, JointConfig,
                                        Level, joints_from_parameters)
from fj_control.can.cia402 import (Command, State, decode_command, decode_state,
                                   drive_transition, encode_statusword, next_controlword)
from fj_plant_sim import cia402_drive
from fj_plant_sim.cia402_drive import SimulatedDriveBus

S, C = State, Command
PERIOD = 1e-3
HEARTBEAT_PERIOD = 0.01
HEARTBEAT_TIMEOUT = 0.03
COMMAND_TIMEOUT = 5          # periods: then torque 0; 2x: quick stop
FEEDBACK_TIMEOUT = 3         # periods without TPDOs before a trip
CONFIG = Path(__file__).resolve().parents[1] / 'config' / 'can_bridge.yaml'

# -- the state machine ----------------------------------------------------------------

# The numbered controlword transitions of CiA 402 (IEC 61800-7-201, figure "state machine").
EXPECTED = {
    (S.SWITCH_ON_DISABLED, C.SHUTDOWN): S.READY_TO_SWITCH_ON,          # 2
    (S.READY_TO_SWITCH_ON, C.SWITCH_ON): S.SWITCHED_ON,                # 3
    (S.READY_TO_SWITCH_ON, C.ENABLE_OPERATION): S.SWITCHED_ON,         # 3 (4 follows)
    (S.SWITCHED_ON, C.ENABLE_OPERATION): S.OPERATION_ENABLED,          # 4
    (S.OPERATION_ENABLED, C.SWITCH_ON): S.SWITCHED_ON,                 # 5 disable operation
    (S.SWITCHED_ON, C.SHUTDOWN): S.READY_TO_SWITCH_ON,                 # 6
    (S.READY_TO_SWITCH_ON, C.DISABLE_VOLTAGE): S.SWITCH_ON_DISABLED,   # 7
    (S.READY_TO_SWITCH_ON, C.QUICK_STOP): S.SWITCH_ON_DISABLED,        # 7
    (S.OPERATION_ENABLED, C.SHUTDOWN): S.READY_TO_SWITCH_ON,           # 8
    (S.OPERATION_ENABLED, C.DISABLE_VOLTAGE): S.SWITCH_ON_DISABLED,    # 9
    (S.SWITCHED_ON, C.DISABLE_VOLTAGE): S.SWITCH_ON_DISABLED,          # 10
    (S.SWITCHED_ON, C.QUICK_STOP): S.SWITCH_ON_DISABLED,               # 10
    (S.OPERATION_ENABLED, C.QUICK_STOP): S.QUICK_STOP_ACTIVE,          # 11
    (S.QUICK_STOP_ACTIVE, C.DISABLE_VOLTAGE): S.SWITCH_ON_DISABLED,    # 12
    (S.FAULT, C.FAULT_RESET): S.SWITCH_ON_DISABLED,                    # 15
    (S.QUICK_STOP_ACTIVE, C.ENABLE_OPERATION): S.OPERATION_ENABLED,    # 16
}


@pytest.mark.parametrize('state, command', list(itertools.product(State, Command)))
def test_drive_transition_of_every_state_and_command(state, command):
    if state is S.NOT_READY_TO_SWITCH_ON:
        expected = S.SWITCH_ON_DISABLED          # 1, automatic
    elif state is S.FAULT_REACTION_ACTIVE:
        expected = S.FAULT                       # 14, automatic
    else:
        expected = EXPECTED.get((state, command), state)
    assert drive_transition(state, command.value, previous_controlword=0) is expected


def test_drive_transition_agrees_with_canopen_table():
    for (origin, target), controlword in State402.TRANSITIONTABLE.items():
        if origin == 'START':
            continue
        assert drive_transition(State[origin.replace(' ', '_')], controlword, 0) is \
            State[target.replace(' ', '_')], (origin, target)


def test_fault_reset_needs_a_rising_edge():
    assert drive_transition(S.FAULT, 0x80, previous_controlword=0x00) is S.SWITCH_ON_DISABLED
    assert drive_transition(S.FAULT, 0x80, previous_controlword=0x80) is S.FAULT   # held
    assert drive_transition(S.OPERATION_ENABLED, 0x8F, 0x0F) is S.OPERATION_ENABLED  # ignored


@pytest.mark.parametrize('controlword, previous, command', [
    (0x0000, 0, C.DISABLE_VOLTAGE),
    (0x000D, 0, C.DISABLE_VOLTAGE),     # bit 1 = 0 wins over everything but the edge
    (0x0002, 0, C.QUICK_STOP),
    (0x000B, 0, C.QUICK_STOP),          # bits 2,1 = 0,1
    (0x0006, 0, C.SHUTDOWN),
    (0x000E, 0, C.SHUTDOWN),            # bit 3 don't care
    (0x0007, 0, C.SWITCH_ON),
    (0x000F, 0, C.ENABLE_OPERATION),
    (0x010F, 0, C.ENABLE_OPERATION),    # halt (bit 8) does not touch the state machine
    (0x0080, 0, C.FAULT_RESET),
    (0x008F, 0x000F, C.FAULT_RESET),
    (0x0080, 0x0080, C.DISABLE_VOLTAGE),  # bit 7 held: no edge
])
def test_decode_command(controlword, previous, command):
    assert decode_command(controlword, previous) is command


@pytest.mark.parametrize('state', list(State))
def test_decode_state_ignores_dont_care_bits(state):
    mask, value = {S.NOT_READY_TO_SWITCH_ON: (0x4F, 0x00), S.SWITCH_ON_DISABLED: (0x4F, 0x40),
                   S.READY_TO_SWITCH_ON: (0x6F, 0x21), S.SWITCHED_ON: (0x6F, 0x23),
                   S.OPERATION_ENABLED: (0x6F, 0x27), S.QUICK_STOP_ACTIVE: (0x6F, 0x07),
                   S.FAULT_REACTION_ACTIVE: (0x4F, 0x0F), S.FAULT: (0x4F, 0x08)}[state]
    assert State402.SW_MASK[state.name.replace('_', ' ')] == (mask, value)   # canopen agrees
    for noise in np.random.default_rng(7).integers(0, 0x10000, 50):
        assert decode_state(value | int(noise) & ~mask & 0xFFFF) is state
    assert decode_state(encode_statusword(state, warning=True)) is state


@pytest.mark.parametrize('statusword', [0x0001, 0x0003, 0x0011, 0x0061])
def test_decode_state_rejects_undefined(statusword):
    with pytest.raises(ValueError, match=f'statusword 0x{statusword:04X} matches no'):
        decode_state(statusword)


@pytest.mark.parametrize('start', list(State))
def test_next_controlword_walks_every_state_to_operation_enabled(start):
    state, previous, sent = start, 0x80, []   # bit 7 high before: the first reset needs 0x00
    while state is not S.OPERATION_ENABLED:
        controlword = next_controlword(state, S.OPERATION_ENABLED, previous)
        sent.append(controlword)
        state, previous = drive_transition(state, controlword, previous), controlword
        assert len(sent) <= 5
    expected = {S.SWITCH_ON_DISABLED: [0x06, 0x07, 0x0F], S.READY_TO_SWITCH_ON: [0x07, 0x0F],
                S.SWITCHED_ON: [0x0F], S.QUICK_STOP_ACTIVE: [0x0F], S.OPERATION_ENABLED: [],
                S.FAULT: [0x00, 0x80, 0x06, 0x07, 0x0F],
                S.NOT_READY_TO_SWITCH_ON: [0x00, 0x06, 0x07, 0x0F],
                S.FAULT_REACTION_ACTIVE: [0x00, 0x80, 0x06, 0x07, 0x0F]}[start]
    assert sent == expected
    assert next_controlword(S.OPERATION_ENABLED) == 0x0F      # hold


def test_next_controlword_other_targets():
    assert next_controlword(S.OPERATION_ENABLED, S.QUICK_STOP_ACTIVE) == 0x02
    assert next_controlword(S.OPERATION_ENABLED, S.SWITCH_ON_DISABLED) == 0x00
    assert next_controlword(S.QUICK_STOP_ACTIVE, S.QUICK_STOP_ACTIVE) == 0x02
    assert next_controlword(S.FAULT, S.SWITCH_ON_DISABLED, previous_controlword=0x06) == 0x80
    with pytest.raises(ValueError, match='no controlword leads from OPERATION_ENABLED to FAULT'):
        next_controlword(S.OPERATION_ENABLED, S.FAULT)


# -- rig: bridge + simulated drives on one virtual bus, one thread, fake clock ------------


class FakeClock:
    """Bridge and drives time [s]; ``sleep`` advances it."""

    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t

    def sleep(self, dt: float) -> None:
        self.t += dt


class DoubleIntegrator:
    """Tiny plant of the JointPlant interface: J q'' = torque, 20-bit encoder."""

    def __init__(self, n: int, inertia: float = 0.01, period: float = PERIOD) -> None:
        self.angle = np.zeros(n)
        self.motor_velocity = np.zeros(n)
        self.inertia, self.period = inertia, period
        self.torques: list[np.ndarray] = []     # applied in each step
        self.sampled: list[np.ndarray] = []     # measured angle at the start of each step

    @property
    def measured_motor_angle(self) -> np.ndarray:
        step = 2 * math.pi / 2 ** 20
        return np.round(self.angle / step) * step

    def step(self, torque: np.ndarray) -> None:
        self.torques.append(np.array(torque))
        self.sampled.append(self.measured_motor_angle)
        self.motor_velocity = self.motor_velocity + torque / self.inertia * self.period
        self.angle = self.angle + self.motor_velocity * self.period


class FlakyBus(can.BusABC):
    """Wrapper whose send / recv raise like a real interface would (TX buffer full ...)."""

    def __init__(self, inner: can.BusABC) -> None:
        self.inner = inner
        self.fail_sends = 0
        self.fail_recvs = 0
        super().__init__(channel='flaky')

    def send(self, msg, timeout=None):
        if self.fail_sends:
            self.fail_sends -= 1
            raise can.CanOperationError('Failed to transmit: No buffer space available')
        self.inner.send(msg, timeout)

    def _recv_internal(self, timeout):
        if self.fail_recvs:
            self.fail_recvs -= 1
            raise can.CanOperationError('Failed to receive: Network is down')
        return self.inner.recv(timeout), False


class Rig:
    def __init__(self, n: int, directions=None) -> None:
        peaks = [75.0, 120.0, 50.0, 20.0, 20.0, 10.0]
        directions = directions or [1] * n
        self.joints = [JointConfig(f'axis{i + 1}', i + 1, 2 ** 20, peaks[i % 6] / 3,
                                   directions[i], peaks[i % 6]) for i in range(n)]
        self.clock = FakeClock()
        channel = f'fjtest-{uuid.uuid4().hex}'
        self.bridge_bus = can.Bus(interface='virtual', channel=channel,
                                  receive_own_messages=False)
        self.drive_bus = can.Bus(interface='virtual', channel=channel,
                                 receive_own_messages=False)
        self.tool_bus = can.Bus(interface='virtual', channel=channel,
                                receive_own_messages=False)
        self.plant = DoubleIntegrator(n)
        self.sim = SimulatedDriveBus(self.drive_bus, self.joints, self.plant, clock=self.clock,
                                     heartbeat_period=HEARTBEAT_PERIOD)
        self.lockstep = self.sim.lockstep(self.bridge_bus)
        self.flaky = FlakyBus(self.lockstep)
        self.bridge = BridgeCore(self.flaky, self.joints, PERIOD, HEARTBEAT_TIMEOUT,
                                 COMMAND_TIMEOUT, self.clock, sleep=self.clock.sleep,
                                 rx_timeout=1e-3, feedback_timeout_periods=FEEDBACK_TIMEOUT)

    def run(self, cycles: int, torque=None):
        """``cycles`` periods: optional fresh torque command, then a bridge cycle."""
        result = None
        for _ in range(cycles):
            self.clock.t += PERIOD
            if torque is not None:
                self.bridge.set_torque(torque, self.clock.t)
            result = self.bridge.cycle(self.clock.t)
        return result

    def run_until_tripped(self, limit: int, torque=None) -> float:
        for _ in range(limit):
            if self.run(1, torque).fault:
                return self.clock.t
        raise AssertionError(f'no trip within {limit} cycles')

    def states(self) -> set:
        return {d.state for d in self.sim.drives}

    def close(self) -> None:
        for bus in (self.flaky, self.lockstep, self.bridge_bus, self.drive_bus, self.tool_bus):
            bus.shutdown()


@pytest.fixture
def make_rig():
    rigs = []

    def make(n=2, directions=None) -> Rig:
        rigs.append(Rig(n, directions))
        return rigs[-1]

    yield make
    for rig in rigs:
        rig.close()


def errors(diagnostics, name):
    return [d.message for d in diagnostics if d.name == name and d.level is Level.ERROR]


def assert_all_stopped(rig: Rig):
    """Every drive quick-stopped (0x605A = 2: then SWITCH_ON_DISABLED) or faulted, and no
    torque reaches the plant."""
    assert rig.states() <= {S.QUICK_STOP_ACTIVE, S.SWITCH_ON_DISABLED, S.FAULT}
    assert np.all(rig.sim.applied_torque == 0.0)
    assert np.all(rig.plant.torques[-1] == 0.0)


def assert_recovers(rig: Rig, torque):
    rig.bridge.reset(0.5)
    assert rig.bridge.operational and not rig.bridge.fault
    assert rig.states() == {S.OPERATION_ENABLED}
    rig.run(2, torque)
    np.testing.assert_allclose(rig.sim.applied_torque, torque, atol=0.02)


# -- bring-up and the torque round trip ---------------------------------------------------


@pytest.mark.parametrize('n', [2, 6])
def test_bring_up_reaches_operation_enabled(make_rig, n):
    rig = make_rig(n)
    rig.bridge.bring_up(0.5)
    assert rig.bridge.operational
    assert rig.states() == {S.OPERATION_ENABLED}
    assert {d.mode for d in rig.sim.drives} == {codec.CYCLIC_SYNCHRONOUS_TORQUE}
    assert {d.nmt for d in rig.sim.drives} == {codec.NmtState.OPERATIONAL}
    assert rig.clock.t < 0.05            # heartbeat wait + SDOs + 3 walk steps
    result = rig.run(1, np.zeros(n))
    assert result.operational and result.fresh.all()
    assert {d.state for d in result.drives} == {S.OPERATION_ENABLED}
    assert [d.level for d in result.drives] == [Level.OK] * n
    assert [d.level for d in rig.bridge.drain_diagnostics()] == [Level.OK]


def test_torque_and_encoder_round_trip(make_rig):
    rig = make_rig(6, directions=[1, -1, 1, 1, -1, 1])
    rig.bridge.bring_up(0.5)
    torque = np.array([10.0, -10.0, 200.0, -0.0124, 6.0, 3.3334])
    rig.run(1, torque)
    rated = np.array([j.rated_torque for j in rig.joints])
    limited = np.clip(torque, -3 * rated, 3 * rated)           # axis3: 200 -> 50 N·m
    received = codec.permille_to_torque([d.target_permille for d in rig.sim.drives], rated,
                                        [j.direction for j in rig.joints])
    assert np.all(np.abs(received - limited) <= rated / 1000)  # within one ‰ step
    np.testing.assert_allclose(rig.sim.applied_torque, received)
    assert rig.sim.drive('axis2').target_permille == 250    # -10 / 40 N·m, direction -1: +250 ‰
    assert rig.sim.drive('axis4').target_permille == -2     # -0.0124 / (20/3) N·m: -1.86 ‰
    # positions come back in the joint's sense, exact to the count: the angle the drive
    # sampled at this cycle's SYNC (before the plant stepped)
    result = rig.run(20, torque)
    np.testing.assert_allclose(result.position, rig.plant.sampled[-1], rtol=0, atol=1e-12)
    assert np.all(np.sign(result.position) == np.sign(limited))
    assert np.all(np.sign(result.velocity) == np.sign(limited))
    np.testing.assert_allclose(result.torque, received)


def test_set_torque_rejects_bad_input_and_keeps_the_last_command(make_rig):
    rig = make_rig(2)
    rig.bridge.bring_up(0.5)
    rig.run(1, [1.0, 2.0])
    with pytest.raises(ValueError, match='expected 2 torques'):
        rig.bridge.set_torque([1.0, 2.0, 3.0], rig.clock.t)
    with pytest.raises(ValueError, match='not finite'):
        rig.bridge.set_torque([1.0, float('nan')], rig.clock.t)
    result = rig.run(1)
    np.testing.assert_allclose(result.torque, [1.0, 2.0], atol=0.05)


# -- faults: each ends in a quick stop of all drives, a diagnostic, and a reset -----------


def test_lost_heartbeat(make_rig):
    rig = make_rig(3)
    rig.bridge.bring_up(0.5)
    rig.run(5, [1.0, 1.0, 1.0])
    stopped_at = rig.clock.t
    rig.sim.stop_heartbeat('axis2')
    tripped_at = rig.run_until_tripped(100, [1.0, 1.0, 1.0])
    # the last heartbeat came at most one heartbeat period before it stopped
    assert stopped_at + HEARTBEAT_TIMEOUT - HEARTBEAT_PERIOD < tripped_at
    assert tripped_at <= stopped_at + HEARTBEAT_TIMEOUT + PERIOD + 1e-9
    assert_all_stopped(rig)              # the RPDOs of the tripping cycle already stop
    diagnostics = rig.bridge.drain_diagnostics()
    assert any('axis2 (node 2) heartbeat lost' in m for m in errors(diagnostics, 'axis2'))
    assert any('quick stop' in d.message for d in diagnostics if d.name == 'axis1')
    rig.run(50, [1.0, 1.0, 1.0])         # still alive, still stopped, reported once
    assert_all_stopped(rig)
    assert not errors(rig.bridge.drain_diagnostics(), 'axis2')
    with pytest.raises(BringUpError, match=r'axis2 \(node 2\) lost its heartbeat'):
        rig.bridge.reset(0.05)
    rig.sim.start_heartbeat('axis2')
    assert_recovers(rig, [1.0, -1.0, 0.5])


def test_emcy_warning_trips(make_rig):
    rig = make_rig(2)
    rig.bridge.bring_up(0.5)
    rig.run(3, [2.0, 2.0])
    sent_at = rig.clock.t
    rig.sim.send_emcy('axis1', 0x4210, register=0x09)   # device temperature, no fault
    tripped_at = rig.run_until_tripped(5, [2.0, 2.0])
    assert tripped_at == pytest.approx(sent_at + PERIOD)
    rig.run(1, [2.0, 2.0])
    assert_all_stopped(rig)
    (message,) = errors(rig.bridge.drain_diagnostics(), 'axis1')
    assert message == ('axis1 (node 1) EMCY Temperature: device temperature (0x4210), '
                       'error register 0x09')
    assert rig.bridge.cycle(rig.clock.t).drives[0].level is Level.ERROR
    assert_recovers(rig, [1.0, 1.0])


def test_emcy_with_fault_is_cleared_by_reset(make_rig):
    rig = make_rig(2)
    rig.bridge.bring_up(0.5)
    rig.run(3, [2.0, 2.0])
    rig.sim.send_emcy('axis2', 0x2310, register=0x03, fault=True)   # over-current, output side
    rig.run_until_tripped(5, [2.0, 2.0])
    rig.run(1, [2.0, 2.0])
    assert rig.sim.drive('axis2').state is S.FAULT
    assert_all_stopped(rig)
    assert any('Current: device output side (0x2310)' in m
               for m in errors(rig.bridge.drain_diagnostics(), 'axis2'))
    assert_recovers(rig, [1.0, 1.0])
    assert any(d.level is Level.OK and 'EMCY error reset' in d.message
               for d in rig.bridge.drain_diagnostics())


def test_fault_bit_trips_and_persistent_fault_blocks_reset(make_rig):
    rig = make_rig(3)
    rig.bridge.bring_up(0.5)
    rig.run(3, [1.0, 1.0, 1.0])
    rig.sim.set_fault('axis3', persistent=True)
    faulted_at = rig.clock.t
    assert rig.run_until_tripped(5, [1.0, 1.0, 1.0]) == pytest.approx(faulted_at + PERIOD)
    rig.run(1, [1.0, 1.0, 1.0])
    assert_all_stopped(rig)
    (message,) = errors(rig.bridge.drain_diagnostics(), 'axis3')
    assert message == 'axis3 (node 3) in FAULT (statusword 0x0208, fault bit set)'
    with pytest.raises(BringUpError, match=r'axis3 \(node 3\) stuck in FAULT after 0.05'):
        rig.bridge.reset(0.05)
    assert rig.run(1).operational is False
    rig.sim.clear_fault('axis3')
    assert_recovers(rig, [0.5, 0.5, 0.5])


def test_stale_torque_commands_zero_then_quick_stop(make_rig):
    rig = make_rig(2)
    rig.bridge.bring_up(0.5)
    rig.run(1, [3.0, -3.0])
    sent = []
    for _ in range(2 * COMMAND_TIMEOUT + 1):           # no new command from here on
        result = rig.run(1)
        sent.append((result.torque[0], result.operational))
    # periods 1..5 after the command: still fresh; 6..10: torque 0; 11: quick stop
    assert sent[:COMMAND_TIMEOUT] == [(pytest.approx(3.0), True)] * COMMAND_TIMEOUT
    assert sent[COMMAND_TIMEOUT:2 * COMMAND_TIMEOUT] == [(0.0, True)] * COMMAND_TIMEOUT
    assert sent[-1] == (0.0, False)
    assert_all_stopped(rig)
    diagnostics = rig.bridge.drain_diagnostics()
    assert [d.level for d in diagnostics if d.name == COMMAND] == [Level.WARN, Level.ERROR]
    stopped = {d.name for d in diagnostics if d.message.startswith('quick stop:')}
    assert stopped == {'axis1', 'axis2'}
    assert_recovers(rig, [1.0, 1.0])


def test_fresh_command_after_zero_torque_resumes(make_rig):
    rig = make_rig(2)
    rig.bridge.bring_up(0.5)
    rig.run(1, [3.0, 3.0])
    assert rig.run(COMMAND_TIMEOUT + 2).torque.tolist() == [0.0, 0.0]
    assert rig.run(1, [2.0, 2.0]).torque == pytest.approx([2.0, 2.0], abs=0.02)
    assert rig.bridge.operational


def test_bus_error_on_send(make_rig):
    rig = make_rig(3)
    rig.bridge.bring_up(0.5)
    rig.run(3, [1.0, 1.0, 1.0])
    rig.flaky.fail_sends = 5                        # five sends fail (TX buffer full)
    result = rig.run(1, [1.0, 1.0, 1.0])             # no exception
    assert not result.operational and not result.fresh.any()
    rig.run(4, [1.0, 1.0, 1.0])                     # each cycle stops at its first failed send
    assert rig.flaky.fail_sends == 0
    rig.run(1, [1.0, 1.0, 1.0])                     # the bus is back: quick stop goes out
    assert_all_stopped(rig)
    diagnostics = rig.bridge.drain_diagnostics()
    assert errors(diagnostics, BUS) == ['send of 0x201 failed: Failed to transmit: '
                                        'No buffer space available']
    assert {d.name for d in diagnostics if d.message.startswith('quick stop: send')} == {
        'axis1', 'axis2', 'axis3'}
    assert_recovers(rig, [1.0, 1.0, 1.0])


def test_bus_error_during_reset_is_a_bring_up_error(make_rig):
    rig = make_rig(2)
    rig.bridge.bring_up(0.5)
    rig.bridge.stop('test', rig.clock.t)
    rig.flaky.fail_sends = 10 ** 6
    with pytest.raises(BringUpError, match='reset aborted: send of 0x201 failed'):
        rig.bridge.reset(0.05)
    rig.flaky.fail_sends = 0
    rig.run(2)
    assert_all_stopped(rig)
    assert_recovers(rig, [1.0, 1.0])


def test_bus_error_on_receive_and_error_frame(make_rig):
    rig = make_rig(2)
    rig.bridge.bring_up(0.5)
    rig.run(2, [1.0, 1.0])
    rig.flaky.fail_recvs = 1
    assert not rig.run(1, [1.0, 1.0]).operational
    rig.run(1, [1.0, 1.0])
    assert_all_stopped(rig)
    assert errors(rig.bridge.drain_diagnostics(), BUS) == [
        'receive failed: Failed to receive: Network is down']
    assert_recovers(rig, [1.0, 1.0])

    rig.tool_bus.send(can.Message(is_error_frame=True, arbitration_id=0x040, data=bytes(8)))
    assert not rig.run(1, [1.0, 1.0]).operational      # 0x040: CAN_ERR_BUSOFF
    rig.run(1, [1.0, 1.0])
    assert_all_stopped(rig)
    assert errors(rig.bridge.drain_diagnostics(), BUS)[0].startswith(
        'error frame on the bus (class 0x40')
    assert_recovers(rig, [1.0, 1.0])


def test_dropped_tpdos_warn_then_trip(make_rig):
    rig = make_rig(2)
    rig.bridge.bring_up(0.5)
    held = rig.run(5, [1.0, 1.0]).position.copy()
    assert [d.level for d in rig.bridge.drain_diagnostics()] == [Level.OK]   # bring-up
    rig.sim.drop_tpdos('axis2', 1)
    result = rig.run(1, [1.0, 1.0])
    assert result.operational and result.fresh.tolist() == [True, False]
    assert result.position[1] == held[1]                      # feedback held
    assert result.drives[1].level is Level.WARN
    assert rig.run(1, [1.0, 1.0]).fresh.all()
    (warning,) = rig.bridge.drain_diagnostics()
    assert (warning.level, warning.name) == (Level.WARN, 'axis2')
    assert 'no TPDO1 and TPDO2 this cycle' in warning.message

    rig.sim.drop_tpdos('axis2', None)
    started = rig.clock.t
    tripped_at = rig.run_until_tripped(10, [1.0, 1.0])
    assert tripped_at == pytest.approx(started + (FEEDBACK_TIMEOUT + 1) * PERIOD)
    rig.run(1, [1.0, 1.0])
    assert_all_stopped(rig)
    assert errors(rig.bridge.drain_diagnostics(), 'axis2') == [
        'axis2 (node 2) no TPDO1 and TPDO2 for 4 cycles']
    rig.sim.drop_tpdos('axis2', 0)
    assert_recovers(rig, [1.0, 1.0])


def test_delayed_tpdos_within_the_feedback_timeout_only_warn(make_rig):
    rig = make_rig(2)
    rig.bridge.bring_up(0.5)
    rig.sim.delay_tpdos('axis1', 2)
    fresh = [rig.run(1, [1.0, 1.0]).fresh[0] for _ in range(4)]
    assert fresh == [False, False, True, True]
    assert rig.bridge.operational
    positions = []
    for _ in range(3):
        positions.append(rig.plant.measured_motor_angle[0])
        result = rig.run(1, [1.0, 1.0])
    assert result.position[0] == positions[0]                 # two periods old


def test_drive_that_rebooted_is_reconfigured_by_reset(make_rig):
    rig = make_rig(2)
    rig.bridge.bring_up(0.5)
    rig.run(2, [1.0, 1.0])
    rig.tool_bus.send(can.Message(arbitration_id=0x000, is_extended_id=False,
                                  data=codec.pack_nmt(codec.NmtCommand.RESET_NODE, 2)))
    rig.run_until_tripped(3, [1.0, 1.0])
    assert 'axis2 (node 2) reports NMT BOOT_UP, expected OPERATIONAL: the drive rebooted' in \
        errors(rig.bridge.drain_diagnostics(), 'axis2')
    assert rig.sim.drive('axis2').mode == 0
    assert_recovers(rig, [1.0, 1.0])
    assert rig.sim.drive('axis2').mode == codec.CYCLIC_SYNCHRONOUS_TORQUE


# -- bring-up errors -----------------------------------------------------------------------


def test_drive_that_will_not_enable(make_rig):
    rig = make_rig(3)
    rig.sim.refuse_enable('axis2')
    with pytest.raises(BringUpError,
                       match=r'^axis2 \(node 2\) stuck in SWITCH_ON_DISABLED after 0.2\d* s$'):
        rig.bridge.bring_up(0.2)
    assert rig.sim.drive('axis2').state is S.SWITCH_ON_DISABLED
    assert rig.sim.drive('axis1').state is S.SWITCH_ON_DISABLED   # quick-stopped (0x605A = 2)
    assert np.all(rig.sim.applied_torque == 0.0)
    result = rig.run(3, [1.0, 1.0, 1.0])                          # alive, nothing applied
    assert not result.operational and np.all(rig.sim.applied_torque == 0.0)
    assert errors(rig.bridge.drain_diagnostics(), 'can_bridge')[0].startswith('axis2 (node 2)')


def test_bring_up_leaves_faults_to_reset(make_rig):
    rig = make_rig(2)
    rig.sim.set_fault('axis1')
    with pytest.raises(BringUpError, match=r'axis1 \(node 1\) stuck in FAULT after .* '
                                           r'\(reset\(\) clears faults\)'):
        rig.bridge.bring_up(0.1)
    assert rig.sim.drive('axis1').state is S.FAULT
    assert_recovers(rig, [1.0, 1.0])


def test_sdo_abort_names_drive_and_code(make_rig, monkeypatch):
    monkeypatch.setattr(cia402_drive, '_MODES', {0})              # a drive without CST
    rig = make_rig(2)
    with pytest.raises(BringUpError, match=r'axis1 \(node 1\) SDO write 0x6060:00 \(modes of '
                                           r'operation\) = 10 aborted: 0x06090030 Value range'):
        rig.bridge.bring_up(0.1)


def test_silent_drive(make_rig):
    rig = make_rig(2)
    rig.sim.stop_heartbeat('axis2')
    with pytest.raises(BringUpError, match=r'^axis2 \(node 2\) sent no heartbeat after 0.05'):
        rig.bridge.bring_up(0.05)


def test_sdo_server_answers_and_aborts(make_rig):
    rig = make_rig(1)
    ask = rig.tool_bus

    def sdo(request: bytes) -> codec.Sdo:
        ask.send(can.Message(arbitration_id=0x601, data=request, is_extended_id=False))
        rig.sim.poll()
        while (reply := ask.recv(0.0)).arbitration_id != 0x581:   # skip heartbeats
            pass
        return codec.unpack_sdo_response(bytes(reply.data))

    assert sdo(codec.pack_sdo_upload(0x1000, 0)).value() == 0x00020192
    assert sdo(codec.pack_sdo_upload(0x6041, 0)).value() == 0x0240   # switch on disabled
    assert sdo(codec.pack_sdo_upload(0x2000, 0)).abort_code == codec.ABORT_NOT_IN_DICTIONARY
    assert sdo(codec.pack_sdo_upload(0x6060, 1)).abort_code == codec.ABORT_NO_SUBINDEX
    assert sdo(codec.pack_sdo_download(0x6061, 0, 10, 1)).abort_code == \
        codec.ABORT_WRITE_READ_ONLY
    assert sdo(codec.pack_sdo_download(0x6060, 0, 10, 2)).abort_code == \
        codec.ABORT_LENGTH_MISMATCH
    assert sdo(bytes([0x21, 0x60, 0x60, 0, 1, 0, 0, 0])).abort_code == \
        codec.ABORT_UNKNOWN_COMMAND
    assert sdo(codec.pack_sdo_download(0x6060, 0, 10, 1)).kind is codec.SdoKind.DOWNLOAD
    assert sdo(codec.pack_sdo_upload(0x6061, 0)).value(signed=True) == 10


# -- configuration and the threaded drives ---------------------------------------------


def test_config_yaml_describes_six_drives():
    params = yaml.safe_load(CONFIG.read_text())['can_bridge']['ros__parameters']
    assert (params['interface'], params['channel'], params['bitrate']) == (
        'socketcan', 'can0', 1000000)
    joints = joints_from_parameters(params)
    peaks = [75.0, 120.0, 50.0, 20.0, 20.0, 10.0]
    assert [j.name for j in joints] == [f'axis{i}' for i in range(1, 7)]
    assert [j.node_id for j in joints] == [1, 2, 3, 4, 5, 6]
    assert [j.torque_limit for j in joints] == peaks
    assert [j.rated_torque for j in joints] == pytest.approx([p / 3 for p in peaks], rel=1e-6)
    assert {j.counts_per_rev for j in joints} == {2 ** 20}
    flat = {'joints': ['a'], 'a.node_id': 9, 'a.counts_per_rev': 4096, 'a.rated_torque': 1.0,
            'a.direction': -1, 'a.torque_limit': 3.0}
    assert joints_from_parameters(flat)[0].direction == -1
    with pytest.raises(ValueError, match="'a.torque_limit' is missing"):
        joints_from_parameters({k: v for k, v in flat.items() if k != 'a.torque_limit'})
    with pytest.raises(ValueError, match='duplicate node_id: 1'):
        joints_from_parameters({'joints': ['axis1', 'axis2'], 'axis1': params['axis1'],
                                'axis2': params['axis1']})
    bus = can.Bus(interface='virtual', channel=f'fjtest-{uuid.uuid4().hex}')
    try:
        BridgeCore(bus, joints, params['period'], params['heartbeat_timeout'],
                   params['command_timeout_periods'],
                   rx_timeout=params['rx_timeout'],
                   feedback_timeout_periods=params['feedback_timeout_periods'])
    finally:
        bus.shutdown()


def test_joint_config_validation():
    with pytest.raises(ValueError, match='node_id must be an integer 1..127'):
        JointConfig('a', 128, 4096, 1.0, 1, 3.0)
    with pytest.raises(ValueError, match='direction must be 1 or -1'):
        JointConfig('a', 1, 4096, 1.0, 0, 3.0)
    with pytest.raises(ValueError, match='exceeds what 0x6071'):
        JointConfig('a', 1, 4096, 0.001, 1, 75.0)


def test_threaded_drives_with_the_wall_clock():
    """Smoke test of the thread mode: real time, bridge and drives in two threads."""
    channel = f'fjtest-{uuid.uuid4().hex}'
    joints = [JointConfig(f'axis{i}', i, 2 ** 20, 25.0, 1, 75.0) for i in (1, 2)]
    bridge_bus = can.Bus(interface='virtual', channel=channel)
    drive_bus = can.Bus(interface='virtual', channel=channel)
    plant = DoubleIntegrator(2)
    sim = SimulatedDriveBus(drive_bus, joints, plant, heartbeat_period=0.005)
    sim.start()
    try:
        bridge = BridgeCore(bridge_bus, joints, PERIOD, 0.1, 20, rx_timeout=0.01)
        bridge.bring_up(2.0)
        for _ in range(5):
            bridge.set_torque([1.0, -1.0], time.monotonic())
            result = bridge.cycle(time.monotonic())
        assert result.operational and result.fresh.all()
        assert sim.applied_torque.tolist() == [1.0, -1.0]
    finally:
        sim.stop()
        bridge_bus.shutdown()
        drive_bus.shutdown()


def test_a_drives_pdo_layout_and_watchdog_times_follow_every_write_to_its_dictionary():
    """SimulatedDrive caches what it derives from its object dictionary (PDO layouts,
    watchdog times); every write, reset and replacement of the dictionary is seen."""
    joint = JointConfig(name='a', node_id=3, counts_per_rev=2 ** 20, rated_torque=10.0,
                        direction=1, torque_limit=30.0)
    d = cia402_drive.SimulatedDrive(joint, 0.01)
    cob, kind, entries = d.pdo(codec.TPDO1_COMMUNICATION)
    assert cob == codec.TPDO1_BASE + 3 and kind == 1 and len(entries) == len(codec.TPDO1_LAYOUT)
    assert d.watchdog_times() == (0.0, 0.0)
    d.od[(codec.TPDO1_COMMUNICATION, codec.PDO_COB_ID)] = codec.PDO_INVALID | 0x183
    d.od[(codec.TPDO1_COMMUNICATION, codec.PDO_TRANSMISSION_TYPE)] = 4
    assert d.pdo(codec.TPDO1_COMMUNICATION)[:2] == (None, 4)
    d.od[(codec.RPDO1_COMMUNICATION, codec.PDO_EVENT_TIMER)] = 100
    d.od.update({(codec.CONSUMER_HEARTBEAT_TIME, 1): codec.heartbeat_consumer_entry(1, 250)})
    assert d.watchdog_times() == (0.25, 0.1)
    d.boot()                          # reset node: the factory dictionary again
    assert d.pdo(codec.TPDO1_COMMUNICATION)[:2] == (codec.TPDO1_BASE + 3, 1)
    assert d.watchdog_times() == (0.0, 0.0)
