"""Each link sample is scored at its own time: a plant of known pure delay gives that delay back."""
import numpy as np
import pytest

from fj_control.experiments import grid as ex
from fj_control.core.metrics import step_metrics


class _PassThrough:
    """A 'controller' whose torque is the reference position itself."""

    def __init__(self, n):
        self.n = n

    def step(self, angle, position, velocity, acceleration, jerk):
        return np.array(position, dtype=float) * np.ones(self.n)


class _DelayLine:
    """A plant whose link angle at t_i is the input applied at t_{i-D} (D ticks, ZOH)."""

    def __init__(self, joints, period, delay):
        self.n = len(joints)
        self.history = [np.zeros(self.n)] * delay
        self.link_angle = np.zeros(self.n)
        self.applied_torque = np.zeros(self.n)
        self.measured_motor_angle = np.zeros(self.n)

    def step(self, tau):
        self.applied_torque = np.array(tau, dtype=float)
        self.history.append(self.applied_torque)
        self.link_angle = self.history.pop(0) if self.history else self.applied_torque


@pytest.mark.parametrize('delay_ticks', [1, 3, 20])
def test_a_pure_delay_plant_gives_exactly_its_delay(monkeypatch, robot, delay_ticks):
    joint, controller = robot.joints[0], robot.controller
    period = controller.period
    monkeypatch.setattr(ex, 'make_controller', lambda cases, *a: _PassThrough(len(cases)))
    monkeypatch.setattr(ex, 'JointPlant',
                        lambda joints, T: _DelayLine(joints, T, delay_ticks - 1))
    ref = ex.axis_reference(joint, period, ex.DEFAULT_JERK)
    cases = [ex.Case(1.0, 0.0, 0.0, 'conventional')]
    link, torque = ex.simulate(cases, joint, controller, None, ref)
    # the link at t_i is the reference at t_{i - D}, exactly
    np.testing.assert_array_equal(link[delay_ticks:, 0], ref.position[:-delay_ticks])
    metrics = step_metrics(ref.t, ref.position, link[:, 0], torque[:, 0], ref.duration)
    assert metrics.servo_delay_ms == pytest.approx(delay_ticks * period * 1e3, abs=1e-9)
    assert metrics.servo_delay_xcorr_ms == pytest.approx(delay_ticks * period * 1e3, abs=1e-6)
