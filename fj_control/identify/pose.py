"""Per-pose load inertia: J_L(q) identified at several poses against the URDF model's M_ii(q).

The model's ``M_ii(q)`` (``core/robot_model.py``, payload included) is what the gain server
schedules on. The ratio ``J_L / M_ii`` per pose says how far the model is off; a payload
correction follows from ``M_ii(q) = M_ii^0(q) + m (d_i(q)^2) + ...``: with the model
evaluated at two payload masses, ``M_ii`` is affine in the mass ``m`` (the payload's
inertia scales with it), so the least-squares mass over the poses is
``m = m_0 + sum_q s_q (J_q - M_q) / sum_q s_q^2``, ``s_q = dM_ii(q)/dm``.

Why ``J_L`` need not equal ``M_ii``: ``M_ii`` is the inertia with the other joints locked,
but their joints are elastic too, and the hold loop keeps only their motors. A one-axis
experiment sees the coupled modes (``M_ij``, the wrist's soft springs): what a two-inertia
fit can find is the equivalent inertia of the linearised coupled plant,
:func:`coupled_equivalent`, which fits the same model to the exact FRF of
``M(q) s^2 q + g'(q) q = K (phi - q)`` (plus damping), ``r^2 J_m s^2 phi = r tau - K (phi - q)``
with the other motors on the hold loop.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

from fj_control.core.params import RobotConfig


def _model(payload: float | None = None):
    from fj_control.core.robot_model import RobotModel
    return RobotModel(None, payload)


def hold_offset(config: RobotConfig, pose) -> np.ndarray:
    """Gravity torque at the drives ``g(q)/r`` that holds the arm at ``pose`` (coupled plant)."""
    from fj_control.core.gravity import GravityFeedforward
    q = np.zeros(6) if pose is None else np.asarray(pose, dtype=float)
    return GravityFeedforward(_model(), config.joints).torque(q)


def config_at_pose(config: RobotConfig, pose) -> RobotConfig:
    """The config with each axis's load inertia scaled to the model's ``M_ii(q)`` ratio (what
    the gain server assumes at ``pose``): hold loop, pre-check and start values fit the pose."""
    if pose is None:
        return config
    ratio = _model().inertia_ratio(np.asarray(pose, dtype=float))
    return RobotConfig(joints=tuple(j.at_inertia(float(x)) for j, x in zip(config.joints, ratio)),
                       controller=config.controller)


def model_inertia(robot: RobotConfig, pose, joint: str, payload: float | None = None) -> float:
    """``M_ii(q)`` of the URDF model for ``joint`` [kg m^2]."""
    from fj_control.core.robot_model import JOINTS
    return float(_model(payload).load_inertia(np.asarray(pose, dtype=float))[JOINTS.index(joint)])


def coupled_equivalent(true_robot: RobotConfig, config: RobotConfig, pose, joint: str,
                       band: tuple[float, float] = (3.0, 80.0), hold_bandwidth: float = 0.15,
                       hold_damping: float = 0.8, period: float = 1e-3) -> dict:
    """Two-inertia fit of the linearised coupled robot's FRF tau_i -> theta_m,i (module doc).

    ``true_robot`` supplies the transmissions, ``config`` (at the pose) the hold loop of
    the other axes, the URDF model ``M(q)`` and ``g'(q)`` (central differences).
    """
    from fj_control.core.robot_model import JOINTS
    from .experiment import hold_gains
    from .fit import FitError, fit_two_inertia
    from .frf import Frf
    q = np.asarray(pose, dtype=float)
    model = _model()
    i = JOINTS.index(joint)

    def column(name):
        return np.array([getattr(j, name) for j in true_robot.joints], dtype=float)
    r, jm, bm = column('gear_ratio'), column('motor_inertia'), column('motor_damping')
    k, ds, bl = column('stiffness'), column('spring_damping'), column('link_damping')
    mass = model.mass_matrix(q)
    h = 1e-6
    stiff = np.array([(model.gravity(q + h * e) - model.gravity(q - h * e)) / (2 * h)
                      for e in np.eye(6)]).T
    at_pose = config_at_pose(config, q)
    gains = hold_gains(at_pose.joints, hold_bandwidth, hold_damping)
    others = np.where(np.arange(6) == i, 0.0, 1.0)
    f = np.arange(band[0], band[1], 0.5)
    g = np.empty(len(f), dtype=complex)
    for n, fk in enumerate(f):
        s = 2j * np.pi * fk
        spring = np.diag(k + ds * s)
        a = np.zeros((12, 12), dtype=complex)
        a[:6, :6] = mass * s * s + stiff + np.diag(bl * s) + spring
        a[:6, 6:] = -spring
        a[6:, :6] = -spring
        a[6:, 6:] = np.diag(r * r * (jm * s * s + bm * s + others * (gains.kp + gains.kd * s))
                            + k + ds * s)
        b = np.zeros(12, dtype=complex)
        b[6 + i] = r[i]
        g[n] = r[i] * np.linalg.solve(a, b)[6 + i]
    g *= (1 - np.exp(-2j * np.pi * f * period)) / (2j * np.pi * f * period)
    ones = np.ones(len(f))
    measured = Frf(f, g, 0.01 * np.abs(g), ones, ones, ones, 5)
    j = at_pose.joints[i]
    start = dict(motor_inertia=j.motor_inertia, link_inertia=j.link_inertia,
                 stiffness=j.stiffness, spring_damping=j.spring_damping,
                 motor_damping=j.motor_damping, link_damping=j.link_damping,
                 transport_delay_s=0.0)
    try:
        result = fit_two_inertia(measured, r[i], period, start)
    except FitError:
        result = fit_two_inertia(measured, r[i], period, start, from_peaks=False)
    return result.values


def payload_correction(poses: Sequence, identified: Sequence[float], joint: str,
                       nominal_mass: float | None = None) -> tuple[float, np.ndarray]:
    """Least-squares payload mass from identified J_L at the poses (module docstring);
    returns (mass [kg], model M_ii at the poses with that mass)."""
    from fj_control.core.robot_model import JOINTS
    i = JOINTS.index(joint)
    base = _model(nominal_mass)
    m0 = float(base.payload_mass) if hasattr(base, 'payload_mass') else 165.0
    other = _model(m0 + 10.0)
    q = [np.asarray(p, dtype=float) for p in poses]
    m_base = np.array([base.load_inertia(p)[i] for p in q])
    slope = (np.array([other.load_inertia(p)[i] for p in q]) - m_base) / 10.0
    j = np.asarray(identified, dtype=float)
    if not np.any(slope > 0):
        return m0, m_base
    dm = float(np.sum(slope * (j - m_base)) / np.sum(slope * slope))
    return m0 + dm, m_base + slope * dm


def pose_table(idents, config: RobotConfig, joint: str,
               true_robot: RobotConfig | None = None) -> str:
    """J_L per pose against M_ii(q), ratio, and the payload correction; with ``true_robot``
    also the two-inertia equivalent of the linearised coupled plant."""
    poses = [p for p, _ in idents]
    values = [i.values['link_inertia'] for _, i in idents]
    lines = ['| pose | J_L identified | 95 % CI | M_ii(q) model | ratio | coupled linear '
             'equivalent | ratio | J_L multi-input | 95 % CI | ratio to M_ii |',
             '|---|---|---|---|---|---|---|---|---|---|']
    for (pose, ident), jl in zip(idents, values):
        m = model_inertia(config, pose, joint)
        lo, hi = ident.ci95['link_inertia']
        eq = (coupled_equivalent(true_robot, config, pose, joint)['link_inertia']
              if true_robot is not None else float('nan'))
        row = getattr(ident, 'coupled', None)
        multi = (f'{row.link_inertia:.5g} | {row.link_inertia_ci95[0]:.5g} .. '
                 f'{row.link_inertia_ci95[1]:.5g} | {row.link_inertia / m:.4f}'
                 if row is not None else '| |')
        lines.append(f'| {ident.pose} | {jl:.5g} | {lo:.5g} .. {hi:.5g} | {m:.5g} | '
                     f'{jl / m:.4f} | {eq:.5g} | {jl / eq:.4f} | {multi} |')
    mass, corrected = payload_correction(poses, values, joint)
    lines.append(f'\npayload correction from {len(poses)} poses: {mass:.4g} kg '
                 f'(model M_ii then {", ".join(f"{c:.5g}" for c in corrected)})')
    return '\n'.join(lines)
