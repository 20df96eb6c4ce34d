"""fj_control.identify: excitation, closed-loop FRF, two-inertia fit, friction, limits, outputs."""
import dataclasses
import math

import numpy as np
import pytest

from fj_control.core.model import plant_matrices, zoh
from fj_control.core.params import ParameterError, load_robot
from fj_control.identify import analysis, excitation, experiment, fit, frf, offline, output

ROBOT = load_robot()
AXIS1 = ROBOT.joints[0]
T = 1e-3


def true_axis1(**extra):
    j = AXIS1
    return dataclasses.replace(
        j, stiffness=0.75 * j.stiffness, link_inertia=1.35 * j.link_inertia,
        motor_inertia=1.1 * j.motor_inertia, spring_damping=2 * j.spring_damping,
        motor_damping=2 * j.motor_damping, link_damping=2 * j.link_damping, **extra)


def values_of(j):
    return dict(motor_inertia=j.motor_inertia, link_inertia=j.link_inertia,
                stiffness=j.stiffness, spring_damping=j.spring_damping,
                motor_damping=j.motor_damping, link_damping=j.link_damping,
                transport_delay_s=0.0)


# --------------------------------------------------------------- excitation ---

def test_multisine_flat_lines_and_schroeder_crest_factor():
    e = excitation.multisine(2000, T, (1.0, 60.0), 10.0)
    assert e.lines[0] == 2 and e.lines[-1] == 120          # f0 = 0.5 Hz
    spec = np.abs(e.spectrum())
    on = spec[e.lines]
    assert np.ptp(on) / on.mean() < 1e-12                  # flat
    off = np.delete(spec, e.lines)
    assert off.max() < 1e-9 * on.mean()                    # nothing between the lines
    assert e.peak == pytest.approx(10.0)
    assert e.crest_factor < 2.0                             # Schroeder: ~1.7-1.8
    rng = np.random.default_rng(0)
    random_phase = np.fft.irfft(np.where(np.isin(np.arange(1001), e.lines),
                                         np.exp(2j * np.pi * rng.random(1001)), 0), 2000)
    crest_random = np.abs(random_phase).max() / np.sqrt(np.mean(random_phase ** 2))
    assert crest_random > e.crest_factor


def test_prbs_and_chirp():
    p = excitation.prbs(7, 3, T, 2.0)
    assert p.n == 127 * 3 and set(np.unique(p.samples)) == {-2.0, 2.0}
    c = excitation.chirp(1000, T, (2.0, 50.0), 1.0)
    assert c.n == 1000 and c.peak <= 1.0 + 1e-12
    assert c.samples[0] == pytest.approx(0.0, abs=1e-12)    # tapered: periodic without a step
    m = excitation.make('prbs', 2000, T, (1.0, 40.0), 1.0)
    assert m.n <= 2000


@pytest.mark.parametrize('band', [(0.0, 10.0), (10.0, 5.0), (1.0, 600.0)])
def test_bad_band_is_refused(band):
    with pytest.raises(excitation.ExcitationError, match='band'):
        excitation.multisine(1000, T, band, 1.0)


# ---------------------------------------------------------------------- FRF ---

def _closed_loop_record(joint, e, periods, kp, kd, noise=0.0, seed=0):
    """The exact ZOH plant in a PD loop; y has white noise of ``noise`` rad."""
    phi, gam = zoh(*plant_matrices(joint), T)
    rng = np.random.default_rng(seed)
    r = np.tile(e.samples, periods)
    x = np.zeros(4)
    y_prev = 0.0
    u_rec, y_rec = np.empty(len(r)), np.empty(len(r))
    for k in range(len(r)):
        y = x[0] + noise * rng.standard_normal()
        u = -kp * y - kd * (y - y_prev) / T + r[k]
        u_rec[k], y_rec[k] = u, y
        x = phi @ x + gam[:, 0] * u
        y_prev = y
    return u_rec, y_rec, r, phi, gam


def test_frf_instrument_exact_on_known_linear_system():
    """Noise free, periodic: the estimate is the discrete system's response, to rounding."""
    e = excitation.multisine(1000, T, (2.0, 80.0), 5.0)
    kp, kd = 2.0, 0.3
    u, y, r, phi, gam = _closed_loop_record(AXIS1, e, 12, kp, kd)
    m = frf.estimate(u, y, r, e.n, e.lines, T, skip=8)
    z = np.exp(2j * np.pi * m.frequency * T)
    exact = np.array([np.linalg.solve(zk * np.eye(4) - phi, gam)[0, 0] for zk in z])
    assert np.max(np.abs(m.response / exact - 1)) < 1e-6
    assert m.periods == 4 and np.all(m.coherence > 1 - 1e-9)


def test_frf_instrument_unbiased_where_h1_is_biased():
    """With output noise in closed loop, S_yu/S_uu is pulled towards -1/C; S_yr/S_ur is not."""
    e = excitation.multisine(500, T, (2.0, 80.0), 0.4)
    kp, kd = 2.0, 0.3
    u, y, r, phi, gam = _closed_loop_record(AXIS1, e, 76, kp, kd, noise=2e-3, seed=3)
    m = frf.estimate(u, y, r, e.n, e.lines, T, skip=16)
    z = np.exp(2j * np.pi * m.frequency * T)
    exact = np.array([np.linalg.solve(zk * np.eye(4) - phi, gam)[0, 0] for zk in z])
    normalised = np.abs(m.response - exact) / m.sigma
    assert np.mean(normalised ** 2) < 2.0          # errors as large as the stated sigma
    uk = frf.period_spectra(u, e.n, 16)[:, e.lines]
    yk = frf.period_spectra(y, e.n, 16)[:, e.lines]
    h1 = np.mean(yk * np.conj(uk), 0) / np.mean(np.abs(uk) ** 2, 0)
    h1_normalised = np.abs(h1 - exact) / m.sigma
    assert np.mean(h1_normalised ** 2) > 3 * np.mean(normalised ** 2)
    # and the bias points towards -1/C (the feedback's inverse) where the noise dominates
    z = np.exp(2j * np.pi * m.frequency * T)
    towards = np.real(np.conj(h1 - exact) * (-1 / (kp + kd * (1 - 1 / z) / T) - exact))
    assert np.mean(towards > 0) > 0.8
    assert m.coherence.min() < 0.99 and np.all(m.coherence_low <= m.coherence)


def test_frf_needs_two_periods():
    with pytest.raises(frf.FrfError, match='2 periods'):
        frf.estimate(np.zeros(1500), np.zeros(1500), np.zeros(1500), 1000, np.array([2, 3]), T)


# ---------------------------------------------------------------------- fit ---

def test_closed_form_response_matches_state_space():
    f = np.linspace(0.5, 80, 300)
    a, b = plant_matrices(AXIS1)
    ss = np.array([np.linalg.solve(2j * np.pi * fk * np.eye(4) - a, b)[0, 0] for fk in f])
    g = fit.two_inertia_response(values_of(AXIS1), AXIS1.gear_ratio, f)
    assert np.max(np.abs(g / ss - 1)) < 1e-10
    fa, fr = fit.resonances(values_of(AXIS1), AXIS1.gear_ratio)
    assert 2 * math.pi * fa == pytest.approx(AXIS1.anti_resonance)
    assert 2 * math.pi * fr == pytest.approx(AXIS1.resonance)


def test_fit_on_noisy_synthetic_frf_recovers_within_intervals():
    truth = dict(values_of(true_axis1()), transport_delay_s=3e-4)
    f = np.arange(2, 121) * 0.5
    g = fit.two_inertia_response(truth, AXIS1.gear_ratio, f, T)
    inside = {name: 0 for name in ('stiffness', 'link_inertia', 'motor_inertia')}
    seeds = range(20)
    for seed in seeds:
        rng = np.random.default_rng(seed)
        sigma = 0.03 * np.abs(g)
        noisy = g + sigma / np.sqrt(2) * (rng.standard_normal(len(f))
                                         + 1j * rng.standard_normal(len(f)))
        ones = np.ones(len(f))
        m = frf.Frf(f, noisy, sigma, 0.99 * ones, 0.98 * ones, ones, 10)
        result = fit.fit_two_inertia(m, AXIS1.gear_ratio, T, values_of(AXIS1))
        assert result.chi2_per_dof == pytest.approx(1.0, abs=0.35)
        for name in inside:
            lo, hi = result.ci95[name]
            inside[name] += lo <= truth[name] <= hi
            assert result.values[name] == pytest.approx(truth[name], rel=0.03)
        fa, fr = fit.resonances(truth, AXIS1.gear_ratio)
        assert result.values['resonance_hz'] == pytest.approx(fr, rel=0.01)
        assert result.values['antiresonance_hz'] == pytest.approx(fa, rel=0.01)
        assert result.values['transport_delay_s'] == pytest.approx(3e-4, abs=1e-4)
    for name, count in inside.items():      # 95 % intervals: 19 of 20 expected
        assert count >= 16, (name, count)


def test_fit_refuses_a_band_without_the_antiresonance():
    f = np.arange(30, 121) * 0.5            # 15..60 Hz: the anti-resonance (8 Hz) is below
    g = fit.two_inertia_response(values_of(AXIS1), AXIS1.gear_ratio, f, T)
    ones = np.ones(len(f))
    m = frf.Frf(f, g, 0.01 * np.abs(g), ones, ones, ones, 5)
    with pytest.raises(fit.FitError, match='anti-resonance'):
        fit.fit_two_inertia(m, AXIS1.gear_ratio, T, values_of(AXIS1))


def test_friction_from_segments_exact():
    w = np.array([4.0, -4.0, 10.0, -10.0])
    tau = 0.5 * np.sign(w) + 0.02 * w
    result = fit.friction_from_segments(w, tau, np.full(4, 1e-3))
    assert result.coulomb == pytest.approx(0.5) and result.viscous == pytest.approx(0.02)
    assert result.coulomb_ci95[0] < 0.5 < result.coulomb_ci95[1]
    with pytest.raises(fit.FitError, match='both directions'):
        fit.friction_from_segments(np.abs(w), tau)


# ------------------------------------------------------ pre-check and aborts ---

def test_precheck_refuses_a_torque_beyond_the_limit():
    run = experiment.Run(ROBOT.joints, experiment.Settings(joint='axis1', amplitude=200.0))
    with pytest.raises(experiment.RefusedError, match='peak torque .* lower the amplitude'):
        run.prepare(T)


def test_precheck_refuses_an_excursion():
    s = experiment.Settings(joint='axis1', max_excursion=0.01)
    with pytest.raises(experiment.RefusedError, match='excursion'):
        experiment.Run(ROBOT.joints, s).prepare(T)


def test_prediction_bounds_the_measured_peaks():
    """The pre-check's steady-state peaks at the config corners cover the true plant's."""
    run = offline.run_offline([true_axis1()], [AXIS1], experiment.Settings(
        joint='axis1', periods=3, period_s=1.0, friction_speeds=(0.01,)))
    data = run.arrays()
    excited = data['phase'] == 1
    assert np.max(np.abs(data['torque'][excited])) <= run.prediction.torque * 1.1
    q = data['motor_angle'][excited] / AXIS1.gear_ratio
    assert np.ptp(q) / 2 <= run.prediction.link_angle * 1.5


def _aborting_run(fault):
    settings = experiment.Settings(joint='axis1', periods=3, period_s=1.0,
                                   friction_speeds=(0.01,))
    return offline.run_offline([true_axis1(coulomb_friction=0.5)], [AXIS1], settings,
                               fault=fault)


def test_abort_on_encoder_loss_stops_excitation_and_holds():
    at = 1500
    run = _aborting_run(lambda k, a: a * np.nan if k == at else a)
    assert 'encoder lost' in run.abort_reason
    data = run.arrays()
    assert np.all(data['excitation'][at:] == 0.0)
    assert np.all(np.isfinite(data['torque'])) and np.max(np.abs(data['torque'])) <= 75.0
    # held: the axis stays near where it was when the encoder came back
    q = data['motor_angle'][-500:] / AXIS1.gear_ratio
    assert np.ptp(q) < 1e-3
    with pytest.raises(fit.FitError, match='aborted'):
        analysis.identify(data, AXIS1)


def test_abort_on_excursion():
    run = _aborting_run(lambda k, a: a + (200 * 0.2 if k >= 2000 else 0.0))
    assert 'excursion' in run.abort_reason
    assert np.all(run.arrays()['excitation'][2000:] == 0.0)


def test_refused_start_next_to_a_position_limit():
    settings = experiment.Settings(joint='axis1', periods=3, period_s=1.0,
                                   friction_speeds=(0.01,))
    run = experiment.Run([AXIS1], settings)
    run.prepare(T)
    tau = run.step(np.array([AXIS1.gear_ratio * (AXIS1.position_limits[1] - 0.01)]))
    assert 'refused: start angle' in run.abort_reason and tau[0] == 0.0


# ---------------------------------------------------------------- end to end ---

def test_offline_identification_of_the_true_robot():
    """Direct (no ROS) run on the example true robot: the done-when accuracy."""
    true = load_robot(output.Path(__file__).parents[1] / 'config/examples/true_robot.yaml')
    run = offline.run_offline_robot(true, ROBOT, experiment.Settings(joint='axis1', periods=4))
    ident = analysis.identify(run.arrays(), AXIS1)
    assert ident.accepted, ident.refusals
    t = output.joint_truth(true.joints[0])
    for name, tol in (('stiffness', 0.03), ('link_inertia', 0.03), ('motor_inertia', 0.05),
                      ('resonance_hz', 0.01), ('antiresonance_hz', 0.01),
                      ('coulomb_friction', 0.1)):
        assert ident.values[name] == pytest.approx(t[name], rel=tol), name


@pytest.fixture(scope='module')
def short_record():
    run = offline.run_offline([true_axis1(coulomb_friction=0.5)], [AXIS1], experiment.Settings(
        joint='axis1', periods=3, period_s=1.0, friction_speeds=(0.01,)))
    return run.arrays()


def test_noisy_record_is_refused_with_a_reason(short_record):
    """Encoder noise of 0.3 rad (motor): low coherence, wide intervals -> no identified.yaml."""
    data = dict(short_record)
    rng = np.random.default_rng(5)
    data["motor_angle"] = data["motor_angle"] + 0.3 * rng.standard_normal(
        len(data['motor_angle']))
    ident = analysis.identify(data, AXIS1)
    assert not ident.accepted
    assert any('coherence' in r or 'interval' in r for r in ident.refusals), ident.refusals
    assert all(('raise the amplitude' in r) or ('narrow the band' in r) or ('band' in r)
               for r in ident.refusals)


def test_clean_short_record_is_accepted(short_record):
    ident = analysis.identify(short_record, AXIS1)
    assert ident.accepted, ident.refusals


def test_no_response_raises_with_a_reason():
    poor = dataclasses.replace(true_axis1(), encoder_bits=10)
    run = offline.run_offline([poor], [AXIS1], experiment.Settings(
        joint='axis1', periods=3, period_s=1.0, amplitude=0.2, friction_speeds=(0.01,)))
    with pytest.raises(fit.FitError, match='raise the amplitude'):
        analysis.identify(run.arrays(), AXIS1)


# ------------------------------------------------------------------- outputs ---

def test_identified_yaml_round_trip(tmp_path):
    values = {'motor_inertia': 0.0091, 'link_inertia': 1340.5, 'stiffness': 1.9e6,
              'coulomb_friction': 0.45}
    path = tmp_path / 'identified.yaml'
    output.write_identified(path, {'axis1': values})
    assert output.read_identified(path) == {'axis1': values}
    robot = output.apply_identified(ROBOT, output.read_identified(path))
    assert robot.joints[0].link_inertia == 1340.5 and robot.joints[1] == ROBOT.joints[1]
    # the same file loads as a --params-file overlay of the ROS parameters
    import yaml
    doc = yaml.safe_load(path.read_text())
    assert doc['/**']['ros__parameters']['axis1']['stiffness'] == 1.9e6
    with pytest.raises(ParameterError, match='not identified'):
        output.write_identified(path, {'axis1': {'gear_ratio': 100.0}})
    with pytest.raises(ParameterError, match='not in the robot'):
        output.apply_identified(ROBOT, {'axis9': values})


def test_csv_columns(tmp_path):
    rows = output.csv_rows('axis1', '', {'stiffness': 2.0e6, 'resonance_hz': 13.0},
                           {'stiffness': (1.9e6, 2.1e6), 'resonance_hz': (12.9, 13.1)})
    path = tmp_path / 'identification.csv'
    output.write_csv(path, rows)
    lines = path.read_text().splitlines()
    assert lines[0] == 'joint,pose,parameter,value,ci95_low,ci95_high,unit'
    assert lines[1].startswith('axis1,,stiffness,2000000,1900000,2100000,N m/rad')


def test_coherence_weights_recover_the_parameters():
    truth = values_of(true_axis1())
    f = np.arange(2, 121) * 0.5
    g = fit.two_inertia_response(truth, AXIS1.gear_ratio, f, T)
    rng = np.random.default_rng(11)
    gamma2 = np.full(len(f), 0.995)
    sigma = np.abs(g) * np.sqrt((1 - gamma2) / (2 * 10 * gamma2))
    noisy = g + sigma / np.sqrt(2) * (rng.standard_normal(len(f))
                                     + 1j * rng.standard_normal(len(f)))
    m = frf.Frf(f, noisy, np.full(len(f), np.nan), gamma2, gamma2, gamma2, 10)
    result = fit.fit_two_inertia(m, AXIS1.gear_ratio, T, values_of(AXIS1), weights='coherence')
    for name in ('stiffness', 'link_inertia', 'motor_inertia'):
        assert result.values[name] == pytest.approx(truth[name], rel=0.01)
    with pytest.raises(fit.FitError, match='weights'):
        fit.fit_two_inertia(m, AXIS1.gear_ratio, T, values_of(AXIS1), weights='h1')


@pytest.mark.parametrize('kind, tol', [('chirp', 0.03), ('prbs', 0.10)])
def test_chirp_and_prbs_runs_identify(kind, tol):
    """Three 1 s periods: chirp as accurate as the multisine, PRBS (762-sample period,
    binary levels) within 10 %."""
    run = offline.run_offline([true_axis1(coulomb_friction=0.5)], [AXIS1], experiment.Settings(
        joint='axis1', kind=kind, periods=3, period_s=1.0, friction_speeds=(0.01,)))
    ident = analysis.identify(run.arrays(), AXIS1)
    truth = output.joint_truth(true_axis1())
    assert ident.accepted, ident.refusals
    for name in ('stiffness', 'link_inertia', 'motor_inertia'):
        assert ident.values[name] == pytest.approx(truth[name], rel=tol), name
