"""Recordings: every ``/fj/*`` topic, ``/diagnostics`` and ``/clock`` into MCAP.

    fj-sim run --record run.mcap
    fj-can run --record run.mcap
    ros2 launch fj_control sim.launch.py recorder:=true record_file:=run.mcap
    ros2 run fj_control recorder_node --ros-args -p file:=run.mcap

Written with rosbags (pure Python, rosbag2 format 9, MCAP storage). Each topic is one
channel whose schema is the ROS 2 message definition (``ros2msg``, with every nested type)
and its RIHS01 type hash. Messages are stored as they arrive (CDR, not re-serialised),
stamped with the recorder's clock: sim time where it uses it (lockstep, like the other
nodes), else system time, as ``ros2 bag record`` does. A ``FILE.mcap`` is one MCAP
file (for PlotJuggler and Foxglove; read back here with rosbags); any other name becomes a
rosbag2 folder (metadata.yaml + MCAP, for ``ros2 bag play``). docs/recording.md has the
PlotJuggler layout.

The topics of fj_msgs_py.topics are subscribed at once, with the project's QoS (so a
lockstep run is recorded from its first tick); any other topic is found in the ROS graph
every ``discovery_period`` (steady time, so it works before the first ``/clock``): those
starting with one of ``prefixes`` or named in ``topics``. Such a subscription takes its QoS
from the topic's publishers: transient local where they all are, best effort where any is.
"""
from __future__ import annotations

import importlib
import shutil
import tempfile
import time
from pathlib import Path
from typing import Callable

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from fj_msgs_py import qos as fj_qos
from fj_msgs_py import topics as fj_topics

DEFAULT_PREFIXES = ['/fj/']
DEFAULT_TOPICS = ['/diagnostics', '/clock', '/controller/controller_state']
QUEUE_DEPTH = 1000          # keep-last queue of each subscription (messages, not bytes)


def message_class(type_name: str):
    """The Python class of ``pkg/msg/Type`` (imported from the installed package)."""
    package, kind, name = type_name.split('/')
    return getattr(importlib.import_module(f'{package}.{kind}'), name)


def type_name_of(msg_class) -> str:
    """``pkg/msg/Type`` of a generated message class."""
    return f"{msg_class.__module__.split('.')[0]}/msg/{msg_class.__name__}"


def known_topic_qos(topic: str) -> QoSProfile:
    """The reader profile for one of fj_msgs_py.topics: latched ones transient local,
    /clock best effort (matches any clock writer), the rest reliable; a deep queue."""
    if topic == fj_topics.CLOCK:
        base = fj_qos.CLOCK
    elif topic in (fj_topics.ROBUST_GAINS, fj_topics.LOAD_INERTIA):
        base = fj_qos.LATCHED
    else:
        base = fj_qos.STATE
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=QUEUE_DEPTH,
                      reliability=base.reliability, durability=base.durability)


def definition_file(type_name: str) -> Path:
    """``<prefix>/share/<pkg>/msg/<Type>.msg`` of an installed message package."""
    package, kind, name = type_name.split('/')
    module = Path(importlib.import_module(package).__file__).resolve()
    for prefix in module.parents:
        candidate = prefix / 'share' / package / kind / f'{name}.msg'
        if candidate.is_file():
            return candidate
    raise LookupError(f'no {kind}/{name}.msg installed for {type_name}')


def _nested_names(value) -> set[str]:
    """Every ``pkg/msg/Type`` string in a rosbags field-definition structure."""
    if isinstance(value, str):
        return {value} if value.count('/') == 2 else set()
    if isinstance(value, (tuple, list)):
        return set().union(*(_nested_names(v) for v in value)) if value else set()
    return set()


def typestore_with(type_names, find_file: Callable[[str], Path] = definition_file):
    """The rosbags Jazzy typestore plus every listed type it lacks, read from .msg files.

    Nested types the store lacks are added too (depth first).
    """
    store = get_typestore(Stores.ROS2_JAZZY)
    missing = [t for t in type_names if t not in store.fielddefs]
    while missing:
        name = missing.pop()
        if name in store.fielddefs:
            continue
        types = get_types_from_msg(find_file(name).read_text(encoding='utf-8'), name)
        nested = _nested_names(list(types.values())) - set(store.fielddefs) - set(types)
        if nested:
            missing += [name, *nested]
            continue
        store.register(types)
    return store


def check_target(path: str | Path) -> None:
    """Exit with a clear message where ``path`` exists (before any node is brought up)."""
    if Path(path).exists():
        raise SystemExit(f'{path} exists already; not overwriting a recording')


class McapRecording:
    """A recording being written: ``add_topic`` once per topic, ``write`` CDR bytes, ``close``.

    ``path`` ending in ``.mcap``: one MCAP file (written in a temporary rosbag2 folder
    beside it and moved into place on ``close``); otherwise a rosbag2 folder.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        if self.path.exists():
            raise FileExistsError(f'{self.path} exists already; not overwriting a recording')
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._single_file = self.path.suffix == '.mcap'
        if self._single_file:
            self._scratch = Path(tempfile.mkdtemp(prefix='.recording_', dir=self.path.parent))
            bag = self._scratch / self.path.stem
        else:
            self._scratch, bag = None, self.path
        self._writer = Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP)
        self._writer.open()
        self._bag = bag
        self._connections = {}
        self.counts: dict[str, int] = {}

    def add_topic(self, topic: str, type_name: str) -> None:
        """A channel for ``topic`` with the ROS 2 schema of ``type_name``."""
        store = typestore_with([type_name])
        self._connections[topic] = self._writer.add_connection(topic, type_name,
                                                               typestore=store)
        self.counts[topic] = 0

    def write(self, topic: str, stamp_ns: int, data: bytes) -> None:
        """One serialized (CDR) message of ``topic`` at log time ``stamp_ns``."""
        self._writer.write(self._connections[topic], int(stamp_ns), data)
        self.counts[topic] += 1

    def close(self) -> Path:
        """Finish the file(s); the recording's path."""
        if self._writer is None:
            return self.path
        self._writer.close()
        self._writer = None
        if self._single_file:
            shutil.move(self._bag / f'{self._bag.name}.mcap', self.path)
            shutil.rmtree(self._scratch)
        return self.path


def subscription_qos(publisher_profiles) -> QoSProfile:
    """A reader profile that matches every one of these writers' profiles."""
    profiles = list(publisher_profiles)
    latched = bool(profiles) and all(
        p.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in profiles)
    reliable = all(p.reliability == ReliabilityPolicy.RELIABLE for p in profiles)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=QUEUE_DEPTH,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


class RecorderNode(Node):
    """Subscribes (raw) to the selected topics as they appear and writes them to ``file``."""

    def __init__(self, file: str | Path | None = None, **kwargs) -> None:
        super().__init__('recorder', **kwargs)
        name = self.declare_parameter('file', '').value if file is None else str(file)
        if not name:
            name = time.strftime('fj_%Y%m%d_%H%M%S.mcap')
        self.prefixes = list(self.declare_parameter('prefixes', DEFAULT_PREFIXES).value)
        self.topics = list(self.declare_parameter('topics', DEFAULT_TOPICS).value)
        period = self.declare_parameter('discovery_period', 0.2).value
        if not period > 0.0:
            raise ValueError(f'discovery_period must be > 0, got {period}')
        self.recording = McapRecording(name)
        self.recorded: dict[str, object] = {}
        self._skipped: set[str] = set()
        for topic, msg_class in fj_topics.TOPIC_TYPES.items():
            if self.wanted(topic):
                self._record(topic, type_name_of(msg_class), msg_class,
                             known_topic_qos(topic))
        self.discover()
        self.create_timer(period, self.discover, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.get_logger().info(f'recording to {self.recording.path}')

    def wanted(self, topic: str) -> bool:
        return topic in self.topics or any(topic.startswith(p) for p in self.prefixes)

    def discover(self) -> None:
        """Subscribe to every wanted topic that has a publisher and no subscription yet."""
        for topic, types in self.get_topic_names_and_types():
            if topic in self.recorded or topic in self._skipped or not self.wanted(topic):
                continue
            publishers = self.get_publishers_info_by_topic(topic)
            if not publishers:
                continue
            type_name = types[0]
            try:
                msg_class = message_class(type_name)
                typestore_with([type_name])             # its schema can be written
            except (ImportError, AttributeError, LookupError, ValueError) as error:
                self._skipped.add(topic)
                self.get_logger().warning(f'not recording {topic} ({type_name}): {error}')
                continue
            self._record(topic, type_name, msg_class,
                         subscription_qos(p.qos_profile for p in publishers))

    def _record(self, topic: str, type_name: str, msg_class, qos: QoSProfile) -> None:
        """Subscribe; the topic's channel is added with its first message."""
        self.recorded[topic] = self.create_subscription(
            msg_class, topic, lambda data, t=topic, n=type_name: self._on_message(t, n, data),
            qos, raw=True)

    def _on_message(self, topic: str, type_name: str, data: bytes) -> None:
        if topic not in self.recording.counts:
            self.recording.add_topic(topic, type_name)
        self.recording.write(topic, self.get_clock().now().nanoseconds, data)

    def destroy_node(self) -> None:
        path = self.recording.close()
        total = sum(self.recording.counts.values())
        self.get_logger().info(f'recorded {total} messages on {len(self.recording.counts)} '
                               f'topics to {path}')
        super().destroy_node()


def main(args=None) -> None:
    """``recorder_node``: record until Ctrl-C (parameters ``file``, ``prefixes``, ``topics``)."""
    from fj_control.nodes import run_node
    run_node(RecorderNode, args)
