"""``fj-experiment corners``: issue 15 item 3's bars counted over the 45 sec. 4.1 cases.

Runs the sec. 4.1 grid (:func:`~fj_control.experiments.grid.joint_step`, no files) for
conventional and the methods asked for (default ``robust_ff`` and ``robust_ff_adaptive``)
and counts, per method, the cases that meet each bar (:data:`BARS`):

* settling (0.01 deg band) <= conventional's in the same case;
* overshoot <= 0.05 deg;
* no saturation: peak torque < 99.9 % of the limit;
* residual oscillation < 0.01 deg (a case that never settles has none and misses);
* zeta_min >= 0.2 (linearised loop of the case, ``grid.case_damping``; for
  ``robust_ff_adaptive`` that is the loop at its start design, the estimate frozen);
* servo delay within +-2 ms of zero.

Prints a markdown table (cases meeting each bar, and all bars at once) and the cases that
miss, per method. Deterministic.
"""
from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from typing import Callable, Sequence

from ..core.params import load_robot, validate_controller
from .grid import ERRORS, RATIOS, joint_step

DEFAULT_METHODS = ('robust_ff', 'robust_ff_adaptive')
MAX_OVERSHOOT_DEG = 0.05
MAX_OSCILLATION_DEG = 0.01
MIN_DAMPING = 0.2
MAX_DELAY_MS = 2.0
SATURATION = 0.999          # of the torque limit


def bars(limit: float) -> dict[str, Callable[[dict, dict], bool]]:
    """Bar name -> test of (row, conventional row of the same case)."""
    return {
        'settling <= conventional': lambda r, c: r['settling_ms'] <= c['settling_ms'],
        f'overshoot <= {MAX_OVERSHOOT_DEG:g} deg':
            lambda r, c: r['overshoot_deg'] <= MAX_OVERSHOOT_DEG,
        'no saturation': lambda r, c: r['peak_torque_nm'] < SATURATION * limit,
        f'residual oscillation < {MAX_OSCILLATION_DEG:g} deg':
            lambda r, c: r['residual_oscillation_deg'] < MAX_OSCILLATION_DEG,
        f'zeta_min >= {MIN_DAMPING:g}': lambda r, c: r['zeta_min'] >= MIN_DAMPING,
        f'delay within +-{MAX_DELAY_MS:g} ms': lambda r, c: abs(r['servo_delay_ms']) <= MAX_DELAY_MS,
    }


def _case(row: dict) -> tuple[float, float, float]:
    return row['inertia_ratio'], row['inertia_error'], row['stiffness_error']


def count(rows: Sequence[dict], methods: Sequence[str], limit: float) -> dict:
    """``{method: {bar: (cases met, [cases missed])}}`` plus ``'all bars'``, from grid rows
    (which must hold conventional's rows for the same cases)."""
    conventional = {_case(r): r for r in rows if r['method'] == 'conventional'}
    tests = bars(limit)
    out = {}
    for method in methods:
        mine = [r for r in rows if r['method'] == method]
        result, every = {}, [True] * len(mine)
        for name, test in tests.items():
            met = [bool(test(r, conventional[_case(r)])) for r in mine]   # NaN compares False
            every = [a and b for a, b in zip(every, met)]
            result[name] = (sum(met), [_case(r) for r, ok in zip(mine, met) if not ok])
        result['all bars'] = (sum(every), [_case(r) for r, ok in zip(mine, every) if not ok])
        out[method] = result
    return out


def table(counts: dict, cases: int) -> str:
    methods = list(counts)
    lines = [f'| bar ({cases} cases) | ' + ' | '.join(methods) + ' |',
             '|---|' + '---|' * len(methods)]
    for name in next(iter(counts.values())):
        lines.append(f'| {name} | ' + ' | '.join(str(counts[m][name][0]) for m in methods)
                     + ' |')
    return '\n'.join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog='fj-experiment corners', description=__doc__.split('\n')[0],
        epilog='example:\n  fj-experiment corners --methods robust_ff robust_ff_adaptive\n\n'
               'exit status: 0 done, 1 the run failed, 2 bad usage',
        formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--config', default=None, help='robot YAML (default config/robot.yaml)')
    parser.add_argument('--methods', nargs='+', default=list(DEFAULT_METHODS),
                        choices=['robust_ff', 'robust_ff_adaptive', 'robust', 'ppi_ff',
                                 'robust_aggressive', 'shaper_zv', 'shaper_zvd'])
    parser.add_argument('--ff-weight-d', type=float, default=None,
                        help="robust_ff's D (ControllerParams.ff_weight_d; default the config's)"
                             ': a remedy to try (a smaller D moves the slow s-loop pair up)')
    parser.add_argument('--disturbance-pole', type=float, default=None,
                        help='disturbance observer pole / resonance (ControllerParams.'
                             "disturbance_pole; default the config's)")
    args = parser.parse_args(argv)
    try:
        robot = load_robot(args.config)
        changes = {name: value for name, value in (('ff_weight_d', args.ff_weight_d),
                                                   ('disturbance_pole', args.disturbance_pole))
                   if value is not None}
        if changes:
            controller = dataclasses.replace(robot.controller, **changes)
            reason = validate_controller(controller)
            if reason:
                raise ValueError(reason)
            robot = dataclasses.replace(robot, controller=controller)
    except (OSError, ValueError) as exc:
        parser.exit(2, f'fj-experiment corners: error: {exc}\n')
    methods = tuple(dict.fromkeys(args.methods))
    start = time.perf_counter()
    try:
        rows = joint_step(None, robot, methods=('conventional',) + methods, figures=False)
    except Exception as exc:            # noqa: BLE001  one line, status 1, not a traceback
        print(f'fj-experiment corners: failed: {type(exc).__name__}: {exc}', file=sys.stderr)
        return 1
    cases = len(RATIOS) * len(ERRORS) ** 2
    counts = count(rows, methods, robot.joints[0].torque_limit)
    c = robot.controller
    print(f'# issue 15 item 3: bars over the {cases} sec. 4.1 cases (pose J/J_nom, inertia '
          f'error, stiffness error); robust_ff D = {c.ff_weight_d:g}, disturbance pole '
          f'{c.disturbance_pole:g} x resonance\n')
    print(table(counts, cases))
    for method in methods:
        missed = counts[method]['all bars'][1]
        print(f'\n{method}: misses some bar in {len(missed)} cases: '
              + ', '.join(f'({r:g}, {ie:+g}, {ke:+g})' for r, ie, ke in missed))
        for name, (_, where) in counts[method].items():
            if where and name != 'all bars':
                print(f'  {name}: ' + ', '.join(f'({r:g}, {ie:+g}, {ke:+g})'
                                                 for r, ie, ke in where))
    print(f'\n{time.perf_counter() - start:.0f} s')
    return 0


if __name__ == '__main__':
    sys.exit(main())
