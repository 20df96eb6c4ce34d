"""The multi-input link-row fit (identify/coupled.py): exact on synthetic linear data, and
M_ii(q) of the coupled six-axis plant at three poses."""
from pathlib import Path

import numpy as np
import pytest

from fj_control.core.params import load_robot
from fj_control.identify import coupled

PERIOD = 1e-3


def _synthetic(mass, stiff, damping, trans, n=2000, periods=4, seed=1, excited=0):
    """Records whose period-averaged spectra obey the linear coupled model exactly."""
    rng = np.random.default_rng(seed)
    lines = np.arange(3, 150)
    w = 2 * np.pi * lines / (n * PERIOD)
    s = 1j * w
    q = rng.normal(size=(len(w), 6)) + 1j * rng.normal(size=(len(w), 6))
    q *= 1e-4 / (1 + w[:, None] / 20)
    spring = (q @ (mass.T)) * (s * s)[:, None] + q @ stiff.T + damping * s[:, None] * q
    zoh = (1 - np.exp(-s * PERIOD)) / (s * PERIOD)
    theta, torque = np.zeros((n, 6)), np.zeros((n, 6))
    for j, t in enumerate(trans):
        phi = q[:, j] + spring[:, j] / (t['stiffness'] + t['spring_damping'] * s)
        r = t['gear_ratio']
        u = (spring[:, j] + r * r * (t['motor_inertia'] * s * s + t['motor_damping'] * s)
             * phi) / (r * zoh)
        for out, spec in ((theta[:, j], r * phi), (torque[:, j], u)):
            full = np.zeros(n // 2 + 1, dtype=complex)
            full[lines] = spec
            out[:] = np.fft.irfft(full, n)
    excitation_start = 7
    pad = np.zeros((excitation_start, 6))
    return {'motor_angles': np.vstack([pad, np.tile(theta, (periods, 1))]),
            'torques': np.vstack([pad, np.tile(torque, (periods, 1))]),
            'samples_per_period': n, 'periods': periods, 'excitation_start': excitation_start,
            'period': PERIOD, 'lines': lines, 'joint_index': excited}


def _robot_matrices():
    from fj_control.core.robot_model import RobotModel
    model = RobotModel()
    q = np.array([0.0, 0.523599, 0.349066, 0.0, 0.698132, 0.0])
    h = 1e-6
    stiff = np.array([(model.gravity(q + h * e) - model.gravity(q - h * e)) / (2 * h)
                      for e in np.eye(6)]).T
    return model.mass_matrix(q), stiff


@pytest.mark.parametrize('axis', [0, 1, 2, 4])
def test_link_row_exact_on_linear_data(axis):
    robot = load_robot()
    trans = [coupled.transmission(j) for j in robot.joints]
    for t in trans:
        t['coulomb_friction'] = 0.0
    mass, stiff = _robot_matrices()
    damping = np.array([j.link_damping for j in robot.joints])
    row = coupled.fit_link_row(_synthetic(mass, stiff, damping, trans, excited=axis), trans)
    np.testing.assert_allclose(row.mass_row, mass[axis], rtol=1e-6, atol=1e-6 * mass[axis, axis])
    np.testing.assert_allclose(row.stiffness_row, stiff[axis], rtol=1e-5,
                               atol=1e-5 * np.abs(stiff).max())
    assert row.link_damping == pytest.approx(damping[axis], rel=1e-5)
    assert row.rms_misfit < 1e-8


def test_link_row_needs_the_all_axis_channels():
    with pytest.raises(coupled.CoupledFitError, match='motor_angles'):
        coupled.fit_link_row({'joint_index': 0}, [])


@pytest.mark.timeout(900)
def test_multi_input_fit_finds_m_ii_on_the_coupled_plant():
    """Axis 2 at pose iii of the coupled six-axis plant (gravity, 20-bit encoders, no
    Coulomb friction): the one-axis fit reads J_L 25 % low, the multi-input fit finds the
    model's M_22(q) and the axis's own K and J_m (the other axes' transmissions known)."""
    import dataclasses

    from fj_control.identify import analysis
    from fj_control.identify.experiment import Run, Settings
    from fj_control.identify.pose import _model, config_at_pose, hold_offset, model_inertia
    from fj_plant_sim.coupled_plant import CoupledRobotPlant
    true = load_robot(Path(__file__).resolve().parents[1] / 'config' / 'examples'
                      / 'true_robot.yaml')
    joints = [dataclasses.replace(j, coulomb_friction=0.0) for j in true.joints]
    pose = np.array([0.0, 0.523599, 0.349066, 0.0, 0.698132, 0.0])
    plant = CoupledRobotPlant(joints, _model(), PERIOD, 4, True, gravity=True)
    plant.reset(pose, preload=True)
    config = config_at_pose(load_robot(), pose)
    run = Run(config.joints, Settings(joint='axis2', periods=3, friction_speeds=()),
              offset=hold_offset(config, pose))
    run.prepare(PERIOD)
    while not run.done:
        plant.step(run.step(plant.measured_motor_angle))
    data = run.arrays()
    ident = analysis.identify(data, config.joints[1])
    m22 = model_inertia(true, pose, 'axis2')
    assert ident.values['link_inertia'] < 0.85 * m22          # the one-axis fit's bias
    row, own = coupled.from_run(data, ident, joints, band_factor=1.5)
    assert row.link_inertia == pytest.approx(m22, rel=0.01)
    lo, hi = row.link_inertia_ci95
    assert hi - lo < 0.02 * m22
    assert own['stiffness'] == pytest.approx(joints[1].stiffness, rel=0.01)
    assert own['motor_inertia'] == pytest.approx(joints[1].motor_inertia, rel=0.01)
    mass = _model().mass_matrix(pose)
    assert row.mass_row[2] == pytest.approx(mass[1, 2], rel=0.05)   # M_23 too
