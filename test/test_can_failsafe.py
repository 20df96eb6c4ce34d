"""Fail-safe on a real bus (issue 12): drive-side watchdogs, atomic enable, wire timing,
verified drive settings, the state-aware controlword, errors by rate and kind.

One thread, a fake clock, simulated CiA 402 drives polled on each receive of the bridge
(``SimulatedDriveBus.lockstep``), optionally through a :class:`WireModel` of a 1 Mbit/s
bus. Every number below counts periods of the fake clock; nothing waits on the wall clock.
"""
import math
import uuid

import can
import numpy as np
import pytest

from fj_control.can import codec
from fj_control.can.bridge_core import (BUS, BridgeCore, BringUpError, DriveProtection,
                                        JointConfig, Level, Phase, bring_up_all, enable_all)
from fj_control.can.cia402 import State
from fj_control.can.settings import ManualClock, bridge_settings
from fj_plant_sim.cia402_drive import SimulatedDriveBus

S = State
PERIOD = 1e-3
PEAKS = [75.0, 120.0, 50.0, 20.0, 20.0, 10.0]
PROTECTION = DriveProtection()           # 5 ms heartbeat, 20 ms consumer, 10 ms RPDO deadline


class Plant:
    """J q'' = torque per joint; records the drives' states and torques at every step."""

    def __init__(self, n: int, sim_ref: list, inertia: float = 0.01) -> None:
        self.angle, self.motor_velocity = np.zeros(n), np.zeros(n)
        self.inertia = inertia
        self._sim = sim_ref
        self.states: list[list[State]] = []     # per step (SYNC or free step)
        self.torques: list[np.ndarray] = []

    @property
    def measured_motor_angle(self) -> np.ndarray:
        step = 2 * math.pi / 2 ** 20
        return np.round(self.angle / step) * step

    def step(self, torque) -> None:
        self.torques.append(np.array(torque, dtype=float))
        self.states.append([d.state for d in self._sim[0].drives])
        self.motor_velocity = self.motor_velocity + np.asarray(torque) / self.inertia * PERIOD
        self.angle = self.angle + self.motor_velocity * PERIOD


class Rig:
    """``n`` drives on one virtual bus (optionally with wire timing), a bridge, a tap."""

    def __init__(self, n=3, clock=None, first_node=1, protection=PROTECTION, bitrate=None,
                 latency=2e-5, rx_timeout=1e-3, factory=(), **bridge_kwargs) -> None:
        self.clock = clock or ManualClock()
        self.joints = [JointConfig(f'axis{first_node + i}', first_node + i, 2 ** 20,
                                   PEAKS[(first_node + i - 1) % 6] / 3, 1,
                                   PEAKS[(first_node + i - 1) % 6]) for i in range(n)]
        self.channel = channel = f'fjtest-{uuid.uuid4().hex}'
        self.ends = [can.Bus(interface='virtual', channel=channel) for _ in range(3)]
        ref: list = []
        self.plant = Plant(n, ref)
        self.sim = SimulatedDriveBus(self.ends[1], self.joints, self.plant, clock=self.clock,
                                     heartbeat_period=0.01)
        ref.append(self.sim)
        for key, index, sub, value in factory:
            self.sim.set_factory(key, index, sub, value)
        self.bus = self.sim.lockstep(self.ends[0], bitrate=bitrate, latency=latency)
        rx_clock = self.bus.wire.time if bitrate else self.clock
        self.bridge = BridgeCore(self.bus, self.joints, PERIOD, 0.03, 5, self.clock,
                                 sleep=self.clock.sleep, rx_timeout=rx_timeout,
                                 rx_clock=rx_clock, protection=protection, **bridge_kwargs)
        self.tap = self.ends[2]

    def run(self, cycles: int, torque=None):
        result = None
        for _ in range(cycles):
            self.clock.sleep(PERIOD)
            if torque is not None:
                self.bridge.set_torque(torque, self.clock())
            result = self.bridge.cycle(self.clock())
        return result

    def frames(self) -> list[can.Message]:
        out = []
        while (msg := self.tap.recv(0.0)) is not None:
            out.append(msg)
        return out

    def close(self) -> None:
        for bus in (self.bus, *self.ends):
            bus.shutdown()


@pytest.fixture
def make_rig():
    rigs = []

    def make(**kwargs) -> Rig:
        rigs.append(Rig(**kwargs))
        return rigs[-1]

    yield make
    for rig in rigs:
        rig.close()


def errors(diagnostics, name=None):
    return [d.message for d in diagnostics if d.level is Level.ERROR
            and (name is None or d.name == name)]


# -- 1. the PC side dies: the drives stop by themselves ---------------------------------------


def test_bridge_is_a_heartbeat_producer_and_writes_the_drive_watchdogs(make_rig):
    rig = make_rig()
    rig.bridge.bring_up(0.5)
    for d in rig.sim.drives:                         # what the bridge wrote, read back
        assert codec.split_heartbeat_consumer_entry(d.od[(0x1016, 1)]) == (127, 20)
        assert d.od[(0x6007, 0)] == codec.ABORT_QUICK_STOP
        assert d.od[(0x1400, 5)] == 10
    rig.frames()
    rig.run(100, [1.0, 1.0, 1.0])
    beats = [m for m in rig.frames() if m.arbitration_id == 0x77F]
    assert len(beats) == 20                          # every 5 ms for 100 ms
    assert {bytes(m.data) for m in beats} == {bytes([codec.NmtState.OPERATIONAL])}


def _kill_mid_motion(rig: Rig, torque, free_periods: int, before_kill=None):
    """Bring up, accelerate for 50 periods, then the bridge is gone (no frame from it any
    more: killed or hung); the drives run alone. Periods until no drive applies torque."""
    rig.bridge.bring_up(0.5)
    rig.run(50, torque)
    if before_kill is not None:
        before_kill()
    assert rig.bridge.operational and np.all(rig.sim.applied_torque != 0.0)
    speed_at_kill = rig.plant.motor_velocity.copy()
    stopped = None
    for k in range(1, free_periods + 1):
        rig.clock.sleep(PERIOD)
        rig.sim.free_step()
        if stopped is None and np.all(rig.sim.applied_torque == 0.0):
            stopped = k
    return stopped, speed_at_kill


def test_a_killed_bridge_leaves_every_drive_quick_stopped_by_its_rpdo_deadline(make_rig):
    rig = make_rig()
    torque = np.array([10.0, -10.0, 5.0])
    stopped, speed = _kill_mid_motion(rig, torque, 200)
    # the last RPDO came in the last cycle; the 10 ms deadline passes in the 11th period
    assert stopped == 11
    assert {d.state for d in rig.sim.drives} == {S.SWITCH_ON_DISABLED}   # 0x605A = 2
    # first the RPDO deadline (EMCY 0x8250), 10 ms later the heartbeat consumer (0x8130)
    assert [[code for _, code in d.connection_lost] for d in rig.sim.drives] == \
        [[0x8250, 0x8130]] * 3
    gained = np.abs(rig.plant.motor_velocity) - np.abs(speed)
    # 10 more periods of torque at most: |dv| <= 10 T tau / J
    assert np.all(gained <= 10 * PERIOD * np.abs(torque) / rig.plant.inertia + 1e-9)


def test_a_killed_bridge_is_caught_by_the_heartbeat_consumer_alone(make_rig):
    rig = make_rig(protection=DriveProtection(rpdo_timeout=0.0))
    stopped, _ = _kill_mid_motion(rig, [10.0, -10.0, 5.0], 200)
    # the last heartbeat was at most 5 ms before the kill (producer period): the 20 ms
    # consumer time runs out 16..21 periods after it
    assert 16 <= stopped <= 21
    assert {code for d in rig.sim.drives for _, code in d.connection_lost} == {0x8130}
    assert {d.state for d in rig.sim.drives} == {S.SWITCH_ON_DISABLED}


def test_without_drive_watchdogs_a_dead_bridge_leaves_the_torque_on(make_rig):
    """What the issue measured with factory settings: nothing stops the drives."""
    rig = make_rig(protection=DriveProtection(rpdo_timeout=0.0))

    def factory_consumer():                         # the consumer entry as from the factory
        for d in rig.sim.drives:
            d.od[(0x1016, 1)] = 0
    stopped, _ = _kill_mid_motion(rig, [10.0, -10.0, 5.0], 200, factory_consumer)
    assert stopped is None
    assert {d.state for d in rig.sim.drives} == {S.OPERATION_ENABLED}
    assert rig.sim.applied_torque.tolist() == pytest.approx([10.0, -10.0, 5.0], abs=0.03)


# -- 2. atomic enable, every bus in one loop --------------------------------------------------


def test_no_drive_is_enabled_while_another_refuses(make_rig):
    rig = make_rig()
    rig.sim.refuse_enable('axis2')
    with pytest.raises(BringUpError, match=r'axis2 \(node 2\) stuck in SWITCH_ON_DISABLED'):
        rig.bridge.bring_up(0.2)
    assert all(S.OPERATION_ENABLED not in states for states in rig.plant.states)
    enable = [m for m in rig.frames() if codec.split_cob_id(m.arbitration_id)[0] ==
              codec.RPDO1_BASE and codec.unpack_rpdo1(bytes(m.data))[0] == 0x0F]
    assert enable == []                             # not one 0x0F (issue: 2,002)
    assert np.all(np.concatenate(rig.plant.torques) == 0.0)
    with pytest.raises(BringUpError, match=r'axis2 \(node 2\) stuck in SWITCH_ON_DISABLED'):
        rig.bridge.reset(0.2)                       # the same on a reset
    assert all(S.OPERATION_ENABLED not in states for states in rig.plant.states)
    assert not [m for m in rig.frames() if codec.split_cob_id(m.arbitration_id)[0] ==
                codec.RPDO1_BASE and codec.unpack_rpdo1(bytes(m.data))[0] == 0x0F]


def test_every_bus_gets_its_sync_every_period_and_all_are_enabled_in_one_cycle(make_rig):
    clock = ManualClock()
    can0 = make_rig(n=3, clock=clock)
    can1 = make_rig(n=3, clock=clock, first_node=4)
    can1.sim.stop_heartbeat('axis5')                # can1 holds the bring-up up for 30 ms

    def sleep(dt):
        clock.sleep(dt)
        if clock() >= 0.03 - 1e-9:
            can1.sim.start_heartbeat('axis5')
    bring_up_all([can0.bridge, can1.bridge], 0.5, False, clock, sleep)
    periods = round(clock() / PERIOD) + 1
    assert periods > 30
    for rig in (can0, can1):                         # one SYNC per period on each bus
        assert rig.sim.sync_count == periods
    assert can0.bridge.ready and can1.bridge.ready
    assert {d.state for r in (can0, can1) for d in r.sim.drives} == {S.SWITCHED_ON}
    hold = np.array([2.0, -3.0, 1.0])
    enable_all([can0.bridge, can1.bridge], [hold, -hold], clock(), clock.sleep)
    first = {rig: next(k for k, states in enumerate(rig.plant.states)
                       if S.OPERATION_ENABLED in states) for rig in (can0, can1)}
    assert first[can0] == first[can1] == periods     # the same SYNC on both buses
    for rig, asked in ((can0, hold), (can1, -hold)):
        assert rig.plant.states[first[rig]] == [S.OPERATION_ENABLED] * 3   # all at once
        # the first period in OPERATION_ENABLED carries the asked torque, not 0 N·m
        np.testing.assert_allclose(rig.plant.torques[first[rig]], asked, atol=0.02)
    # can0's drives were started long before can1's, and never missed an RPDO
    assert [d.connection_lost for r in (can0, can1) for d in r.sim.drives] == [[]] * 6


def test_a_short_drive_rpdo_deadline_survives_a_slow_second_bus(make_rig):
    """The issue: a drive-side RPDO timeout below ~20 ms made autostart fail (can0 had no
    RPDO while can1 came up). Now every bus cycles from the start: 2 ms is fine."""
    clock = ManualClock()
    short = DriveProtection(heartbeat_period=0.002, consumer_time=0.004, rpdo_timeout=0.002)
    can0 = make_rig(n=3, clock=clock, protection=short)
    can1 = make_rig(n=3, clock=clock, first_node=4, protection=short)
    can1.sim.refuse_enable('axis4')

    def sleep(dt):
        clock.sleep(dt)
        if clock() >= 0.05 - 1e-9:
            can1.sim.refuse_enable('axis4', False)
    bring_up_all([can0.bridge, can1.bridge], 0.5, False, clock, sleep)
    enable_all([can0.bridge, can1.bridge], [np.ones(3), np.ones(3)], clock(), clock.sleep)
    assert [d.od[(0x1400, 5)] for r in (can0, can1) for d in r.sim.drives] == [2] * 6
    assert [d.connection_lost for r in (can0, can1) for d in r.sim.drives] == [[]] * 6
    assert {d.state for r in (can0, can1) for d in r.sim.drives} == {S.OPERATION_ENABLED}


def test_a_bus_that_fails_keeps_every_bus_disabled(make_rig):
    clock = ManualClock()
    can0 = make_rig(n=3, clock=clock)
    can1 = make_rig(n=3, clock=clock, first_node=4)
    can1.sim.refuse_enable('axis6')
    with pytest.raises(BringUpError, match=r'axis6 \(node 6\) stuck in SWITCH_ON_DISABLED'):
        bring_up_all([can0.bridge, can1.bridge], 0.1, False, clock, clock.sleep)
    for rig in (can0, can1):
        assert all(S.OPERATION_ENABLED not in s for s in rig.plant.states)
        assert rig.bridge.tripped and not rig.bridge.ready
    assert can0.bridge.fault      # stopped with can1 (or at the same deadline)
    with pytest.raises(ValueError, match='enable needs every bus ready'):
        enable_all([can0.bridge, can1.bridge], [np.zeros(3)] * 2, clock())


def test_ready_without_a_torque_command_times_out_disabled(make_rig):
    rig = make_rig()
    bring_up_all([rig.bridge], 0.1, False, rig.clock, rig.clock.sleep)
    assert rig.bridge.phase is Phase.READY
    for _ in range(200):
        rig.run(1)
        if rig.bridge.tripped:
            break
    assert 'no torque command to enable with within 0.1 s' in rig.bridge.fault
    assert rig.clock() == pytest.approx(0.1, abs=PERIOD)
    assert all(S.OPERATION_ENABLED not in s for s in rig.plant.states)


# -- 3. real wire timing ----------------------------------------------------------------------


def test_bit_stuffing_lies_between_none_and_the_worst_case():
    rng = np.random.default_rng(3)
    for _ in range(500):
        n = int(rng.integers(0, 9))
        cob = int(rng.integers(0, 0x800))
        data = bytes(rng.integers(0, 256, n).tolist())
        bits = codec.stuffed_frame_bits(cob, data)
        assert codec.frame_bits(n) <= bits <= codec.frame_bits(n, worst_case=True)
    # a stuff bit after every five equal bits: 0x000 + 8 zero bytes needs many
    assert codec.stuffed_frame_bits(0x000, bytes(8)) - codec.frame_bits(8) >= 16


def test_the_old_rx_timeout_trips_on_a_real_bus_and_the_derived_one_runs(make_rig):
    old = make_rig(bitrate=1e6, rx_timeout=0.0005)   # the shipped value before
    # axis3's TPDOs end ~0.86 ms after the cycle starts: never inside a 0.5 ms window
    with pytest.raises(BringUpError, match=r'axis3 \(node 3\) stuck in UNKNOWN \(no TPDO1\)'):
        old.bridge.bring_up(0.1)

    settings = bridge_settings(_params())
    derived = settings.receive_timeout()
    assert derived == pytest.approx(codec.cycle_wire_time(3, 1e6, 2e-5))   # 990 us
    rig = make_rig(bitrate=1e6, rx_timeout=derived)
    rig.bridge.bring_up(0.5)
    for _ in range(300):
        result = rig.run(1, [1.0, -1.0, 0.5])
        assert result.operational and result.fresh.all()
    done = np.array(rig.bus.wire.tpdo_done[-300:])
    # measured: the last TPDO of a cycle is in 0.88 ms after the cycle starts (median;
    # stuffing adds ~50 us to the 826 us without), up to 0.98 ms when heartbeats (bridge
    # every 5 ms, drives every 10 ms) push a cycle back
    assert codec.cycle_wire_time(3, 1e6, 2e-5, worst_case=False) <= done.min()
    assert 850e-6 < np.median(done) < 900e-6
    assert done.max() < derived


def _params(**changes) -> dict:
    joints = {f'axis{i}': {'node_id': i, 'counts_per_rev': 2 ** 20, 'rated_torque': 5.0,
                           'direction': 1, 'torque_limit': 15.0} for i in range(1, 4)}
    params = dict(interface='socketcan', channel='can0', bitrate=1_000_000, period=0.001,
                  heartbeat_timeout=0.03, command_timeout_periods=5,
                  feedback_timeout_periods=3, rx_timeout=0.0, bring_up_timeout=2.0,
                  sync_mode='timer', joints=list(joints), **joints)
    params.update(changes)
    return params


def _on_one_bus(n: int, period: float) -> dict:
    joints = {f'axis{i}': {'node_id': i, 'counts_per_rev': 2 ** 20, 'rated_torque': 5.0,
                           'direction': 1, 'torque_limit': 15.0} for i in range(1, n + 1)}
    return _params(period=period, joints=list(joints), **joints)


def test_drives_per_bus_that_fit_at_1_khz_and_500_hz():
    assert codec.drives_that_fit(1e-3, 1e6, 2e-5) == 3
    assert codec.drives_that_fit(2e-3, 1e6, 2e-5) == 6
    bridge_settings(_on_one_bus(3, 1e-3))
    bridge_settings(_on_one_bus(6, 2e-3))
    with pytest.raises(ValueError, match=r'4 drives at 1 Mbit/s need up to 1295 us per cycle'):
        bridge_settings(_on_one_bus(4, 1e-3))
    with pytest.raises(ValueError, match=r'7 drives at 1 Mbit/s need up to 2210 us'):
        bridge_settings(_on_one_bus(7, 2e-3))
    with pytest.raises(ValueError, match=r"'rx_timeout' \(500 us\) is shorter than the 826 us"):
        bridge_settings(_params(rx_timeout=0.0005))


# -- 4. the state-aware controlword ------------------------------------------------------------


def test_a_drive_that_quick_stops_by_itself_is_never_re_enabled(make_rig):
    rig = make_rig()
    rig.bridge.bring_up(0.5)
    rig.run(5, [17.5, 17.5, 10.0])
    rig.sim.quick_stop('axis2')                      # between two SYNCs
    steps = len(rig.plant.torques)
    result = rig.run(1, [17.5, 17.5, 10.0])          # its RPDO still says 0x0F
    assert 'axis2 (node 2) left OPERATION_ENABLED' in result.fault
    rig.run(20, [17.5, 17.5, 10.0])
    after = np.array(rig.plant.torques[steps:])
    assert np.all(after[:, 1] == 0.0)                # axis2: not one period of torque
    assert np.all(after[1:] == 0.0)                  # all stopped from the next cycle
    assert all(states[1] is not S.OPERATION_ENABLED for states in rig.plant.states[steps:])
    assert rig.sim.drive('axis2').state is S.SWITCH_ON_DISABLED


def test_quick_stop_option_that_allows_re_enabling_is_refused(make_rig):
    rig = make_rig(factory=[('axis3', 0x605A, 0, 6)])
    with pytest.raises(BringUpError, match=r'axis3 \(node 3\) 0x605A quick stop option code is '
                                           r'6, expected 2'):
        rig.bridge.bring_up(0.5)
    with pytest.raises(ValueError, match='quick_stop_option'):
        DriveProtection(quick_stop_option=6)


def test_controlword_follows_each_drives_statusword(make_rig):
    rig = make_rig()
    rig.bridge.bring_up(0.5)
    rig.run(2, [1.0, 1.0, 1.0])
    rig.frames()
    rig.sim.drop_tpdos('axis1', 1)                   # no statusword from axis1 this cycle
    rig.run(2, [1.0, 1.0, 1.0])
    words = [codec.unpack_rpdo1(bytes(m.data))[0] for m in rig.frames()
             if codec.split_cob_id(m.arbitration_id)[0] == codec.RPDO1_BASE]
    assert words == [0x0F] * 6                       # its last statusword said OE


def test_enable_operation_goes_out_only_in_the_enable_cycle_and_after(make_rig):
    rig = make_rig()
    bring_up_all([rig.bridge], 0.5, False, rig.clock, rig.clock.sleep)
    rig.run(3)                                      # READY: hold SWITCHED_ON
    before = [codec.unpack_rpdo1(bytes(m.data))[0] for m in rig.frames()
              if codec.split_cob_id(m.arbitration_id)[0] == codec.RPDO1_BASE]
    assert 0x0F not in before and before[-3:] == [0x07] * 3
    enable_all([rig.bridge], [np.zeros(3)], rig.clock(), rig.clock.sleep)
    rig.run(1, [1.0, 1.0, 1.0])
    after = [codec.unpack_rpdo1(bytes(m.data))[0] for m in rig.frames()
             if codec.split_cob_id(m.arbitration_id)[0] == codec.RPDO1_BASE]
    assert after == [0x0F] * 6                      # the enable cycle, then a normal one


# -- 5. verified drive settings ---------------------------------------------------------------


@pytest.mark.parametrize('index, sub, value, message', [
    (0x6076, 0, 50000, r'axis1 \(node 1\) 0x6076 motor rated torque \[mN·m\] \(rated_torque 25 '
                       r'N·m\) is 50000, expected 25000'),
    (0x6072, 0, 1000, r'0x6072 max torque \[‰ of rated\] \(torque_limit 75 N·m\) is 1000, '
                      r'expected 3000'),
    (0x1017, 0, 100, r'0x1017 producer heartbeat time is 100 ms, expected 1..15 ms'),
    (0x1A00, 2, codec.mapping_entry(0x6064, 0, 16), r'0x1A00:02 TPDO1 mapped object is '
                                                    r'0x60640010, expected 0x60640020'),
    (0x1800, 2, 255, r'0x1800:02 TPDO1 transmission type is 255, expected 1 \(every SYNC\)'),
    (0x1400, 1, 0x80000201, r'0x1400:01 RPDO1 COB-ID \(valid\) is 0x80000201, expected '
                            r'0x00000201'),
    (0x1A01, 0, 0, r'0x1A01:00 TPDO2 number of mapped objects is 0, expected 1'),
])
def test_a_drive_setting_that_differs_refuses_bring_up(make_rig, index, sub, value, message):
    rig = make_rig(factory=[('axis1', index, sub, value)])
    with pytest.raises(BringUpError, match=message):
        rig.bridge.bring_up(0.5)
    assert all(S.OPERATION_ENABLED not in s for s in rig.plant.states)
    assert rig.sim.drive('axis1').nmt is codec.NmtState.PRE_OPERATIONAL   # never started


def test_with_the_wrong_rated_torque_a_command_would_have_doubled(make_rig):
    """The issue's case with the check off: 0x6076 = 50 N·m, configured 25: 10 -> 20 N·m."""
    rig = make_rig(factory=[('axis1', 0x6076, 0, 50000)],
                   protection=DriveProtection(check_settings=False))
    rig.bridge.bring_up(0.5)
    rig.run(1, [10.0, 0.0, 0.0])
    permille = rig.sim.drive('axis1').target_permille
    assert permille == 400 and permille * 50.0 / 1000 == 20.0   # what that drive applies


def test_configure_pdos_writes_the_mapping_by_the_cia301_procedure(make_rig):
    wrong = [('axis2', 0x1A00, 0, 1), ('axis2', 0x1A00, 2, 0),      # TPDO1: statusword only
             ('axis2', 0x1801, 2, 10), ('axis2', 0x1400, 2, 255)]
    with pytest.raises(BringUpError, match='0x1400:02 RPDO1 transmission type is 255'):
        make_rig(factory=wrong).bridge.bring_up(0.5)
    rig = make_rig(factory=wrong, protection=DriveProtection(configure_pdos=True))
    rig.bridge.bring_up(0.5)
    d = rig.sim.drive('axis2')
    assert [d.od[(0x1A00, i)] for i in range(3)] == [2, *codec.TPDO1_LAYOUT]
    assert (d.od[(0x1801, 2)], d.od[(0x1400, 2)]) == (1, 1)
    result = rig.run(3, [1.0, 2.0, 1.0])
    assert result.operational and result.fresh.all()
    np.testing.assert_allclose(rig.sim.applied_torque, [1.0, 2.0, 1.0], atol=0.02)


def test_the_drive_refuses_remapping_an_enabled_pdo(make_rig):
    rig = make_rig(n=1)
    sent = codec.pack_sdo_download(0x1A00, 1, codec.mapping_entry(0x6041, 0, 16), 4)
    rig.tap.send(can.Message(arbitration_id=0x601, data=sent, is_extended_id=False))
    rig.sim.poll()
    reply = next(codec.unpack_sdo_response(bytes(m.data)) for m in rig.frames()
                 if m.arbitration_id == 0x581)
    assert reply.abort_code == 0x08000022          # disable the PDO first (CiA 301)


# -- 7. errors by rate and kind ----------------------------------------------------------------


def _error_frame(rig: Rig, error_class: int, status: int = 0) -> None:
    rig.tap.send(can.Message(is_error_frame=True, arbitration_id=error_class,
                             data=bytes([0, status, 0, 0, 0, 0, 0, 0])))


def test_single_error_frames_are_counted_and_a_burst_trips(make_rig):
    rig = make_rig(error_frame_limit=10, error_frame_window=1.0)
    rig.bridge.bring_up(0.5)
    for _ in range(10):                              # ten bus errors within 1 s: counted
        _error_frame(rig, 0x088)                     # protocol violation + bus error
        assert rig.run(1, [1.0, 1.0, 1.0]).operational
    assert rig.bridge.error_frames == 10
    assert rig.bridge.error_kinds == {'protocol violation + bus error': 10}
    warnings = [d for d in rig.bridge.drain_diagnostics() if d.name == BUS]
    assert [d.level for d in warnings] == [Level.WARN]           # reported once
    rig.run(1000, [1.0, 1.0, 1.0])                   # a second later the window is empty
    _error_frame(rig, 0x088)
    assert rig.run(1, [1.0, 1.0, 1.0]).operational
    for _ in range(10):
        _error_frame(rig, 0x088)
    assert 'error frames within 1 s (limit 10)' in rig.run(1, [1.0, 1.0, 1.0]).fault


@pytest.mark.parametrize('error_class, status, kind', [
    (0x040, 0x00, 'bus off'), (0x004, 0x10, 'error passive (RX)'),
    (0x004, 0x20, 'error passive (TX)')])
def test_error_passive_and_bus_off_trip_at_once(make_rig, error_class, status, kind):
    rig = make_rig()
    rig.bridge.bring_up(0.5)
    _error_frame(rig, error_class, status)
    assert kind in rig.run(1, [1.0, 1.0, 1.0]).fault


def test_every_malformed_frame_is_counted_per_drive(make_rig):
    rig = make_rig()
    rig.bridge.bring_up(0.5)
    for _ in range(3):
        rig.tap.send(can.Message(arbitration_id=0x282, data=b'\x01', is_extended_id=False))
        rig.run(1, [1.0, 1.0, 1.0])
    assert rig.bridge.malformed_by_drive == {'axis1': 0, 'axis2': 3, 'axis3': 0}
    assert rig.bridge.status()[1].malformed == 3
    assert rig.bridge.operational                    # WARN only


@pytest.mark.parametrize('send_tpdos', [True, False])
def test_two_devices_on_one_node_id_trip(make_rig, send_tpdos):
    rig = make_rig()
    ref: list = []
    twin = SimulatedDriveBus(can.Bus(interface='virtual', channel=rig.channel),
                             [rig.joints[1]], Plant(1, ref), clock=rig.clock,
                             heartbeat_period=0.01)
    ref.append(twin)
    twin._outbox.clear()                             # not a boot-up: that trips on its own
    rig.bridge.bring_up(0.5)
    rig.run(5, [1.0, 1.0, 1.0])
    twin.drive(0).nmt = codec.NmtState.OPERATIONAL    # an OPERATIONAL twin of axis2
    if not send_tpdos:
        twin.drop_tpdos(0, None)                     # only its heartbeats give it away
    for k in range(1, 200):
        rig.clock.sleep(PERIOD)
        rig.bridge.set_torque([1.0, 1.0, 1.0], rig.clock())
        rig.bridge.send_cycle(rig.clock())
        twin.poll()                                  # it hears the same SYNC
        if rig.bridge.receive_cycle(rig.clock()).fault:
            break
    assert 'two devices answer as node 2' in rig.bridge.fault
    # two TPDO1 in the first cycle; else 17 heartbeats within 100 ms (one device: <= 11)
    assert k == 1 if send_tpdos else 40 <= k <= 100
