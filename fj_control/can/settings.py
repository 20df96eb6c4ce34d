"""The CAN bridge's configuration as a frozen dataclass, and a clock for lockstep; pure.

:func:`bridge_settings` turns a ``ros__parameters`` mapping (``config/can_bridge.yaml``
or the node's declared parameters, flattened ``'<joint>.<key>'`` or nested) into
:class:`BridgeSettings`; every error names the parameter. A joint may name its own bus
(``<joint>.channel``); joints without one are on the node's ``channel``. The bridge runs
one :class:`~fj_control.can.bridge_core.BridgeCore` per bus.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping

from fj_control.can.bridge_core import (DriveProtection, JointConfig, joints_from_parameters,
                                        validate_joints, validate_protection)
from fj_control.can.codec import cycle_bus_load, cycle_wire_time

SYNC_MODES = ('timer', 'lockstep')
VIRTUAL = 'virtual'       # python-can's in-process bus: no bitrate, no bus-load limit


@dataclass(frozen=True)
class BridgeSettings:
    """What the CAN bridge node needs; see ``config/can_bridge.yaml`` for the meaning."""

    interface: str
    channel: str                       # bus of the joints that do not name their own
    bitrate: int
    period: float
    heartbeat_timeout: float
    command_timeout_periods: int
    feedback_timeout_periods: int
    rx_timeout: float
    bring_up_timeout: float
    sync_mode: str
    joints: tuple[JointConfig, ...]
    joint_channels: tuple[str, ...]    # bus of each joint, in joint order
    drive_latency: float = 2e-5        # a drive's TPDOs start this long after the SYNC [s]
    heartbeat_node_id: int = 127
    producer_heartbeat_period: float = 0.005
    drive_consumer_time: float = 0.02
    drive_rpdo_timeout: float = 0.01
    abort_connection_option: int = 3
    quick_stop_option: int = 2
    check_drive_settings: bool = True
    configure_pdos: bool = False
    error_frame_limit: int = 10
    error_frame_window: float = 1.0

    @property
    def protection(self) -> DriveProtection:
        """What the bridge writes into and checks in every drive."""
        return DriveProtection(
            node_id=self.heartbeat_node_id, heartbeat_period=self.producer_heartbeat_period,
            consumer_time=self.drive_consumer_time, rpdo_timeout=self.drive_rpdo_timeout,
            abort_connection=self.abort_connection_option,
            quick_stop_option=self.quick_stop_option,
            check_settings=self.check_drive_settings, configure_pdos=self.configure_pdos)

    def wire_time(self, channel: str, worst_case: bool = True) -> float:
        """:func:`codec.cycle_wire_time` of ``channel``'s drives at the bitrate [s]."""
        return cycle_wire_time(len(self.bus_joints(channel)), self.bitrate,
                               self.drive_latency, worst_case)

    def receive_timeout(self) -> float:
        """``rx_timeout``, or when it is 0 the worst-case wire time of the busiest bus
        (every frame maximally stuffed, plus the drive latency): the TPDOs cannot come
        later on an otherwise idle bus. On the 'virtual' interface: half a period."""
        if self.rx_timeout > 0.0:
            return self.rx_timeout
        if self.interface == VIRTUAL:     # in process: no wire, frames come at once
            return self.period / 2
        return max(self.wire_time(c) for c in self.channels)

    @property
    def names(self) -> tuple[str, ...]:
        """Joint names in configuration (and message) order."""
        return tuple(j.name for j in self.joints)

    @property
    def channels(self) -> tuple[str, ...]:
        """The buses, in order of their first joint."""
        return tuple(dict.fromkeys(self.joint_channels))

    def bus_joints(self, channel: str) -> tuple[int, ...]:
        """Indices (into :attr:`joints`) of the joints on ``channel``."""
        return tuple(i for i, c in enumerate(self.joint_channels) if c == channel)

    def bus_load(self, channel: str) -> tuple[float, float]:
        """(nominal, worst-case bit stuffing) fraction of ``channel``'s bitrate the cyclic
        frames take (SYNC + RPDO1 + TPDO1 + TPDO2 per drive per period)."""
        n = len(self.bus_joints(channel))
        return (cycle_bus_load(n, self.period, self.bitrate),
                cycle_bus_load(n, self.period, self.bitrate, worst_case=True))


_SCALARS = {'interface': str, 'channel': str, 'bitrate': int, 'period': float,
            'heartbeat_timeout': float, 'command_timeout_periods': int,
            'feedback_timeout_periods': int, 'rx_timeout': float, 'bring_up_timeout': float,
            'sync_mode': str}
_OPTIONAL = {'drive_latency': float, 'heartbeat_node_id': int,
             'producer_heartbeat_period': float, 'drive_consumer_time': float,
             'drive_rpdo_timeout': float, 'abort_connection_option': int,
             'quick_stop_option': int, 'check_drive_settings': bool, 'configure_pdos': bool,
             'error_frame_limit': int, 'error_frame_window': float}


def bridge_settings(params: Mapping) -> BridgeSettings:
    """:class:`BridgeSettings` from a parameter mapping; ValueError names the bad parameter."""
    values = {}
    for key, kind in _SCALARS.items():
        if key not in params:
            raise ValueError(f"parameter '{key}' is missing")
        values[key] = kind(params[key])
    for key, kind in _OPTIONAL.items():
        if key in params and params[key] is not None:
            values[key] = kind(params[key])
    joints = joints_from_parameters(params)
    channels = []
    for j in joints:
        entry = params.get(j.name)
        own = entry.get('channel', '') if isinstance(entry, Mapping) else \
            params.get(f'{j.name}.channel', '')
        channels.append(str(own) or values['channel'])
    settings = BridgeSettings(joints=joints, joint_channels=tuple(channels), **values)
    error = validate_bridge_settings(settings)
    if error:
        raise ValueError(error)
    return settings


def validate_bridge_settings(s: BridgeSettings) -> str:
    """Why ``s`` cannot run, or ''. A physical bus must carry its cyclic frames (nominal
    load at most 100 %); node ids must be unique per bus."""
    if not s.interface:
        return "parameter 'interface' must name a python-can interface"
    if not s.channel:
        return "parameter 'channel' must name a CAN channel"
    if s.sync_mode not in SYNC_MODES:
        return f"parameter 'sync_mode' must be one of {list(SYNC_MODES)}, got {s.sync_mode!r}"
    for key in ('period', 'heartbeat_timeout', 'bring_up_timeout'):
        value = getattr(s, key)
        if not math.isfinite(value) or value <= 0.0:
            return f"parameter '{key}' must be positive, got {value!r}"
    if not math.isfinite(s.rx_timeout) or s.rx_timeout < 0.0:
        return f"parameter 'rx_timeout' must be 0 (derived) or positive, got {s.rx_timeout!r}"
    if not math.isfinite(s.drive_latency) or s.drive_latency < 0.0:
        return f"parameter 'drive_latency' must be >= 0, got {s.drive_latency!r}"
    if s.bitrate <= 0:
        return f"parameter 'bitrate' must be positive, got {s.bitrate}"
    error = validate_protection(s.protection)
    if error:
        return f'drive protection: {error}'
    if s.heartbeat_node_id in {j.node_id for j in s.joints}:
        return f"parameter 'heartbeat_node_id' ({s.heartbeat_node_id}) is a drive's node id"
    if s.drive_consumer_time < 2 * s.period:
        return (f"parameter 'drive_consumer_time' ({s.drive_consumer_time:g} s) must be at "
                f"least two periods")
    if s.command_timeout_periods < 1:
        return "parameter 'command_timeout_periods' must be at least 1"
    if s.feedback_timeout_periods < 0:
        return "parameter 'feedback_timeout_periods' must be at least 0"
    for channel in s.channels:
        error = validate_joints([s.joints[i] for i in s.bus_joints(channel)])
        if error:
            return f'bus {channel}: {error}'
        if s.interface != VIRTUAL:
            n = len(s.bus_joints(channel))
            worst = s.wire_time(channel)
            if worst >= s.period:
                return (f'bus {channel}: {n} drives at {s.bitrate / 1e6:g} Mbit/s need up to '
                        f'{worst * 1e6:.0f} us per cycle (RPDO1s + SYNC, {s.drive_latency * 1e6:g}'
                        f' us drive latency, TPDO1s + TPDO2s, worst-case bit stuffing): that '
                        f'does not fit the {s.period * 1e6:g} us period; give some joints '
                        f"another 'channel' or a longer period")
            least = s.wire_time(channel, worst_case=False)
            if s.rx_timeout and s.rx_timeout < least:
                return (f"bus {channel}: parameter 'rx_timeout' ({s.rx_timeout * 1e6:g} us) "
                        f'is shorter than the {least * 1e6:.0f} us the {n} drives\' TPDOs '
                        f'need on the wire at best (no stuffing): no cycle could complete; '
                        f'use 0 (derived: {worst * 1e6:.0f} us)')
            nominal, _ = s.bus_load(channel)
            if nominal > 1.0:
                return (f'bus {channel}: {len(s.bus_joints(channel))} drives at '
                        f'{1 / s.period:g} Hz need {100 * nominal:.1f} % of '
                        f'{s.bitrate / 1e6:g} Mbit/s (SYNC + RPDO1 + TPDO1 + TPDO2 per '
                        f'drive): give some joints '
                        f"another 'channel' or a longer period")
    if s.receive_timeout() >= s.period:
        return (f"parameter 'rx_timeout' ({s.receive_timeout():g} s"
                f"{'' if s.rx_timeout else ', derived'}) must be shorter than the "
                f"period ({s.period:g} s)")
    return ''


class ManualClock:
    """Bridge time [s] that moves only when told: :meth:`sleep` advances it.

    The lockstep bridge and the simulated drives share one: bring-up waits and ticks
    take no wall-clock time, and every run is the same.
    """

    def __init__(self, t: float = 0.0) -> None:
        self.t = float(t)

    def __call__(self) -> float:
        return self.t

    def sleep(self, dt: float) -> None:
        """Advance the time by ``dt`` [s]."""
        self.t += dt
