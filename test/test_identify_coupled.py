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


# ------------------------------------------------ hold drift and the identified.yaml write ---

def test_hold_drift_schedule_mirrors_period_to_period():
    """The held axes' reference speed: +v then -v over each period, period p + 1 the mirror
    of p, back at the start after every period, the travel v T / 2 either way."""
    from fj_control.identify.experiment import Run, Settings, drift_excursion
    robot = load_robot()
    settings = Settings(joint='axis2', periods=3, hold_drift=5.0, friction_speeds=())
    run = Run(robot.joints, settings)
    run.prepare(PERIOD)
    n, start = run.excitation.n, run.excitation_start
    v = run.schedule_held
    assert np.all(v[:, 1] == 0.0)                       # the excited axis does not drift
    assert np.all(v[:start] == 0.0) and np.all(v[start + 3 * n:] == 0.0)
    blocks = v[start:start + 3 * n].reshape(3, n, 6)
    np.testing.assert_array_equal(blocks[1], -blocks[0])
    np.testing.assert_array_equal(blocks[2], blocks[0])
    travel = np.cumsum(v[:, 2]) * PERIOD
    assert np.max(np.abs(travel)) == pytest.approx(5.0 * settings.period_s / 2, rel=1e-9)
    assert np.abs(travel[start + n - 1]) < 1e-9            # back at the start each period
    assert drift_excursion(settings, robot.joints[2]) == pytest.approx(
        5.0 * 2.0 / 2 / robot.joints[2].gear_ratio)


def test_hold_drift_beyond_the_excursion_is_refused():
    from fj_control.identify.experiment import RefusedError, Run, Settings
    robot = load_robot()
    # axis 6 (r = 100): 25 rad/s over a 2 s period travels 0.25 rad > 0.1 rad
    run = Run(robot.joints, Settings(joint='axis2', hold_drift=25.0))
    with pytest.raises(RefusedError, match='axis6: hold drift travel 0.25 rad'):
        run.prepare(PERIOD)
    with pytest.raises(ValueError, match='hold_drift'):
        Settings(joint='axis2', hold_drift=-1.0)



def test_held_axis_at_a_position_limit_does_not_drift():
    """Pose i has axis 5 at its limit (2.18166 rad): it is held still, the others drift."""
    from fj_control.identify.experiment import Run, Settings
    robot = load_robot()
    run = Run(robot.joints, Settings(joint='axis2', hold_drift=5.0, friction_speeds=()))
    run.prepare(PERIOD)
    assert np.any(run.schedule_held[:, 4])
    pose = np.array([0.0, -0.785398, 0.174533, 0.0, 2.181662, 0.0])
    run.step(pose * np.array([j.gear_ratio for j in robot.joints]))
    assert run.drift_skipped == ['axis5'] and not run.aborted
    assert not np.any(run.schedule_held[:, 4]) and np.any(run.schedule_held[:, 2])

def _row(m, half, index=1):
    mass = np.zeros(6)
    mass[index] = m
    ci = np.zeros(6)
    ci[index] = half
    return coupled.LinkRow(index, mass, ci, np.zeros(6), np.zeros(6), 0.0, 0.0, 0.0)


def test_nominal_inertia_is_the_weighted_least_squares_of_the_ratio_line():
    # M_ii(q) = J rho(q) exactly: J back; with one pose off, the weights decide
    rho = [0.87, 1.0, 1.53]
    rows = [_row(700.0 * r, 7.0) for r in rho]
    j, half = coupled.nominal_inertia(rows, rho)
    assert j == pytest.approx(700.0, rel=1e-12)
    assert half == pytest.approx(7.0 / np.sqrt(sum(r * r for r in rho)), rel=1e-12)
    rows = [_row(700.0 * 0.87, 1.0), _row(800.0, 1e3), _row(700.0 * 1.53, 1.0)]
    j, _ = coupled.nominal_inertia(rows, rho)
    expected = (1 / 1e6 * 800.0 + 700.0 * (0.87 ** 2 + 1.53 ** 2)) / (
        1 / 1e6 + 0.87 ** 2 + 1.53 ** 2)
    assert j == pytest.approx(expected, rel=1e-12)


def test_multi_input_result_goes_to_identified_yaml_and_back(tmp_path):
    """cli.write_multi_input: identified.yaml (nominal link_inertia from the poses, the
    fitted J_m, K, D_s) read back and applied; a wide interval writes none."""
    from types import SimpleNamespace

    from fj_control.identify import cli, output
    from fj_control.identify.pose import _model
    poses = [np.array([0.0, -0.785398, 0.174533, 0.0, 2.181662, 0.0]),
             np.array([0.0, 0.523599, 0.349066, 0.0, 0.698132, 0.0])]
    rho = [float(_model().inertia_ratio(p)[1]) for p in poses]
    own = [dict(motor_inertia=0.0088, stiffness=3.0e6, spring_damping=6000.0),
           dict(motor_inertia=0.0090, stiffness=3.2e6, spring_damping=6200.0)]
    idents = [(p, SimpleNamespace(pose=f'pose{k}', coupled=_row(760.0 * r, 10.0),
                                  coupled_own=o, values={'coulomb_friction': 0.5 + 0.1 * k}))
              for k, (p, r, o) in enumerate(zip(poses, rho, own))]
    rows = []
    assert cli.write_multi_input(tmp_path, 'axis2', idents, rows)
    back = output.read_identified(tmp_path / 'identified.yaml')
    assert set(back) == {'axis2'}
    assert back['axis2'] == pytest.approx(dict(link_inertia=760.0, motor_inertia=0.0089,
                                               stiffness=3.1e6, spring_damping=6100.0),
                                          rel=1e-9)
    robot = output.apply_identified(load_robot(), back)
    assert robot.joints[1].link_inertia == pytest.approx(760.0)
    assert [r['pose'] for r in rows if r['parameter'] == 'link_inertia'] == [
        'pose0 multi-input', 'pose1 multi-input']
    # one pose's interval +-20 %: nothing written, the old file removed
    idents[1][1].coupled = _row(760.0 * rho[1], 0.2 * 760.0 * rho[1])
    assert not cli.write_multi_input(tmp_path, 'axis2', idents, [])
    assert not (tmp_path / 'identified.yaml').exists()


def _coupled_run(true, pose, settings):
    from fj_control.identify.experiment import Run
    from fj_control.identify.pose import _model, config_at_pose, hold_offset
    from fj_plant_sim.coupled_plant import CoupledRobotPlant
    plant = CoupledRobotPlant(true.joints, _model(), PERIOD, 4, True, gravity=True)
    plant.reset(pose, preload=True)
    config = config_at_pose(load_robot(), pose)
    run = Run(config.joints, settings, offset=hold_offset(config, pose))
    run.prepare(PERIOD)
    while not run.done:
        plant.step(run.step(plant.measured_motor_angle))
    return run.arrays(), config


@pytest.mark.timeout(900)
def test_hold_drift_takes_coulomb_friction_out_of_the_multi_input_fit():
    """Axis 2 at pose iii of the coupled plant with Coulomb friction (the example true robot:
    0.5 N m on axes 1-3, 0.16, 0.16, 0.08 on 4-6), the other axes' transmissions known: held
    still, their motors stick (about half the ticks) and the friction taken out as F_c sign(w) is wrong
    there, and the fit of the axis's own J_m, K, D_s turns that error into M_22 6 % low;
    with the mirrored hold drift (5 rad/s) within 2 %. With the excited axis's
    transmission given as well, within 2 % with or without the drift."""
    from fj_control.identify import analysis
    from fj_control.identify.experiment import Settings
    from fj_control.identify.pose import model_inertia
    true = load_robot(Path(__file__).resolve().parents[1] / 'config' / 'examples'
                      / 'true_robot.yaml')
    pose = np.array([0.0, 0.523599, 0.349066, 0.0, 0.698132, 0.0])
    m22 = model_inertia(true, pose, 'axis2')
    ratios = {}
    for drift in (0.0, 5.0):
        data, config = _coupled_run(true, pose, Settings(joint='axis2', periods=3,
                                                         friction_speeds=(0.01, 0.025),
                                                         hold_drift=drift))
        ident = analysis.identify(data, config.joints[1])
        row, _ = coupled.from_run(data, ident, true.joints)
        ratios[drift] = row.link_inertia / m22
        # the excited axis's transmission given too (no own fit): within 2 % either way
        given, own = coupled.from_run(data, ident, true.joints, fit_own=False)
        assert given.link_inertia == pytest.approx(m22, rel=0.02)
        assert own['stiffness'] == true.joints[1].stiffness
        if drift == 0.0:   # the held axis 3 sticks
            steps = np.diff(data['motor_angles'][data['phase'] == 1][:, 2])
            assert np.mean(steps == 0) > 0.3
    assert ratios[0.0] < 0.95
    assert ratios[5.0] == pytest.approx(1.0, abs=0.02)
