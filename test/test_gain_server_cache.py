"""The gain server's schedule cache (core.schedule_cache): a hit is the fresh synthesis bit
for bit, any changed input misses, and a bad or hostile file is never used.

A small robot (two joints, three grid points) keeps the solves short.
"""
from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest
import rclpy
from rclpy.parameter import Parameter

from fj_control.core import schedule
from fj_control.core.params import RobotConfig, load_robot
from fj_control.core.schedule_cache import (MAX_BYTES, ScheduleSetCache, check_schedule_set,
                                            schedule_set_key, user_cache_dir)
from fj_control.core.servo_settings import ScheduleSet

BASE = load_robot()
SMALL = RobotConfig(joints=(BASE.joints[0], BASE.joints[5]),
                    controller=dataclasses.replace(BASE.controller, schedule_points=3))
RATIOS = [0.7, 1.3]

# a fresh process: the small robot, its schedules solved (or read) first thing
_SCRIPT = textwrap.dedent('''
    import dataclasses, json, sys
    from fj_control.core.params import RobotConfig, load_robot
    from fj_control.core.schedule_cache import ScheduleSetCache
    from fj_control.core.servo_settings import ScheduleSet
    base = load_robot()
    small = RobotConfig(joints=(base.joints[0], base.joints[5]),
                        controller=dataclasses.replace(base.controller, schedule_points=3))
    cache = ScheduleSetCache(sys.argv[2])
    if sys.argv[1] == 'solve':
        found = ScheduleSet.build(small)
        cache.save(small, found)
    else:
        found, why = cache.load(small)
        assert found is not None, why
    table = found.table(small.names, [0.7, 1.3])
    print(json.dumps({'table': table.tobytes().hex(), 'cvxpy': 'cvxpy' in sys.modules,
                      'scipy': 'scipy.interpolate' in sys.modules}))
''')


def _run(mode: str, directory) -> dict:
    env = dict(os.environ, FJ_SCHEDULE_CACHE='off')
    done = subprocess.run([sys.executable, '-c', _SCRIPT, mode, str(directory)], env=env,
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout.splitlines()[-1])


@pytest.fixture(scope='module')
def built():
    """The small robot's schedules, solved in this process (store off)."""
    old = os.environ.pop(schedule.CACHE_ENV, None)
    try:
        return ScheduleSet.build(SMALL)
    finally:
        if old is not None:
            os.environ[schedule.CACHE_ENV] = old


def test_hit_is_the_fresh_synthesis_bit_for_bit(tmp_path):
    """Two fresh processes solve, a third reads the cache: the same gain-table bits, and
    the reader imported neither cvxpy nor scipy."""
    first = _run('solve', tmp_path / 'a')
    second = _run('solve', tmp_path / 'b')
    hit = _run('read', tmp_path / 'a')
    assert first['table'] == second['table'] == hit['table']
    assert first['cvxpy'] and not hit['cvxpy'] and not hit['scipy']
    table = np.frombuffer(bytes.fromhex(hit['table'])).reshape(2, 5)
    assert np.all(np.isfinite(table)) and np.all(table[:, 1:] > 0)
    assert table[:, 0].tolist() == RATIOS


def test_saved_and_loaded_in_process_is_identical(tmp_path, built):
    cache = ScheduleSetCache(tmp_path)
    path = cache.save(SMALL, built)
    assert path.name == f'{schedule_set_key(SMALL)}.json'
    found, why = cache.load(SMALL)
    assert why == '' and found.to_dict() == built.to_dict()
    np.testing.assert_array_equal(found.table(SMALL.names, RATIOS),
                                  built.table(SMALL.names, RATIOS))
    assert check_schedule_set(built, SMALL) == ''
    assert not list(tmp_path.glob('*.tmp'))              # the temporary file was renamed


def _variants():
    j, c = SMALL.joints[0], SMALL.controller
    low, high = j.inertia_range
    joints = [dataclasses.replace(j, stiffness=j.stiffness * 1.001),
              dataclasses.replace(j, link_inertia=j.link_inertia * 1.001),
              dataclasses.replace(j, link_damping=j.link_damping + 0.01),
              dataclasses.replace(j, inertia_range=(low, high * 1.001)),
              dataclasses.replace(j, name='renamed')]
    controllers = [dataclasses.replace(c, robust_weight_h=c.robust_weight_h * 1.001),
                   dataclasses.replace(c, robust_weight_d=c.robust_weight_d * 1.001),
                   dataclasses.replace(c, ff_weight_d=c.ff_weight_d * 1.001),
                   dataclasses.replace(c, uncertainty=c.uncertainty + 0.01),
                   dataclasses.replace(c, gamma=c.gamma + 200.0),
                   dataclasses.replace(c, schedule_points=4)]
    out = [RobotConfig(joints=(x,) + SMALL.joints[1:], controller=c) for x in joints]
    out += [RobotConfig(joints=SMALL.joints, controller=x) for x in controllers]
    out.append(RobotConfig(joints=SMALL.joints[::-1], controller=c))        # joint order
    out.append(RobotConfig(joints=SMALL.joints[:1], controller=c))          # joint count
    return out


def test_every_input_changes_the_key_and_misses(tmp_path, built, monkeypatch):
    cache = ScheduleSetCache(tmp_path)
    cache.save(SMALL, built)
    variants = _variants()
    keys = {schedule_set_key(r) for r in variants}
    assert len(keys) == len(variants) and schedule_set_key(SMALL) not in keys
    for robot in variants:
        assert cache.load(robot) == (None, 'no entry')
    # a slope is not a schedule input: same key
    other = RobotConfig(joints=SMALL.joints, controller=dataclasses.replace(
        SMALL.controller, slope=SMALL.controller.slope + 1.0))
    assert schedule_set_key(other) == schedule_set_key(SMALL)
    # other code or solver versions: another key
    monkeypatch.setattr(schedule, 'code_fingerprint', lambda: 'other-solver')
    assert cache.load(SMALL) == (None, 'no entry')


def _tampered(built, edit) -> dict:
    data = {'format': 'fj_control.schedule_set_cache', 'version': 1,
            'key': schedule_set_key(SMALL), 'schedules': built.to_dict()}
    edit(data)
    return data


def _first(data):
    return data['schedules']['robust'][SMALL.names[0]]


HOSTILE = {
    'P doubled, spline left': (lambda d: _first(d).update(P=[2 * p for p in _first(d)['P']]),
                               'knot value'),
    'P doubled, spline dropped (finite, positive, consistent)':
        (lambda d: _first(d).update(P=[2 * p for p in _first(d).pop('spline') and
                                       _first(d)['P']]), 'is not the design'),
    'P not finite': (lambda d: _first(d).update(P=[float('nan')] * 3), 'positive and finite'),
    'spline edited': (lambda d: _first(d)['spline'][1].__setitem__(0, 0.5), 'not-a-knot'),
    'spline of the wrong shape': (lambda d: _first(d).update(spline=[[0.0]]), '(4, 2)'),
    'gamma edited': (lambda d: _first(d)['design'].update(gamma=1e4), 'is not the design'),
    'gamma source edited': (lambda d: _first(d)['design'].update(gamma_source='explicit'),
                            'does not match'),
    'a joint missing': (lambda d: d['schedules']['robust_ff'].pop(SMALL.names[1]), 'joints'),
    'a joint renamed': (lambda d: d['schedules']['robust'].update(
        other=d['schedules']['robust'].pop(SMALL.names[1])), 'joints'),
    'another key inside': (lambda d: d.update(key='0' * 64), 'key'),
    'another format': (lambda d: d.update(format='something'), 'not a schedule set cache'),
    'schedules not a mapping': (lambda d: d.update(schedules=[1, 2]), 'bad schedules'),
    'ratios as text': (lambda d: _first(d).update(ratios='abc'), 'bad schedules'),
}


@pytest.mark.parametrize('case', sorted(HOSTILE))
def test_hostile_content_is_ignored(tmp_path, built, case):
    edit, reason = HOSTILE[case]
    cache = ScheduleSetCache(tmp_path)
    cache.path(SMALL).write_text(json.dumps(_tampered(built, edit)))
    found, why = cache.load(SMALL)
    assert found is None and reason in why


@pytest.mark.parametrize('content', [b'', b'{not json', b'\xff\xfe\x00garbage', b'[1, 2, 3]',
                                     b'[' * 100_000, b' ' * (MAX_BYTES + 1)])
def test_corrupted_file_is_ignored(tmp_path, content):
    cache = ScheduleSetCache(tmp_path)
    cache.path(SMALL).write_bytes(content)
    found, why = cache.load(SMALL)
    assert found is None and why


def test_unreadable_entry_and_unwritable_directory(tmp_path, built):
    cache = ScheduleSetCache(tmp_path)
    cache.path(SMALL).mkdir()                            # a directory where the file goes
    found, why = cache.load(SMALL)
    assert found is None and why.startswith('unreadable')
    blocker = tmp_path / 'file'
    blocker.write_text('')
    with pytest.raises(OSError):
        ScheduleSetCache(blocker / 'sub').save(SMALL, built)


def test_user_cache_dir(monkeypatch, tmp_path):
    monkeypatch.setenv('XDG_CACHE_HOME', str(tmp_path))
    assert user_cache_dir() == tmp_path / 'fj_control' / 'gain_schedules'
    monkeypatch.delenv('XDG_CACHE_HOME')
    monkeypatch.setenv('HOME', str(tmp_path))
    assert user_cache_dir() == tmp_path / '.cache' / 'fj_control' / 'gain_schedules'


# ----------------------------------------------------------- through the node ---

def _server(directory):
    from fj_control.nodes import robot_overrides
    from fj_control.nodes.gain_server_node import GainServerNode
    context = rclpy.Context()
    rclpy.init(context=context)
    node = GainServerNode(context=context, start_parameter_services=False,
                          parameter_overrides=robot_overrides(SMALL) + [
                              Parameter('schedule_cache_dir', value=str(directory)),
                              Parameter('inertia_ratio', value=RATIOS)])
    table = node.gain_table()
    source = node.schedule_source
    node.destroy_node()
    rclpy.try_shutdown(context=context)
    return source, table


def test_node_serves_a_hit_and_synthesises_past_a_corrupted_file(tmp_path, built, monkeypatch):
    monkeypatch.setenv(schedule.CACHE_ENV, 'off')
    cache = ScheduleSetCache(tmp_path)
    cache.save(SMALL, built)
    source, table = _server(tmp_path)
    assert source == 'cache'
    np.testing.assert_array_equal(table, built.table(SMALL.names, RATIOS))
    cache.path(SMALL).write_text(json.dumps(_tampered(built, HOSTILE[
        'P doubled, spline dropped (finite, positive, consistent)'][0])))
    source, table = _server(tmp_path)
    assert source == 'synthesis'
    np.testing.assert_allclose(table, built.table(SMALL.names, RATIOS), rtol=1e-9)
    assert _server('off')[0] == 'synthesis'
