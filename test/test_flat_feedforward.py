"""The coupled feedforward (RNEA + elastic-joint flat output): closed forms and open loop."""
import dataclasses
import math

import numpy as np
import pinocchio
import pytest

from fj_control.core.flat_feedforward import FlatFeedforward
from fj_control.core.params import JointParams, load_robot
from fj_control.core.robot_model import POSES, RobotModel
from fj_plant_sim.coupled_plant import CoupledRobotPlant

MASS, LENGTH, IYY, G0 = 12.0, 0.8, 0.4, 9.81


def pendulum():
    """One revolute joint about y, centre of mass LENGTH along x: with z up,
    ``z_c = -l sin q``, so ``g(q) = -m g0 l cos q`` and ``tau = J q'' + g(q)``,
    ``J = I_yy + m l^2``."""
    model = pinocchio.Model()
    joint = model.addJoint(0, pinocchio.JointModelRY(), pinocchio.SE3.Identity(), 'j1')
    model.appendBodyToJoint(joint, pinocchio.Inertia(MASS, np.array([LENGTH, 0.0, 0.0]),
                                                     np.diag([0.1, IYY, 0.1])),
                            pinocchio.SE3.Identity())
    return model


def sine(t, amplitude=0.6, w=3.0):
    """``q = A sin(w t)`` and its four derivatives, each shape (1,)."""
    return [np.array([amplitude * w ** n * math.sin(w * t + n * math.pi / 2)]) for n in range(5)]


JOINT = JointParams(name='j1', gear_ratio=100.0, motor_inertia=0.002, motor_damping=0.003,
                    stiffness=2.0e5, spring_damping=120.0, link_damping=4.0, link_inertia=1.0)


def test_pendulum_spring_torque_and_its_derivatives_are_the_closed_form():
    ff = FlatFeedforward(pendulum(), [JOINT])
    inertia, mgl = IYY + MASS * LENGTH ** 2, MASS * G0 * LENGTH
    for t in np.linspace(0.0, 2.0, 9):
        q, v, a, j, s = (x[0] for x in sine(t))
        ref = ff.reference(*sine(t))
        tau = inertia * a - mgl * math.cos(q) + JOINT.link_damping * v
        tau1 = inertia * j + mgl * math.sin(q) * v + JOINT.link_damping * a
        tau2 = inertia * s + mgl * (math.cos(q) * v * v + math.sin(q) * a) + JOINT.link_damping * j
        assert ref.spring_torque[0] == pytest.approx(tau, rel=1e-12, abs=1e-9)
        assert ref.spring_torque_rate[0] == pytest.approx(tau1, rel=1e-7, abs=1e-6)
        assert ref.spring_torque_acceleration[0] == pytest.approx(tau2, rel=1e-5, abs=1e-4)
        assert ref.gravity[0] == pytest.approx(-mgl * math.cos(q), rel=1e-12)


def test_pendulum_motor_reference_and_torque_are_the_closed_form():
    """Flat output with spring damping: ``K th_s + D_s th_s' = tau_s`` to rounding, and the
    motor torque ``J_m r (q'' + th_s'') + B_m r (q' + th_s') + tau_s / r``."""
    ff = FlatFeedforward(pendulum(), [JOINT])
    k, d, r = JOINT.stiffness, JOINT.spring_damping, JOINT.gear_ratio
    for t in np.linspace(0.0, 2.0, 9):
        q, v, a, j, s = (x[0] for x in sine(t))
        ref = ff.reference(*sine(t))
        tau, tau1, tau2 = ref.spring_torque[0], ref.spring_torque_rate[0], \
            ref.spring_torque_acceleration[0]
        assert k * ref.theta_s[0] + d * ref.omega_s[0] == pytest.approx(tau, rel=1e-12)
        theta_s = tau / k - d * tau1 / k ** 2 + d * d * tau2 / k ** 3
        assert ref.theta_s[0] == pytest.approx(theta_s, rel=1e-12)
        assert ref.theta_m[0] == pytest.approx(r * (q + theta_s), rel=1e-12)
        assert ref.omega_m[0] == pytest.approx(r * (v + tau1 / k - d * tau2 / k ** 2), rel=1e-12)
        alpha_m = r * (a + tau2 / k)
        assert ref.alpha_m[0] == pytest.approx(alpha_m, rel=1e-12)
        expected = JOINT.motor_inertia * alpha_m + JOINT.motor_damping * ref.omega_m[0] + tau / r
        assert ref.torque[0] == pytest.approx(expected, rel=1e-12)


def test_stiff_joint_has_no_deflection_and_the_rigid_torque():
    """K -> infinity: th_m / r -> q_d as 1/K, the motor torque -> J_m r q'' + B_m r q' + tau/r."""
    deflections = []
    for scale in (1.0, 10.0, 100.0, 1000.0):
        joint = dataclasses.replace(JOINT, stiffness=JOINT.stiffness * scale)
        ref = FlatFeedforward(pendulum(), [joint]).reference(*sine(0.3))
        deflections.append(abs(ref.theta_m[0] / joint.gear_ratio - sine(0.3)[0][0]))
    deflections = np.array(deflections)
    assert deflections[0] > 1e-4
    np.testing.assert_allclose(deflections[1:] / deflections[:-1], 0.1, rtol=1e-3)
    q, v, a, _, _ = (x[0] for x in sine(0.3))
    r = JOINT.gear_ratio
    rigid = JOINT.motor_inertia * r * a + JOINT.motor_damping * r * v + (
        (IYY + MASS * LENGTH ** 2) * a - MASS * G0 * LENGTH * math.cos(q) + JOINT.link_damping * v) / r
    assert ref.torque[0] == pytest.approx(rigid, rel=1e-5)


def test_controller_reference_splits_gravity_off():
    ff = FlatFeedforward(pendulum(), [JOINT])
    ref, split = ff.reference(*sine(0.7)), ff.controller_reference(*sine(0.7))
    g = ref.gravity[0]
    assert split.offset[0] == pytest.approx(g / JOINT.gear_ratio, rel=1e-12)
    assert split.torque[0] + split.offset[0] == pytest.approx(ref.torque[0], rel=1e-12)
    assert split.theta_s[0] == pytest.approx(ref.theta_s[0] - g / JOINT.stiffness, rel=1e-9)
    assert split.theta_m[0] == ref.theta_m[0]


def test_bad_reference_is_refused():
    ff = FlatFeedforward(pendulum(), [JOINT])
    with pytest.raises(ValueError, match='finite'):
        ff.reference(np.array([math.nan]), *sine(0.0)[1:])
    with pytest.raises(ValueError, match='expected 1 joints'):
        FlatFeedforward(pendulum(), [JOINT, JOINT])


def robot_motion(t, q0):
    """A smooth six-axis motion about ``q0``: each axis ``A_i (1 - cos(w_i t))``."""
    amp = np.array([0.3, 0.15, -0.2, 0.4, 0.3, 0.5])
    w = np.array([4.0, 5.0, 6.0, 7.0, 8.0, 9.0])
    c, s = np.cos(w * t), np.sin(w * t)
    return [q0 + amp * (1.0 - c), amp * w * s, amp * w ** 2 * c, -amp * w ** 3 * s,
            -amp * w ** 4 * c]


@pytest.mark.parametrize('gravity', [False, True])
def test_open_loop_torque_reproduces_the_link_reference_on_the_coupled_plant(gravity):
    """The motor torque feedforward alone, no feedback, drives the coupled six-axis plant
    (no friction, no quantisation, 8 RK4 substeps) along ``q_d`` for 0.6 s, started in the
    reference's state at t = 0 (motor angle and speed of the flat output). The torque is
    held over each period at its value at the period's middle (the ZOH of a smooth torque
    then errs by O(T^2)). Without the feedforward's coupling (each axis's own rigid-body
    torque only) the error is many times larger."""
    joints = [dataclasses.replace(j, coulomb_friction=0.0) for j in load_robot().joints]
    model = RobotModel()
    ff = FlatFeedforward(model, joints, gravity=gravity)
    q0 = POSES['iii']
    period = 1e-3

    def run(torque_of):
        plant = CoupledRobotPlant(joints, model, period, substeps=8, quantise=False,
                                  gravity=gravity)
        start = ff.reference(*robot_motion(0.0, q0))
        plant.x = np.column_stack([start.theta_m, start.omega_m, q0, np.zeros(6)])
        worst = 0.0
        for i in range(600):
            plant.step(torque_of((i + 0.5) * period))
            worst = max(worst, float(np.abs(plant.link_angle - robot_motion((i + 1) * period,
                                                                             q0)[0]).max()))
        return worst

    coupled = run(lambda t: ff.reference(*robot_motion(t, q0)).torque)
    print('open loop, coupled feedforward: largest link error', coupled)
    assert coupled < 1e-4            # rad, over motions of 0.3-1.0 rad

    def diagonal(t):                 # each axis's own M_ii q_i'' (the rest as the coupled one)
        ref = ff.reference(*robot_motion(t, q0))
        q, v, a = robot_motion(t, q0)[:3]
        mass = model.mass_matrix(q)
        off = (mass - np.diag(np.diag(mass))) @ a
        return ref.torque - off / ff.r
    decoupled = run(diagonal)
    print('open loop, without the off-diagonal M_ij: largest link error', decoupled)
    assert decoupled > 20 * coupled


# --- the tracking controller that takes it (robust_ff_coupled) --------------------------------

def coupled_controller(joints, q0, coupled):
    from fj_control.core.coupled_tracking import CoupledTrackingController
    from fj_control.core.joint_controller import design_joint
    from fj_control.core.params import ControllerParams
    model = RobotModel()
    ratios = model.load_inertia(q0) / np.array([j.link_inertia for j in joints])
    base = ControllerParams().tracking()
    designs = [design_joint(j.at_inertia(float(r)), base, disturbance=True)
               for j, r in zip(joints, ratios)]
    return CoupledTrackingController(designs, coupled)


def test_coupled_controller_holds_a_pose_with_the_gravity_torque_alone():
    """At rest on the reference (spring carrying gravity), the equilibrium: torque g(q)/r,
    integrator empty, estimate unchanged, tick after tick."""
    from fj_control.core.coupled_tracking import CoupledDesign
    joints = load_robot().joints
    q0 = POSES['iii']
    ff = FlatFeedforward(RobotModel(), joints)
    zero = np.zeros(6)
    ref = ff.controller_reference(q0, zero, zero, zero, zero)
    ctrl = coupled_controller(joints, q0, CoupledDesign(link_loop=1.0, robust_gain=0.005))
    ctrl.reset(ref.theta_m)
    for _ in range(5):
        torque = ctrl.track(ref.theta_m, ref)
    np.testing.assert_allclose(torque, ref.offset, rtol=0, atol=1e-9)
    np.testing.assert_allclose(ctrl.iota, 0.0, atol=1e-15)
    assert np.abs(ref.offset[1:3]).max() > 1.0         # axes 2, 3 carry gravity


def test_coupled_design_refuses_bad_numbers():
    from fj_control.core.coupled_tracking import CoupledDesign
    with pytest.raises(ValueError, match='link_loop'):
        CoupledDesign(link_loop=0.5)
    with pytest.raises(ValueError, match='slope'):
        CoupledDesign(slope=-1.0)


def test_coupled_controller_tracks_six_axes_on_the_coupled_plant():
    """Closed loop on the coupled plant with friction and encoder quantisation, started in
    the reference's state: the link stays within 5e-4 rad of q_d (2.3e-4 measured) over 0.6 s of the motion
    of the open-loop test; without the coupling torque as the observer's known input the
    observer mistakes the coupling for motion and the error is over 5x larger."""
    from fj_control.core.coupled_tracking import CoupledDesign
    joints = load_robot().joints
    model = RobotModel()
    q0 = POSES['iii']
    ff = FlatFeedforward(model, joints)

    def run(coupled):
        ctrl = coupled_controller(joints, q0, coupled)
        plant = CoupledRobotPlant(joints, model, 1e-3)
        start = ff.controller_reference(*robot_motion(0.0, q0))
        plant.x = np.column_stack([start.theta_m, start.omega_m, q0, np.zeros(6)])
        ctrl.reset(plant.measured_motor_angle)
        ctrl.x_hat[:, 1:4] = np.column_stack([start.omega_m, start.theta_s, start.link_velocity])
        ctrl.torque = start.torque.copy()
        worst, peak = 0.0, 0.0
        for i in range(600):
            ref = ff.controller_reference(*robot_motion(i * 1e-3, q0))
            torque = ctrl.track(plant.measured_motor_angle, ref)
            assert np.all(np.abs(torque) <= plant.limit)
            plant.step(torque)
            peak = max(peak, float(np.max(np.abs(torque) / plant.limit)))
            worst = max(worst, float(np.abs(plant.link_angle
                                            - robot_motion((i + 1) * 1e-3, q0)[0]).max()))
        return worst, peak

    informed, peak = run(CoupledDesign(link_loop=0.0))
    blind, _ = run(CoupledDesign(link_loop=0.0, observer_input=False))
    print('closed loop: largest link error', informed, 'without the observer input', blind,
          'peak torque / limit', peak)
    assert peak < 1.0
    assert informed < 5e-4
    assert blind > 5 * informed
