"""Per-pose load inertia: J_L(q) identified at several poses against the URDF model's M_ii(q).

The model's ``M_ii(q)`` (``core/robot_model.py``, payload included) is what the gain server
schedules on. The ratio ``J_L / M_ii`` per pose says how far the model is off; a payload
correction follows from ``M_ii(q) = M_ii^0(q) + m (d_i(q)^2) + ...``: with the model
evaluated at two payload masses, ``M_ii`` is affine in the mass ``m`` (the payload's
inertia scales with it), so the least-squares mass over the poses is
``m = m_0 + sum_q s_q (J_q - M_q) / sum_q s_q^2``, ``s_q = dM_ii(q)/dm``.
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


def pose_table(idents, config: RobotConfig, joint: str) -> str:
    """J_L per pose against M_ii(q), ratio, and the payload correction."""
    poses = [p for p, _ in idents]
    values = [i.values['link_inertia'] for _, i in idents]
    lines = ['| pose | J_L identified | 95 % CI | M_ii(q) model | ratio |', '|---|---|---|---|---|']
    for (pose, ident), jl in zip(idents, values):
        m = model_inertia(config, pose, joint)
        lo, hi = ident.ci95['link_inertia']
        lines.append(f'| {ident.pose} | {jl:.5g} | {lo:.5g} .. {hi:.5g} | {m:.5g} | '
                     f'{jl / m:.4f} |')
    mass, corrected = payload_correction(poses, values, joint)
    lines.append(f'\npayload correction from {len(poses)} poses: {mass:.4g} kg '
                 f'(model M_ii then {", ".join(f"{c:.5g}" for c in corrected)})')
    return '\n'.join(lines)
