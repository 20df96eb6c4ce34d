"""``fj-experiment tune-robust``: the paper's method within the sec. 4.1 constraints.

The robust gain ``k`` grows as the LMI weight ``D`` on ``theta_fr`` shrinks (``k ~ 2 H / D``)
and its effect with the slope ``lambda`` (the integrator stores ``1 / (k lambda)`` of the
move). This sweep runs the whole sec. 4.1 grid (five poses x nine +-20 % corners) for
each ``(lambda, D)`` with the exact LMI gain at each pose and keeps the pairs that meet,
in every one of the 45 cases:

* no torque saturation: peak below ``SATURATION`` x the torque limit,
* overshoot <= ``MAX_OVERSHOOT_DEG``,
* smallest damping ratio of the linearised loop ``zeta_min >= MIN_DAMPING``.

Of those it picks the one with the largest median delay reduction against conventional
state feedback in the same case.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from . import grid as ex
from ..core.metrics import step_metrics
from ..core.params import RobotConfig

MAX_OVERSHOOT_DEG = 0.05
MIN_DAMPING = 0.2
SATURATION = 0.999       # a peak at 99.9 % of the limit counts as saturated
SLOPES = (20.0, 30.0, 40.0)
WEIGHTS_D = (40.0, 60.0, 80.0, 120.0, 160.0, 240.0, 320.0)


@dataclass(frozen=True)
class TuningRow:
    """One (lambda, D) over the 45 cases."""

    slope: float
    weight_d: float
    k_nominal: float              # LMI gain at the nominal pose
    delay_reduction_median: float  # [%] against conventional in the same case
    delay_reduction_min: float
    settle_reduction_median: float
    overshoot_max_deg: float
    peak_torque_max: float
    zeta_min: float
    feasible: bool


def grid_metrics(robot: RobotConfig, method: str, ref=None, damping: bool = True) -> list[dict]:
    """``method`` on the 45 cases of the grid with ``robot``'s controller: one metrics row each."""
    joint, controller = robot.joints[0], robot.controller
    ref = ref or ex.axis_reference(joint, controller.period, ex.DEFAULT_JERK)
    gains = ex.GainBook(joint, controller)
    cases = ex.grid((method,))
    link, torque = ex.simulate(cases, joint, controller, gains, ref)
    rows = []
    for i, case in enumerate(cases):
        row = dataclasses.asdict(case)
        row.update(dataclasses.asdict(step_metrics(ref.t, ref.position, link[:, i],
                                                   torque[:, i], ref.duration)))
        row['zeta_min'] = (ex.case_damping(case, joint, controller, gains) if damping
                           else math.nan)
        rows.append(row)
    return rows


def _reductions(rows, base, field) -> np.ndarray:
    key = lambda r: (r['inertia_ratio'], r['inertia_error'], r['stiffness_error'])  # noqa: E731
    conv = {key(r): r[field] for r in base}
    return np.array([100.0 * (1.0 - r[field] / conv[key(r)]) for r in rows])


def sweep(robot: RobotConfig, slopes: Sequence[float] = SLOPES,
          weights_d: Sequence[float] = WEIGHTS_D) -> list[TuningRow]:
    """Every ``(lambda, D)`` of the sweep, scored on the grid against conventional."""
    joint = robot.joints[0]
    base = grid_metrics(robot, 'conventional', damping=False)
    out = []
    for slope in slopes:
        for weight in weights_d:
            controller = dataclasses.replace(robot.controller, slope=float(slope),
                                             robust_weight_d=float(weight))
            trial = dataclasses.replace(robot, controller=controller)
            rows = grid_metrics(trial, 'robust')
            delay = _reductions(rows, base, 'servo_delay_ms')
            settle = _reductions(rows, base, 'settling_ms')
            overshoot = max(r['overshoot_deg'] for r in rows)
            peak = max(r['peak_torque_nm'] for r in rows)
            zeta = min(r['zeta_min'] for r in rows)
            feasible = (overshoot <= MAX_OVERSHOOT_DEG and zeta >= MIN_DAMPING
                        and peak < SATURATION * joint.torque_limit)
            k = ex.GainBook(joint, controller).gain('exact', 1.0)
            out.append(TuningRow(float(slope), float(weight), float(k),
                                 float(np.median(delay)), float(delay.min()),
                                 float(np.nanmedian(np.where(np.isfinite(settle), settle,
                                                             np.nan))),
                                 float(overshoot), float(peak), float(zeta), bool(feasible)))
    return out


def best(rows: Sequence[TuningRow]) -> TuningRow | None:
    """The feasible row with the largest median delay reduction (None if none is feasible)."""
    feasible = [r for r in rows if r.feasible]
    return max(feasible, key=lambda r: r.delay_reduction_median) if feasible else None


def table(rows: Sequence[TuningRow]) -> str:
    head = ['lambda', 'D', 'k (nominal)', 'k lambda', 'delay red. median (min)',
            'settle red. median', 'overshoot max deg', 'peak torque max Nm', 'zeta_min',
            'meets the bars']
    lines = ['| ' + ' | '.join(head) + ' |', '|' + '---|' * len(head)]
    for r in rows:
        lines.append('| ' + ' | '.join([
            f'{r.slope:g}', f'{r.weight_d:g}', f'{r.k_nominal:.4f}', f'{r.k_nominal * r.slope:.2f}',
            f'{r.delay_reduction_median:.1f} % ({r.delay_reduction_min:.1f} %)',
            f'{r.settle_reduction_median:.0f} %', f'{r.overshoot_max_deg:.3f}',
            f'{r.peak_torque_max:.1f}', f'{r.zeta_min:.3f}', 'yes' if r.feasible else 'no']) + ' |')
    return '\n'.join(lines)
