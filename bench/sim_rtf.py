"""The simulator's real-time factors side by side (issue 16, deliverable 3): medians of
``repeats`` runs each, with the reference (numpy) path of the same run beside.

* **decoupled, 6 joints offline**: ``JointController`` (robust) on ``JointPlant``
  (``bench.sim_speed.offline``): tick by tick with the compiled kernels, the same with
  the numpy kernels, and the fused compiled loop (``run_closed_loop``). Target 200x.
* **coupled six-axis robot offline**: gravity feedforward + controller + the coupled
  plant (RK4 at T/4; ``bench.sim_speed.robot_loop``): the whole loop compiled
  (``fj_plant_sim.robot_loop``, the articulated-body algorithm and gravity compiled),
  beside the previous path tick by tick (pinocchio ``aba``, the plant's arithmetic compiled
  by ``coupled_kernels``, and its numpy step). Target 20x.
* **lockstep over ROS**: plant and controller nodes stepping on the plant's clock
  (``bench.ros_loop.lockstep``: ``composed_direct``, the one process with the direct
  coupling that ``fj-sim``'s lockstep runs use, ``combined_events``, one process over DDS,
  and the two processes of ``events``). Target 5x.

``python -m bench.sim_rtf`` prints the table; ``--json`` the numbers as well.
"""
from __future__ import annotations

import argparse
import json
import os

import numpy as np

from . import ros_loop, sim_speed
from ._table import markdown

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')

TARGETS = {'decoupled': 200.0, 'coupled': 20.0, 'lockstep': 5.0}


def _med(values) -> float:
    return float(np.median(values))


def measure(repeats: int = 3, domain: int = 185, lockstep_seconds: float = 3.0,
            lockstep: bool = True) -> dict:
    """Every real-time factor, ``repeats`` runs each (lists); ``lockstep=False`` leaves out
    the ROS rows (offline only)."""
    off = sim_speed.offline(repeats=repeats)
    coupled = {'compiled': [], 'aba': [], 'numpy': [], 'plant_us_compiled': [],
               'plant_us_numpy': [], 'gravity_us': [], 'controller_us': [],
               'max_link_difference_rad': []}
    for _ in range(repeats):
        fast = sim_speed.robot_loop(plant_kernel='numba')
        slow = sim_speed.robot_loop(plant_kernel='numpy')
        coupled['compiled'].append(fast['rtf'])
        coupled['aba'].append(fast['aba_rtf'])
        coupled['numpy'].append(slow['aba_rtf'])
        coupled['max_link_difference_rad'].append(max(fast['max_link_difference_rad'],
                                                      slow['max_link_difference_rad']))
        coupled['plant_us_compiled'].append(_med(fast['plant']))
        coupled['plant_us_numpy'].append(_med(slow['plant']))
        coupled['gravity_us'].append(_med(fast['gravity']))
        coupled['controller_us'].append(_med(fast['controller']))
    lockstep_runs = {}
    for i, name in enumerate(('composed_direct', 'combined_events', 'events')
                              if lockstep else ()):
        lockstep_runs[name] = [ros_loop.lockstep(name, lockstep_seconds, 1.0,
                                                 domain=domain + i)['realtime_factor']
                               for _ in range(repeats)]
    return {'decoupled': {'tick_compiled': off['today'], 'tick_numpy': off['numpy'],
                          'fused': off['fused']},
            'coupled': coupled, 'lockstep': lockstep_runs}


def table(m: dict) -> str:
    d, c, s = m['decoupled'], m['coupled'], m['lockstep']

    def verdict(value: float, key: str) -> str:
        return f'{TARGETS[key]:g}x: **{"met" if value >= TARGETS[key] else "missed"}**'
    best_lock = max((_med(v) for v in s.values()), default=float('nan'))
    rows = [
        ('what', 'median [x real time]', 'reference in the same run', 'target'),
        ('decoupled, 6 joints offline, fused compiled loop', f'{_med(d["fused"]):.0f}',
         f'tick by tick: compiled {_med(d["tick_compiled"]):.1f}, numpy '
         f'{_med(d["tick_numpy"]):.1f}', verdict(_med(d['fused']), 'decoupled')),
        ('coupled six-axis robot offline (gravity ff + controller + plant), compiled loop',
         f'{_med(c["compiled"]):.1f}',
         f'tick by tick with pinocchio aba {_med(c["aba"]):.1f} (numpy plant step '
         f'{_med(c["numpy"]):.1f}); per tick there: plant '
         f'{_med(c["plant_us_compiled"]):.0f} us (numpy {_med(c["plant_us_numpy"]):.0f}), '
         f'gravity ff {_med(c["gravity_us"]):.0f} us, controller '
         f'{_med(c["controller_us"]):.0f} us; largest link-angle difference '
         f'{max(c["max_link_difference_rad"]):.1e} rad', verdict(_med(c['compiled']), 'coupled')),
    ]
    if s:
        rows.append(('lockstep over ROS, 6 joints', f'{best_lock:.2f}',
                     ', '.join(f'{k} {_med(v):.2f}' for k, v in s.items()),
                     verdict(best_lock, 'lockstep')))
    return markdown(rows)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--repeats', type=int, default=3)
    parser.add_argument('--domain', type=int, default=185)
    parser.add_argument('--json', action='store_true', help='print the numbers too')
    parser.add_argument('--offline', action='store_true',
                        help='only the offline rows (no ROS lockstep)')
    args = parser.parse_args(argv)
    m = measure(args.repeats, args.domain, lockstep=not args.offline)
    print(table(m))
    if args.json:
        print(json.dumps(m, indent=1))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
