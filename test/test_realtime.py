"""Real-time options: applied when the system allows, refused with a logged cause otherwise,
never half-applied. FIFO and mlockall run in a child process (not in the test runner)."""
from __future__ import annotations

import gc
import json
import os
import subprocess
import sys

import pytest

from fj_control.nodes import realtime
from fj_control.nodes.realtime import RealtimeOptions, apply_realtime


class Log:
    def __init__(self):
        self.lines = []

    def info(self, message):
        self.lines.append(('info', message))

    def warning(self, message):
        self.lines.append(('warning', message))


def test_defaults_change_nothing():
    log, threshold, frozen = Log(), gc.get_threshold(), gc.get_freeze_count()
    out = apply_realtime(RealtimeOptions(), log)
    assert set(out.values()) == {'off'} and not log.lines
    assert gc.get_threshold() == threshold and gc.get_freeze_count() == frozen


@pytest.mark.parametrize('bad', [dict(fifo_priority=100), dict(fifo_priority=-1),
                                 dict(fifo_priority=1.5), dict(gc_threshold0=-5),
                                 dict(cpus=(-1,))])
def test_bad_options_are_rejected(bad):
    with pytest.raises(ValueError):
        RealtimeOptions(**bad)


def test_gc_freeze_and_threshold():
    log, threshold = Log(), gc.get_threshold()
    junk = [[i] for i in range(1000)]
    try:
        out = apply_realtime(RealtimeOptions(gc_freeze=True, gc_threshold0=5000), log)
        assert out['gc_freeze'] == 'applied' and out['gc_threshold0'] == 'applied'
        assert gc.get_freeze_count() >= len(junk)          # the live objects are frozen
        assert gc.get_threshold()[0] == 5000
        assert [kind for kind, _ in log.lines] == ['info', 'info']
    finally:
        gc.unfreeze()
        gc.set_threshold(*threshold)


def test_affinity_applied_and_refused():
    allowed = os.sched_getaffinity(0)
    log = Log()
    try:
        out = apply_realtime(RealtimeOptions(cpus=(min(allowed),)), log)
        assert out['cpus'] == 'applied' and os.sched_getaffinity(0) == {min(allowed)}
    finally:
        os.sched_setaffinity(0, allowed)
    log = Log()
    out = apply_realtime(RealtimeOptions(cpus=(4095,)), log)
    assert out['cpus'].startswith('refused') and os.sched_getaffinity(0) == allowed
    assert log.lines[0][0] == 'warning' and 'CPUs allowed here' in log.lines[0][1]


CHILD = '''
import json, os, sys
from fj_control.nodes.realtime import RealtimeOptions, apply_realtime, unlock_memory
class Log:
    lines = []
    def info(self, m): self.lines.append(('info', m))
    def warning(self, m): self.lines.append(('warning', m))
log = Log()
out = apply_realtime(RealtimeOptions(fifo_priority=10, lock_memory=True), log)
policy = os.sched_getscheduler(0)
locked = [l for l in open('/proc/self/status') if l.startswith('VmLck')][0].split()[1]
os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
unlock_memory()
print(json.dumps({'out': out, 'fifo': policy == os.SCHED_FIFO, 'locked_kb': int(locked),
                  'log': log.lines}))
'''


def test_fifo_and_mlockall_report_what_happened():
    done = subprocess.run([sys.executable, '-c', CHILD], capture_output=True, text=True,
                          timeout=120, check=True)
    r = json.loads(done.stdout.strip().splitlines()[-1])
    assert r['fifo'] == (r['out']['fifo_priority'] == 'applied')
    assert (r['locked_kb'] > 0) == (r['out']['lock_memory'] == 'applied')
    for name, hint in (('fifo_priority', 'CAP_SYS_NICE'), ('lock_memory', 'memlock')):
        lines = [m for _, m in r['log'] if name in m]
        assert len(lines) == 1
        if r['out'][name] != 'applied':
            assert r['out'][name].startswith('refused') and hint in lines[0]


def test_collect_young_runs_a_pass():
    before = gc.get_stats()[0]['collections']
    realtime.collect_young()
    assert gc.get_stats()[0]['collections'] == before + 1


def test_switch_interval_applied_and_bad_values_rejected():
    log, before = Log(), sys.getswitchinterval()
    try:
        out = apply_realtime(RealtimeOptions(switch_interval=0.0005), log)
        assert out['switch_interval'] == 'applied'
        assert sys.getswitchinterval() == pytest.approx(0.0005)
    finally:
        sys.setswitchinterval(before)
    for bad in (0.0, -1.0, 2.0, 'fast'):
        with pytest.raises(ValueError, match='switch_interval'):
            RealtimeOptions(switch_interval=bad)
