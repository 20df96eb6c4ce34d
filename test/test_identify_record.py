"""``fj-identify ... --record FILE.mcap``: the run's topics, read back with rosbags."""
import os
from pathlib import Path

import numpy as np

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')

from rosbags.rosbag2 import Reader  # noqa: E402

from fj_control.identify import cli  # noqa: E402
from fj_control.recording import typestore_with  # noqa: E402
from fj_msgs_py import topics  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
TRUE = ROOT / 'config' / 'examples' / 'true_robot.yaml'
SHORT = ['--joint', 'axis1', '--periods', '3', '--period-s', '0.5']


def _stamp_ns(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def test_sim_records_every_tick_of_the_run_bit_for_bit(tmp_path):
    path = tmp_path / 'ident.mcap'
    code = cli.main(['sim', '--true-params', str(TRUE), *SHORT, '--record', str(path),
                     '--out', str(tmp_path / 'out')])
    assert code in (0, 1, 5)                 # ran (a 1 s excitation may not fit well)
    run = np.load(tmp_path / 'out' / 'run_axis1.npz')
    assert path.is_file() and not list(tmp_path.glob('.recording_*'))
    store = typestore_with([])
    found = {}
    with Reader(path) as reader:
        assert reader.connections[0].msgtype           # schemas written
        for connection, _, raw in reader.messages():
            found.setdefault(connection.topic, []).append(
                store.deserialize_cdr(raw, connection.msgtype))
    assert {topics.MOTOR_ENCODERS, topics.TORQUE_COMMAND, topics.CLOCK,
            topics.LINK_STATE_TRUE} <= set(found)
    encoders = {_stamp_ns(m): m for m in found[topics.MOTOR_ENCODERS]}
    torques = {_stamp_ns(m): m for m in found[topics.TORQUE_COMMAND]}
    stamps = sorted(encoders)
    n = len(run['torque'])
    assert n > 1000 and len(stamps) >= n
    assert stamps[0] == 0 and set(np.diff(stamps[:n])) == {1_000_000}    # every 1 ms tick
    # the identifier's record is what went over the wire: tick k's encoder and torque
    angle = np.array([encoders[s].position[0] for s in stamps[:n]])
    torque = np.array([torques[s].effort[0] for s in stamps[:n]])
    assert np.array_equal(angle, run['motor_angle'])
    assert np.array_equal(torque, run['torque'])
    assert np.abs(torque).max() > 0.1                                    # excited
    clock = {m.clock.sec * 10**9 + m.clock.nanosec for m in found[topics.CLOCK]}
    assert set(stamps[:n]) <= clock                                      # sim time


def test_record_refuses_an_existing_file_and_direct_before_anything_runs(tmp_path, capsys):
    path = tmp_path / 'ident.mcap'
    path.write_bytes(b'keep')
    out = tmp_path / 'out'
    assert cli.main(['sim', '--true-params', str(TRUE), *SHORT, '--record', str(path),
                     '--out', str(out)]) == 2
    assert 'not overwriting' in capsys.readouterr().err
    assert cli.main(['sim', '--true-params', str(TRUE), *SHORT, '--direct', '--record',
                     str(tmp_path / 'new.mcap'), '--out', str(out)]) == 2
    assert '--direct' in capsys.readouterr().err
    assert path.read_bytes() == b'keep' and not out.exists()
    assert not (tmp_path / 'new.mcap').exists()


def test_several_poses_get_a_file_each():
    assert cli.record_paths(Path('/r/run.mcap'), 2) == [Path('/r/run_pose0.mcap'),
                                                       Path('/r/run_pose1.mcap')]
    assert cli.record_paths(Path('/r/run.mcap'), 1) == [Path('/r/run.mcap')]
    assert cli.record_paths(None, 3) == [None, None, None]
