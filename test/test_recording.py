"""Recordings read back with rosbags: topics, schemas, type hashes, message contents."""
import pytest
import rclpy
from builtin_interfaces.msg import Time
from control_msgs.msg import JointTrajectoryControllerState
from rclpy.executors import SingleThreadedExecutor
from rosbags.rosbag2 import Reader
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String

from fj_control.recording import McapRecording, RecorderNode, typestore_with
from fj_msgs_py import qos, topics

STATE_HASH = 'RIHS01_51d8dd89cc624cbe9daaeeb4d80d6de9b86168ffdc3be41fefc0953e3c26e480'


@pytest.fixture
def context():
    context = rclpy.Context()
    rclpy.init(context=context)
    yield context
    rclpy.shutdown(context=context)


def _spin_until(executor, condition, max_rounds=400):
    for _ in range(max_rounds):
        if condition():
            return True
        executor.spin_once(timeout_sec=0.02)
    return condition()


def test_recorder_writes_the_selected_topics_and_rosbags_reads_them(context, tmp_path):
    source = rclpy.create_node('source', context=context)
    encoders = source.create_publisher(JointState, topics.MOTOR_ENCODERS, qos.CONTROL_STREAM)
    gains = source.create_publisher(Float64MultiArray, topics.ROBUST_GAINS, qos.LATCHED)
    clock = source.create_publisher(Clock, topics.CLOCK, qos.CLOCK_PUBLISHER)
    state = source.create_publisher(JointTrajectoryControllerState,
                                    '/controller/controller_state', qos.STATE)
    other = source.create_publisher(String, '/not_fj/chatter', 10)
    gains.publish(Float64MultiArray(data=[0.05, 0.07]))          # before the recorder exists

    path = tmp_path / 'run.mcap'
    recorder = RecorderNode(file=path, context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(source)
    executor.add_node(recorder)
    wanted = {topics.MOTOR_ENCODERS, topics.ROBUST_GAINS, topics.CLOCK,
              '/controller/controller_state'}
    assert _spin_until(executor, lambda: wanted <= set(recorder.recorded))
    for _ in range(20):               # let every subscription match its writer
        executor.spin_once(timeout_sec=0.01)
    for k in range(5):
        encoders.publish(JointState(name=['axis1', 'axis2'], position=[0.1 * k, -0.1 * k]))
        clock.publish(Clock(clock=Time(sec=k, nanosec=1000)))
        state.publish(JointTrajectoryControllerState(joint_names=['axis1'],
                                                     speed_scaling_factor=1.0 + k))
        other.publish(String(data='ignored'))
        executor.spin_once(timeout_sec=0.01)
    counts = recorder.recording.counts
    assert _spin_until(executor, lambda: counts.get(topics.MOTOR_ENCODERS) == 5
                       and counts.get('/controller/controller_state') == 5)
    wire_hashes = {t: str(source.get_publishers_info_by_topic(t)[0].topic_type_hash)
                   for t in wanted}
    executor.remove_node(recorder)
    recorder.destroy_node()
    source.destroy_node()
    executor.shutdown()
    assert path.is_file() and not list(tmp_path.glob('.recording_*'))     # one MCAP file

    store = typestore_with(['control_msgs/msg/JointTrajectoryControllerState'])
    # the schema read from the installed .msg hashes as the published type does
    assert store.hash_rihs01('control_msgs/msg/JointTrajectoryControllerState') == STATE_HASH
    with Reader(path) as reader:
        by_topic = {c.topic: c for c in reader.connections}
        assert set(by_topic) == wanted                    # /not_fj/chatter left out
        assert by_topic[topics.MOTOR_ENCODERS].msgtype == 'sensor_msgs/msg/JointState'
        assert 'float64 speed_scaling_factor' in by_topic['/controller/controller_state'] \
            .msgdef.data
        messages = {}
        for connection, stamp, raw in reader.messages():
            messages.setdefault(connection.topic, []).append(
                store.deserialize_cdr(raw, connection.msgtype))
    # the schemas written are the types on the wire: rosbags' hash == rmw's
    assert {t: store.hash_rihs01(by_topic[t].msgtype) for t in wanted} == wire_hashes
    assert wire_hashes['/controller/controller_state'] == STATE_HASH
    assert [m.position.tolist() for m in messages[topics.MOTOR_ENCODERS]] == \
        [[0.1 * k, -0.1 * k] for k in range(5)]
    assert [m.clock.sec for m in messages[topics.CLOCK]] == list(range(5))
    assert [m.speed_scaling_factor for m in messages['/controller/controller_state']] == \
        [1.0, 2.0, 3.0, 4.0, 5.0]
    assert [m.data.tolist() for m in messages[topics.ROBUST_GAINS]] == [[0.05, 0.07]]


def test_a_recording_never_overwrites(tmp_path):
    (tmp_path / 'run.mcap').write_bytes(b'keep')
    with pytest.raises(FileExistsError, match='not overwriting'):
        McapRecording(tmp_path / 'run.mcap')
    assert (tmp_path / 'run.mcap').read_bytes() == b'keep'


def test_a_name_without_mcap_suffix_is_a_rosbag2_folder(tmp_path):
    recording = McapRecording(tmp_path / 'bag')
    recording.add_topic('/fj/x', 'std_msgs/msg/Float64MultiArray')
    store = typestore_with([])
    data = store.serialize_cdr(store.types['std_msgs/msg/Float64MultiArray'](
        layout=store.types['std_msgs/msg/MultiArrayLayout'](dim=[], data_offset=0),
        data=__import__('numpy').array([1.5, 2.5])), 'std_msgs/msg/Float64MultiArray')
    recording.write('/fj/x', 10, data)
    recording.write('/fj/x', 20, data)
    recording.close()
    metadata = (tmp_path / 'bag' / 'metadata.yaml').read_text(encoding='utf-8')
    assert store.hash_rihs01('std_msgs/msg/Float64MultiArray') in metadata
    with Reader(tmp_path / 'bag') as reader:
        stamps = [stamp for _, stamp, _ in reader.messages()]
        assert stamps == [10, 20] and reader.message_count == 2


def plotjuggler_names(topic: str, msg) -> set[str]:
    """Series names as PlotJuggler's ROS 2 parser gives them: nested fields joined by '/',
    array elements as [i], sensor_msgs/JointState per joint name (/topic/<name>/position)."""
    if hasattr(msg, 'name') and hasattr(msg, 'effort'):            # JointState
        return {f'{topic}/{n}/{f}' for f in ('position', 'velocity', 'effort')
                for n, _ in zip(msg.name, getattr(msg, f))}
    names = set()

    def walk(prefix, value):
        if hasattr(value, '__msgtype__'):
            for field in value.__dataclass_fields__:
                walk(f'{prefix}/{field}', getattr(value, field))
        elif hasattr(value, '__len__') and not isinstance(value, str):
            for i, item in enumerate(value):
                walk(f'{prefix}[{i}]', item)
        else:
            names.add(prefix)
    walk(topic, msg)
    return names


def _stamp_ns(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def test_fj_sim_run_records_a_lockstep_run(context, tmp_path):
    """``fj-sim run --record``: every tick from the first, each torque answering its sample."""
    import os
    import signal
    import subprocess
    import sys
    from pathlib import Path
    path = tmp_path / 'sim.mcap'
    fj_sim = Path(sys.executable).with_name('fj-sim')
    probe = rclpy.create_node('tick_counter', context=context)
    ticks, diagnostics = [], []
    probe.create_subscription(Clock, topics.CLOCK, ticks.append, qos.CLOCK)
    from diagnostic_msgs.msg import DiagnosticArray     # (published every second: with the
    probe.create_subscription(DiagnosticArray, topics.DIAGNOSTICS,  # schedule cache warm,
                              diagnostics.append, qos.DIAGNOSTICS)  # 100 ticks come sooner)
    proc = subprocess.Popen([str(fj_sim), 'run', '--record', str(path)], cwd=tmp_path,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            env=dict(os.environ, PYTHONUNBUFFERED='1'))
    try:
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(probe)
        # two /diagnostics messages: the recorder in fj-sim had the first one in hand for
        # a second (it could still be on its way when the probe saw it)
        assert _spin_until(executor, lambda: (len(ticks) >= 100 and len(diagnostics) >= 2)
                           or proc.poll() is not None, max_rounds=9000), 'fj-sim did not tick'
        assert proc.poll() is None
    finally:
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=60) == 0
        probe.destroy_node()
    store = typestore_with(['control_msgs/msg/JointTrajectoryControllerState'])
    found = {}
    with Reader(path) as reader:
        for connection, _, raw in reader.messages():
            found.setdefault(connection.topic, []).append(
                store.deserialize_cdr(raw, connection.msgtype))
    encoders = [_stamp_ns(m) for m in found[topics.MOTOR_ENCODERS]]
    torques = [_stamp_ns(m) for m in found[topics.TORQUE_COMMAND]]
    assert len(encoders) >= len(ticks) - 1       # all the probe saw, but the one in flight
    assert encoders[0] == 0 and set(encoders[1:] - __import__('numpy').array(encoders[:-1])) \
        == {1_000_000}                                   # every 1 ms tick, none lost
    assert set(torques) <= set(encoders) and len(torques) >= len(encoders) - 1
    assert len(found[topics.CLOCK]) >= len(encoders) - 1
    assert len(found[topics.ROBUST_GAINS]) == 1 and len(found[topics.DIAGNOSTICS]) >= 1
    assert all(len(m.effort) == 6 for m in found[topics.TORQUE_COMMAND])
    # every curve of the PlotJuggler layout is a series of this recording, the JTC-state
    # curves (the controller's ~/controller_state, found in the graph) included
    import xml.etree.ElementTree as ET
    layout = Path(__file__).resolve().parents[1] / 'docs' / 'plotjuggler_layout.xml'
    curves = {c.get('name') for c in ET.parse(layout).iter('curve')}
    series = set().union(*(plotjuggler_names(t, m[-1]) for t, m in found.items()))
    jtc = {c for c in curves if c.startswith('/controller/controller_state/')}
    assert len(curves) == 42 and len(jtc) == 6          # 42 distinct series
    assert curves <= series, sorted(curves - series)
    state = found['/controller/controller_state'][-1]
    assert list(state.joint_names) == list(found[topics.TORQUE_COMMAND][-1].name)
