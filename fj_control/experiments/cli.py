"""``fj-experiment``: the paper's experiments, offline (no ROS in the loop).

``fj-experiment joint-step --out DIR`` runs the sec. 4.1 grid (:mod:`.grid`),
``fj-experiment path --out DIR`` the sec. 4.2 six-axis path (:mod:`.path`),
``fj-experiment tune-robust`` the sweep of the robust method's lambda and D (:mod:`.tuning`),
``fj-experiment corners`` the bars of issue 15 item 3 over the 45 cases (:mod:`.corners`).
Exit status: 0 done, 1 the run failed (one line on stderr), 2 bad usage (docs/commands.md).
"""
from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

from ..core.params import load_robot
from .grid import (DEFAULT_JERK, ERRORS, METHODS, MOVE_DEG, RATIOS, TABLE_METHODS, joint_step,
                   markdown_table, summary_table)

EPILOG = '''examples:
  fj-experiment joint-step --out results                  # the whole sec. 4.1 grid
  fj-experiment joint-step --methods conventional robust --poses 0.5 2 --no-figures
  fj-experiment path --out results/path --methods robust_ff ppi_ff
  fj-experiment tune-robust --slopes 30 40 --weights-d 60 80
  fj-experiment corners --methods robust_ff robust_ff_adaptive

exit status: 0 done, 1 the run failed, 2 bad usage'''

STEP_EPILOG = '''examples:
  fj-experiment joint-step --out results
  fj-experiment joint-step --methods conventional robust_ff --poses 1.0 --errors 0 --no-figures

--poses are load-inertia ratios J_L / nominal (the sec. 4.1 "poses"); each must lie in the
joint's inertia_range. --errors are the true inertia and stiffness errors (relative).
conventional always runs: the reductions in the tables are against it.'''


def _positive(text: str) -> float:
    value = float(text)
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f'must be positive and finite, got {text!r}')
    return value


def _error(text: str) -> float:
    value = float(text)
    if not (math.isfinite(value) and -1.0 < value < 1.0):
        raise argparse.ArgumentTypeError(f'must be in (-1, 1), got {text!r}')
    return value


def parser() -> argparse.ArgumentParser:
    """The command line (sub-commands ``joint-step``, ``tune-robust``, ``path``)."""
    top = argparse.ArgumentParser(prog='fj-experiment', description=__doc__.split('\n')[0],
                                  epilog=EPILOG,
                                  formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = top.add_subparsers(dest='command', required=True)
    step = sub.add_parser('joint-step', help='sec. 4.1: axis-1 10-degree move across poses',
                          epilog=STEP_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    step.add_argument('--out', type=Path, default=Path('results'), help='output folder')
    step.add_argument('--config', type=Path, default=None,
                      help='robot YAML (default config/robot.yaml)')
    step.add_argument('--jerk', type=_positive, default=DEFAULT_JERK,
                      help='reference jerk limit [rad/s^3]')
    step.add_argument('--methods', nargs='+', default=list(METHODS), choices=list(METHODS),
                      metavar='METHOD', help='methods to run (default all: %(default)s)')
    step.add_argument('--poses', nargs='+', type=_positive, default=list(RATIOS),
                      metavar='RATIO', help='load-inertia ratios (default %(default)s)')
    step.add_argument('--errors', nargs='+', type=_error, default=list(ERRORS), metavar='ERR',
                      help='model errors of inertia and stiffness (default %(default)s)')
    step.add_argument('--no-figures', action='store_true')
    tune = sub.add_parser('tune-robust', help='sweep lambda and D of the robust method over '
                          'the sec. 4.1 grid against its constraints (experiments/tuning.py)',
                          epilog='example:\n  fj-experiment tune-robust --slopes 30 40 '
                          '--weights-d 60 80', formatter_class=argparse.RawDescriptionHelpFormatter)
    tune.add_argument('--config', type=Path, default=None, help='robot YAML')
    tune.add_argument('--slopes', type=_positive, nargs='+', default=None, help='lambda values')
    tune.add_argument('--weights-d', type=_positive, nargs='+', default=None, help='D values')
    sub.add_parser('path', add_help=False,
                   help='sec. 4.2: six-axis rectangle path on the coupled plant (see path --help)')
    sub.add_parser('corners', add_help=False,
                   help='robust_ff and robust_ff_adaptive against the bars of issue 15 item 3 '
                        'over the 45 sec. 4.1 cases (see corners --help)')
    return top


def main(argv: list[str] | None = None) -> int:
    """Run one sub-command; 0 done, 1 failed (the reason on stderr), 2 bad usage."""
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ['path']:
        from .path import main_path     # the path's modules load only for this command
        return main_path(argv[1:])
    if argv[:1] == ['corners']:         # issue 15 item 3's bars over the 45 cases
        from .corners import main as main_corners
        return main_corners(argv[1:])
    top = parser()
    args = top.parse_args(argv)         # bad usage: argparse exits with status 2
    try:
        robot = load_robot(args.config)
    except (OSError, ValueError) as exc:
        top.exit(2, f'fj-experiment: error: --config: {exc}\n')
    try:
        if args.command == 'joint-step':
            return _joint_step(top, args, robot)
        return _tune(args, robot)
    except Exception as exc:            # noqa: BLE001  one line, status 1, not a traceback
        print(f'fj-experiment {args.command}: failed: {type(exc).__name__}: {exc}', file=sys.stderr)
        return 1


def _joint_step(top, args, robot) -> int:
    lo, hi = robot.joints[0].inertia_range
    outside = [p for p in args.poses if not lo <= p <= hi]
    if outside:
        top.exit(2, f'fj-experiment: error: --poses {outside} outside the inertia range '
                    f'[{lo:g}, {hi:g}] of {robot.joints[0].name}\n')
    methods = tuple(dict.fromkeys(['conventional'] + list(args.methods)))   # the baseline
    start = time.perf_counter()
    rows = joint_step(args.out, robot, methods=methods, jerk=args.jerk,
                      figures=not args.no_figures, ratios=tuple(dict.fromkeys(args.poses)),
                      errors=tuple(dict.fromkeys(args.errors)))
    elapsed = time.perf_counter() - start
    print(f'# sec. 4.1 joint step: axis 1, {MOVE_DEG:g} deg, jerk-limited at {args.jerk:g} rad/s^3\n')
    print(summary_table(rows, robot.joints[0], methods=methods))
    print()
    print(markdown_table(rows, methods=[m for m in TABLE_METHODS if m in methods]))
    print('\n(peer methods per case: see the CSV)')
    print(f'\n{len(rows)} cases in {elapsed:.1f} s; table in {args.out / "joint_step.csv"}')
    return 0


def _tune(args, robot) -> int:
    from . import tuning
    rows = tuning.sweep(robot, args.slopes or tuning.SLOPES, args.weights_d or tuning.WEIGHTS_D)
    print(tuning.table(rows))
    chosen = tuning.best(rows)
    print('\nbars: no saturation, overshoot <= %g deg, zeta_min >= %g in all 45 cases; '
          % (tuning.MAX_OVERSHOOT_DEG, tuning.MIN_DAMPING)
          + ('none met' if chosen is None else
             f'best: lambda = {chosen.slope:g}, D = {chosen.weight_d:g}'))
    return 0


if __name__ == '__main__':
    sys.exit(main())
