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

from fj_control.can.bridge_core import JointConfig, joints_from_parameters, validate_joints
from fj_control.can.codec import cycle_bus_load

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


def bridge_settings(params: Mapping) -> BridgeSettings:
    """:class:`BridgeSettings` from a parameter mapping; ValueError names the bad parameter."""
    values = {}
    for key, kind in _SCALARS.items():
        if key not in params:
            raise ValueError(f"parameter '{key}' is missing")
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
    for key in ('period', 'heartbeat_timeout', 'rx_timeout', 'bring_up_timeout'):
        value = getattr(s, key)
        if not math.isfinite(value) or value <= 0.0:
            return f"parameter '{key}' must be positive, got {value!r}"
    if s.command_timeout_periods < 1:
        return "parameter 'command_timeout_periods' must be at least 1"
    if s.feedback_timeout_periods < 0:
        return "parameter 'feedback_timeout_periods' must be at least 0"
    if s.rx_timeout >= s.period:
        return (f"parameter 'rx_timeout' ({s.rx_timeout:g} s) must be shorter than the "
                f"period ({s.period:g} s)")
    for channel in s.channels:
        error = validate_joints([s.joints[i] for i in s.bus_joints(channel)])
        if error:
            return f'bus {channel}: {error}'
        if s.interface != VIRTUAL:
            if s.bitrate <= 0:
                return f"parameter 'bitrate' must be positive, got {s.bitrate}"
            nominal, _ = s.bus_load(channel)
            if nominal > 1.0:
                return (f'bus {channel}: {len(s.bus_joints(channel))} drives at '
                        f'{1 / s.period:g} Hz need {100 * nominal:.1f} % of '
                        f'{s.bitrate / 1e6:g} Mbit/s (SYNC + RPDO1 + TPDO1 + TPDO2 per '
                        f'drive): give some joints '
                        f"another 'channel' or a longer period")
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
