"""Trajectory intake in a process of its own: large messages never hold the tick's interpreter.

Why (docs/safety.md, "Torque gap while hostile trajectories arrive"): taking one 18 MB
serialized trajectory from Fast DDS holds the Python interpreter of the taking process for
~60 ms on an idle 2-vCPU machine and 140-230 ms on a busy one (rclpy's take copies the
payload with the GIL held), so a controller that subscribes to the trajectory topic itself
stops ticking for that long, whatever it then does with the bytes. Here a child process
(``python -m fj_control.nodes.trajectory_intake``) owns that subscription (same topic name,
same QoS, serialized), refuses a message larger than ``max_bytes`` without forwarding it,
and writes every other message to a pipe. The controller's reader thread reads the pipe
with ``os.readv`` (the GIL is released in the system call; the buffer is an anonymous
``mmap``, so it is not zero-filled under the GIL) and hands the bytes to the preparation
worker, exactly as the in-process subscription did.

Wire format on the pipe, one frame per message: ``kind`` (1 byte) and ``length`` (uint64,
little-endian), then ``length`` payload bytes. Kinds: ``R`` ready (the subscription exists,
payload = the child's pid as text), ``T`` a trajectory (payload = its CDR bytes), ``L`` too
large (payload = its size as uint64; nothing else is forwarded). With ``gains_topic`` the
child owns the gains subscription as well: ``K`` a gains message (its CDR bytes, at most
``max_gains_bytes``; a real one is a few hundred bytes), ``k`` one too large (its size).

FollowJointTrajectory (with ``action_name``): the child also hosts the controller's action
server, so that rclpy's typed take of a goal (31 us per point) happens here, not in the
tick's process. Every goal is accepted (as in process, ``nodes/follow_joint_trajectory.py``)
and forwarded as ``G`` (payload = the 16-byte goal id, then ``goal_wire.encode_goal``'s
bytes); a cancel request of a goal still running is accepted and forwarded as ``C`` (the
goal id). The parent answers on the child's stdin with frames of the same header: ``F``
feedback (goal id, then the serialized ``FollowJointTrajectory.Feedback``) and ``E`` the
end (goal id, how ``S``/``A``/``C`` = succeeded/aborted/canceled, int32 error code, then the
error string in UTF-8), which the child turns into the goal's state and result.

Life cycle: the child exits when its stdin reaches EOF (the parent closed it or died,
SIGKILL included), ignores SIGINT (a terminal's Ctrl-C reaches the whole process group; the
parent decides), and is restarted by the parent, after ``restart_delay``, if it dies.
"""
from __future__ import annotations

import argparse
import mmap
import os
import queue
import signal
import struct
import subprocess
import sys
import threading
from collections import deque
from typing import Callable

HEADER = struct.Struct('<cQ')
READY, TRAJECTORY, TOO_LARGE = b'R', b'T', b'L'
GOAL, CANCEL, FEEDBACK, END = b'G', b'C', b'F', b'E'
GAINS, GAINS_TOO_LARGE = b'K', b'k'
SIZE = struct.Struct('<Q')
END_HEAD = struct.Struct('<16sci')            # goal id, how, error code
GOAL_ID_SIZE = 16
#: Frames queued to the child beyond which feedback is dropped (ends are always queued).
MAX_QUEUED_TO_CHILD = 200
#: Longest clean exit of the child at EOF on its stdin [s] before it exits hard.
EXIT_GRACE = 2.0


def _write_all(fd: int, data) -> None:
    view = memoryview(data)
    while view:
        view = view[os.write(fd, view):]


def _read_exactly(fd: int, size: int):
    """``size`` bytes from ``fd`` into an anonymous mmap (or bytes when small); None at EOF."""
    if size == 0:
        return b''
    buffer = mmap.mmap(-1, size) if size >= 65536 else bytearray(size)
    view, done = memoryview(buffer), 0
    while done < size:
        got = os.readv(fd, [view[done:]])
        if got == 0:
            return None
        done += got
    return buffer


class TrajectoryIntake:
    """The parent's end: spawns the child, reads its frames in a thread, restarts it.

    ``on_trajectory(buffer, size)`` gets each forwarded message, ``on_too_large(size)`` each
    refused one, ``on_event(text, level)`` life-cycle news ('info' | 'warn' | 'error'); all
    three run on the reader thread and must not block.
    """

    def __init__(self, topic: str, node_name: str, max_bytes: int, depth: int,
                 on_trajectory: Callable, on_too_large: Callable, on_event: Callable,
                 restart_delay: float = 1.0, env: dict | None = None,
                 action_name: str | None = None, max_points: int = 0,
                 gains_topic: str | None = None, max_gains_bytes: int = 0,
                 on_gains: Callable | None = None, on_gains_too_large: Callable | None = None):
        self.topic, self.node_name = topic, node_name
        self.gains_topic, self.max_gains_bytes = gains_topic, int(max_gains_bytes)
        self._on_gains, self._on_gains_too_large = on_gains, on_gains_too_large
        self.action_name, self.max_points = action_name, int(max_points)
        #: ('goal', goal id, payload) and ('cancel', goal id, None) from the child, in order;
        #: the controller's executor thread drains it (nodes/follow_joint_trajectory.py).
        self.goal_inbox: deque = deque()
        self._to_child: queue.Queue = queue.Queue()
        self.max_bytes, self.depth = int(max_bytes), int(depth)
        self._on_trajectory, self._on_too_large = on_trajectory, on_too_large
        self._on_event = on_event
        self.restart_delay = float(restart_delay)
        self._env = env
        self._stop = threading.Event()
        self._process: subprocess.Popen | None = None
        self.ready = threading.Event()
        self.pid = 0
        self.counters = dict(intake_starts=0, intake_deaths=0, intake_forwarded=0)
        if action_name:
            self.counters.update(intake_goals=0, intake_feedback_dropped=0)
        if gains_topic:
            self.counters['intake_gains'] = 0
        self._thread = threading.Thread(target=self._run, name='fj-intake', daemon=True)
        self._writer = threading.Thread(target=self._write_to_child, name='fj-intake-out',
                                        daemon=True)

    def start(self) -> None:
        self._thread.start()
        if self.action_name:
            self._writer.start()

    # --- to the child (any thread; never blocks) ---------------------------------------

    def send_feedback(self, goal_id: bytes, feedback_cdr: bytes) -> None:
        """Queue a goal's feedback (dropped, and counted, while the queue is long)."""
        if self._to_child.qsize() >= MAX_QUEUED_TO_CHILD:
            self.counters['intake_feedback_dropped'] += 1
            return
        self._to_child.put((FEEDBACK, bytes(goal_id) + bytes(feedback_cdr)))

    def send_end(self, goal_id: bytes, how: bytes, code: int, message: str) -> None:
        """Queue a goal's end: ``how`` b'S' | b'A' | b'C', its error code and string."""
        self._to_child.put((END, END_HEAD.pack(bytes(goal_id), how, int(code))
                            + message.encode('utf-8', errors='replace')))

    def _write_to_child(self) -> None:
        """Writer thread: frames to the current child's stdin (a dead child's are lost:
        the goals it held are gone with its action server)."""
        while True:
            item = self._to_child.get()
            if item is None:
                return
            kind, payload = item
            process = self._process
            if process is None or process.stdin is None:
                continue
            try:
                fd = process.stdin.fileno()
                _write_all(fd, HEADER.pack(kind, len(payload)))
                _write_all(fd, payload)
            except (OSError, ValueError):
                pass

    @property
    def alive(self) -> bool:
        return self._process is not None and self._process.poll() is None

    def _spawn(self) -> int:
        read_fd, write_fd = os.pipe()
        cmd = [sys.executable, '-m', 'fj_control.nodes.trajectory_intake', '--topic',
               self.topic, '--node-name', self.node_name, '--max-bytes', str(self.max_bytes),
               '--depth', str(self.depth), '--fd', str(write_fd)]
        if self.action_name:
            cmd += ['--action', self.action_name, '--max-points', str(self.max_points)]
        if self.gains_topic:
            cmd += ['--gains-topic', self.gains_topic, '--max-gains-bytes',
                    str(self.max_gains_bytes)]
        try:
            self._process = subprocess.Popen(cmd, stdin=subprocess.PIPE, pass_fds=(write_fd,),
                                             env=self._env)
        finally:
            os.close(write_fd)
        self.counters['intake_starts'] += 1
        return read_fd

    def _event(self, text: str, level: str) -> None:
        try:
            self._on_event(text, level)
        except Exception:  # noqa: BLE001 - a logging failure must not end the reader
            pass

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                fd = self._spawn()
            except OSError as exc:
                self._event(f'trajectory intake could not start: {exc}', 'error')
                self._stop.wait(self.restart_delay)
                continue
            try:
                self._read_frames(fd)
            except Exception as exc:  # noqa: BLE001 - a callback failed: restart the child
                self._event(f'trajectory intake reader failed: {type(exc).__name__}: {exc}',
                            'error')
                self._process.kill()
            finally:
                os.close(fd)
                self.ready.clear()
            if self._stop.is_set():
                return
            code = self._process.wait()
            self.counters['intake_deaths'] += 1
            self._event(f'trajectory intake process exited (rc {code}); no trajectories '
                           f'arrive until it is restarted in {self.restart_delay:g} s', 'error')
            self._stop.wait(self.restart_delay)

    def _read_frames(self, fd: int) -> None:
        while not self._stop.is_set():
            header = _read_exactly(fd, HEADER.size)
            if header is None:
                return
            kind, length = HEADER.unpack(bytes(header))
            payload = _read_exactly(fd, length)
            if payload is None:
                return
            if kind == TRAJECTORY:
                self.counters['intake_forwarded'] += 1
                self._on_trajectory(payload, length)
            elif kind == TOO_LARGE:
                self._on_too_large(SIZE.unpack(bytes(payload))[0])
            elif kind == GOAL:
                self.counters['intake_goals'] += 1
                self.goal_inbox.append(('goal', bytes(payload[:GOAL_ID_SIZE]),
                                        memoryview(payload)[GOAL_ID_SIZE:]))
            elif kind == CANCEL:
                self.goal_inbox.append(('cancel', bytes(payload), None))
            elif kind == GAINS:
                self.counters['intake_gains'] += 1
                self._on_gains(bytes(payload))
            elif kind == GAINS_TOO_LARGE:
                self._on_gains_too_large(SIZE.unpack(bytes(payload))[0])
            elif kind == READY:
                self.pid = int(bytes(payload))
                self.ready.set()
                self._event(f'trajectory intake process {self.pid} subscribed to '
                               f'{self.topic}', 'info')

    def stop(self, timeout: float = EXIT_GRACE + 1.0) -> None:
        """Close the child's stdin (it exits), then wait, then kill."""
        self._stop.set()
        self._to_child.put(None)
        if self._writer.is_alive():       # its last write, before the fd is closed
            self._writer.join(0.5)
        process = self._process
        if process is None:
            return
        try:
            process.stdin.close()
        except OSError:
            pass
        try:
            process.wait(timeout)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait(timeout)
        self._thread.join(timeout)


# --- the child process ------------------------------------------------------------------


def _read_frame(stream):
    """(kind, payload) from a binary stream, or None at EOF."""
    header = stream.read(HEADER.size)
    if len(header) < HEADER.size:
        return None
    kind, length = HEADER.unpack(header)
    payload = stream.read(length)
    return None if len(payload) < length else (kind, payload)


class _ChildActionServer:
    """The child's FollowJointTrajectory server: goals out as ``G`` frames, cancels as
    ``C``; the parent's ``F``/``E`` frames (read by the stdin thread) are applied on the
    executor thread through a guard condition."""

    def __init__(self, node, name: str, send: Callable, max_points: int):
        from rclpy.action import ActionServer, CancelResponse, GoalResponse
        from control_msgs.action import FollowJointTrajectory
        from fj_control.nodes.goal_wire import MAX_GOAL_ENTRIES
        self._types = FollowJointTrajectory
        self._cancel_response = CancelResponse
        self._send, self._max_points, self._max_entries = send, max_points, MAX_GOAL_ENTRIES
        self._goals: dict = {}                    # goal id -> (handle, rclpy Future)
        self._inbox: deque = deque()
        self._wake = node.create_guard_condition(self._apply)
        self._server = ActionServer(node, FollowJointTrajectory, name,
                                    execute_callback=self._execute,
                                    goal_callback=lambda request: GoalResponse.ACCEPT,
                                    cancel_callback=self._on_cancel)

    async def _execute(self, handle):
        from rclpy.task import Future
        from fj_control.nodes.goal_wire import encode_goal
        goal_id = bytes(handle.goal_id.uuid)
        future = Future()
        self._goals[goal_id] = (handle, future)
        try:
            payload = encode_goal(handle.request, self._max_points, self._max_entries)
        except Exception as exc:  # noqa: BLE001 - a goal the encoder cannot read
            self._goals.pop(goal_id, None)
            handle.abort()
            return self._types.Result(error_code=-1, error_string=f'goal not readable: '
                                      f'{type(exc).__name__}: {exc}')
        self._send(GOAL, goal_id + payload)
        return await future

    def _on_cancel(self, handle):
        goal_id = bytes(handle.goal_id.uuid)
        if goal_id not in self._goals:
            return self._cancel_response.REJECT
        self._send(CANCEL, goal_id)
        return self._cancel_response.ACCEPT

    def destroy(self) -> None:
        self._server.destroy()

    def deliver(self, kind: bytes, payload: bytes) -> None:
        """Stdin thread: a parent frame, applied on the executor thread."""
        self._inbox.append((kind, payload))
        self._wake.trigger()

    def _apply(self) -> None:
        from rclpy.serialization import deserialize_message
        while self._inbox:
            kind, payload = self._inbox.popleft()
            goal_id = payload[:GOAL_ID_SIZE]
            entry = self._goals.get(goal_id)
            if entry is None:                    # a goal of an earlier child, or ended
                continue
            handle, future = entry
            if kind == FEEDBACK:
                if handle.is_active:
                    handle.publish_feedback(deserialize_message(
                        payload[GOAL_ID_SIZE:], self._types.Feedback))
            elif kind == END:
                _, how, code = END_HEAD.unpack_from(payload)
                message = payload[END_HEAD.size:].decode('utf-8', errors='replace')
                del self._goals[goal_id]
                if handle.is_active:
                    if how == b'S':
                        handle.succeed()
                    elif how == b'C' and handle.is_cancel_requested:
                        handle.canceled()
                    else:
                        handle.abort()
                future.set_result(self._types.Result(error_code=code, error_string=message))


def _child(args: argparse.Namespace) -> int:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions
    from trajectory_msgs.msg import JointTrajectory

    from fj_msgs_py import qos

    fd, lock = args.fd, threading.Lock()

    def send(kind: bytes, payload) -> None:
        with lock:
            _write_all(fd, HEADER.pack(kind, len(payload)))
            _write_all(fd, payload)

    def on_message(raw: bytes) -> None:
        if len(raw) > args.max_bytes:
            send(TOO_LARGE, SIZE.pack(len(raw)))
        else:
            send(TRAJECTORY, raw)

    def on_gains(raw: bytes) -> None:
        if len(raw) > args.max_gains_bytes:
            send(GAINS_TOO_LARGE, SIZE.pack(len(raw)))
        else:
            send(GAINS, raw)

    action: list = []                      # the action server, once it exists
    leaving, wake = threading.Event(), []

    def watch_parent() -> None:
        """The parent's frames until EOF on stdin (the parent closed it or died): leave,
        cleanly if that takes under ``EXIT_GRACE`` s (the endpoints leave the graph at
        once; a killed participant stays discovered until its lease ends), else hard."""
        stream = sys.stdin.buffer
        while True:
            frame = _read_frame(stream)
            if frame is None:
                break
            if action and frame[0] in (FEEDBACK, END):
                action[0].deliver(*frame)
        leaving.set()
        threading.Timer(EXIT_GRACE, os._exit, (0,)).start()
        if wake:
            wake[0].trigger()

    threading.Thread(target=watch_parent, daemon=True).start()
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node(args.node_name)
    if args.action:
        action.append(_ChildActionServer(node, args.action, send, args.max_points))
    profile = qos.TRAJECTORY
    if args.depth != profile.depth:
        from rclpy.qos import QoSProfile
        profile = QoSProfile(history=profile.history, depth=args.depth,
                             reliability=profile.reliability, durability=profile.durability)
    node.create_subscription(JointTrajectory, args.topic, on_message, profile, raw=True)
    if args.gains_topic:
        from std_msgs.msg import Float64MultiArray
        node.create_subscription(Float64MultiArray, args.gains_topic, on_gains,
                                 qos.LATCHED_READER, raw=True)
    wake.append(node.create_guard_condition(lambda: None))
    send(READY, str(os.getpid()).encode())
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        while not leaving.is_set():
            executor.spin_once(timeout_sec=0.5)
    except BrokenPipeError:               # the parent is gone: nobody to tell
        pass
    if action:
        action[0].destroy()
    node.destroy_node()
    rclpy.try_shutdown()
    os._exit(0)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description='child process of the controller: owns '
                                     'the trajectory subscription (not to be run by hand)')
    parser.add_argument('--topic', required=True)
    parser.add_argument('--node-name', required=True)
    parser.add_argument('--max-bytes', type=int, required=True)
    parser.add_argument('--depth', type=int, default=100)
    parser.add_argument('--fd', type=int, required=True)
    parser.add_argument('--action', default='',
                        help='host this FollowJointTrajectory action server too')
    parser.add_argument('--gains-topic', default='',
                        help='own this gains subscription too (forwarded as bytes)')
    parser.add_argument('--max-gains-bytes', type=int, default=0,
                        help='gains messages larger than this are refused with their size')
    parser.add_argument('--max-points', type=int, default=0,
                        help='goals with more points are forwarded as their counts only')
    return _child(parser.parse_args(argv))


if __name__ == '__main__':
    sys.exit(main())
