"""Step-response metrics on synthetic signals with known answers."""
import ast
import math
from pathlib import Path

import numpy as np
import pytest

from fj_control.core import metrics as metrics_module
from fj_control.core.metrics import (StepMetrics, max_tracking_error, overshoot, peak_torque,
                                     residual_vibration, servo_delay_50, servo_delay_xcorr,
                                     servo_delay_xcorr_positions, settling_time, step_metrics)
from fj_control.core.reference import bang_bang, sample

T = 1e-3
A1 = 5.0
BAND = math.radians(0.01)


def delayed_move(delay: float, distance: float = math.radians(-10.0), hold: float = 1.0):
    """Axis-1 bang-bang reference and the same motion delayed by ``delay`` (exact)."""
    ref = bang_bang(0.0, distance, math.radians(110.0), A1, T, hold=hold)
    return ref, sample(ref, ref.t - delay)


@pytest.mark.parametrize('delay', [0.037, 0.0125, 0.0123])
@pytest.mark.parametrize('distance', [math.radians(-10.0), math.radians(10.0), math.radians(90.0)])
def test_servo_delay_of_a_delayed_copy(delay, distance):
    ref, response = delayed_move(delay, distance)
    assert servo_delay_50(ref.t, ref.position, response.position) == pytest.approx(delay, abs=1e-4)
    assert servo_delay_xcorr(ref.t, ref.velocity, response.velocity, 0.1) == \
        pytest.approx(delay, abs=1e-4)
    assert servo_delay_xcorr_positions(ref.t, ref.position, response.position, 0.1) == \
        pytest.approx(delay, abs=1e-4)


def test_servo_delay_edge_cases():
    ref, response = delayed_move(0.0)
    assert servo_delay_50(ref.t, ref.position, response.position) == pytest.approx(0.0, abs=1e-12)
    assert servo_delay_xcorr(ref.t, ref.velocity, response.velocity, 0.1) == \
        pytest.approx(0.0, abs=1e-6)
    # a response that leads: 50 % delay is negative, the correlation lag is clipped at 0
    _, leading = delayed_move(-0.02)
    assert servo_delay_50(ref.t, ref.position, leading.position) == pytest.approx(-0.02, abs=1e-4)
    assert servo_delay_xcorr(ref.t, ref.velocity, leading.velocity, 0.1) == 0.0
    # a response that never gets halfway
    assert servo_delay_50(ref.t, ref.position, 0.4 * ref.position) == math.inf
    # the lag search stops at max_lag
    _, late = delayed_move(0.08)
    assert servo_delay_xcorr(ref.t, ref.velocity, late.velocity, 0.05) <= 0.05


def decaying(t, t_end, final, amplitude, tau, omega):
    """``final + A e^(-s/tau) cos(omega s)`` for ``s = t - t_end >= 0``, ``final + A`` before."""
    s = np.clip(t - t_end, 0.0, None)
    return final + amplitude * np.exp(-s / tau) * np.cos(omega * s)


@pytest.mark.parametrize('final', [0.3, -0.3])
def test_settling_of_a_decaying_oscillation(final):
    t = np.arange(3001) * T
    t_end, amplitude, tau = 0.5, math.radians(1.0), 0.05
    envelope_in_band = tau * math.log(amplitude / BAND)   # A e^(-s/tau) = band
    # put a peak of the cosine at the envelope crossing, so |e| leaves the band there last
    omega = 4 * math.pi / envelope_in_band
    reference = np.full_like(t, final)
    response = decaying(t, t_end, final, amplitude, tau, omega)
    assert settling_time(t, reference, response, t_end) == \
        pytest.approx(envelope_in_band, abs=1e-4)
    # no oscillation, either sign of error: the envelope time up to the
    # chord-versus-exponential bias of linear interpolation, T^2 / (8 tau)
    response = decaying(t, t_end, final, -amplitude, tau, 0.0)
    assert settling_time(t, reference, response, t_end, BAND) == \
        pytest.approx(envelope_in_band, abs=T ** 2 / (4 * tau))


def test_settling_boundaries():
    t = np.arange(2001) * T
    reference = np.zeros_like(t)
    within = np.where(t < 0.5, 1.0, 0.5 * BAND)
    assert settling_time(t, reference, within, 0.5) == 0.0
    ringing = 2 * BAND * np.cos(2 * math.pi * 5 * t)   # out of band at the last sample
    assert settling_time(t, reference, ringing, 0.5) == math.inf
    late = np.where(t < 1.9995, 2 * BAND, 0.0)
    assert math.isfinite(settling_time(t, reference, late, 0.5))


def test_residual_vibration_of_a_sinusoid():
    t = np.arange(3001) * T
    amplitude, frequency, t_settle = 1e-4, 10.0, 0.8
    sinusoid = amplitude * np.sin(2 * math.pi * frequency * (t - t_settle))
    error = np.where(t >= t_settle, sinusoid, 5.0)
    reference = np.full_like(t, 0.2)
    response = reference - error
    assert residual_vibration(t, reference, response, t_settle) == \
        pytest.approx(2 * amplitude, rel=1e-9)
    # 20 ms window: sin rises from 0 to sin(0.4 pi)
    assert residual_vibration(t, reference, response, t_settle, window=0.02) == \
        pytest.approx(amplitude * math.sin(0.4 * math.pi), rel=1e-9)
    # fewer samples than the window: use what remains (2.97 .. 3.0 s, 0.3 of a period from a zero)
    assert residual_vibration(t, reference, response, 2.97, window=1.0) == \
        pytest.approx(np.ptp(error[t >= 2.97 - 1e-9]), rel=1e-12)
    assert residual_vibration(t, reference, response, 3.0) == 0.0


def test_overshoot_max_error_and_peak_torque():
    response = np.array([0.0, 0.5, 1.2, 0.9, 1.05, 1.0])
    assert overshoot(1.0, response, direction=1.0) == pytest.approx(0.2)
    assert overshoot(-1.0, -response, direction=-2.0) == pytest.approx(0.2)
    assert overshoot(1.0, np.minimum(response, 1.0), direction=1.0) == 0.0
    reference = np.array([0.0, 1.0, 1.0, 1.0, 1.0, 1.0])
    assert max_tracking_error(reference, response) == pytest.approx(0.5)
    assert peak_torque(np.array([3.0, -40.0, 12.0])) == 40.0


@pytest.mark.parametrize('distance', [math.radians(-10.0), math.radians(10.0)])
def test_step_metrics_of_a_delayed_copy(distance):
    delay = 0.037
    ref, response = delayed_move(delay, distance)
    torque = 33.0 * np.sign(distance) * np.sin(2 * math.pi * ref.t)
    m = step_metrics(ref.t, ref.position, response.position, torque, ref.duration)
    assert isinstance(m, StepMetrics)
    assert m.servo_delay_ms == pytest.approx(37.0, abs=0.1)
    assert m.servo_delay_xcorr_ms == pytest.approx(37.0, abs=0.1)
    # after t_end the error is the delayed deceleration, a s^2 / 2 with s = t_end + delay - t
    assert m.settling_ms == pytest.approx(1e3 * (delay - math.sqrt(2 * BAND / A1)), abs=0.05)
    assert m.max_error_deg == pytest.approx(
        math.degrees(np.max(np.abs(ref.position - response.position))), rel=1e-12)
    assert m.peak_torque_nm == pytest.approx(33.0, rel=1e-6)
    assert 0.0 < m.residual_deg <= 0.01 + 1e-9      # error falls from the band edge to 0
    assert m.overshoot_deg == 0.0


def test_step_metrics_of_a_response_that_never_settles():
    t = np.arange(1001) * T
    reference = np.minimum(t / 0.2, 1.0)
    response = reference + 0.01 * np.cos(2 * math.pi * 20 * t)
    m = step_metrics(t, reference, response, np.zeros_like(t), 0.2)
    assert m.settling_ms == math.inf and math.isnan(m.residual_deg)
    assert m.overshoot_deg == pytest.approx(math.degrees(0.01), rel=1e-3)


T2 = np.arange(10) * T
Z2 = np.zeros(10)
MOVE = np.linspace(0.0, 1.0, 10)


@pytest.mark.parametrize('call, message', [
    (lambda: servo_delay_50(T2, MOVE, MOVE[:-1]), 'response has 9 samples but t has 10'),
    (lambda: servo_delay_50(T2[:1], MOVE[:1], MOVE[:1]), 'at least 2 samples'),
    (lambda: servo_delay_50(T2, MOVE.reshape(2, 5), MOVE), 'must be a 1-D array'),
    (lambda: servo_delay_50(np.r_[T2[:-1], 1.0], MOVE, MOVE), 'uniformly sampled'),
    (lambda: servo_delay_50(T2[::-1], MOVE, MOVE), 'uniformly sampled and increasing'),
    (lambda: servo_delay_50(T2, np.r_[MOVE[:-1], np.nan], MOVE), 'reference contains non-finite'),
    (lambda: servo_delay_50(T2, Z2, MOVE), 'does not move'),
    (lambda: servo_delay_xcorr(T2, MOVE, MOVE, 0.5 * T), 'at least one sample'),
    (lambda: servo_delay_xcorr(T2, MOVE, MOVE, 1.0), 'not shorter than the record'),
    (lambda: servo_delay_xcorr(T2, Z2, MOVE, 2 * T), 'identically zero'),
    (lambda: settling_time(T2, MOVE, MOVE, 1.0), 't_end 1.0 s lies outside the record'),
    (lambda: settling_time(T2, MOVE, MOVE, 0.0, band=0.0), 'band must be positive'),
    (lambda: residual_vibration(T2, MOVE, MOVE, math.inf), 't_settle must be finite'),
    (lambda: residual_vibration(T2, MOVE, MOVE, 0.0, window=-1.0), 'window must be positive'),
    (lambda: overshoot(1.0, MOVE, 0.0), 'direction must be non-zero'),
    (lambda: overshoot(math.nan, MOVE, 1.0), 'reference_final must be finite'),
    (lambda: max_tracking_error(MOVE, MOVE[:3]), 'response has 3 samples but reference has 10'),
    (lambda: peak_torque(np.array([1.0])), 'tau needs at least 2 samples'),
])
def test_invalid_input_raises(call, message):
    with pytest.raises(ValueError, match=message):
        call()


def test_module_does_not_import_rclpy():
    tree = ast.parse(Path(metrics_module.__file__).read_text())
    imported = {alias.name.split('.')[0] for node in ast.walk(tree) if isinstance(node, ast.Import)
                for alias in node.names}
    imported |= {node.module.split('.')[0] for node in ast.walk(tree)
                 if isinstance(node, ast.ImportFrom) and node.module}
    assert 'rclpy' not in imported


def test_residual_oscillation_keeps_a_vibration_and_drops_a_creep():
    from fj_control.core.metrics import residual_oscillation, residual_vibration
    t = np.arange(3000) * 1e-3
    ref = np.zeros_like(t)
    creep = -math.radians(0.01) * np.exp(-(t - 1.0).clip(0) / 0.3)     # band edge -> 0, no ringing
    ring = math.radians(0.004) * np.sin(2 * math.pi * 20.0 * t)          # 0.008 deg p-p at 20 Hz
    assert math.degrees(residual_vibration(t, ref, creep, 1.0)) > 0.009
    assert math.degrees(residual_oscillation(t, ref, creep, 1.0)) < 0.001
    assert math.degrees(residual_oscillation(t, ref, ring, 1.0)) == pytest.approx(0.008, rel=0.05)
