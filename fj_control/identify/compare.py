"""The sec. 4.1 step on the true plant with controllers designed from three parameter sets.

``robust`` and ``robust_ff`` (``fj_control.experiments.grid``: design at the nominal pose, the
exact LMI gain resp. the robust_ff schedule) designed from the identified, the true and the
untouched config parameters of one axis; each runs the -10 deg move on the true joint
(Coulomb friction and encoder quantisation included). The identified design should reach
the true design's servo delay and settling time within 5 %.
"""
from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from fj_control.experiments import grid as ex
from fj_control.core.metrics import step_metrics
from fj_control.core.params import JointParams, RobotConfig
from fj_plant_sim.joint_plant import JointPlant

from . import output

METHODS = ('robust', 'robust_ff')
SOURCES = ('identified', 'true', 'config')
TOLERANCE = 0.05


def step_run(design: JointParams, plant_joint: JointParams, controller, methods=METHODS,
             jerk: float = ex.DEFAULT_JERK) -> dict:
    """{method: StepMetrics} of the move with the design from ``design`` on ``plant_joint``."""
    cases = [ex.Case(1.0, 0.0, 0.0, m) for m in methods]
    gains = ex.GainBook(design, controller)
    ctrl = ex.build_controller(cases, design, controller, gains)
    ref = ex.axis_reference(design, controller.period, jerk)
    plant = JointPlant([plant_joint] * len(cases), controller.period)
    link = np.empty((len(ref.t), len(cases)))
    torque = np.empty_like(link)
    for i in range(len(ref.t)):
        ones = np.ones(len(cases))
        tau = ctrl.step(plant.measured_motor_angle, ref.position[i] * ones,
                        ref.velocity[i] * ones, ref.acceleration[i] * ones, ref.jerk[i] * ones)
        plant.step(tau)
        link[i], torque[i] = plant.link_angle, plant.applied_torque
    return {m: step_metrics(ref.t, ref.position, link[:, k], torque[:, k], ref.duration)
            for k, m in enumerate(methods)}


def step_comparison(config: RobotConfig, true_robot: RobotConfig, identified_file: Path,
                    joint: str, csv_path: Path | None = None) -> str:
    """The table (markdown) and ``csv_path``; 'within 5 %' per method for delay and settling."""
    i = config.names.index(joint)
    identified = output.apply_identified(config, output.read_identified(identified_file))
    plant_joint = true_robot.joints[true_robot.names.index(joint)]
    designs = {'identified': identified.joints[i], 'true': plant_joint,
               'config': config.joints[i]}
    results = {src: step_run(designs[src], plant_joint, config.controller) for src in SOURCES}
    rows = []
    for m in METHODS:
        ref = results['true'][m]
        for src in SOURCES:
            r = results[src][m]
            rows.append(dict(method=m, design=src, servo_delay_ms=r.servo_delay_ms,
                             settling_ms=r.settling_ms, max_error_deg=r.max_error_deg,
                             residual_deg=r.residual_deg,
                             delay_diff_ms=r.servo_delay_ms - ref.servo_delay_ms,
                             settling_diff_ms=r.settling_ms - ref.settling_ms,
                             delay_vs_true=r.servo_delay_ms / ref.servo_delay_ms - 1,
                             settling_vs_true=r.settling_ms / ref.settling_ms - 1))
    if csv_path is not None:
        with open(csv_path, 'w', newline='', encoding='utf-8') as stream:
            writer = csv.DictWriter(stream, fieldnames=list(rows[0]))
            writer.writeheader()
            writer.writerows(rows)
    lines = [f'sec. 4.1 step on the true {joint} (designs at the nominal pose)', '',
             '| method | design from | servo delay [ms] | vs true | settling [ms] | vs true | '
             'max error [deg] |', '|---|---|---|---|---|---|---|']
    for r in rows:
        lines.append(f"| {r['method']} | {r['design']} | {r['servo_delay_ms']:.1f} | "
                     f"{r['delay_diff_ms']:+.1f} ms ({100 * r['delay_vs_true']:+.1f} %) | "
                     f"{r['settling_ms']:.1f} | {r['settling_diff_ms']:+.1f} ms "
                     f"({100 * r['settling_vs_true']:+.1f} %) | {r['max_error_deg']:.4f} |")
    for m in METHODS:
        row = next(r for r in rows if r['method'] == m and r['design'] == 'identified')
        ok = abs(row['delay_vs_true']) <= TOLERANCE and abs(row['settling_vs_true']) <= TOLERANCE
        lines.append(f'{m}: identified design {"within" if ok else "NOT within"} '
                     f'{100 * TOLERANCE:g} % of the true design (delay and settling)')
    return '\n'.join(lines)
