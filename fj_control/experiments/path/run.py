"""``fj-experiment path``: every method on the sec. 4.2 path, the metrics (step 6 of
``fj_control.experiments.path``), CSV, table and command line.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

from ...core.params import RobotConfig, load_robot
from ...core.robot_model import RobotModel
from ...progress import progress
from ..grid import GainBook, write_csv as write_table
from .control import (GRID_POINTS, PATH_METHODS, REDESIGN_PERIOD, design_ratios, method_setup,
                      pose_ratios)
from .figures import path_figures
from .coupled import COUPLED_METHOD, coupled_damping, simulate_coupled, smooth_path_trajectory
from .geometry import PathDistance, RoundedRectangle
from .reference import PathTrajectory, path_trajectory
from .simulation import (GRAVITY_MODES, SimulationLog, coupled_loop_damping, simulate_path,
                         tool_points)

CSV_COLUMNS = ('method', 'max_path_error_mm', 'rms_path_error_mm', 'duration_s', 'hold_error_mm',
               'peak_torque_ratio')


@dataclass
class PathRun:
    """Everything one call of :func:`run_path` computed (for figures and tests)."""

    path: RoundedRectangle
    ref: PathTrajectory
    ratios: np.ndarray               # design M_ii(q_0) / link_inertia per axis
    inertia_span: np.ndarray         # (2, 6): min and max of M_ii(q) / M_ii(q_0) along the path
    tool: dict[str, np.ndarray]       # method -> (n, 3) tool points of the true links
    error: dict[str, np.ndarray]      # method -> (n,) path error [m]
    torque: dict[str, np.ndarray]
    rows: list[dict]
    logs: dict[str, SimulationLog] = field(default_factory=dict)   # method -> time grid etc.
    elapsed: dict[str, float] = field(default_factory=dict)        # method -> wall time [s]


def run_path(out_dir: Path | str | None = None, methods: Sequence[str] = PATH_METHODS,
             robot: RobotConfig | None = None, model: RobotModel | None = None,
             path: RoundedRectangle | None = None, figures: bool = True,
             details: bool = False, gravity: str = 'drive', damping: bool = True,
             pose_gain: bool = True, redesign_period: float = REDESIGN_PERIOD,
             grid_points: int = GRID_POINTS, rigid_body: str = 'compiled',
             **trajectory_options):
    """Run the sec. 4.2 path for each method; one row per method (CSV/figures in ``out_dir``).

    Rows: ``method``, ``max_path_error_mm``, ``rms_path_error_mm``, ``duration_s`` (the
    method's motion, without the hold: for the shapers the shaped one, later by the
    largest shaper delay), plus ``end_path_error_mm`` = ``hold_error_mm`` (the tool error at
    the end of the hold; path.csv carries the latter),
    ``peak_torque_ratio`` (largest |tau| / limit), ``command_path_error_mm`` (largest
    distance of the tool at the *commanded* joint angles to the path: 0 but for the
    shapers, whose per-axis shaping bends the path), ``switches`` (design changes of the
    ``*_posesched`` methods) and, with ``damping``, ``zeta_min`` and ``zeta_hz``
    (:func:`coupled_loop_damping` at the start pose). The errors are over the method's
    whole record (motion and 0.3 s hold). ``gravity``, ``pose_gain``, ``redesign_period``,
    ``grid_points``: see :func:`simulate_path`. ``robust_ff_coupled`` runs on its own C^4
    reference of the same path (``coupled.smooth_path_trajectory``, built once, 0.11 s
    longer) with the coupled inverse model (``coupled.simulate_coupled``); its ``zeta_min``
    is that of its own loop (``coupled.coupled_damping``). With ``details`` returns a
    :class:`PathRun` instead of the rows. ``rigid_body``: the plant's rigid-body dynamics
    and gravity feedforward compiled (default) or through pinocchio, the reference
    (:func:`simulate_path`; the rows agree to rounding). The damping is linearised on
    the pinocchio plant either way.
    """
    robot = robot or load_robot()
    model = model or RobotModel()
    path = path or RoundedRectangle()
    joints = robot.joints
    for method in methods:
        if method not in ('ppi_ff', COUPLED_METHOD):
            method_setup(method)                  # unknown names fail before any work
    ref = path_trajectory(model, joints, path, robot.controller.period, **trajectory_options)
    ratios = design_ratios(model, joints, ref.q[0])
    visited = pose_ratios(model, joints, ref.q[::20]) / ratios
    books = [GainBook(j, robot.controller) for j in joints]
    distance = PathDistance(path)
    run = PathRun(path, ref, ratios, np.array([visited.min(0), visited.max(0)]), {}, {}, {}, [])
    limits = np.array([j.torque_limit for j in joints])
    smooth = None
    for method in (bar := progress(methods, desc='sec. 4.2 path', unit='method')):
        bar.set_postfix_str(method)
        start = time.perf_counter()
        if method == COUPLED_METHOD:      # its own C^4 reference of the same path (coupled.py)
            smooth = smooth or smooth_path_trajectory(model, joints, path, robot.controller.period)
            log = SimulationLog(smooth.t, smooth.duration, reference=smooth)
            link, torque = simulate_coupled(smooth, model, joints, robot, ratios,
                                            rigid_body=rigid_body)
        else:
            log = SimulationLog(ref.t, ref.duration)
            link, torque = simulate_path(method, ref, model, joints, robot, ratios, books,
                                         gravity=gravity, pose_gain=pose_gain,
                                         redesign_period=redesign_period,
                                         grid_points=grid_points, log=log,
                                         rigid_body=rigid_body)
        tool = tool_points(model, link)
        error = distance(tool)
        run.tool[method], run.error[method], run.torque[method] = tool, error, torque
        run.logs[method] = log
        row = {'method': method, 'max_path_error_mm': 1e3 * float(error.max()),
               'rms_path_error_mm': 1e3 * float(np.sqrt(np.mean(error ** 2))),
               'duration_s': log.duration, 'end_path_error_mm': 1e3 * float(error[-1]),
               'hold_error_mm': 1e3 * float(error[-1]),
               'peak_torque_ratio': float(np.max(np.abs(torque) / limits)),
               'command_path_error_mm': 1e3 * float(
                   distance(tool_points(model, log.reference.q)).max()),
               'switches': log.switches}
        if damping and method == COUPLED_METHOD:
            zeta, hz = coupled_damping(ref.q[0], model, joints, robot, ratios)
            row['zeta_min'], row['zeta_hz'] = float(zeta.min()), float(hz[np.argmin(zeta)])
        elif damping:
            row['zeta_min'], row['zeta_hz'] = coupled_loop_damping(
                method, ref.q[0], model, joints, robot, ratios, books)
        run.rows.append(row)
        run.elapsed[method] = time.perf_counter() - start
    if out_dir is not None:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        write_csv(out / 'path.csv', run.rows)
        if figures:
            path_figures(out, run)
    return run if details else run.rows


def write_csv(path: Path, rows: list[dict]) -> None:
    """``path.csv``: the issue's four columns."""
    write_table(path, rows, CSV_COLUMNS)


def markdown_table(rows: list[dict]) -> str:
    """One line per method: path errors, motion duration, how far the command itself leaves
    the path, peak torque, coupled-loop damping."""
    head = ['method', 'max path error [mm]', 'RMS path error [mm]', 'duration [s]',
            'error at end of hold [mm]', 'command off path [mm]', 'peak torque / limit',
            'coupled loop zeta_min (at Hz)']
    lines = ['| ' + ' | '.join(head) + ' |', '|' + '---|' * len(head)]
    for r in rows:
        zeta = (f"{r['zeta_min']:.3f} ({r['zeta_hz']:.1f})" if 'zeta_min' in r else '-')
        lines.append(f"| {r['method']} | {r['max_path_error_mm']:.3f} | {r['rms_path_error_mm']:.3f}"
                     f" | {r['duration_s']:.3f} | {r.get('end_path_error_mm', math.nan):.3f}"
                     f" | {r.get('command_path_error_mm', math.nan):.3f}"
                     f" | {r['peak_torque_ratio']:.2f} | {zeta} |")
    return '\n'.join(lines)

# --- command line --------------------------------------------------------------------------

def main_path(argv: list[str] | None = None) -> int:
    """``fj-experiment path --out DIR``: run, print the table, write CSV and figures."""
    parser = argparse.ArgumentParser(
        prog='fj-experiment path', description='sec. 4.2: six-axis path following',
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog='examples:\n  fj-experiment path --out results/path\n'
               '  fj-experiment path --methods conventional robust_ff --no-figures\n\n'
               'exit status: 0 done, 1 the run failed, 2 bad usage')
    parser.add_argument('--out', type=Path, default=Path('results'), help='output folder')
    parser.add_argument('--config', type=Path, default=None,
                        help='robot YAML (default config/robot.yaml)')
    parser.add_argument('--methods', nargs='+', default=list(PATH_METHODS),
                        choices=list(PATH_METHODS))
    parser.add_argument('--gravity', default='drive', choices=GRAVITY_MODES,
                        help='how gravity compensation is applied (see simulate_path)')
    parser.add_argument('--no-pose-gain', action='store_true',
                        help='keep the robust gains of the start pose (see simulate_path)')
    parser.add_argument('--redesign-ms', type=float, default=1e3 * REDESIGN_PERIOD,
                        help='design switching period of the *_posesched methods [ms]')
    parser.add_argument('--no-figures', action='store_true')
    parser.add_argument('--rigid-body', default='compiled', choices=('compiled', 'pinocchio'),
                        help="the plant's rigid-body dynamics and the gravity feedforward: "
                             'compiled (default) or through pinocchio (the reference; the '
                             'same rows to rounding)')
    args = parser.parse_args(argv)
    try:
        robot = load_robot(args.config)
    except (OSError, ValueError) as exc:
        parser.exit(2, f'fj-experiment path: error: --config: {exc}\n')
    start = time.perf_counter()
    try:
        run = run_path(args.out, tuple(dict.fromkeys(args.methods)), robot,
                       figures=not args.no_figures, details=True, gravity=args.gravity,
                       pose_gain=not args.no_pose_gain, redesign_period=1e-3 * args.redesign_ms,
                       rigid_body=args.rigid_body)
    except Exception as exc:            # noqa: BLE001  one line, status 1, not a traceback
        print(f'fj-experiment path: failed: {type(exc).__name__}: {exc}', file=sys.stderr)
        return 1
    elapsed = time.perf_counter() - start
    path = run.path
    print(f'# sec. 4.2 path: {path.size[0]:g} m x {path.size[1]:g} m rectangle, corner radius '
          f'{path.radius:g} m, centre {tuple(path.centre)} m, {path.length:.3f} m, '
          f'{run.ref.duration:.3f} s; gravity {args.gravity}\n')
    print(markdown_table(run.rows))
    print('\ndesign inertia M_ii(q0) / link_inertia: '
          + ', '.join(f'{r:.2f}' for r in run.ratios))
    print('M_ii along the path / M_ii(q0): '
          + ', '.join(f'{lo:.2f}-{hi:.2f}' for lo, hi in run.inertia_span.T))
    print('wall time per method [s]: '
          + ', '.join(f'{m} {t:.2f}' for m, t in run.elapsed.items()))
    print(f'{len(run.rows)} methods in {elapsed:.1f} s; table in {args.out / "path.csv"}')
    return 0


if __name__ == '__main__':
    sys.exit(main_path())
