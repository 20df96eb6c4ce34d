"""Gain-server node: the robust-gain schedule per joint, published latched at the current load.

Builds ``ScheduleSet.build(robot)`` (one LMI grid per distinct joint, for ``robust`` and
``robust_ff``; ~30 s of solves on a loaded 2-core machine), or reads it from a cache:

* ``cache_file`` given: that JSON file (``ScheduleSet.to_dict``) when the cached
  schedules match the configured design; stale or missing entries are rebuilt and the
  file rewritten (the experiments' per-run cache).
* else ``schedule_cache_dir`` ('' = the user cache, ``$XDG_CACHE_HOME/fj_control/
  gain_schedules`` or ``~/.cache/fj_control/gain_schedules``; ``off`` = none): one file
  per key of every input of the build (``core.schedule_cache``), checked against the
  LMI's closed form before use; a miss, or a file that fails a check, is synthesised
  and written. A hit imports neither cvxpy nor scipy, and is bit for bit the synthesis
  of a fresh gain server (only such a synthesis is written).

The log says which, how long it took, and how long after the process started the first
gains went out. ``~/rebuild_schedule`` (std_srvs/Trigger) rebuilds from scratch.

The load inertia of each joint follows LOAD_INERTIA (link-side J_L [kg m^2], latched;
a message may name some of the joints), the ``inertia_ratio`` parameter ([] = 1,
[x] = every joint, or one per joint), or — with ``pose_topic`` set — the robot's pose:
link angles from a JointState on that topic, through the six-axis model
(``fj_control.core.robot_model``, pinocchio), ``J_i = M_ii(q)`` with the payload, at most
every ``pose_period`` seconds; whichever changed last. On every change it
publishes ROBUST_GAINS (latched) with fields ``servo.GAIN_TABLE_FIELDS``: the contract's
``inertia_ratio, robust_gain_k, robust_P`` and ``robust_gain_k_ff, robust_P_ff`` for
``robust_ff``.
"""
from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

import numpy as np
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

# servo_settings, not servo: the controller's modules pull in scipy.linalg (~1 s of import)
from fj_control.core.schedule_cache import ScheduleSetCache, user_cache_dir
from fj_control.core.servo_settings import (GAIN_TABLE_FIELDS, ScheduleSet, inertia_to_ratio,
                                            per_joint, validate_per_joint)
from fj_control.nodes import declare_robot, descriptor, run_node
from fj_msgs_py import qos, topics
from fj_msgs_py.convert import (ContractError, NameIndex, gains_to_msg, joint_state_to_arrays,
                                msg_to_load_inertia)


class GainServerNode(Node):
    """Robust gains k(inertia ratio) per joint, latched on ROBUST_GAINS."""

    NODE_NAME = 'gain_server'

    def __init__(self, **kwargs):
        super().__init__('gain_server', **kwargs)
        self.robot = declare_robot(self)
        n = len(self.robot.joints)
        ratio = self.declare_parameter('inertia_ratio', Parameter.Type.DOUBLE_ARRAY, descriptor(
            'load inertia ratio per joint when no LOAD_INERTIA message says otherwise '
            '([] = 1, [x] = every joint)', constraints='values > 0')).value or ()
        reason = validate_per_joint(ratio, n, 'inertia_ratio', low=0.0, low_inclusive=False)
        if reason:
            raise ValueError(reason)
        self.ratio = per_joint(ratio, n, 1.0, 'inertia_ratio')
        cache = self.declare_parameter('cache_file', '', descriptor(
            'JSON cache of the schedules ("" = none); rebuilt when stale', read_only=True)).value
        self.cache_file = Path(cache) if cache else None
        cache_dir = self.declare_parameter('schedule_cache_dir', '', descriptor(
            'directory of the schedule cache ("" = $XDG_CACHE_HOME/fj_control/gain_schedules '
            'or ~/.cache/...; "off" = none); not used when cache_file is set',
            read_only=True)).value.strip()
        self.schedule_cache = (None if cache_dir.lower() == 'off' else
                               ScheduleSetCache(cache_dir or user_cache_dir()))
        #: how the schedules in force were obtained: 'cache', 'cache_file' or 'synthesis'
        self.schedule_source = ''
        self.schedules = self._load_or_build(force=False)
        self._pub = self.create_publisher(Float64MultiArray, topics.ROBUST_GAINS, qos.LATCHED)
        self.create_subscription(Float64MultiArray, topics.LOAD_INERTIA, self._on_load_inertia,
                                 qos.LATCHED)
        self.create_service(Trigger, topics.REBUILD_SCHEDULE_SERVICE, self._on_rebuild)
        pose_topic = self.declare_parameter('pose_topic', '', descriptor(
            'JointState topic of the link angles to schedule by pose through the robot model '
            '("" = off; e.g. /fj/link_state_true in simulation)', read_only=True)).value
        self.pose_period = self.declare_parameter('pose_period', 0.02, descriptor(
            'shortest interval between pose-driven updates [s]', read_only=True)).value
        self._model, self._last_pose_ns = None, None
        if pose_topic:
            from fj_control.core.robot_model import JOINTS, RobotModel
            if self.robot.names != JOINTS:
                raise ValueError(f'pose_topic needs the six model axes {JOINTS} as joints, '
                                 f'got {self.robot.names}')
            self._model = RobotModel()
            self._pose_index = NameIndex(self.robot.names)
            self.create_subscription(JointState, pose_topic, self._on_pose, qos.STATE)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.publish_gains()
        since = process_age()
        after = f' {since:.2f} s after the process started' if since is not None else ''
        self.get_logger().info(
            f'gain server up: {n} joints, gains ({self.schedule_source}) published{after}')

    def _load_or_build(self, force: bool) -> ScheduleSet:
        log = self.get_logger()
        if self.cache_file is None and self.schedule_cache is not None and not force:
            start = time.perf_counter()
            path = self.schedule_cache.path(self.robot)
            found, why = self.schedule_cache.load(self.robot)
            if found is not None:
                log.info(f'schedule cache hit: {path} (read and checked in '
                         f'{time.perf_counter() - start:.3f} s)')
                self.schedule_source = 'cache'
                return found
            log.info(f'schedule cache miss ({why}): {path}; synthesising')
        cached = None
        if self.cache_file is not None and self.cache_file.is_file() and not force:
            try:
                cached = ScheduleSet.from_dict(json.loads(self.cache_file.read_text()))
            except (OSError, ValueError) as exc:
                log.warning(f'ignoring cache {self.cache_file}: {exc}')
        clean = _fresh_solver_state()
        start = time.perf_counter()
        schedules = ScheduleSet.build(self.robot, cached)
        fresh = cached is None or not cached.matches(self.robot)
        self.schedule_source = 'synthesis' if fresh else 'cache_file'
        if fresh:
            log.info(f'schedules built in {time.perf_counter() - start:.2f} s')
        if fresh and self.cache_file is None and self.schedule_cache is not None:
            if not clean:
                log.info('schedule cache not written: this process had solved LMIs before, '
                         'so the last bits may differ from a fresh gain server\'s')
            else:
                try:
                    log.info(f'schedule cache written: '
                             f'{self.schedule_cache.save(self.robot, schedules)}')
                except OSError as exc:
                    log.warning(f'schedule cache not written: {exc}')
        if fresh and self.cache_file is not None:
            try:
                self.cache_file.parent.mkdir(parents=True, exist_ok=True)
                self.cache_file.write_text(json.dumps(schedules.to_dict(), indent=1))
            except OSError as exc:
                self.get_logger().warning(f'cannot write cache {self.cache_file}: {exc}')
        return schedules

    def gain_table(self) -> np.ndarray:
        """The table now in force, (N, 5), columns ``GAIN_TABLE_FIELDS``."""
        return self.schedules.table(self.robot.names, self.ratio)

    def publish_gains(self) -> None:
        self._pub.publish(gains_to_msg(self.robot.names, GAIN_TABLE_FIELDS, self.gain_table()))

    def _on_load_inertia(self, msg: Float64MultiArray) -> None:
        try:
            names, inertia = msg_to_load_inertia(msg)
        except ContractError as exc:
            self.get_logger().warning(f'load inertia rejected: {exc}')
            return
        unknown = [name for name in names if name not in self.robot.names]
        if unknown:
            self.get_logger().warning(f'load inertia rejected: unknown joints {unknown}')
            return
        index = [self.robot.names.index(name) for name in names]
        joints = [self.robot.joints[i] for i in index]
        ratio = self.ratio.copy()
        ratio[index] = inertia_to_ratio(joints, inertia)
        if not np.array_equal(ratio, self.ratio):
            self.ratio = ratio
            self.publish_gains()

    def _on_pose(self, msg: JointState) -> None:
        """Load inertia from the pose: ``M_ii(q)`` of the model, rate-limited by ``pose_period``."""
        now = self.get_clock().now().nanoseconds
        if self._last_pose_ns is not None and now - self._last_pose_ns < self.pose_period * 1e9:
            return
        try:
            q, _, _ = joint_state_to_arrays(msg, self._pose_index)
        except (ContractError, ValueError, KeyError) as exc:
            self.get_logger().warning(f'pose rejected: {exc}', throttle_duration_sec=5.0)
            return
        if q is None or len(q) != 6 or not np.all(np.isfinite(q)):
            self.get_logger().warning('pose rejected: need six finite link angles',
                                      throttle_duration_sec=5.0)
            return
        self._last_pose_ns = now
        ratio = inertia_to_ratio(self.robot.joints, self._model.load_inertia(q))
        if not np.allclose(ratio, self.ratio, rtol=1e-9, atol=0.0):
            self.ratio = ratio
            self.publish_gains()

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        for p in params:
            if p.name == 'inertia_ratio':
                value = p.value or ()
                n = len(self.robot.joints)
                reason = validate_per_joint(value, n, 'inertia_ratio', low=0.0,
                                            low_inclusive=False)
                if reason:
                    return SetParametersResult(successful=False, reason=reason)
                self.ratio = per_joint(value, n, 1.0, 'inertia_ratio')
                self.publish_gains()
        return SetParametersResult(successful=True)

    def _on_rebuild(self, request: Trigger.Request, response: Trigger.Response):
        start = time.perf_counter()
        try:
            self.schedules = self._load_or_build(force=True)
        except Exception as exc:  # noqa: BLE001 - report, keep the old schedule
            response.success, response.message = False, f'rebuild failed: {exc}'
            return response
        self.publish_gains()
        response.success = True
        response.message = f'schedule rebuilt in {time.perf_counter() - start:.2f} s'
        return response


def _fresh_solver_state() -> bool:
    """Whether a synthesis now is what a fresh gain server computes, bit for bit: no LMI
    compiled yet in this process (cvxpy's first solve of a shape takes another path than
    the re-solves) and no per-schedule store (``FJ_SCHEDULE_CACHE``) to draw from."""
    from fj_control.core.schedule import ScheduleStore
    robust_gain = sys.modules.get('fj_control.core.robust_gain')
    return (robust_gain is None or not robust_gain._COMPILED) and ScheduleStore.default() is None


def process_age() -> float | None:
    """Seconds since this process started (Linux ``/proc``; None elsewhere), 10 ms steps."""
    try:
        fields = Path('/proc/self/stat').read_text().rsplit(')', 1)[1].split()
        started = int(fields[19]) / os.sysconf('SC_CLK_TCK')
        return time.clock_gettime(time.CLOCK_BOOTTIME) - started
    except (OSError, ValueError, IndexError, AttributeError):
        return None


def main(args=None):
    run_node(GainServerNode, args)


if __name__ == '__main__':
    main()
