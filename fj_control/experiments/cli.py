"""``fj-experiment``: the paper's experiments, offline (no ROS in the loop).

``fj-experiment joint-step --out DIR`` runs the sec. 4.1 grid (:mod:`.grid`),
``fj-experiment path --out DIR`` the sec. 4.2 six-axis path (:mod:`.path`),
``fj-experiment tune-robust`` the sweep of the robust method's lambda and D (:mod:`.tuning`).
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from ..core.params import load_robot
from .grid import DEFAULT_JERK, MOVE_DEG, joint_step, markdown_table, summary_table


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog='fj-experiment', description=__doc__.split('\n')[0])
    sub = parser.add_subparsers(dest='command', required=True)
    step = sub.add_parser('joint-step', help='sec. 4.1: axis-1 10-degree move across poses')
    step.add_argument('--out', type=Path, default=Path('results'), help='output folder')
    step.add_argument('--config', type=Path, default=None, help='robot YAML (default config/robot.yaml)')
    step.add_argument('--jerk', type=float, default=DEFAULT_JERK, help='reference jerk limit [rad/s^3]')
    step.add_argument('--no-figures', action='store_true')
    tune = sub.add_parser('tune-robust', help='sweep lambda and D of the robust method over '
                          'the sec. 4.1 grid against its constraints (fj_control/experiments/tuning.py)')
    tune.add_argument('--config', type=Path, default=None, help='robot YAML')
    tune.add_argument('--slopes', type=float, nargs='+', default=None, help='lambda values')
    tune.add_argument('--weights-d', type=float, nargs='+', default=None, help='D values')
    sub.add_parser('path', add_help=False,
                   help='sec. 4.2: six-axis rectangle path on the coupled plant (see path --help)')
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ['path']:
        from .path import main_path     # the path's modules load only for this command
        return main_path(argv[1:])
    args = parser.parse_args(argv)
    if args.command == 'joint-step':
        robot = load_robot(args.config)
        start = time.perf_counter()
        rows = joint_step(args.out, robot, jerk=args.jerk, figures=not args.no_figures)
        elapsed = time.perf_counter() - start
        print(f'# sec. 4.1 joint step: axis 1, {MOVE_DEG:g} deg, jerk-limited at {args.jerk:g} rad/s^3\n')
        print(summary_table(rows, robot.joints[0]))
        print()
        print(markdown_table(rows))
        print('\n(peer methods per case: see the CSV)')
        print(f'\n{len(rows)} cases in {elapsed:.1f} s; table in {args.out / "joint_step.csv"}')
    elif args.command == 'tune-robust':
        from . import tuning
        robot = load_robot(args.config)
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
