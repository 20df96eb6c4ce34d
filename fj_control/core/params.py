"""Joint and controller parameters as frozen dataclasses, loaded from ROS 2 parameter YAML.

Units are SI. ``link_inertia`` is the link-side load inertia at the nominal pose
(pose iii of the paper); the load inertia at another pose is
``inertia_ratio * link_inertia``. Stiffness and damping of the transmission are
link side; motor inertia and damping are motor side.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import yaml

PACKAGE = 'fj_control'


def share_path(*parts: str) -> Path:
    """A data file of the package: the source tree when run from it, else the installed share.

    From a checkout (or an editable install) ``config/`` and ``urdf/`` sit next to the
    Python packages; after ``colcon build`` they are in ``share/fj_control/``, found through
    the ament index.
    """
    source = Path(__file__).resolve().parents[2].joinpath(*parts)
    if source.exists():
        return source
    try:
        from ament_index_python.packages import get_package_share_directory
        return Path(get_package_share_directory(PACKAGE)).joinpath(*parts)
    except (ImportError, LookupError, ValueError):
        return source


CONFIG_DIR = share_path('config')


class ParameterError(ValueError):
    """A parameter set that cannot describe a physical joint or a working controller."""


@dataclass(frozen=True)
class JointParams:
    """One elastic joint (two-inertia model, Eq. 1 of the paper, with damping)."""

    name: str
    gear_ratio: float            # r, motor angle / link angle
    motor_inertia: float         # J_m [kg m^2], motor side
    motor_damping: float         # B_m [N m s/rad], motor side
    stiffness: float             # K [N m/rad], link side
    spring_damping: float        # D_s [N m s/rad], link side, across the spring
    link_damping: float          # B_L [N m s/rad], link side
    link_inertia: float          # J_L [kg m^2] at the nominal pose
    inertia_range: tuple[float, float] = (0.2, 2.0)  # J_L ratios the pose can reach
    torque_limit: float = 75.0   # peak motor torque [N m]
    coulomb_friction: float = 0.0  # motor-side Coulomb friction [N m] (plant only)
    max_velocity: float = math.radians(110.0)   # link side [rad/s]
    max_acceleration: float = 5.0                # link side [rad/s^2]
    max_jerk: float = 500.0                      # link side [rad/s^3] (trajectory check)
    position_limits: tuple[float, float] = (-math.pi, math.pi)  # link side [rad]
    encoder_bits: int = 20       # motor encoder resolution per motor revolution

    def __post_init__(self) -> None:
        error = validate_joint(self)
        if error:
            raise ParameterError(f'joint {self.name!r}: {error}')

    def at_inertia(self, ratio: float) -> 'JointParams':
        """The same joint with load inertia ``ratio`` times nominal (nominal range kept)."""
        return dataclasses.replace(self, link_inertia=self.link_inertia * ratio)

    def scaled(self, inertia: float = 1.0, stiffness: float = 1.0) -> 'JointParams':
        """The same joint with inertia and stiffness multiplied (for uncertainty corners)."""
        return dataclasses.replace(self, link_inertia=self.link_inertia * inertia,
                                   stiffness=self.stiffness * stiffness)

    @property
    def anti_resonance(self) -> float:
        """Locked-motor (anti-resonance) frequency sqrt(K/J_L) [rad/s]."""
        return math.sqrt(self.stiffness / self.link_inertia)

    @property
    def resonance(self) -> float:
        """Free two-mass resonance sqrt(K (1/J_L + 1/(r^2 J_m))) [rad/s]."""
        reflected = self.gear_ratio ** 2 * self.motor_inertia
        return math.sqrt(self.stiffness * (1.0 / self.link_inertia + 1.0 / reflected))

    @property
    def encoder_step(self) -> float:
        """Motor-angle quantum of the encoder [rad]."""
        return 2.0 * math.pi / 2 ** self.encoder_bits


def validate_joint(p: JointParams) -> str:
    """Return why ``p`` is not a valid joint, or '' when it is."""
    for label in ('gear_ratio', 'motor_inertia', 'stiffness', 'link_inertia', 'torque_limit',
                  'max_velocity', 'max_acceleration', 'max_jerk'):
        value = getattr(p, label)
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
            return f'{label} must be a positive finite number, got {value!r}'
    for label in ('motor_damping', 'spring_damping', 'link_damping', 'coulomb_friction'):
        value = getattr(p, label)
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
            return f'{label} must be a non-negative finite number, got {value!r}'
    lo, hi = p.inertia_range
    if not (0 < lo <= 1.0 <= hi):
        return f'inertia_range must satisfy 0 < low <= 1 <= high, got {p.inertia_range!r}'
    qlo, qhi = p.position_limits
    if not (math.isfinite(qlo) and math.isfinite(qhi) and qlo < qhi):
        return f'position_limits must be finite with low < high, got {p.position_limits!r}'
    if not (isinstance(p.encoder_bits, int) and 8 <= p.encoder_bits <= 32):
        return f'encoder_bits must be an integer in [8, 32], got {p.encoder_bits!r}'
    return ''


@dataclass(frozen=True)
class ControllerParams:
    """Design choices of the per-joint controller, shared by all joints.

    Poles are given relative to each joint's anti-resonance ``w_a = sqrt(K/J_L)`` at
    the assumed load inertia, so one set of numbers fits every pose and axis.
    """

    period: float = 1e-3                 # control period T [s]
    # State feedback (Eq. 4 + position loop, Fig. 3): closed-loop poles as
    # (frequency / w_a, damping ratio) pairs; a real pole has damping 1 and
    # appears once. Five poles for the five states [int e, th_m, w_m, th_s, w_L].
    feedback_poles: tuple[tuple[float, float], ...] = ((0.8, 1.0), (0.5, 0.7), (1.4, 0.8))
    # Observer poles (4 states [th_m, w_m, th_s, w_L]) as multiples of the resonance.
    observer_poles: tuple[tuple[float, float], ...] = ((2.5, 0.8), (3.0, 0.8))
    disturbance_pole: float = 0.3        # robust_ff's torque-disturbance estimate, x resonance
    # lambda and D of the paper's method: the best sec. 4.1 delay reduction that keeps no
    # saturation, overshoot <= 0.05 deg and zeta_min >= 0.2 in all 45 cases
    # (``fj-experiment tune-robust``; the paper-like 40 / 40 is ``robust_aggressive``)
    slope: float = 70.0                  # lambda of s = de + lambda e [1/s] (paper's method)
    robust_weight_h: float = 1.0         # H: weight on s in z
    robust_weight_d: float = 100.0       # D: weight on theta_fr in z (k ~ 2 H/D, polytopic, 1.5 gamma_min)
    ff_slope: float = 20.0               # lambda for robust_ff
    ff_weight_d: float = 400.0           # D for robust_ff (slower s-loop: the motor now follows)
    # robust_ff's own poles (tracking form): chosen for worst-case damping at +-20 %
    ff_feedback_poles: tuple[tuple[float, float], ...] = ((0.4, 1.0), (0.5, 0.9), (1.0, 0.8))
    ff_observer_poles: tuple[tuple[float, float], ...] = ((4.0, 0.8), (5.0, 0.8))
    gamma: float = 0.0                   # L2 gain bound; 0 = 1.5 x the minimum feasible
    uncertainty: float = 0.2             # +- relative uncertainty of J_L and K in the LMI
    schedule_points: int = 7             # LMI grid points over the inertia range

    def __post_init__(self) -> None:
        error = validate_controller(self)
        if error:
            raise ParameterError(f'controller: {error}')

    def tracking(self) -> 'ControllerParams':
        """The design ``robust_ff`` uses: its own lambda, D and poles in the generic fields."""
        return dataclasses.replace(self, slope=self.ff_slope, robust_weight_d=self.ff_weight_d,
                                   feedback_poles=self.ff_feedback_poles,
                                   observer_poles=self.ff_observer_poles)


def validate_controller(c: ControllerParams) -> str:
    """Return why ``c`` is not a usable controller design, or '' when it is."""
    if not (math.isfinite(c.period) and 1e-5 <= c.period <= 0.1):
        return f'period must be in [1e-5, 0.1] s, got {c.period!r}'
    for label in ('slope', 'robust_weight_h', 'robust_weight_d', 'ff_slope', 'ff_weight_d',
                  'disturbance_pole'):
        value = getattr(c, label)
        if not (math.isfinite(value) and value > 0):
            return f'{label} must be positive, got {value!r}'
    if not (math.isfinite(c.gamma) and c.gamma >= 0):
        return f'gamma must be >= 0 (0 = automatic), got {c.gamma!r}'
    if not (0 <= c.uncertainty < 1):
        return f'uncertainty must be in [0, 1), got {c.uncertainty!r}'
    if c.schedule_points < 2:
        return f'schedule_points must be >= 2, got {c.schedule_points!r}'
    for label, poles, order in (('feedback_poles', c.feedback_poles, 5),
                                ('observer_poles', c.observer_poles, 4),
                                ('ff_feedback_poles', c.ff_feedback_poles, 5),
                                ('ff_observer_poles', c.ff_observer_poles, 4)):
        count = sum(1 if zeta >= 1.0 else 2 for _, zeta in poles)
        if count != order:
            return f'{label} must give {order} poles (damping >= 1 counts one), got {count}'
        if any(not (w > 0 and zeta > 0) for w, zeta in poles):
            return f'{label} need positive frequency and damping, got {poles!r}'
    return ''


@dataclass(frozen=True)
class RobotConfig:
    """Joints in command order and the controller design."""

    joints: tuple[JointParams, ...]
    controller: ControllerParams = field(default_factory=ControllerParams)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(j.name for j in self.joints)


_JOINT_FIELDS = {f.name for f in dataclasses.fields(JointParams)} - {'name'}
_CONTROLLER_FIELDS = {f.name for f in dataclasses.fields(ControllerParams)}


def _tuple_pairs(value: Any) -> tuple[tuple[float, float], ...]:
    flat = [float(v) for v in value]
    if len(flat) % 2:
        raise ParameterError(f'pole list must hold (frequency, damping) pairs, got {value!r}')
    return tuple((flat[i], flat[i + 1]) for i in range(0, len(flat), 2))


def joint_from_mapping(name: str, values: Mapping[str, Any]) -> JointParams:
    """Build a joint from a mapping of its fields; unknown keys are an error."""
    unknown = set(values) - _JOINT_FIELDS
    if unknown:
        raise ParameterError(f'joint {name!r}: unknown parameters {sorted(unknown)}')
    kwargs = dict(values)
    for key in ('inertia_range', 'position_limits'):
        if key in kwargs:
            kwargs[key] = tuple(float(v) for v in kwargs[key])
    if 'encoder_bits' in kwargs:
        kwargs['encoder_bits'] = int(kwargs['encoder_bits'])
    try:
        return JointParams(name=name, **kwargs)
    except TypeError as exc:
        raise ParameterError(f'joint {name!r}: {exc}') from exc


def controller_from_mapping(values: Mapping[str, Any]) -> ControllerParams:
    """Build the controller design from a mapping; pole lists are flat [w, zeta, w, zeta...]."""
    unknown = set(values) - _CONTROLLER_FIELDS
    if unknown:
        raise ParameterError(f'controller: unknown parameters {sorted(unknown)}')
    kwargs = dict(values)
    for key in ('feedback_poles', 'observer_poles', 'ff_feedback_poles', 'ff_observer_poles'):
        if key in kwargs:
            kwargs[key] = _tuple_pairs(kwargs[key])
    if 'schedule_points' in kwargs:
        kwargs['schedule_points'] = int(kwargs['schedule_points'])
    return ControllerParams(**kwargs)


def robot_from_parameters(params: Mapping[str, Any]) -> RobotConfig:
    """Build the robot from a ``ros__parameters`` mapping.

    Layout: ``joints: [names]``, one mapping per joint name with its fields, and an
    optional ``controller`` mapping.
    """
    names = params.get('joints')
    if not names or not all(isinstance(n, str) for n in names):
        raise ParameterError("'joints' must be a non-empty list of joint names")
    if len(set(names)) != len(names):
        raise ParameterError(f"'joints' has duplicate names: {names}")
    missing = [n for n in names if n not in params]
    if missing:
        raise ParameterError(f'no parameters for joints {missing}')
    joints = tuple(joint_from_mapping(n, params[n]) for n in names)
    controller = controller_from_mapping(params.get('controller', {}))
    return RobotConfig(joints=joints, controller=controller)


def load_robot(path: str | Path | None = None, node: str | None = None) -> RobotConfig:
    """Load a robot from ROS 2 parameter YAML (``node: ros__parameters: ...``).

    With no path, ``config/robot.yaml`` (the reference robot, sources in
    ``docs/robot_model.md``). With no node name, the first node in the file.
    """
    path = Path(path) if path else CONFIG_DIR / 'robot.yaml'
    with open(path, encoding='utf-8') as stream:
        document = yaml.safe_load(stream)
    if not isinstance(document, dict) or not document:
        raise ParameterError(f'{path}: expected a mapping of node names')
    key = node if node is not None else next(iter(document))
    if key not in document or 'ros__parameters' not in (document[key] or {}):
        raise ParameterError(f'{path}: no {key!r} node with ros__parameters')
    return robot_from_parameters(document[key]['ros__parameters'])
