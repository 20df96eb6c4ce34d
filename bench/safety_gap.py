"""Issue 11: the longest gap in torque publishing while hostile trajectories arrive.

The shipped plant node (real time, decoupled 6 joints, timer at 1 ms) and controller node
(mode conventional) run as separate processes on their own ROS domain; this process
subscribes to the torque topic and notes the arrival time of every message (monotonic),
and publishes, one after the other with quiet windows between:

1. nothing (the machine's own floor: vCPU stalls and scheduling on this VM);
2. a JointTrajectory with 20,000 joint names (rejected on its name count);
3. a 100,000-point trajectory (positions, velocities, accelerations; 18 MB): with the
   default ``max_trajectory_points`` (50,000) it is rejected on its size before decoding;
   with the limit raised to 200,000 it is decoded, validated, checked for feasibility and
   prepared in the worker thread, then accepted;
4. two oversized encoder messages on the controller's control-stream topic (a JointState
   of 2.3 million positions, 18 MB; one of a million names, 13 MB): dropped by validation,
   but taken and deserialized by the controller's own subscription first;
5. the 100,000-point trajectory as a FollowJointTrajectory goal (with ``trajectory_intake:
   thread`` rclpy's action server takes and deserializes it in the controller's process;
   with ``process`` the intake child does; rejected on its point count, or accepted);
6. two oversized gains messages on ``/fj/robust_gains`` (2 million values, 16 MB; 300,000
   layout labels): taken by the controller (thread) or refused on their size by the child.

Four controller runs (``CONFIGS``): the trajectories taken in the controller's executor
(``trajectory_intake: thread``) with the default limit, and by the intake child process
(``process``, the shipped configuration) with the default and the raised limit, the last
also with the real-time options (``REALTIME``) on the plant and the controller.

The figure is the longest interval between two torque messages inside each window, in
control periods (target: <= 5), beside the same figure for a quiet window (the machine's
floor). The trajectories are serialized beforehand and published as bytes by a fourth
process, so the recording process does no message work.

``python -m bench.safety_gap`` prints the figures; ``bench.run_all`` calls :func:`run`.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

PERIOD_S = 1e-3
ROOT = Path(__file__).resolve().parent.parent


def _env(domain: int) -> dict:
    env = dict(os.environ)
    env.update(ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', ROS_DOMAIN_ID=str(domain),
               PYTHONDONTWRITEBYTECODE='1')
    return env


def _start(module: str, params: list[str], domain: int) -> subprocess.Popen:
    cmd = [sys.executable, '-m', module, '--ros-args'] + [a for p in params for a in ('-p', p)]
    return subprocess.Popen(cmd, env=_env(domain), cwd=ROOT, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)


def _messages(names: list[str]) -> dict[str, bytes]:
    from rclpy.serialization import serialize_message

    from fj_msgs_py.convert import points_to_trajectory_msg
    n, m = len(names), 100_000
    big = points_to_trajectory_msg(names, np.arange(1, m + 1) * PERIOD_S, np.zeros((m, n)),
                                   np.zeros((m, n)), np.zeros((m, n)))
    many = points_to_trajectory_msg(names, [1.0], np.zeros((1, n)))
    many.joint_names = [names[0]] * 20_000
    from sensor_msgs.msg import JointState
    encoders = JointState(name=list(names), position=np.zeros(2_300_000).tolist())
    named = JointState(name=[names[0]] * 1_000_000, position=[0.0] * n)
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension
    gains = Float64MultiArray(data=np.zeros(2_000_000).tolist())
    labelled = Float64MultiArray(data=[0.0] * n)
    labelled.layout.dim = [MultiArrayDimension(label='axis1', size=1, stride=1)] * 300_000
    return {'gains_2000000_values': serialize_message(gains),
            'gains_300000_labels': serialize_message(labelled),
            '20000_names': serialize_message(many), '100000_points': serialize_message(big),
            'encoders_2300000_positions': serialize_message(encoders),
            'encoders_1000000_names': serialize_message(named),
            'action_goal_100000_points': serialize_message(big)}


#: message -> the topic and type it is published on (encoders: the controller's own
#: control-stream subscription, which no child process can take for it)
TOPIC_OF = {'20000_names': 'trajectory', '100000_points': 'trajectory',
            'encoders_2300000_positions': 'encoders', 'encoders_1000000_names': 'encoders',
            'action_goal_100000_points': 'action', 'gains_2000000_values': 'gains',
            'gains_300000_labels': 'gains'}


SENDER = """
import sys, time
import rclpy, rclpy.node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory
from fj_msgs_py import qos, topics
files, quiet = sys.argv[1:-1], float(sys.argv[-1])
rclpy.init()
node = rclpy.node.Node('safety_gap_sender')
pubs = {'trajectory': node.create_publisher(JointTrajectory, topics.JOINT_TRAJECTORY,
                                            qos.TRAJECTORY),
        'encoders': node.create_publisher(JointState, topics.MOTOR_ENCODERS,
                                          qos.CONTROL_STREAM),
        'gains': node.create_publisher(Float64MultiArray, topics.ROBUST_GAINS, qos.LATCHED)}
raw = [open(f.split('=')[1], 'rb').read() for f in files]
while any(p.get_subscription_count() == 0 for p in pubs.values()):
    time.sleep(0.01)
action = None
try:
    from control_msgs.action import FollowJointTrajectory
    from rclpy.action import ActionClient
    from rclpy.serialization import deserialize_message
    action = ActionClient(node, FollowJointTrajectory, '/controller/follow_joint_trajectory')
    action.wait_for_server(timeout_sec=60.0)
except ImportError:
    pass
print('READY', flush=True)
sys.stdin.readline()
for f, data in zip(files, raw):
    topic, path = f.split('=')
    if topic == 'action':
        if action is None:
            continue
        goal = FollowJointTrajectory.Goal(
            trajectory=deserialize_message(data, JointTrajectory))
        print('SENT', path, time.monotonic(), flush=True)
        action.send_goal_async(goal)
    else:
        print('SENT', path, time.monotonic(), flush=True)
        pubs[topic].publish(data)
    print('DONE', path, time.monotonic(), flush=True)
    time.sleep(quiet)
for p in pubs.values():
    p.wait_for_all_acked()
node.destroy_node()
rclpy.shutdown()
"""


#: (label, max_trajectory_points, trajectory_intake) of each controller run
CONFIGS = (('thread intake, limit 50000', 50_000, 'thread'),
           ('process intake, limit 50000', 50_000, 'process'),
           ('process intake, limit 200000', 200_000, 'process'),
           ('process intake, limit 200000, realtime', 200_000, 'process'))
#: parameters of the plant and the controller in a ``realtime`` run (nodes/realtime.py):
#: SCHED_FIFO 50 for the main thread (the tick; the intake child, started from another
#: thread, and the preparation workers keep the normal policy) and gc.freeze after start-up
REALTIME = ['realtime.fifo_priority:=50', 'realtime.gc_freeze:=true']


def _longest_gap(arrivals, start: float, end: float) -> float:
    """Longest interval between torque arrivals overlapping [start, end], in periods."""
    a = np.asarray(arrivals)
    inside = a[(a >= start) & (a <= end)]
    before, after = a[a < start], a[a > end]
    stamps = np.concatenate([before[-1:], inside, after[:1]])
    return float(np.diff(stamps).max() / PERIOD_S) if len(stamps) > 1 else float('inf')


def run(domain: int = 175, quiet_s: float = 3.0, raw: dict | None = None) -> dict:
    """Both controller runs; {run: {window: longest gap [periods], ...}}.

    A separate sender process publishes the serialized trajectories (so neither the
    publish of 18 MB nor its DDS work runs in this recording process); windows start when
    the sender starts publishing and last ``quiet_s`` (9 s for the accepted 100k points:
    its preparation takes seconds). The monotonic clock is shared by the processes.
    """
    import tempfile

    import rclpy
    import rclpy.node
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile
    from sensor_msgs.msg import JointState

    from fj_control.core.params import load_robot
    from fj_msgs_py import topics
    os.environ.update(_env(domain))
    names = list(load_robot().names)
    raw = raw or _messages(names)
    out = {}
    with tempfile.TemporaryDirectory(prefix='fj_gap_') as tmp:
        files = []
        for name in TOPIC_OF:
            path = Path(tmp) / name
            path.write_bytes(raw[name])
            files.append(f'{TOPIC_OF[name]}={path}')
        for label, limit, intake in CONFIGS:
            window = {name: quiet_s for name in TOPIC_OF}
            window['100000_points'] = quiet_s + (6.0 if limit > 100_000 else 0.0)
            window['action_goal_100000_points'] = quiet_s + 6.0   # the sender builds it first
            extra = REALTIME if label.endswith('realtime') else []
            plant = _start('fj_control.nodes.plant_node', [
                'sim_mode:=realtime', 'plant_model:=decoupled'] + extra, domain)
            controller = _start('fj_control.nodes.controller_node', [
                'mode:=conventional', 'watchdog_periods:=2000',
                f'max_trajectory_points:={limit}', f'trajectory_intake:={intake}'] + extra,
                domain)
            sender = subprocess.Popen([sys.executable, '-c', SENDER] + files + [
                str(max(window.values()))], env=_env(domain), cwd=ROOT, text=True,
                stdin=subprocess.PIPE, stdout=subprocess.PIPE)
            context = rclpy.Context()
            rclpy.init(context=context)
            node = rclpy.node.Node('safety_gap_probe', context=context)
            executor = SingleThreadedExecutor(context=context)
            executor.add_node(node)
            arrivals: list[float] = []
            node.create_subscription(JointState, topics.TORQUE_COMMAND,
                                     lambda _: arrivals.append(time.monotonic()),
                                     QoSProfile(depth=10_000))
            try:
                assert sender.stdout.readline().startswith('READY')
                deadline = time.monotonic() + 60.0
                while len(arrivals) < 2000 and time.monotonic() < deadline:
                    executor.spin_once(timeout_sec=0.01)
                quiet_start = time.monotonic()
                while time.monotonic() < quiet_start + quiet_s:
                    executor.spin_once(timeout_sec=0.001)
                gaps = {'quiet': _longest_gap(arrivals, quiet_start, time.monotonic())}
                sender.stdin.write('go\n')
                sender.stdin.flush()
                sent = {}
                stop = time.monotonic() + len(TOPIC_OF) * max(window.values()) + 30.0
                while sender.poll() is None and time.monotonic() < stop:
                    executor.spin_once(timeout_sec=0.001)
                for line in sender.stdout.read().splitlines():
                    word, path, stamp = line.split()
                    if word == 'SENT':
                        sent[Path(path).name] = float(stamp)
                for name, start in sent.items():
                    gaps[name] = _longest_gap(arrivals, start, start + window[name])
                gaps['torques'] = len(arrivals)
                out[label] = gaps
            finally:
                executor.shutdown()
                node.destroy_node()
                rclpy.try_shutdown(context=context)
                for proc in (sender, controller, plant):
                    proc.terminate()
                    try:
                        proc.wait(timeout=15)
                    except subprocess.TimeoutExpired:
                        proc.kill()
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--domain', type=int, default=175)
    args = parser.parse_args()
    print(json.dumps(run(args.domain), indent=1))


if __name__ == '__main__':
    main()
