"""``fj-identify``: run the identification experiment, fit, write the outputs.

    fj-identify sim --true-params TRUE.yaml --joint axis1 [--plant decoupled|coupled]
                    [--pose q1,...,q6 | --poses FILE] --out DIR
    fj-identify ros --joint axis1 --out DIR            (against running nodes)
    fj-identify can --true-params TRUE.yaml --joint axis1 --out DIR   (simulated CiA 402)

The controller side (hold loop, pre-check, start values) uses ``--params-file``
(default ``config/robot.yaml``); the true robot of ``sim``/``can`` is only given to the
plant and, after the fit, to the comparison table. Outputs in DIR: ``identified.yaml``
(only when the fit is good enough), ``identification.csv``, ``bode_<joint>.png``,
``run_<joint>[_<pose>].npz``; ``sim --compare`` adds the sec. 4.1 step table
(``step_comparison.csv``).

``--record FILE.mcap`` (sim through the nodes, ros, can) records the run's ``/fj/*``
topics, ``/diagnostics`` and ``/clock`` (fj_control.recording); with ``--poses`` one
file per pose, ``FILE_pose<k>.mcap``.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from fj_control.core.params import ParameterError, RobotConfig, load_robot

from . import analysis, output
from .experiment import RefusedError, Settings
from .fit import FitError


def _floats(text: str) -> tuple[float, ...]:
    try:
        return tuple(float(v) for v in text.split(','))
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f'expected comma-separated numbers, got {text!r}') \
            from exc


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog='fj-identify', description=__doc__.split('\n')[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog='examples:\n'
               '  fj-identify sim --true-params config/examples/true_robot.yaml --joint axis1 '
               '--periods 4 --compare --out results/identify\n'
               '  fj-identify ros --joint axis1 --out results/identify   # against running nodes\n\n'
               'exit status: 0 identified, 1 a fit not good enough, 2 bad usage or config, '
               '3 refused by the pre-check, 4 run aborted, 5 no fit')
    sub = p.add_subparsers(dest='command', required=True)
    for name in ('sim', 'ros', 'can'):
        s = sub.add_parser(name)
        s.add_argument('--joint', required=True)
        s.add_argument('--out', type=Path, required=True)
        s.add_argument('--params-file', type=Path, default=None,
                       help='robot config the controller side uses (default config/robot.yaml)')
        s.add_argument('--kind', default='multisine', choices=('multisine', 'chirp', 'prbs'))
        s.add_argument('--band', type=_floats, default=None, help='low,high [Hz]')
        s.add_argument('--amplitude', type=float, default=None, help='peak torque [N m]')
        s.add_argument('--periods', type=int, default=8)
        s.add_argument('--period-s', type=float, default=2.0)
        s.add_argument('--max-excursion', type=float, default=0.1, help='[rad] link')
        s.add_argument('--weights', default='covariance', choices=('covariance', 'coherence'),
                       help='fit weights: 1/sigma from the period scatter, or from coherence')
        s.add_argument('--identified', type=Path, action='append', default=[],
                       metavar='identified.yaml',
                       help='identified values (identified.yaml of earlier runs), applied over '
                            '--params-file (repeatable); the coupled fit takes the axes\' '
                            'transmissions from them (the excited axis\'s too, if given)')
        s.add_argument('--hold-drift', type=float, default=None, metavar='RAD_S',
                       help='held axes\' reference speed [rad/s motor], +- over each period, '
                            'mirrored period to period, so their motors never stick '
                            '(default 5 with --plant coupled, else 0)')
        s.add_argument('--record', type=Path, default=None, metavar='FILE.mcap',
                       help='record /fj/*, /diagnostics and /clock of the run to this MCAP '
                            'file (another name: a rosbag2 folder)')
        if name == 'ros':
            s.add_argument('--watchdog-s', type=float, default=2.0,
                           help='abort after this long without an encoder message [s, steady '
                                'time]; a lockstep plant on a loaded machine may need more')
        if name in ('sim', 'can'):
            s.add_argument('--true-params', type=Path, required=True)
        if name == 'sim':
            s.add_argument('--plant', default='decoupled', choices=('decoupled', 'coupled'))
            s.add_argument('--pose', type=_floats, default=None)
            s.add_argument('--poses', type=Path, default=None,
                           help='one pose per line (q1,...,q6) [rad]')
            s.add_argument('--direct', action='store_true',
                           help='the plant simulator in this process, no ROS (reference)')
            s.add_argument('--compare', action='store_true',
                           help='sec. 4.1 step with robust/robust_ff designed from identified, '
                                'true and config parameters')
    return p


#: Default held-axis drift on the coupled plant [rad/s motor] (docs/identification.md).
COUPLED_HOLD_DRIFT = 5.0


def settings_from(args) -> Settings:
    drift = args.hold_drift
    if drift is None:
        drift = COUPLED_HOLD_DRIFT if getattr(args, 'plant', '') == 'coupled' else 0.0
    return Settings(joint=args.joint, kind=args.kind, band=args.band, amplitude=args.amplitude,
                    periods=args.periods, period_s=args.period_s,
                    max_excursion=args.max_excursion, hold_drift=drift)


def report(ident: analysis.Identification, config_joint, out: Path, truth: dict | None,
           rows: list, label: str = '') -> None:
    """Print the table and the verdict; add the CSV rows; the Bode figure."""
    new = output.csv_rows(ident.joint, ident.pose, ident.values, ident.ci95)
    rows.extend(new)
    print(output.table(new, truth))
    suffix = f'_{label}' if label else ''
    output.bode_figure(out / f'bode_{ident.joint}{suffix}.png', ident)
    if ident.accepted:
        print(f'{ident.joint}{" " + ident.pose if ident.pose else ""}: accepted')
    else:
        print(f'{ident.joint}: NOT accepted - ' + '; '.join(ident.refusals))


def record_paths(record: Path | None, runs: int) -> list:
    """Where each of ``runs`` runs is recorded: ``record`` itself for one run, else
    ``<stem>_pose<k><suffix>``; Nones without ``record``."""
    if record is None:
        return [None] * runs
    if runs == 1:
        return [record]
    return [record.with_name(f'{record.stem}_pose{k}{record.suffix}') for k in range(runs)]


def run_one(args, config: RobotConfig, true_robot: RobotConfig | None, settings: Settings,
            pose=None, record: Path | None = None):
    """One run (through the nodes, or direct) -> the run's record; ``record``: an MCAP
    file of the run's topics (fj_control.recording)."""
    if args.command == 'ros':
        from .runner import run_ros
        return run_ros(config, settings, offset=None, watchdog_s=args.watchdog_s,
                       record=record)
    if args.command == 'can':
        from .can_runner import run_can
        return run_can(true_robot, config, settings, record=record)
    offset = None
    if args.plant == 'coupled':
        from .pose import hold_offset
        offset = hold_offset(config, pose)
    if args.direct:
        from .offline import run_offline_robot
        return run_offline_robot(true_robot, config, settings, args.plant, pose, offset)
    from .runner import run_sim
    return run_sim(true_robot, config, settings, args.plant, pose, offset, record=record)


def write_multi_input(out: Path, joint: str, idents: list, rows: list) -> bool:
    """Coupled arm at poses: identified.yaml from the multi-input fits (``coupled.py``):
    ``link_inertia`` referred to the nominal pose by the model's inertia ratio and the
    excited axis's ``J_m``, ``K``, ``D_s`` (not the Coulomb friction: the constant-speed
    segments on the arm read it 20-30 % high); CSV rows per pose (``<label> multi-input``).
    Written only when every pose has a multi-input row with ``M_ii`` within +-10 %;
    returns whether it was written."""
    from .coupled import identified_values
    from .pose import _model
    from fj_control.core.robot_model import JOINTS
    stale = out / 'identified.yaml'
    if stale.exists():
        stale.unlink()
    fitted = [(p, i) for p, i in idents if getattr(i, 'coupled', None) is not None]
    if len(fitted) < len(idents):
        print('no identified.yaml written: a pose has no multi-input fit')
        return False
    index = JOINTS.index(joint)
    ratios = [float(_model().inertia_ratio(np.asarray(p, dtype=float))[index])
              for p, _ in fitted]
    for _, i in fitted:
        r = i.coupled
        m, (lo, hi) = r.link_inertia, r.link_inertia_ci95
        rows.extend(output.csv_rows(joint, f'{i.pose} multi-input',
                                    {'link_inertia': m, **i.coupled_own},
                                    {'link_inertia': (lo, hi),
                                     **{k: (float('nan'),) * 2 for k in i.coupled_own}}))
    values, reasons = identified_values([i.coupled for _, i in fitted],
                                        [i.coupled_own for _, i in fitted], ratios)
    if reasons:
        print('no identified.yaml written: ' + '; '.join(reasons))
        return False
    output.write_identified(stale, {joint: values})
    print(f'wrote {stale} (multi-input: link_inertia {values["link_inertia"]:.5g} kg m^2 at '
          f'the nominal pose, from {len(fitted)} poses)')
    return True


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    try:
        config = load_robot(args.params_file)
        given = set()      # joints whose identified values were passed with --identified
        for path in args.identified:
            identified = output.read_identified(path)
            config = output.apply_identified(config, identified)
            given |= set(identified)
        true_robot = load_robot(args.true_params) if getattr(args, 'true_params', None) else None
        settings = settings_from(args)
        if args.joint not in config.names:
            raise ParameterError(f'joint {args.joint!r} not among {list(config.names)}')
    except (ParameterError, ValueError, OSError) as exc:
        print(f'fj-identify: {exc}', file=sys.stderr)
        return 2
    out = args.out
    config_joint = config.joints[config.names.index(args.joint)]
    truth = None
    if true_robot is not None:
        truth = output.joint_truth(true_robot.joints[true_robot.names.index(args.joint)])
    poses = [getattr(args, 'pose', None)]
    if getattr(args, 'poses', None):
        poses = [_floats(line.strip()) for line in args.poses.read_text().splitlines()
                 if line.strip() and not line.startswith('#')]
    recordings = record_paths(args.record, len(poses))
    if args.record is not None and getattr(args, 'direct', False):
        print('fj-identify: --record records the ROS topics; --direct has none',
              file=sys.stderr)
        return 2
    for path in recordings:
        if path is not None and path.exists():
            print(f'fj-identify: {path} exists already; not overwriting a recording',
                  file=sys.stderr)
            return 2
    out.mkdir(parents=True, exist_ok=True)
    rows, accepted, idents = [], {}, []
    for pose, recording in zip(poses, recordings):
        label = '' if pose is None else 'q=' + ','.join(f'{q:g}' for q in pose)
        run_config, run_joint = config, config_joint
        if getattr(args, 'plant', '') == 'coupled':
            from .pose import config_at_pose
            run_config = config_at_pose(config, pose)
            run_joint = run_config.joints[config.names.index(args.joint)]
        try:
            run = run_one(args, run_config, true_robot, settings, pose, recording)
        except RefusedError as exc:
            print(f'fj-identify: refused: {exc}', file=sys.stderr)
            return 3
        except RuntimeError as exc:      # no encoders, a run that never ends
            print(f'fj-identify: {exc}', file=sys.stderr)
            return 4
        if getattr(run, 'drift_skipped', None):
            print(f'hold drift: {", ".join(run.drift_skipped)} closer than the drift travel to '
                  f'a position limit: held still')
        data = run.arrays()
        tag = f'{args.joint}' + (f'_pose{len(idents)}' if pose is not None else '')
        np.savez_compressed(out / f'run_{tag}.npz', **data)
        if run.aborted:
            print(f'fj-identify: aborted: {run.abort_reason}', file=sys.stderr)
            return 4
        try:
            ident = analysis.identify(data, run_joint, pose=label, weights=args.weights)
        except FitError as exc:
            print(f'fj-identify: no fit: {exc}', file=sys.stderr)
            return 5
        if pose is not None and getattr(args, 'plant', '') == 'coupled':
            from .coupled import CoupledFitError, from_run
            try:
                ident.coupled, ident.coupled_own = from_run(
                    data, ident, config.joints, fit_own=args.joint not in given)
            except CoupledFitError as exc:
                print(f'fj-identify: no multi-input fit: {exc}', file=sys.stderr)
        pose_truth = truth
        if pose is not None and args.command == 'sim' and args.plant == 'coupled':
            from .pose import model_inertia
            import dataclasses
            true_joint = true_robot.joints[true_robot.names.index(args.joint)]
            pose_truth = output.joint_truth(dataclasses.replace(
                true_joint, link_inertia=model_inertia(true_robot, pose, args.joint)))
        report(ident, run_joint, out, pose_truth, rows,
               '' if pose is None else f'pose{len(idents)}')
        idents.append((pose, ident))
        if ident.accepted:
            accepted = ident.written()
            if 'link_inertia' in accepted and run_joint.link_inertia != config_joint.link_inertia:
                # config semantics: link_inertia at the nominal pose; back by the model's ratio
                accepted['link_inertia'] *= config_joint.link_inertia / run_joint.link_inertia
    if len(idents) > 1:
        from .pose import pose_table
        print(pose_table(idents, config, args.joint,
                         true_robot if getattr(args, 'plant', '') == 'coupled' else None))
    all_ok = all(i.accepted for _, i in idents)
    multi = getattr(args, 'plant', '') == 'coupled' and poses[0] is not None
    if multi:
        all_ok = write_multi_input(out, args.joint, idents, rows)
    elif all_ok and len(idents) == 1:
        output.write_identified(out / 'identified.yaml', {args.joint: accepted})
        print(f'wrote {out / "identified.yaml"}')
    elif not all_ok:
        stale = out / 'identified.yaml'
        if stale.exists():
            stale.unlink()
        print('no identified.yaml written (see the reasons above)')
    output.write_csv(out / 'identification.csv', rows)
    if getattr(args, 'compare', False) and all_ok and true_robot is not None:
        from .compare import step_comparison
        print(step_comparison(config, true_robot, out / 'identified.yaml', args.joint,
                              out / 'step_comparison.csv'))
    print(f'wrote {out / "identification.csv"}')
    return 0 if all_ok else 1


if __name__ == '__main__':
    sys.exit(main())
