"""``fj-experiment corners``: the bar counts on rows with known answers, and its command line."""
import math

import pytest

from fj_control.experiments import corners


def _row(method, case, **metrics):
    base = dict(settling_ms=100.0, overshoot_deg=0.0, peak_torque_nm=10.0,
                residual_oscillation_deg=0.001, zeta_min=0.5, servo_delay_ms=0.0)
    base.update(metrics)
    return dict(method=method, inertia_ratio=case[0], inertia_error=case[1],
                stiffness_error=case[2], **base)


def test_each_bar_counts_the_cases_that_meet_it():
    a, b, c = (1.0, 0.0, 0.0), (2.0, 0.2, 0.0), (0.5, -0.2, 0.2)
    rows = [_row('conventional', a, settling_ms=50.0), _row('conventional', b),
            _row('conventional', c),
            _row('m', a, settling_ms=60.0, overshoot_deg=0.06),           # two misses
            _row('m', b, peak_torque_nm=74.95, servo_delay_ms=-2.5),      # saturated, late
            _row('m', c, settling_ms=math.inf, residual_oscillation_deg=math.nan,
                 zeta_min=0.19)]                                          # never settles
    got = corners.count(rows, ['m'], limit=75.0)['m']
    assert {name: n for name, (n, _) in got.items()} == {
        'settling <= conventional': 1, 'overshoot <= 0.05 deg': 2, 'no saturation': 2,
        'residual oscillation < 0.01 deg': 2, 'zeta_min >= 0.2': 2,
        'delay within +-2 ms': 2, 'all bars': 0}
    assert got['settling <= conventional'][1] == [a, c]
    assert got['no saturation'][1] == [b]
    table = corners.table({'m': got}, 3)
    assert '| settling <= conventional | 1 |' in table and '| all bars | 0 |' in table


def test_bad_usage_exits_2(capsys):
    with pytest.raises(SystemExit) as exc:
        corners.main(['--ff-weight-d', '-1'])
    assert exc.value.code == 2
    assert 'ff_weight_d must be positive' in capsys.readouterr().err
