"""fj_plant_sim.loopback_bus: the in-process channel of the simulated drives behaves as
python-can's ``virtual`` one where the bridge and the drives rely on it."""
import threading

import can
import pytest

from fj_plant_sim.loopback_bus import LoopbackChannel


def _frame(cob: int, *data: int) -> can.Message:
    return can.Message(arbitration_id=cob, data=bytes(data), is_extended_id=False)


def test_a_frame_reaches_every_other_endpoint_in_order_and_not_the_sender():
    channel = LoopbackChannel()
    a, b, c = channel.open(), channel.open(), channel.open()
    frames = [_frame(0x80), _frame(0x201, 1, 2), _frame(0x181, 3)]
    for f in frames:
        a.send(f)
    assert a.recv(0.0) is None
    for end in (b, c):
        got = [end.recv(0.0) for _ in range(3)]
        assert [m.arbitration_id for m in got] == [0x80, 0x201, 0x181]
        assert [bytes(m.data) for m in got] == [b'', b'\x01\x02', b'\x03']
        assert end.recv(0.0) is None


def test_recv_waits_for_a_frame_sent_from_another_thread_and_times_out_without_one():
    channel = LoopbackChannel()
    a, b = channel.open(), channel.open()
    assert b.recv(0.01) is None
    sender = threading.Timer(0.05, lambda: a.send(_frame(0x701, 5)))
    sender.start()
    got = b.recv(5.0)
    sender.join()
    assert got is not None and got.arbitration_id == 0x701


def test_an_endpoint_opened_later_sees_only_later_frames_and_filters_apply():
    channel = LoopbackChannel()
    a, b = channel.open(), channel.open()
    a.send(_frame(0x100))
    c = channel.open()
    c.set_filters([{'can_id': 0x200, 'can_mask': 0x7FF}])
    a.send(_frame(0x101))
    a.send(_frame(0x200))
    assert [b.recv(0.0).arbitration_id for _ in range(3)] == [0x100, 0x101, 0x200]
    assert c.recv(1.0).arbitration_id == 0x200     # 0x101 filtered out on the way
    assert c.recv(0.0) is None


def test_a_shut_down_endpoint_refuses_to_send_and_receives_nothing_more():
    channel = LoopbackChannel()
    a, b = channel.open(), channel.open()
    a.send(_frame(0x100))
    b.shutdown()
    assert b.recv(0.0) is None
    a.send(_frame(0x101))           # no receiver left: nothing raised
    with pytest.raises(can.CanOperationError):
        b.send(_frame(0x102))
