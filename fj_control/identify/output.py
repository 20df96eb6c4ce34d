"""Writers: ``identified.yaml`` (robot.yaml format), ``identification.csv``, the Bode figure."""
from __future__ import annotations

import csv
import dataclasses
import math
from pathlib import Path
from typing import Iterable, Mapping

import numpy as np
import yaml

from fj_control.core.params import JointParams, ParameterError, RobotConfig

from .fit import UNITS

CSV_COLUMNS = ('joint', 'pose', 'parameter', 'value', 'ci95_low', 'ci95_high', 'unit')
CSV_ORDER = ('motor_inertia', 'link_inertia', 'stiffness', 'spring_damping', 'motor_damping',
             'link_damping', 'coulomb_friction', 'resonance_hz', 'antiresonance_hz',
             'transport_delay_s')
#: Keys of identified.yaml a joint may carry (config/robot.yaml keys).
YAML_KEYS = CSV_ORDER[:7]


def write_identified(path: Path, joints: Mapping[str, Mapping[str, float]]) -> None:
    """``joints`` {name: {key: value}} as a ROS 2 parameter file, node ``/**`` (every node)."""
    params = {}
    for name, values in joints.items():
        unknown = set(values) - set(YAML_KEYS)
        if unknown:
            raise ParameterError(f'{name}: not identified parameters {sorted(unknown)}')
        params[name] = {k: float(values[k]) for k in YAML_KEYS if k in values}
    document = {'/**': {'ros__parameters': params}}
    header = ('# Identified by fj-identify (docs/identification.md). Pass as an extra\n'
              '# --params-file after config/robot.yaml: these keys override the config\'s.\n')
    Path(path).write_text(header + yaml.safe_dump(document, sort_keys=False), encoding='utf-8')


def read_identified(path: Path) -> dict:
    """{joint: {key: value}} from an identified.yaml (validated keys, finite values)."""
    document = yaml.safe_load(Path(path).read_text(encoding='utf-8'))
    try:
        params = document['/**']['ros__parameters']
    except (TypeError, KeyError) as exc:
        raise ParameterError(f'{path}: expected /**: ros__parameters: ...') from exc
    out = {}
    for name, values in params.items():
        if not isinstance(values, dict) or set(values) - set(YAML_KEYS):
            raise ParameterError(f'{path}: joint {name!r}: only {YAML_KEYS} may be given')
        if not all(isinstance(v, (int, float)) and math.isfinite(v) for v in values.values()):
            raise ParameterError(f'{path}: joint {name!r}: values must be finite numbers')
        out[name] = {k: float(v) for k, v in values.items()}
    return out


def apply_identified(robot: RobotConfig, identified: Mapping[str, Mapping[str, float]]
                     ) -> RobotConfig:
    """``robot`` with the identified values replacing the config's (validated)."""
    names = set(robot.names)
    unknown = set(identified) - names
    if unknown:
        raise ParameterError(f'identified joints {sorted(unknown)} not in the robot')
    joints = tuple(dataclasses.replace(j, **identified.get(j.name, {})) for j in robot.joints)
    return RobotConfig(joints=joints, controller=robot.controller)


def csv_rows(joint: str, pose: str, values: Mapping[str, float],
             ci95: Mapping[str, tuple[float, float]]) -> list[dict]:
    rows = []
    for name in CSV_ORDER:
        if name in values:
            lo, hi = ci95.get(name, (math.nan, math.nan))
            rows.append(dict(joint=joint, pose=pose, parameter=name, value=values[name],
                             ci95_low=lo, ci95_high=hi, unit=UNITS.get(name, '')))
    return rows


def write_csv(path: Path, rows: Iterable[dict]) -> None:
    with open(path, 'w', newline='', encoding='utf-8') as stream:
        writer = csv.DictWriter(stream, fieldnames=CSV_COLUMNS)
        writer.writeheader()
        for row in rows:
            writer.writerow({k: (f'{v:.9g}' if isinstance(v, float) else v)
                             for k, v in row.items()})


def table(rows: Iterable[dict], truth: Mapping[str, float] | None = None) -> str:
    """Markdown table of the rows (and the error against ``truth`` when given)."""
    head = '| joint | pose | parameter | value | 95 % CI | unit |'
    line = '|---|---|---|---|---|---|'
    if truth:
        head, line = head + ' true | error |', line + '---|---|'
    out = [head, line]
    for r in rows:
        cells = (f"| {r['joint']} | {r['pose']} | {r['parameter']} | {r['value']:.5g} | "
                 f"{r['ci95_low']:.5g} .. {r['ci95_high']:.5g} | {r['unit']} |")
        if truth:
            t = truth.get(r['parameter'])
            err = (f'{100 * (r["value"] / t - 1):+.2f} %' if t else '') if t is not None else ''
            cells += f" {'' if t is None else f'{t:.5g}'} | {err} |"
        out.append(cells)
    return '\n'.join(out)


def bode_figure(path: Path, ident, title: str = '') -> None:
    """Measured velocity FRF w_m / tau with coherence, the fitted model, f_a and f_r marked."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    f = ident.frf.frequency
    jw = 2j * np.pi * f
    measured = ident.frf.response * jw
    dense = np.geomspace(f[0], f[-1], 800)
    model = ident.fit.response(dense) * 2j * np.pi * dense
    fig, axes = plt.subplots(3, 1, figsize=(7.5, 8), sharex=True,
                             gridspec_kw=dict(height_ratios=[3, 2, 1.5]))
    ax = axes[0]
    ax.loglog(f, np.abs(measured), '.', ms=4, label='measured (instrument: excitation)')
    ax.loglog(dense, np.abs(model), '-', lw=1.2, label='fitted two-inertia model')
    ax.set_ylabel('|w_m / tau| [rad/s / N m]')
    axes[1].semilogx(f, np.degrees(np.unwrap(np.angle(measured))), '.', ms=4)
    axes[1].semilogx(dense, np.degrees(np.unwrap(np.angle(model))), '-', lw=1.2)
    axes[1].set_ylabel('phase [deg]')
    axes[2].semilogx(f, ident.frf.coherence, '.', ms=4, label='coherence')
    axes[2].fill_between(f, ident.frf.coherence_low, ident.frf.coherence_high, alpha=0.3,
                         label='95 % band')
    axes[2].set_ylim(min(0.5, float(np.min(ident.frf.coherence_low))), 1.02)
    axes[2].set_ylabel('gamma^2')
    axes[2].set_xlabel('frequency [Hz]')
    fa, fr = ident.values['antiresonance_hz'], ident.values['resonance_hz']
    for a in axes:
        a.axvline(fa, color='C2', ls='--', lw=0.8)
        a.axvline(fr, color='C3', ls='--', lw=0.8)
        a.grid(True, which='both', alpha=0.3)
    axes[0].text(fa, axes[0].get_ylim()[0], f' f_a {fa:.3g} Hz', color='C2', va='bottom')
    axes[0].text(fr, axes[0].get_ylim()[0], f' f_r {fr:.3g} Hz', color='C3', va='bottom')
    axes[0].legend(loc='upper right', fontsize=8)
    axes[2].legend(loc='lower right', fontsize=8)
    fig.suptitle(title or f'{ident.joint}: motor torque to motor speed')
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def joint_truth(joint: JointParams) -> dict:
    """The parameters of a (true) joint under the CSV names, for comparison tables."""
    from .fit import resonances
    values = {k: getattr(joint, k) for k in YAML_KEYS}
    values['antiresonance_hz'], values['resonance_hz'] = resonances(values, joint.gear_ratio)
    values['transport_delay_s'] = 0.0
    return values
