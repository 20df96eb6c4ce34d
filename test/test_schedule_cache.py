"""The schedule cache: keyed by every input of a build, never stale, and what a hit skips.

Solves are counted by wrapping ``GainSchedule._solve``; a hit must not call it.
"""
from __future__ import annotations

import dataclasses
import json
import subprocess
import sys

import pytest

from fj_control.core import schedule
from fj_control.core.params import load_robot
from fj_control.core.schedule import GainSchedule, ScheduleStore, design_key
from fj_control.core.servo import ScheduleSet

POINTS = 3


@pytest.fixture(scope='module')
def robot():
    return load_robot()


@pytest.fixture
def solves(monkeypatch):
    calls = []
    solve = GainSchedule._solve.__func__

    def counted(cls, *args):
        calls.append(args)
        return solve(cls, *args)
    monkeypatch.setattr(GainSchedule, '_solve', classmethod(counted))
    return calls


def test_hit_skips_the_solve_and_gives_the_same_schedule(tmp_path, robot, solves):
    store = ScheduleStore(tmp_path)
    joint, c = robot.joints[0], robot.controller
    first = GainSchedule.build(joint, c, POINTS, store=store)
    assert len(solves) == 1 and len(list(tmp_path.glob('*.json'))) == 1
    again = GainSchedule.build(joint, c, POINTS, store=store)
    assert len(solves) == 1                                  # read, not solved
    assert again.to_dict() == first.to_dict() and again.matches(joint, c) is False  # 3 != points
    assert again.gain(1.3) == first.gain(1.3)
    renamed = GainSchedule.build(dataclasses.replace(joint, name='copy'), c, POINTS, store=store)
    assert len(solves) == 1 and renamed.joint_name == 'copy'   # the name is not in the key


def test_every_input_changes_the_key(robot):
    joint, c = robot.joints[0], robot.controller
    base = design_key(joint, c, POINTS)
    low, high = joint.inertia_range
    changed = [
        (joint.scaled(stiffness=1.01), c), (joint.at_inertia(1.01), c),
        (dataclasses.replace(joint, link_damping=joint.link_damping + 0.1), c),
        (dataclasses.replace(joint, inertia_range=(low, high * 1.01)), c),
        (joint, dataclasses.replace(c, robust_weight_h=c.robust_weight_h * 1.01)),
        (joint, dataclasses.replace(c, robust_weight_d=c.robust_weight_d * 1.01)),
        (joint, dataclasses.replace(c, uncertainty=c.uncertainty + 0.01)),
        (joint, dataclasses.replace(c, gamma=c.gamma + 1.0)),
        (joint, dataclasses.replace(c, schedule_points=c.schedule_points + 1)),
    ]
    keys = {design_key(j, cc, POINTS) for j, cc in changed}
    assert base not in keys and len(keys) == len(changed)
    assert design_key(joint, c, POINTS + 1) != base and design_key(joint, c, POINTS, 50.0) != base
    assert design_key(dataclasses.replace(joint, name='other'), c, POINTS) == base


def test_code_change_invalidates(tmp_path, robot, solves, monkeypatch):
    store = ScheduleStore(tmp_path)
    joint, c = robot.joints[0], robot.controller
    built = GainSchedule.build(joint, c, POINTS, store=store)
    full = GainSchedule.build(joint, c, store=None)
    assert full.matches(joint, c)
    monkeypatch.setattr(schedule, 'code_fingerprint', lambda: 'edited-solver')
    assert not full.matches(joint, c)            # a cache_file of other code is stale
    assert design_key(joint, c, POINTS) not in {p.stem for p in tmp_path.glob('*.json')}
    solves.clear()
    rebuilt = GainSchedule.build(joint, c, POINTS, store=store)
    assert len(solves) == 1 and rebuilt.fingerprint == 'edited-solver'
    assert rebuilt.p_grid == pytest.approx(built.p_grid, rel=1e-6)


def test_bad_or_foreign_file_is_rebuilt(tmp_path, robot, solves):
    store = ScheduleStore(tmp_path)
    joint, c = robot.joints[0], robot.controller
    key = design_key(joint, c, POINTS)
    store.path(key).write_text('{not json')
    GainSchedule.build(joint, c, POINTS, store=store)
    assert len(solves) == 1 and json.loads(store.path(key).read_text())['key'] == key
    store.path(key).write_text(json.dumps({'key': 'other', 'schedule': {}}))
    GainSchedule.build(joint, c, POINTS, store=store)
    assert len(solves) == 2


def test_unwritable_store_warns_and_builds(tmp_path, robot):
    blocker = tmp_path / 'file'
    blocker.write_text('')
    with pytest.warns(RuntimeWarning, match='not written'):
        got = GainSchedule.build(robot.joints[0], robot.controller, POINTS,
                                 store=ScheduleStore(blocker / 'sub'))
    assert len(got.p_grid) == POINTS


def test_default_store_from_environment(tmp_path, monkeypatch):
    monkeypatch.setenv(schedule.CACHE_ENV, 'off')
    assert ScheduleStore.default() is None
    monkeypatch.delenv(schedule.CACHE_ENV)
    assert ScheduleStore.default() is None                   # opt-in
    monkeypatch.setenv(schedule.CACHE_ENV, str(tmp_path))
    assert ScheduleStore.default().directory == tmp_path
    monkeypatch.setenv(schedule.CACHE_ENV, 'user')
    monkeypatch.setenv('XDG_CACHE_HOME', str(tmp_path))
    assert ScheduleStore.default().directory == tmp_path / 'fj_control' / 'schedules'


def test_schedule_set_through_cache_file_and_store(tmp_path, robot, solves, monkeypatch):
    """The gain server's path: ``ScheduleSet.build(robot, ScheduleSet.from_dict(file))``."""
    monkeypatch.setenv(schedule.CACHE_ENV, str(tmp_path / 'store'))
    built = ScheduleSet.build(robot)
    distinct = len({(j.stiffness, j.link_inertia, j.link_damping, j.inertia_range)
                    for j in robot.joints})
    assert len(solves) == 2 * distinct          # robust and robust_ff per distinct joint
    solves.clear()
    cache_file = tmp_path / 'gain_schedule.json'
    cache_file.write_text(json.dumps(built.to_dict()))
    cached = ScheduleSet.from_dict(json.loads(cache_file.read_text()))
    assert cached.matches(robot)
    assert ScheduleSet.build(robot, cached).to_dict() == built.to_dict() and not solves
    monkeypatch.setenv(schedule.CACHE_ENV, 'off')   # the file alone, no store
    assert ScheduleSet.build(robot, cached).to_dict() == built.to_dict() and not solves
    monkeypatch.setenv(schedule.CACHE_ENV, str(tmp_path / 'store'))
    assert ScheduleSet.build(robot).to_dict() == built.to_dict() and not solves   # the store


def test_hit_imports_no_solver(tmp_path, robot):
    """A cache hit in a fresh process does not import cvxpy (its import is most of a
    cold start)."""
    store = tmp_path / 'store'
    code = ('import sys; from fj_control.core.params import load_robot; '
            'from fj_control.core.servo import ScheduleSet; '
            'ScheduleSet.build(load_robot()); print("cvxpy" in sys.modules)')
    env = {**__import__('os').environ, schedule.CACHE_ENV: str(store)}
    first = subprocess.run([sys.executable, '-c', code], env=env, capture_output=True,
                           text=True, timeout=300, check=True)
    second = subprocess.run([sys.executable, '-c', code], env=env, capture_output=True,
                            text=True, timeout=300, check=True)
    assert first.stdout.split()[-1] == 'True' and second.stdout.split()[-1] == 'False'
