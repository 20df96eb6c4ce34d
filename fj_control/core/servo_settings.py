"""The controller's live settings and gains, pure: modes, :class:`ServoSettings` and their
validation, gain updates from the gain server, the per-joint robust-gain schedules
(:class:`ScheduleSet`) and per-joint array parameters.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np

from fj_control.core.methods import SETUPS, MethodSetup
from fj_control.core.params import ControllerParams, JointParams, RobotConfig
from fj_control.core.schedule import GainSchedule

#: Controller modes and the experiment method (per-joint numbers) each one runs.
MODES: dict[str, MethodSetup] = {
    'conventional': SETUPS['conventional'],
    'modified': SETUPS['modified'],
    'robust': SETUPS['robust_scheduled'],
    'robust_ff': SETUPS['robust_ff'],
}
#: Columns of the gain table the gain server publishes (the contract requires the first
#: three; ``_ff`` are the schedule for ``robust_ff``, designed with ``ff_weight_d``).
GAIN_TABLE_FIELDS = ('inertia_ratio', 'robust_gain_k', 'robust_P', 'robust_gain_k_ff',
                     'robust_P_ff')
#: Columns of one tick's state table (fj_msgs_py CONTROLLER_STATE_FIELDS order).


# -------------------------------------------------------------------- schedules ---

def ff_controller(controller: ControllerParams) -> ControllerParams:
    """The design ``robust_ff`` uses for its observer, feedback and schedule (as the
    experiment: ``controller.tracking()``, its own lambda, D and poles)."""
    return controller.tracking()


def _anonymous(joint: JointParams) -> JointParams:
    return dataclasses.replace(joint, name='')


SCHEDULE_SET_FORMAT = 'fj_control.gain_schedule_set'


@dataclass(frozen=True)
class ScheduleSet:
    """Per joint, the robust-gain schedule (``robust``) and the ``robust_ff`` one."""

    robust: Mapping[str, GainSchedule]
    robust_ff: Mapping[str, GainSchedule]

    @classmethod
    def build(cls, robot: RobotConfig, cached: 'ScheduleSet | None' = None) -> 'ScheduleSet':
        """Schedules for every joint; reuses ``cached`` ones that still match the design.

        Joints with identical parameters (e.g. virtual copies of one axis) share one LMI
        solve; each keeps its own name.
        """
        memo: dict[Any, dict] = {}
        tables: dict[str, dict[str, GainSchedule]] = {'robust': {}, 'robust_ff': {}}
        designs = {'robust': robot.controller, 'robust_ff': ff_controller(robot.controller)}
        for kind, controller in designs.items():
            old = getattr(cached, kind) if cached is not None else {}
            for joint in robot.joints:
                found = old.get(joint.name)
                if found is not None and found.matches(joint, controller):
                    tables[kind][joint.name] = found
                    continue
                key = (_anonymous(joint), controller)
                if key not in memo:
                    memo[key] = GainSchedule.build(joint, controller).to_dict()
                data = dict(memo[key], joint=joint.name)
                tables[kind][joint.name] = GainSchedule.from_dict(data)
        return cls(robust=tables['robust'], robust_ff=tables['robust_ff'])

    def matches(self, robot: RobotConfig) -> bool:
        """Whether every joint has schedules matching ``robot``'s design."""
        ff = ff_controller(robot.controller)
        return all(j.name in self.robust and self.robust[j.name].matches(j, robot.controller)
                   and j.name in self.robust_ff and self.robust_ff[j.name].matches(j, ff)
                   for j in robot.joints)

    def table(self, names: Sequence[str], ratios) -> np.ndarray:
        """Gain table (N, 5), columns ``GAIN_TABLE_FIELDS``, at inertia ratios (N,)."""
        rows = []
        for name, ratio in zip(names, np.asarray(ratios, dtype=float)):
            rho = float(ratio)
            normal, ff = self.robust[name], self.robust_ff[name]
            rows.append([rho, float(normal.gain(rho)), float(normal.P(rho)),
                         float(ff.gain(rho)), float(ff.P(rho))])
        return np.array(rows, dtype=float).reshape(len(rows), len(GAIN_TABLE_FIELDS))

    def to_dict(self) -> dict:
        """JSON-ready mapping (each schedule as ``GainSchedule.to_dict``)."""
        return {'format': SCHEDULE_SET_FORMAT, 'version': 1,
                'robust': {n: s.to_dict() for n, s in self.robust.items()},
                'robust_ff': {n: s.to_dict() for n, s in self.robust_ff.items()}}

    @classmethod
    def from_dict(cls, data: Mapping) -> 'ScheduleSet':
        """Inverse of :meth:`to_dict`; raises ValueError on a wrong format."""
        if not isinstance(data, Mapping) or data.get('format') != SCHEDULE_SET_FORMAT:
            raise ValueError(f'not a schedule set (format must be {SCHEDULE_SET_FORMAT!r})')
        try:
            return cls(robust={n: GainSchedule.from_dict(d) for n, d in data['robust'].items()},
                       robust_ff={n: GainSchedule.from_dict(d)
                                  for n, d in data['robust_ff'].items()})
        except (KeyError, AttributeError, TypeError) as exc:
            raise ValueError(f'schedule set is missing or has a bad field: {exc}') from exc


def inertia_to_ratio(joints: Sequence[JointParams], inertia) -> np.ndarray:
    """Load inertia J_L [kg m^2] (N,) -> ratio to each joint's nominal ``link_inertia``."""
    inertia = np.asarray(inertia, dtype=float)
    return inertia / np.array([j.link_inertia for j in joints])


def per_joint(values: Sequence[float], n: int, default: float, label: str) -> np.ndarray:
    """A per-joint array parameter: [] -> default, one value -> every joint, else N values."""
    values = np.asarray(list(values), dtype=float)
    if values.size == 0:
        return np.full(n, float(default))
    if values.size == 1:
        return np.full(n, float(values[0]))
    if values.size != n:
        raise ValueError(f'{label}: {values.size} values for {n} joints (give 0, 1 or {n})')
    return values


def validate_per_joint(values: Sequence[float], n: int, label: str, low: float | None = None,
                       low_inclusive: bool = True) -> str:
    """'' if ``values`` is a valid per-joint array (0, 1 or N finite values above ``low``)."""
    try:
        array = per_joint(values, n, 0.0 if low is None else max(low, 0.0) + 1.0, label)
    except (TypeError, ValueError) as exc:
        return str(exc)
    if not np.all(np.isfinite(array)):
        return f'{label}: values must be finite, got {list(values)}'
    if low is not None:
        bad = array < low if low_inclusive else array <= low
        if bad.any():
            relation = '>=' if low_inclusive else '>'
            return f'{label}: values must be {relation} {low:g}, got {list(values)}'
    return ''


# ------------------------------------------------------------------------ servo ---

@dataclass(frozen=True)
class ServoSettings:
    """The live-changeable part of the controller (parameters of the node)."""

    mode: str = 'robust'
    slope: float = 40.0              # lambda of the paper's method [1/s]
    ff_slope: float = 20.0           # lambda of robust_ff [1/s]
    robust_gain_override: tuple[float, ...] = ()   # () none, (k,) every joint, or N values
    redesign_threshold: float = 0.02  # relative inertia-ratio change that triggers a redesign
    watchdog_periods: int = 50       # encoder silence [periods of steady time] before fault
    encoder_velocity_margin: float = 1.5   # plausible jump: margin x max_velocity x dt (+4 counts)
    encoder_limit_margin: float = 0.1      # plausible angle: position_limits +- this [rad link]
    future_stamp_tolerance: float = 0.25   # an encoder stamp this far ahead of the clock [s]

    @classmethod
    def from_controller(cls, controller: ControllerParams, **changes) -> 'ServoSettings':
        return cls(slope=controller.slope, ff_slope=controller.ff_slope, **changes)


def validate_settings(s: ServoSettings, n: int) -> str:
    """'' if ``s`` is usable for ``n`` joints, else the reason."""
    if s.mode not in MODES:
        return f'mode must be one of {list(MODES)}, got {s.mode!r}'
    for label in ('slope', 'ff_slope'):
        value = getattr(s, label)
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
            return f'{label} must be positive and finite, got {value!r}'
    reason = validate_per_joint(s.robust_gain_override, n, 'robust_gain_override', low=0.0)
    if reason:
        return reason
    if not (math.isfinite(s.redesign_threshold) and 0.0 <= s.redesign_threshold < 1.0):
        return f'redesign_threshold must be in [0, 1), got {s.redesign_threshold!r}'
    if not (isinstance(s.watchdog_periods, int) and s.watchdog_periods >= 1):
        return f'watchdog_periods must be an integer >= 1, got {s.watchdog_periods!r}'
    for label, low in (('encoder_velocity_margin', 1.0), ('encoder_limit_margin', 0.0),
                       ('future_stamp_tolerance', 0.0)):
        value = getattr(s, label)
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= low):
            return f'{label} must be finite and >= {low:g}, got {value!r}'
    return ''


@dataclass(frozen=True)
class GainUpdate:
    """Gains from the gain server, joints in the controller's order."""

    inertia_ratio: np.ndarray
    robust_gain_k: np.ndarray
    robust_gain_k_ff: np.ndarray | None = None
