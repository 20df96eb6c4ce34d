"""Issue 16, deliverable 2: the CAN loop in both layouts, each beside its floor, and the GC
and real-time option sets, in one run; writes the keys into ``bench/results.json`` (merged)
and the table into ``docs/performance.md``.

* floor (``bench.floor``): a bare 1 kHz rclpy timer with idle neighbours, 3 processes
  (the separate CAN layout: gain server, controller, bridge) and 2 (composed: gain server,
  controller + bridge);
* ``bench.can_loop`` separate (3 processes) and composed (2), real time, simulated drives;
  composed also with ``gc_freeze``, ``gc_manual`` (freeze + automatic collection off + a
  generation-0 pass every 100 ms between ticks), and where the system allows SCHED_FIFO 50
  (a FIFO floor beside it).

Missed period (the target's "late periods"): its torque had not arrived at the bridge
when the next cycle started (``late``; composed: the torque is computed inside the cycle,
so this is 0), or the next cycle started more than T/2 late (the timer's ``late``, the
floor's measure), or the timer skipped the cycle (``lost``). The floor counts its own late
and lost periods the same way. Targets (issue 16): missed periods <= 1.5 x the floor's,
p99 encoder -> torque <= the floor's p99 + 0.2 ms.

``python -m bench.loops --seconds 20`` (about 5 minutes).
"""
from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

from . import can_loop, floor
from ._table import markdown

HERE = Path(__file__).resolve().parent
DOCS = HERE.parent / 'docs' / 'performance.md'
os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')


def _fifo_allowed() -> bool:
    try:
        param = os.sched_param(1)
        os.sched_setscheduler(0, os.SCHED_FIFO, param)
    except (OSError, PermissionError):
        return False
    os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    return True


def measure(seconds: float = 20.0, domain: int = 140, fifo: bool = True) -> dict:
    """The floors and the loops, one after the other (the machine is shared: each figure
    is beside its floor from the same few minutes)."""
    t0 = time.monotonic()
    out = {'floor': {}, 'can': {}}
    fifo = fifo and _fifo_allowed()
    out['floor']['3p'] = floor.run(3, seconds, domain=domain + 1)
    out['can']['separate'] = can_loop.run(seconds, domain=domain + 2, layout='separate')
    out['floor']['2p'] = floor.run(2, seconds, domain=domain + 3)
    out['can']['composed'] = can_loop.run(seconds, domain=domain + 4, layout='composed')
    out['can']['composed_gc_freeze'] = can_loop.run(seconds, domain=domain + 5,
                                                    layout='composed', rt='gc_freeze')
    out['can']['composed_gc_manual'] = can_loop.run(seconds, domain=domain + 6,
                                                    layout='composed', rt='gc_manual')
    if fifo:
        out['floor']['2p_fifo'] = floor.run(2, seconds, domain=domain + 7, realtime=50)
        out['can']['composed_fifo'] = can_loop.run(seconds, domain=domain + 8,
                                                   layout='composed', rt='fifo')
        out['floor']['3p_fifo'] = floor.run(3, seconds, domain=domain + 9, realtime=50)
        out['can']['separate_fifo'] = can_loop.run(seconds, domain=domain + 10,
                                                   layout='separate', rt='fifo')
    out['fifo_allowed'] = fifo
    out['seconds'] = seconds
    out['wall_s'] = time.monotonic() - t0
    return out


def floor_of(m: dict, name: str) -> dict:
    """The floor a loop run is measured against: same process count and priority."""
    key = '3p' if name.startswith('separate') else '2p'
    return m['floor'][key + ('_fifo' if name.endswith('fifo') else '')]


def missed_periods(run: dict) -> int:
    """Periods a loop run got wrong, counted as its floor's are: its torque came after the
    next cycle began (``late``; separate layout), the next cycle began more than T/2 late
    (the timer's ``late``), or a cycle never ran (``lost``: the timer skipped it). The sum
    may count a period twice (a late torque before a late cycle): it never flatters."""
    t = run['tick_lateness']
    return run['late'] + t['late'] + max(t['lost'], 0)


def floor_missed_periods(fl: dict) -> int:
    """The floor's late plus lost periods (its timer's; there is no torque)."""
    return fl['late'] + max(fl['lost'], 0)


def verdict(run: dict, fl: dict) -> tuple[bool, bool]:
    """(missed periods <= 1.5 x the floor's, p99 encoder->torque <= floor p99 + 0.2 ms)."""
    return (missed_periods(run) <= 1.5 * floor_missed_periods(fl),
            run['latency_ms']['p99'] <= fl['p99_ms'] + 0.2)


def headline(m: dict) -> dict:
    """Keys for ``bench/results.json``: the issue's names for the separate layout (as
    shipped before) beside its floor, ``can_loop_<variant>_*`` for the others."""
    out = {}
    # as bench/run_all: floor_* = 2 processes (the composed CAN layout, the two-process ROS
    # loop), floor_can_* = 3 processes (the separate CAN layout)
    for key, name in (('2p', 'floor'), ('3p', 'floor_can'), ('2p_fifo', 'floor_fifo'),
                      ('3p_fifo', 'floor_can_fifo')):
        if key in m['floor']:
            f = m['floor'][key]
            out.update({f'{name}_late_periods': f['late'], f'{name}_p50_ms': f['p50_ms'],
                        f'{name}_p99_ms': f['p99_ms'], f'{name}_periods': f['periods'],
                        f'{name}_lost_periods': f['lost'],
                        f'{name}_missed_periods': floor_missed_periods(f)})
    for name, r in m['can'].items():
        prefix = 'can_loop' if name == 'separate' else f'can_loop_{name.replace("separate_", "")}'
        if not r['periods']:       # the bridge never went operational: nothing measured
            out[f'{prefix}_periods'] = 0
            out[f'{prefix}_not_measured'] = str(r['counters'])
            continue
        fl = floor_of(m, name)
        late_ok, p99_ok = verdict(r, fl)
        out.update({
            f'{prefix}_late_periods': r['late'], f'{prefix}_periods': r['periods'],
            f'{prefix}_missing': r['missing'],
            f'{prefix}_p50_ms': r['latency_ms']['p50'], f'{prefix}_p99_ms': r['latency_ms']['p99'],
            f'{prefix}_max_ms': r['latency_ms']['max'],
            f'{prefix}_tick_late_periods': r['tick_lateness']['late'],
            f'{prefix}_tick_p99_ms': r['tick_lateness']['p99_ms'],
            f'{prefix}_tick_lost_periods': r['tick_lateness']['lost'],
            f'{prefix}_missed_periods': missed_periods(r),
            f'{prefix}_missed_ratio_to_floor': missed_periods(r) / max(floor_missed_periods(fl), 1),
            f'{prefix}_late_ratio_to_floor': r['late'] / max(fl['late'], 1),
            f'{prefix}_tick_late_ratio_to_floor': r['tick_lateness']['late'] / max(fl['late'], 1),
            f'{prefix}_p99_minus_floor_p99_ms': r['latency_ms']['p99'] - fl['p99_ms'],
            f'{prefix}_target_late_met': late_ok, f'{prefix}_target_p99_met': p99_ok,
            f'{prefix}_gc_passes': sum(sum(g['count']) for g in r['gc'].values()),
            f'{prefix}_old_torques': r['counters'].get('old_torques', 0),
        })
        for role, cpu in r['cpu_percent'].items():
            out[f'{prefix}_cpu_{role}_percent'] = cpu
    return out


def _gc(r: dict) -> str:
    passes = sum(sum(g['count']) for g in r['gc'].values())
    longest = max((max(g['max_ms']) for g in r['gc'].values()), default=0.0)
    return f'{passes} GC passes (longest {longest:.2f} ms)'


LABELS = {'separate': 'separate: gain server, controller, bridge (3 processes)',
          'composed': 'composed: gain server, controller + bridge (2 processes)',
          'composed_gc_freeze': 'composed, gc.freeze after start-up',
          'composed_gc_manual': 'composed, gc.freeze + no automatic GC + gen-0 pass every '
                                '100 ms',
          'composed_fifo': 'composed, SCHED_FIFO 50 + gc.freeze',
          'separate_fifo': 'separate, SCHED_FIFO 50 + gc.freeze'}


def table(m: dict) -> str:
    rows = [('loop (1 kHz, simulated drives, real time)', 'missed periods (torque late + '
             'timer late + lost)', 'encoder->torque p50 / p99 / max [ms]', 'timer: late / lost '
             '/ p99 [ms]', 'floor (same layout): missed / p99 [ms]', 'targets: missed <= 1.5x, '
             'p99 <= +0.2 ms', 'CPU, GC')]
    for key, f in m['floor'].items():
        rows.append((f'floor: bare timer, {f["processes"]} processes'
                     + (', SCHED_FIFO 50' if f['realtime'] else ''),
                     f'{floor_missed_periods(f)} of {f["periods"] + max(f["lost"], 0)}', '-',
                     f'{f["late"]} / {f["lost"]} / {f["p99_ms"]:.3f}', '-', '-', '-'))
    for name, r in m['can'].items():
        fl = floor_of(m, name)
        if not r['periods']:
            rows.append((LABELS[name], 'not measured: the bridge never went operational',
                         '-', '-', '-', '-', str(r['counters'])))
            continue
        late_ok, p99_ok = verdict(r, fl)
        lat, tl = r['latency_ms'], r['tick_lateness']
        cpu = ', '.join(f'{k} {v:.0f} %' for k, v in r['cpu_percent'].items())
        missed, floor_missed = missed_periods(r), floor_missed_periods(fl)
        rows.append((LABELS[name], f'{missed} of {r["periods"] + max(tl["lost"], 0)} '
                     f'({r["late"]} + {tl["late"]} + {max(tl["lost"], 0)})',
                     f'{lat["p50"]:.3f} / {lat["p99"]:.3f} / {lat["max"]:.1f}',
                     f'{tl["late"]} / {tl["lost"]} / {tl["p99_ms"]:.3f}',
                     f'{floor_missed} / {fl["p99_ms"]:.3f}',
                     f'missed x{missed / max(floor_missed, 1):.2f} '
                     f'{"met" if late_ok else "missed"}; p99 '
                     f'{lat["p99"] - fl["p99_ms"]:+.3f} ms {"met" if p99_ok else "missed"}',
                     f'{cpu}; {_gc(r)}'))
    return markdown(rows)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--seconds', type=float, default=20.0)
    parser.add_argument('--domain', type=int, default=140)
    parser.add_argument('--no-write', action='store_true')
    parser.add_argument('--no-fifo', action='store_true', help='skip the SCHED_FIFO runs')
    args = parser.parse_args(argv)
    m = measure(args.seconds, args.domain, not args.no_fifo)
    text = table(m)
    print(text)
    h = headline(m)
    print(json.dumps(h, indent=1))
    if not args.no_write:
        path = HERE / 'results.json'
        data = json.loads(path.read_text()) if path.exists() else {}
        data.update(h)
        path.write_text(json.dumps(data, indent=2) + '\n')
        (HERE / 'loops.json').write_text(json.dumps(m, indent=1, default=str) + '\n')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
