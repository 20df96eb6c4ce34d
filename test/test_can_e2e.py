"""Sec. 4.1 end to end over CAN: controller node -> TORQUE_COMMAND -> bridge node -> CAN frames
-> simulated CiA 402 drives over JointPlant -> TPDOs -> bridge -> MOTOR_ENCODERS -> controller.

Axis 1 at the nominal pose, conventional and robust (exact LMI gain), lockstep on
python-can's virtual bus (``fj_control.bringup.can``). Against the offline experiment
(``fj_control.experiments.grid``, no ROS, no CAN) three things differ: the target torque is
quantised to 1 per mille of the rated torque, positions travel as encoder counts (exact
here), and a CST drive applies a torque at the SYNC after the one whose position it
answers (one period of transport delay), which the controller compensates
(``transport_delay_periods`` 1: state predicted one period ahead, reference sampled
there). So: servo delay and settling time within 5 % of the offline run; and, exactly, the
CAN run is the offline loop with those changes, written out independently below.
"""
import numpy as np
import pytest

from fj_control.bringup import can as bringup_can
from fj_control.experiments import grid as ex
from fj_control.can import codec
from fj_control.core.metrics import step_metrics
from fj_control.core.params import load_robot
from fj_plant_sim.joint_plant import JointPlant

METHODS = ('conventional', 'robust')
NOMINAL = (1.0, 0.0, 0.0)
ROBOT = load_robot()
JOINT, CONTROLLER = ROBOT.joints[0], ROBOT.controller
RATED = JOINT.torque_limit / 3          # bridge_joints: rated torque = peak / 3
STEP = RATED / 1000                     # one per mille of rated torque [N m]


@pytest.fixture(scope='module')
def runs():
    runs = {}
    rows = bringup_can.can_joint_step(None, ROBOT, methods=METHODS, corners=[NOMINAL],
                                      damping=False, tap=True, runs=runs)
    ref = ex.axis_reference(JOINT, CONTROLLER.period, ex.DEFAULT_JERK)
    cases = [ex.Case(*NOMINAL, m) for m in METHODS]
    link, torque = ex.simulate(cases, JOINT, CONTROLLER, ex.GainBook(JOINT, CONTROLLER), ref)
    offline = [step_metrics(ref.t, ref.position, link[:, i], torque[:, i], ref.duration)
               for i in range(len(cases))]
    return dict(zip(METHODS, rows)), dict(zip(METHODS, offline)), runs, ref


@pytest.mark.parametrize('method', METHODS)
def test_delay_and_settling_agree_with_the_offline_run(runs, method):
    rows, offline, _, _ = runs
    row, reference = rows[method], offline[method]
    for key in ('servo_delay_ms', 'settling_ms', 'max_error_deg'):
        assert np.isfinite(row[key])
        assert row[key] == pytest.approx(getattr(reference, key), rel=0.05), key
    # the delay hardly moves (measured: within 0.1 %); the settling band crossing moves
    # most (one period of transport delay: +2.1 % conventional, +1.3 % robust)
    assert row['servo_delay_ms'] == pytest.approx(reference.servo_delay_ms, rel=0.005)


def test_robust_still_cuts_the_delay_by_a_third_over_can(runs):
    """robust within its constraints: 37 % less delay at the nominal pose (offline too)."""
    rows = runs[0]
    assert rows['robust']['servo_delay_ms'] < 0.68 * rows['conventional']['servo_delay_ms']


@pytest.mark.parametrize('method', METHODS)
def test_frames_on_the_bus_carry_the_published_torques(runs, method):
    run = runs[2][method]
    assert np.abs(run.torque).max() > 10.0                     # the move needs torque
    # RPDO1 target torque decoded from the frames: the published torque rounded to the
    # nearest per mille of rated torque (within half a step; the limit is never reached)
    assert np.all(np.abs(run.bus_torque - run.torque) <= 0.5 * STEP + 1e-9)
    assert np.unique(np.round(run.bus_torque / STEP, 6) % 1).tolist() == [0.0]
    np.testing.assert_array_equal(run.applied, run.bus_torque)  # and the drive applied it
    assert run.counters['rejected_torques'] == run.counters['cycle_errors'] == 0
    assert run.counters['stale_torques'] == 0


def _offline_with_can_timing(method, ref):
    """Oracle: the offline loop, torque quantised to per mille and applied one period late,
    by the controller that knows it (prediction, reference of the next sample)."""
    case = ex.Case(*NOMINAL, method)
    gains = ex.GainBook(JOINT, CONTROLLER)
    controller = ex.build_controller([case], JOINT, CONTROLLER, gains, transport_delay=1)
    plant = JointPlant([ex.true_joint(JOINT, case)], CONTROLLER.period)
    link, previous = np.empty(len(ref.t)), np.zeros(1)
    for i in range(len(ref.t)):
        link[i] = plant.link_angle[0]              # the link at sample i's own time
        k = min(i + 1, len(ref.t) - 1)            # the torque of sample i acts at i + 1
        tau = controller.step(plant.measured_motor_angle, ref.position[k], ref.velocity[k],
                              ref.acceleration[k], ref.jerk[k])
        plant.step(previous)
        previous = codec.permille_to_torque(codec.torque_to_permille(
            tau, RATED, JOINT.torque_limit), RATED)
    return link


@pytest.mark.parametrize('method', METHODS)
def test_the_can_loop_is_the_offline_loop_with_cst_timing_and_quantisation(runs, method):
    run, ref = runs[2][method], runs[3]
    # link at sample i: over CAN the torque of sample i acts in step i + 1
    np.testing.assert_allclose(run.link[:, 0], _offline_with_can_timing(method, ref),
                               rtol=0, atol=1e-12)
