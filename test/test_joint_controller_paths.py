"""JointController.step's fast path and its cache of derived numbers (no timing here).

A batch without robust_ff joints takes a shorter path than a mixed batch; a joint's
numbers must not depend on which path its batch takes, bit for bit, including faults on
non-finite input. Design arrays may be edited in place or replaced between ticks.
"""
import numpy as np
import pytest

from fj_control.core.joint_controller import JointController, design_joint
from fj_control.core.params import load_robot

ROBOT = load_robot()
C = ROBOT.controller
JOINTS = ROBOT.joints[:3]


def plain_batch(mods=(1.0, 0.0, 1.0)):
    designs = [design_joint(j, C) for j in JOINTS]
    return JointController(designs, list(mods), [0.05, 0.0, 0.02], 0.0)


def mixed_batch(mods=(1.0, 0.0, 1.0)):
    """The same three joints plus one robust_ff joint: the batch takes the full path."""
    designs = [design_joint(j, C) for j in JOINTS] + [design_joint(JOINTS[0], C.tracking(),
                                                                   disturbance=True)]
    return JointController(designs, list(mods) + [1.0], [0.05, 0.0, 0.02, 0.05],
                           [0.0, 0.0, 0.0, 1.0])


def inputs(k, n):
    t = k * C.period
    p = 0.05 * np.sin(2.0 * t + np.arange(n))
    return (0.3 * p * np.arange(1, n + 1), p, 0.1 * np.cos(2.0 * t + np.arange(n)),
            -0.2 * p, np.full(n, 0.01))


@pytest.mark.parametrize('mods', [(1.0, 1.0, 1.0), (0.0, 0.0, 0.0), (1.0, 0.0, 1.0)])
def test_a_joint_gives_the_same_bits_whichever_path_its_batch_takes(mods):
    plain, mixed = plain_batch(mods), mixed_batch(mods)
    for k in range(300):
        args = inputs(k, 3)
        tau_plain = plain.step(*args)
        tau_mixed = mixed.step(*[np.append(a, a[0]) for a in args])
        assert np.array_equal(tau_plain, tau_mixed[:3]), k
        assert np.array_equal(plain.get_state(), mixed.get_state()[:3]), k
        assert np.array_equal(plain.theta_f, mixed.theta_f[:3])
        assert np.array_equal(plain.s, mixed.s[:3])


@pytest.mark.parametrize('field', [0, 1, 2, 3, 4])
def test_non_finite_reference_faults_the_joint_on_either_path(field):
    plain, mixed = plain_batch(), mixed_batch()
    args = [np.array(a, dtype=float) for a in inputs(1, 3)]
    args[field][1] = np.nan
    tau_plain = plain.step(*args)
    tau_mixed = mixed.step(*[np.append(a, a[0]) for a in args])
    assert np.array_equal(tau_plain, tau_mixed[:3])
    assert np.array_equal(plain.fault, mixed.fault[:3])
    assert plain.fault[1] and tau_plain[1] == 0.0


def test_design_arrays_edited_in_place_or_replaced_take_effect_on_the_next_step():
    ctrl = plain_batch()
    ctrl.step(*inputs(0, 3))
    state = ctrl.get_state()
    ctrl.k[0, 1] *= 1.5                          # in place
    ctrl.slope = np.array([30.0, 40.0, 50.0])    # replaced
    ctrl.robust_gain[2] = 0.07
    fresh = plain_batch()
    fresh.k = fresh.k * np.array([[1.0, 1.5, 1.0, 1.0, 1.0]] + [[1.0] * 5] * 2)
    fresh.slope = np.array([30.0, 40.0, 50.0])
    fresh.set_robust_gain(np.array([0.05, 0.0, 0.07]))
    fresh.set_state(state)
    args = inputs(1, 3)
    assert np.array_equal(ctrl.step(*args), fresh.step(*args))


def test_an_assigned_design_array_is_copied_not_aliased():
    ctrl = plain_batch()
    gains = np.array([0.05, 0.0, 0.02])
    ctrl.robust_gain = gains
    ctrl.step(*inputs(0, 3))
    gains[0] = 99.0                              # the caller's array, after the step
    assert ctrl.robust_gain[0] == 0.05
