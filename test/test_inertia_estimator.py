"""The online load-inertia estimate (fj_control/core/inertia_estimator.py): RLS with
forgetting, projection, excitation gate, bounded rate; the observer-lag filter; the design
table; the estimate in the loop on the sec. 4.1 move."""
import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from fj_control.core import inertia_estimator as ie
from fj_control.core.joint_controller import JointController, design_joint
from fj_control.core.model import observer_matrices, zoh
from fj_control.core.params import load_robot
from fj_control.core.reference import jerk_limited
from fj_plant_sim.joint_plant import JointPlant

ROBOT = load_robot()
JOINT = ROBOT.joints[0]
TRACKING = ROBOT.controller.tracking()
PERIOD = ROBOT.controller.period
BOUNDS = np.array([[0.2, 2.0]]) * JOINT.link_inertia


def move():
    """The sec. 4.1 move: 0 -> -10 deg at 5 rad/s^2, jerk 200 rad/s^3, 0.5 s hold."""
    return jerk_limited(0.0, math.radians(-10.0), JOINT.max_velocity, JOINT.max_acceleration,
                        200.0, PERIOD, hold=0.5)


def test_rls_converges_to_known_inertia_and_friction():
    """y = J a + r F sign(w) + noise (sigma 2 N m) on the move's reference: within 0.5 %."""
    ref, rng = move(), np.random.default_rng(1)
    true_j, true_f, r = 1200.0, 0.3, JOINT.gear_ratio
    rls = ie.InertiaRLS([1000.0], BOUNDS)
    for a, w in zip(ref.acceleration, ref.velocity):
        phi = np.array([[a, r * np.sign(w)]])
        y = phi @ [true_j, true_f] + rng.normal(0.0, 2.0, 1)
        rls.update(y, phi, [abs(a) >= 0.5])
    assert abs(rls.inertia[0] / true_j - 1.0) < 0.005
    assert abs(rls.friction[0] - true_f) < 0.05
    assert rls.updates[0] > 300


@settings(max_examples=60, deadline=None)
@given(true_j=st.floats(1.0, 1e5), scale=st.floats(1e-3, 1e3), seed=st.integers(0, 2 ** 16))
def test_rls_never_leaves_the_range(true_j, scale, seed):
    """Any true inertia, regressor scale and noise: the estimate stays in the range, finite,
    and the covariance symmetric positive semidefinite with its trace bounded."""
    rng = np.random.default_rng(seed)
    rls = ie.InertiaRLS([1000.0], BOUNDS)
    for _ in range(200):
        phi = rng.normal(0.0, scale, (1, 2))
        y = phi @ [true_j, 0.3] + rng.normal(0.0, scale * 50, 1)
        j = rls.update(y, phi, [True])
        assert BOUNDS[0, 0] <= j[0] <= BOUNDS[0, 1]
        assert 0.0 <= rls.friction[0] <= rls.params.max_friction
    assert np.isfinite(rls.cov).all()
    assert np.allclose(rls.cov, np.swapaxes(rls.cov, 1, 2))
    assert np.linalg.eigvalsh(rls.cov[0]).min() >= -1e-9 * np.trace(rls.cov[0])
    assert np.trace(rls.cov[0]) <= np.trace(rls.p0[0]) * (1 + 1e-12)


def test_rls_zero_and_bad_excitation_change_nothing():
    """Gated, zero or non-finite regressors: theta and P unchanged to the bit, no NaN."""
    rls = ie.InertiaRLS([1000.0, 500.0], np.vstack([BOUNDS, BOUNDS]))
    theta, cov = rls.theta.copy(), rls.cov.copy()
    for phi, y, gate in ((np.zeros((2, 2)), np.zeros(2), [False, False]),
                         (np.full((2, 2), np.nan), np.ones(2), [True, True]),
                         (np.ones((2, 2)), np.array([np.inf, np.nan]), [True, True])):
        rls.update(y, phi, gate)
    assert np.array_equal(rls.theta, theta) and np.array_equal(rls.cov, cov)
    # zero regressor but gate open: the update is a no-op on theta, P only forgets
    rls.update(np.zeros(2), np.zeros((2, 2)), [True, True])
    assert np.array_equal(rls.theta, theta) and np.isfinite(rls.cov).all()


def test_bad_parameters_are_refused():
    with pytest.raises(ValueError):
        ie.EstimatorParams(forgetting=1.5)
    with pytest.raises(ValueError):
        ie.EstimatorParams(rate=0.0)
    with pytest.raises(ValueError):
        ie.InertiaRLS([1000.0], [[2000.0, 200.0]])
    with pytest.raises(ValueError):
        ie.InertiaRLS([-1.0], BOUNDS)


def test_rate_limit():
    used = ie.rate_limited(np.array([1000.0, 1000.0]), np.array([2000.0, 999.0]), 4.0, 1e-3)
    assert used[0] == pytest.approx(1004.0) and used[1] == 999.0


def test_design_table_interpolates_the_exact_design():
    """At a grid point the stored design is the exact one; half-way between points the
    interpolated gains are within 0.1 % of the exact design there."""
    table = ie.design_table(JOINT, TRACKING)
    exact = design_joint(JOINT.at_inertia(float(table.ratios[10])), TRACKING, disturbance=True)
    phi, gamma, gain, feedback = table.at(np.array([table.ratios[10]]))
    assert np.allclose(feedback[0], exact.feedback, rtol=1e-12)
    assert np.allclose(phi[0], exact.phi, rtol=1e-12, atol=0)
    mid = float(np.sqrt(table.ratios[20] * table.ratios[21]))
    exact = design_joint(JOINT.at_inertia(mid), TRACKING, disturbance=True)
    phi, gamma, gain, feedback = table.at(np.array([mid]))
    assert np.max(np.abs(feedback[0] / exact.feedback - 1.0)) < 1e-3
    assert np.max(np.abs(gain[0] - exact.observer_gain) / np.abs(exact.observer_gain)) < 1e-3


def _adaptive(assumed_ratio: float = 1.0, params: ie.EstimatorParams = ie.EstimatorParams()):
    design = design_joint(JOINT.at_inertia(assumed_ratio), TRACKING, disturbance=True)
    ctrl = JointController([design], [1.0], [0.0], [1.0], kernel='numpy')
    return ie.wrap_adaptive(ctrl, [True], [JOINT], TRACKING, params=params)


def test_shadow_filter_reproduces_the_observer_lag_exactly():
    """On the observer's own model with an extra motor torque ``d = c a_d(t)`` the
    disturbance estimate is exactly ``c G[a_d]`` (the error dynamics do not depend on the
    control): the regressor the estimate uses is the observer's lag, to 1e-9 relative."""
    adaptive = _adaptive(params=ie.EstimatorParams(min_acceleration=1e9))   # gate shut
    a, b, _ = observer_matrices(JOINT, disturbance=False)
    phi, gamma = zoh(a, b, PERIOD)
    ref, c = move(), -1.3     # N m per rad/s^2
    x = np.zeros(4)
    estimates, filtered = [], []
    for i in range(len(ref.t)):
        tau = adaptive.step(np.array([x[0]]), ref.position[i], ref.velocity[i],
                            ref.acceleration[i], ref.jerk[i])
        estimates.append(adaptive.x_hat[0, 4])
        filtered.append(adaptive.regressor[0, 0])
        x = phi @ x + gamma[:, 0] * (tau[0] + c * ref.acceleration[i])
    estimates, filtered = np.array(estimates), np.array(filtered)
    # the estimate at tick i is of the disturbance over [i, i+1] (of the input of tick i)
    assert np.max(np.abs(estimates - c * filtered)) < 1e-9 * abs(c) * 5.0
    assert np.max(np.abs(estimates - c * ref.acceleration)) > 0.5      # and a real lag


@pytest.mark.parametrize('error', [-0.2, 0.2])
def test_estimate_in_the_loop_converges(error):
    """The sec. 4.1 move on the plant (friction, encoder quantisation) with the true inertia
    20 % off: the estimate ends within 3 % of the truth, inside the range, rate bounded."""
    adaptive = _adaptive()
    plant = JointPlant([JOINT.scaled(1.0 + error)], PERIOD)
    ref = move()
    used = [adaptive.inertia_estimate[0]]
    for i in range(len(ref.t)):
        tau = adaptive.step(plant.measured_motor_angle, ref.position[i], ref.velocity[i],
                            ref.acceleration[i], ref.jerk[i])
        assert np.all(np.isfinite(tau)) and abs(tau[0]) <= JOINT.torque_limit
        plant.step(tau)
        used.append(adaptive.inertia_estimate[0])
    used = np.array(used)
    truth = JOINT.link_inertia * (1.0 + error)
    assert abs(used[-1] / truth - 1.0) < 0.03
    assert np.all(np.abs(np.diff(used)) <= adaptive.params.rate * used[:-1] * PERIOD * (1 + 1e-12))
    assert adaptive.switches[0] > 10
    assert adaptive.ctrl.inertia[0] == pytest.approx(used[-1], rel=adaptive.params.quantum)


def test_inactive_joints_are_untouched():
    designs = [design_joint(JOINT, TRACKING, disturbance=True)] * 2
    ctrl = JointController(designs, [1.0, 1.0], [0.0, 0.0], [1.0, 1.0], kernel='numpy')
    twin = JointController(designs, [1.0, 1.0], [0.0, 0.0], [1.0, 1.0], kernel='numpy')
    adaptive = ie.wrap_adaptive(ctrl, [False, True], [JOINT, JOINT.scaled(1.2)], TRACKING)
    plant = JointPlant([JOINT.scaled(1.2)] * 2, PERIOD)
    plant2 = JointPlant([JOINT.scaled(1.2)] * 2, PERIOD)
    ref = move()
    for i in range(400):
        tau = adaptive.step(plant.measured_motor_angle, ref.position[i], ref.velocity[i],
                            ref.acceleration[i], ref.jerk[i])
        tau2 = twin.step(plant2.measured_motor_angle, ref.position[i], ref.velocity[i],
                         ref.acceleration[i], ref.jerk[i])
        assert tau[0] == tau2[0]
        plant.step(tau)
        plant2.step(tau2)
    assert adaptive.switches[0] == 0 and adaptive.switches[1] > 0


def test_only_robust_ff_joints():
    design = design_joint(JOINT, ROBOT.controller)      # no disturbance observer
    ctrl = JointController([design], [1.0], [0.02], [0.0], kernel='numpy')
    with pytest.raises(ValueError):
        ie.wrap_adaptive(ctrl, [True], [JOINT], TRACKING)
    assert ie.wrap_adaptive(ctrl, [False], [JOINT], TRACKING) is ctrl
