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
large (payload = its size as uint64; nothing else is forwarded).

Life cycle: the child exits when its stdin reaches EOF (the parent closed it or died,
SIGKILL included), ignores SIGINT (a terminal's Ctrl-C reaches the whole process group; the
parent decides), and is restarted by the parent, after ``restart_delay``, if it dies.
"""
from __future__ import annotations

import argparse
import mmap
import os
import signal
import struct
import subprocess
import sys
import threading
from typing import Callable

HEADER = struct.Struct('<cQ')
READY, TRAJECTORY, TOO_LARGE = b'R', b'T', b'L'
SIZE = struct.Struct('<Q')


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
                 restart_delay: float = 1.0, env: dict | None = None):
        self.topic, self.node_name = topic, node_name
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
        self._thread = threading.Thread(target=self._run, name='fj-intake', daemon=True)

    def start(self) -> None:
        self._thread.start()

    @property
    def alive(self) -> bool:
        return self._process is not None and self._process.poll() is None

    def _spawn(self) -> int:
        read_fd, write_fd = os.pipe()
        cmd = [sys.executable, '-m', 'fj_control.nodes.trajectory_intake', '--topic',
               self.topic, '--node-name', self.node_name, '--max-bytes', str(self.max_bytes),
               '--depth', str(self.depth), '--fd', str(write_fd)]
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
            elif kind == READY:
                self.pid = int(bytes(payload))
                self.ready.set()
                self._event(f'trajectory intake process {self.pid} subscribed to '
                               f'{self.topic}', 'info')

    def stop(self, timeout: float = 2.0) -> None:
        """Close the child's stdin (it exits), then wait, then kill."""
        self._stop.set()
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

    def watch_parent() -> None:
        sys.stdin.buffer.read()           # returns at EOF: the parent closed it or died
        os._exit(0)

    threading.Thread(target=watch_parent, daemon=True).start()
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node(args.node_name)
    profile = qos.TRAJECTORY
    if args.depth != profile.depth:
        from rclpy.qos import QoSProfile
        profile = QoSProfile(history=profile.history, depth=args.depth,
                             reliability=profile.reliability, durability=profile.durability)
    node.create_subscription(JointTrajectory, args.topic, on_message, profile, raw=True)
    send(READY, str(os.getpid()).encode())
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        executor.spin()
    except BrokenPipeError:
        return 0
    return 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description='child process of the controller: owns '
                                     'the trajectory subscription (not to be run by hand)')
    parser.add_argument('--topic', required=True)
    parser.add_argument('--node-name', required=True)
    parser.add_argument('--max-bytes', type=int, required=True)
    parser.add_argument('--depth', type=int, default=100)
    parser.add_argument('--fd', type=int, required=True)
    return _child(parser.parse_args(argv))


if __name__ == '__main__':
    sys.exit(main())
