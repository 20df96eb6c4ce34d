"""Robust-term LMI: closed forms, numpy residuals and error messages pin the solver."""
import ast
import math
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg

from fj_control.core import robust_gain
from fj_control.core.params import ControllerParams, load_robot
from fj_control.core.robust_gain import (InfeasibleGammaError, fixed_gain_l2, joint_vertices,
                                         minimum_gamma, riccati_closed_form, riccati_residual,
                                         robust_design, s_dynamics, s_loop_bandwidth,
                                         s_loop_pole, solve_robust_lmi)

H, D = 1.0, 80.0
RTOL = 1e-6


@pytest.fixture(scope='module')
def axis1():
    return load_robot().joints[0]


@pytest.fixture(scope='module')
def controller():
    return ControllerParams(robust_weight_h=H, robust_weight_d=D)


@pytest.fixture(scope='module')
def nominal(axis1):
    return s_dynamics(axis1.link_inertia, axis1.stiffness, axis1.link_damping)


def test_s_dynamics_of_axis1(nominal):
    A, B1, B2 = nominal
    assert A == pytest.approx(-200.0 / 1000.0, rel=1e-15)
    assert B1 == B2 == pytest.approx(2.5e6 / 1000.0, rel=1e-15)


def test_closed_form_is_the_stabilising_root(nominal):
    A, B1, B2 = nominal
    gamma = 120.0
    P = riccati_closed_form(A, B1, B2, H, D, gamma)
    c = B2 ** 2 / D ** 2 - B1 ** 2 / gamma ** 2
    assert P == pytest.approx((A + math.sqrt(A * A + c * H * H)) / c, rel=1e-13)
    assert riccati_residual(P, A, B1, B2, H, D, gamma) == pytest.approx(0.0, abs=1e-12)
    assert A - c * P == pytest.approx(-math.sqrt(A * A + c * H * H), rel=1e-12)  # stable


def test_closed_form_below_the_undamped_bound():
    # c < 0 is still feasible with link damping: A = -5, B = 10, D = 2, gamma = 1.8 < 2
    A, B, d, gamma = -5.0, 10.0, 2.0, 1.8
    P = riccati_closed_form(A, B, B, 1.0, d, gamma)
    assert P > 0
    assert riccati_residual(P, A, B, B, 1.0, d, gamma) == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize('d', [10.0, 80.0, 300.0])
@pytest.mark.parametrize('factor', [1.01, 1.5, 3.0])
def test_single_vertex_lmi_equals_closed_form(nominal, d, factor):
    A, B1, B2 = nominal
    gamma = factor * d
    result = solve_robust_lmi([nominal], H, d, gamma, nominal=nominal)
    P = riccati_closed_form(A, B1, B2, H, d, gamma)
    assert result.p == pytest.approx(P, rel=RTOL)
    assert result.k == pytest.approx(B2 * P / d ** 2, rel=RTOL)
    assert result.Q.item() == pytest.approx(1.0 / P, rel=RTOL)


def test_lmi_solution_satisfies_riccati_inequality(axis1, controller):
    result = robust_design(axis1, 1.0, controller, gamma=120.0)
    assert np.linalg.eigvalsh(result.P).min() > 0
    vertices = joint_vertices(axis1.link_inertia, axis1.stiffness, axis1.link_damping, 0.2)
    residuals = [riccati_residual(result.p, *v, H, D, 120.0) for v in vertices]
    assert max(residuals) <= 1e-8 * H ** 2      # active vertex: zero up to solver tolerance
    assert sorted(residuals)[-2] < -1e-3        # the others hold strictly
    assert result.residual == pytest.approx(max(residuals), abs=1e-12)


def test_gamma_minimisation_returns_closed_form_minimum(nominal):
    A, B1, B2 = nominal
    result = solve_robust_lmi([nominal], H, D)
    assert result.minimised
    assert result.gamma == pytest.approx(minimum_gamma(B1, B2, D, A, H), rel=1e-8)
    # link damping lowers it below D|B1|/|B2| = 80, by (A D / H B2)^2 / 2 relative
    assert result.gamma == pytest.approx(D * abs(B1) / abs(B2), rel=1e-4)
    assert 1 - result.gamma / D == pytest.approx((A * D / (H * B2)) ** 2 / 2, rel=1e-3)


def test_gamma_minimisation_with_strong_damping():
    # A = -5, B = 10, D = 2, H = 1: D|B1|/sqrt(B2^2 + (A D/H)^2) = 20/sqrt(200) = sqrt 2
    result = solve_robust_lmi([(-5.0, 10.0, 10.0)], 1.0, 2.0)
    assert result.gamma == pytest.approx(math.sqrt(2.0), rel=1e-7)
    assert minimum_gamma(10.0, 10.0, 2.0) == 2.0          # undamped bound D|B1|/|B2|


def test_gamma_minimisation_without_damping_approaches_the_bound():
    result = solve_robust_lmi([(0.0, 3.0, 2.0)], 1.0, 5.0)
    assert result.gamma == pytest.approx(5.0 * 3.0 / 2.0, rel=1e-6)


def test_infeasible_gamma_names_the_minimum(nominal):
    A, B1, B2 = nominal
    with pytest.raises(InfeasibleGammaError, match=r'gamma=50 .*minimum 79\.998') as info:
        riccati_closed_form(A, B1, B2, H, D, 50.0)
    assert info.value.minimum_gamma == pytest.approx(minimum_gamma(B1, B2, D, A, H), rel=1e-12)
    with pytest.raises(InfeasibleGammaError, match=r'gamma=50 .*minimum 79\.998') as info:
        solve_robust_lmi([nominal], H, D, 50.0)
    assert info.value.minimum_gamma == pytest.approx(minimum_gamma(B1, B2, D, A, H), rel=1e-8)
    with pytest.raises(InfeasibleGammaError, match=r'exceed the minimum 2 \(= D\|B1\|/\|B2\|\)'):
        riccati_closed_form(0.0, 1.0, 1.0, 1.0, 2.0, 1.9)


def test_polytope_minimum_gamma_is_at_least_the_vertex_bound(axis1):
    vertices = joint_vertices(axis1.link_inertia, axis1.stiffness, axis1.link_damping, 0.2)
    a, b1, b2 = np.array(vertices).T
    bound = minimum_gamma(b1, b2, D, a, H)
    assert bound == max(minimum_gamma(*v[1:], D, v[0], H) for v in vertices)
    result = solve_robust_lmi(vertices, H, D)
    assert bound * (1 - 1e-9) <= result.gamma <= bound * (1 + 1e-5)
    with pytest.raises(InfeasibleGammaError, match='LMI minimum over 4 vertices'):
        solve_robust_lmi(vertices, H, D, 0.9 * bound)


def test_polytope_P_is_the_largest_vertex_P(axis1, controller):
    # Each vertex admits Q in (0, 1/P_i]; the largest common Q is min 1/P_i.
    gamma = 120.0
    vertices = joint_vertices(axis1.link_inertia, axis1.stiffness, axis1.link_damping, 0.2)
    closed = [riccati_closed_form(*v, H, D, gamma) for v in vertices]
    result = robust_design(axis1, 1.0, controller, gamma=gamma)
    assert result.p == pytest.approx(max(closed), rel=RTOL)
    assert all(result.p >= p * (1 - RTOL) for p in closed)
    assert int(np.argmax(closed)) == 2     # (1+u) J_L, (1-u) K: the smallest B2


def test_design_scales_exactly_with_inertia(axis1, controller):
    base = robust_design(axis1, 1.0, controller)
    for ratio in (0.2, 2.0):
        scaled = robust_design(axis1, ratio, controller)
        assert scaled.p == pytest.approx(ratio * base.p, rel=RTOL)
        assert scaled.k == pytest.approx(base.k, rel=RTOL)


def test_closed_loop_pole_stable_at_every_vertex(axis1, controller):
    for ratio in (0.2, 1.0, 2.0):
        result = robust_design(axis1, ratio, controller)
        inertia = ratio * axis1.link_inertia
        vertices = joint_vertices(inertia, axis1.stiffness, axis1.link_damping, 0.2)
        poles = [s_loop_pole(a, b2, result.k) for a, _, b2 in vertices]
        assert max(poles) < 0
        A, _, B2 = s_dynamics(inertia, axis1.stiffness, axis1.link_damping)
        expected = (axis1.link_damping + axis1.stiffness * result.k) / inertia
        assert s_loop_bandwidth(axis1, ratio, result.k) == pytest.approx(expected, rel=1e-14)
        assert -s_loop_pole(A, B2, result.k) == pytest.approx(expected, rel=1e-12)


def test_fixed_gain_l2_against_frequency_sweep(axis1, controller):
    result = robust_design(axis1, 1.0, controller)
    vertices = joint_vertices(axis1.link_inertia, axis1.stiffness, axis1.link_damping, 0.2)
    analysis = fixed_gain_l2(result.k, vertices, H, D)
    w = np.concatenate([[0.0], np.geomspace(1e-3, 1e5, 2000)])
    for (a, b1, b2), gain in zip(vertices, analysis.gains):
        response = abs(b1) * np.hypot(H, D * result.k) / np.abs(1j * w - (a - b2 * result.k))
        assert gain == pytest.approx(response.max(), rel=1e-12)
    assert analysis.worst == max(analysis.gains) < result.gamma
    assert fixed_gain_l2(-1.0, vertices, H, D).worst == math.inf    # unstable loop


def test_gamma_choice(axis1, controller):
    auto = robust_design(axis1, 1.0, controller)
    vertices = joint_vertices(axis1.link_inertia, axis1.stiffness, axis1.link_damping, 0.2)
    assert auto.gamma == pytest.approx(1.5 * solve_robust_lmi(vertices, H, D).gamma, rel=1e-12)
    fixed = ControllerParams(robust_weight_d=D, gamma=200.0)
    assert robust_design(axis1, 1.0, fixed).gamma == 200.0
    assert robust_design(axis1, 1.0, fixed, gamma=150.0).gamma == 150.0


def test_matrix_lmi_matches_scipy_care():
    A = np.array([[0.0, 1.0], [-2.0, -0.5]])
    B = np.array([[0.0], [1.0]])
    h, d = np.array([[1.0, 0.0]]), np.array([[0.5]])
    gamma = 2 * solve_robust_lmi([(A, B, B)], h, d).gamma
    result = solve_robust_lmi([(A, B, B)], h, d, gamma)
    oracle = scipy.linalg.solve_continuous_are(A, np.hstack([B, B]), h.T @ h,
                                               np.diag([-gamma ** 2, 0.25]))
    np.testing.assert_allclose(result.P, oracle, rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(result.gain, B.T @ oracle / 0.25, rtol=1e-7)
    assert np.abs(riccati_residual(result.P, A, B, B, h, d, gamma)).max() < 1e-8


@pytest.mark.parametrize('call, message', [
    (lambda: s_dynamics(0.0, 1.0, 0.0), 'link_inertia must be a positive'),
    (lambda: s_dynamics(1.0, -1.0, 0.0), 'stiffness must be a positive'),
    (lambda: s_dynamics(1.0, 1.0, -1.0), 'link_damping must be >= 0'),
    (lambda: riccati_closed_form(-1.0, 1.0, 1.0, 1.0, 0.0, 2.0), 'D must be a positive'),
    (lambda: riccati_closed_form(-1.0, 1.0, 1.0, 1.0, 1.0, -2.0), 'gamma must be a positive'),
    (lambda: solve_robust_lmi([(-1.0, 1.0, 1.0)], 1.0, -3.0, 5.0), 'D must be a positive'),
    (lambda: solve_robust_lmi([(-1.0, 1.0, 1.0)], 0.0, 3.0, 5.0), 'H must be a positive'),
    (lambda: solve_robust_lmi([], 1.0, 3.0, 5.0), 'at least one vertex'),
    (lambda: solve_robust_lmi([(-1.0, 1.0, 0.0)], 1.0, 3.0, 5.0), 'B2 is zero'),
    (lambda: joint_vertices(1.0, 1.0, 0.0, 1.0), r'uncertainty must be in \[0, 1\)'),
    (lambda: minimum_gamma(1.0, 1.0, 0.0), 'D must be a positive'),
])
def test_bad_inputs_raise(call, message):
    with pytest.raises(ValueError, match=message):
        call()


def test_bad_inertia_ratio_raises(axis1, controller):
    with pytest.raises(ValueError, match='inertia_ratio must be a positive'):
        robust_design(axis1, 0.0, controller)
    with pytest.raises(ValueError, match='inertia_ratio must be positive'):
        s_loop_bandwidth(axis1, -1.0, 0.02)


def imported_modules(path):
    """Top-level names of every module ``path`` imports."""
    tree = ast.parse(Path(path).read_text(encoding='utf-8'))
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name.split('.')[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module.split('.')[0])
    return names


def test_core_module_has_no_rclpy():
    assert 'rclpy' not in imported_modules(robust_gain.__file__)
