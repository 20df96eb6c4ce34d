"""QoS profiles of fj_control, one per kind of stream, each with the reason for it.

Publisher and subscriber of a topic use the same profile (a reliable reader
cannot match a best-effort writer; a transient-local reader gets no history
from a volatile writer), except for ``/clock``, see ``CLOCK_PUBLISHER``.
"""
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

CONTROL_STREAM = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=1,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
"""Motor encoders and torque commands (the 1 kHz control loop).

Reliable: in lockstep the plant waits for the torque that answers each
encoder sample, so one lost sample stalls the loop; DDS retransmission on
loopback is cheaper than a timeout. Keep-last depth 1: at most one sample per
topic is in flight in lockstep, and in real time a sample that waited behind
a newer one is stale, so the reader only ever sees the newest (no queueing
latency); a skipped tick shows up as a gap in the echoed stamps. Volatile: a
late-joining controller must not act on an old encoder reading.
"""

TRAJECTORY = QoSProfile(
    history=HistoryPolicy.KEEP_ALL, depth=100,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
"""Trajectory commands: reliable, keep all, volatile.

A command must never be lost silently. With keep-last 10 a burst of 201
messages in 18 ms kept one valid trajectory of five (issue 11); keep-last 100
still lost 894 of 1005 in a test here (a reader spinning rclpy's executor takes
~0.2 ms a message). Keep-all with reliability is flow control instead: a reader
whose queue is full does not acknowledge, so the writer's ``publish`` waits
(Fast DDS: up to its max blocking time, then the sender gets the error), and
every message that was sent arrives. The controller's callback only hands the
serialized bytes to its preparation queue (bounded and counted there), so the
reader drains fast. ``depth`` is unused with keep-all (kept at the issue's 100
for tools that print it). Volatile on purpose: a restarted controller must not
replay a trajectory that was sent to its predecessor.
"""

LATCHED = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=1,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
"""Robust gains and load inertia: reliable, transient local, depth 1 ("latched").

These change rarely and only the newest value matters; a controller that
starts after the gain server still receives the gains now in force.
The subscriber must use this profile too (transient local on both sides).
"""

LATCHED_READER = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=100,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
"""The controller's reader of LATCHED gains: as ``LATCHED`` but keep-last 100.

Compatible with the depth-1 writer (depth is not matched). A flood of gains then
reaches the controller's callback, which coalesces it and counts every message it
overwrote; a depth-1 reader would drop them inside DDS, uncounted.
"""

STATE = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=10,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
"""Controller state and true link state (monitoring, evaluation, recording).

Reliable so a recorder gets every tick when it keeps up; a keep-last queue
of 10 absorbs scheduling jitter without ever blocking the publisher.
"""

DIAGNOSTICS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=10,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
"""``/diagnostics``: the rclpy default (reliable, keep-last 10, volatile), as tools expect."""

CLOCK = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=1,
    reliability=ReliabilityPolicy.BEST_EFFORT, durability=DurabilityPolicy.VOLATILE)
"""``/clock`` subscriber: best effort, depth 1, the ROS convention.

Identical to what rclpy's ``TimeSource`` (and rclcpp's ``ClockQoS``) subscribe
with for ``use_sim_time``. A dropped clock sample is superseded by the next;
the control loop takes its tick time from the encoder stamp, not from /clock.
"""

CLOCK_PUBLISHER = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=1,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
"""``/clock`` publisher: reliable depth 1.

A reliable writer matches both best-effort readers (TimeSource) and reliable
ones (recorders); a best-effort writer would match only the former.
"""

__all__ = ['CLOCK', 'CLOCK_PUBLISHER', 'CONTROL_STREAM', 'DIAGNOSTICS', 'LATCHED',
           'LATCHED_READER', 'STATE', 'TRAJECTORY']
