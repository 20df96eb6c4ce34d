"""The sec. 4.1 grid, offline (no ROS in the loop).

``fj-experiment joint-step --out DIR`` runs the sec. 4.1 command-following test: axis 1,
0 -> -10 deg at maximum acceleration, load inertia {0.2, 0.5, 1, 1.5, 2} x nominal, the
true inertia and stiffness each at -20 %, 0, +20 % of what the controller assumes, for
every method. All cases run as one batch (one vectorised controller and plant of
``cases`` joints), so the grid takes seconds. Prints a markdown table and writes
``DIR/joint_step.csv`` and PNG figures.
"""
from __future__ import annotations

import csv
import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..core import peers
from ..core.closed_loop import closed_loop_matrix, damping_ratios
from ..core.inertia_estimator import wrap_adaptive
from ..core.joint_controller import JointController, design_joint
from ..core.methods import SETUPS, MethodSetup  # noqa: F401  (re-exported for callers)
from ..core.metrics import step_metrics
from ..core.params import ControllerParams, JointParams, RobotConfig, load_robot
from ..core.reference import Reference, jerk_limited
from ..core.robust_gain import robust_design
from ..core.schedule import GainSchedule
from ..progress import progress
from fj_plant_sim.closed_loop import run_closed_loop
from fj_plant_sim.joint_plant import JointPlant

RATIOS = (0.2, 0.5, 1.0, 1.5, 2.0)
ERRORS = (-0.2, 0.0, 0.2)
PAPER_METHODS = ('conventional', 'modified', 'robust', 'robust_scheduled', 'robust_aggressive')
METHODS = PAPER_METHODS + ('robust_ff',) + peers.PEER_METHODS
MOVE_DEG = -10.0
DEFAULT_JERK = 200.0   # rad/s^3: reaches 5 rad/s^2 in 25 ms; the move lasts 0.40 s (0.37 s bang-bang)
HOLD = 1.6             # s recorded after the move (settling + 1 s residual window)
CSV_COLUMNS = ('inertia_ratio', 'inertia_error', 'stiffness_error', 'method', 'servo_delay_ms',
               'servo_delay_xcorr_ms', 'settling_ms', 'max_error_deg', 'peak_torque_nm',
               'residual_deg', 'overshoot_deg', 'zeta_min', 'residual_oscillation_deg')


@dataclass(frozen=True)
class Case:
    """One run: pose (assumed inertia ratio), plant error corner, method."""

    inertia_ratio: float
    inertia_error: float
    stiffness_error: float
    method: str


class GainBook:
    """Robust gains k per method and inertia ratio: exact LMI, or the schedules."""

    def __init__(self, joint: JointParams, controller: ControllerParams):
        self.joint, self.controller = joint, controller
        self.ff_controller = controller.tracking()
        self.schedule = GainSchedule.build(joint, controller)
        self.ff_schedule = GainSchedule.build(joint, self.ff_controller)
        self._exact: dict[float, float] = {}

    def gain(self, kind: str, ratio: float, design: ControllerParams | None = None) -> float:
        """k of ``kind`` at ``ratio``; 'exact' solves the LMI with ``design`` (default: the
        book's controller), e.g. a method's own tuning (``MethodSetup.controller``)."""
        if kind == 'none':
            return 0.0
        if kind == 'exact':
            design = design or self.controller
            key = (ratio, design.slope, design.robust_weight_h, design.robust_weight_d)
            if key not in self._exact:
                self._exact[key] = robust_design(self.joint, ratio, design).k
            return self._exact[key]
        if kind == 'scheduled':
            return float(self.schedule.gain(ratio))
        if kind == 'scheduled_ff':
            return float(self.ff_schedule.gain(ratio))
        raise ValueError(f'unknown gain kind {kind!r}')


def axis_reference(joint: JointParams, period: float, jerk: float) -> Reference:
    """The sec. 4.1 move: 0 -> -10 deg at the axis's maximum acceleration (jerk-limited)."""
    return jerk_limited(0.0, math.radians(MOVE_DEG), joint.max_velocity, joint.max_acceleration,
                        jerk, period, hold=HOLD)


def grid(methods=METHODS, ratios=RATIOS, errors=ERRORS) -> list[Case]:
    """Every pose x corner x method."""
    return [Case(r, ie, ke, m) for r in ratios for ie in errors for ke in errors for m in methods]


def build_controller(cases, joint, controller, gains: GainBook,
                     transport_delay: int = 0) -> JointController:
    """One batched controller: per case, the design at its assumed inertia and its method
    (``transport_delay``: periods between computing and applying a torque, 0 or 1)."""
    designs, mods, ks, ffs, cache = [], [], [], [], {}
    for case in cases:
        setup = SETUPS[case.method]
        design = setup.controller(controller)
        key = (case.inertia_ratio, setup.feedforward, setup.design)
        if key not in cache:
            cache[key] = design_joint(joint.at_inertia(case.inertia_ratio), design,
                                      disturbance=bool(setup.feedforward))
        designs.append(cache[key])
        mods.append(setup.modification)
        ffs.append(setup.feedforward)
        ks.append(gains.gain(setup.gain, case.inertia_ratio, design))
    ctrl = JointController(designs, mods, ks, ffs, transport_delay=transport_delay)
    # robust_ff_adaptive: the online inertia estimate steers those cases' designs
    active = [SETUPS[case.method].adaptive for case in cases]
    return wrap_adaptive(ctrl, active, [joint] * len(cases), controller.tracking(),
                         lambda j, ratio: float(gains.ff_schedule.gain(ratio)))


def true_joint(joint: JointParams, case: Case) -> JointParams:
    """The plant of a case: the pose's inertia, then the error corner on inertia and stiffness."""
    return joint.at_inertia(case.inertia_ratio).scaled(1.0 + case.inertia_error,
                                                       1.0 + case.stiffness_error)


def make_controller(cases, joint, controller, gains):
    """The batched controller of ``cases``: the P-PI cascade for ``ppi_ff``, else JointController."""
    if all(c.method == 'ppi_ff' for c in cases):
        return peers.build_ppi(cases, joint, controller)
    return build_controller(cases, joint, controller, gains)


def simulate(cases, joint, controller, gains, ref: Reference) -> tuple[np.ndarray, np.ndarray]:
    """Run all cases on batched plants; returns link angle and torque, shape (steps, cases).

    Row i is tick i: the link angle at ``t_i`` (the instant the encoder sample of tick i is
    taken, so it is scored against the reference at ``t_i``) and the torque applied from
    ``t_i`` to ``t_{i+1}``.

    Two batches: the P-PI cascade cases, and all others (one JointController). Shaper cases
    get their shaped reference per case; metrics are taken against the original command.
    """
    n_steps, n = len(ref.t), len(cases)
    link = np.empty((n_steps, n))
    torque = np.empty((n_steps, n))
    ppi = [i for i, c in enumerate(cases) if c.method == 'ppi_ff']
    rest = [i for i, c in enumerate(cases) if c.method != 'ppi_ff']
    batches = [idx for idx in (ppi, rest) if idx]
    bar = progress(total=n_steps * len(batches), desc=f'sec. 4.1 grid, {n} cases', unit='tick')
    for idx in batches:
        sub = [cases[i] for i in idx]
        ctrl = make_controller(sub, joint, controller, gains)
        refs = peers.shaped_references(sub, joint, controller, ref)
        plant = JointPlant([true_joint(joint, c) for c in sub], controller.period)
        if type(ctrl) is JointController and n_steps:
            # the same loop as one compiled call (closed_loop.run_closed_loop, bit for bit
            # the loop below); it returns the link angle after each step: shift by one tick
            start = plant.link_angle.copy()
            after, applied = run_closed_loop(ctrl, plant, refs.position, refs.velocity,
                                             refs.acceleration, refs.jerk)
            link[0, idx], link[1:, idx] = start, after[:-1]
            torque[:, idx] = applied
            bar.update(n_steps)
            continue
        for i in range(n_steps):
            link[i, idx] = plant.link_angle      # at t_i, where the reference is scored
            tau = ctrl.step(plant.measured_motor_angle, refs.position[i], refs.velocity[i],
                            refs.acceleration[i], refs.jerk[i])
            plant.step(tau)
            torque[i, idx] = plant.applied_torque
            if i % 100 == 99:
                bar.update(100)
        bar.update(n_steps % 100)
    bar.close()
    return link, torque


def corner_rows(method: str, corners, ref: Reference, link, torque, joint, controller,
                gains: GainBook, damping: bool = True) -> list[dict]:
    """One CSV row per corner ``(inertia ratio, inertia error, stiffness error)`` of a run
    of ``method`` whose link angles and torques are the columns of ``link``, ``torque``:
    the case, its ``step_metrics`` and (with ``damping``) its ``zeta_min``."""
    rows = []
    for i, (ratio, ie, ke) in enumerate(corners):
        case = Case(ratio, ie, ke, method)
        row = dataclasses.asdict(case)
        row.update(dataclasses.asdict(step_metrics(ref.t, ref.position, link[:, i],
                                                   torque[:, i], ref.duration)))
        row['zeta_min'] = case_damping(case, joint, controller, gains) if damping else math.nan
        rows.append(row)
    return rows


def case_damping(case: Case, joint, controller, gains) -> float:
    """Smallest damping ratio of the linearised loop of one case (negative: unstable)."""
    ctrl = make_controller([case], joint, controller, gains)
    state = ctrl.get_state()

    def fresh():
        ctrl.set_state(state)
        ctrl.fault[:] = False
        return ctrl
    m = closed_loop_matrix(fresh, true_joint(joint, case), controller.period)
    return float(damping_ratios(m, controller.period)[0].min())


def range_damping(method: str, joint, controller, gains, points: int = 10) -> float:
    """Worst damping ratio over the whole inertia range and the four +-20 % corners."""
    lo, hi = joint.inertia_range
    ratios = np.geomspace(lo, hi, points)
    return min(case_damping(Case(float(r), ie, ke, method), joint, controller, gains)
               for r in ratios for ie in (-0.2, 0.2) for ke in (-0.2, 0.2))


def ideal_motor_run(joint: JointParams, case: Case, controller: ControllerParams, k: float,
                    ref: Reference) -> np.ndarray:
    """Diagnostic bound: the motor angle *is* theta_f (imposed), the link sees it through the spring.

    The modification uses the true link state, so what is left is the method's own
    s-dynamics under the model error. Returns the link angle (steps,).
    """
    from ..core.input_modification import modified_reference
    from ..core.model import zoh
    true = true_joint(joint, case)
    assumed = joint.at_inertia(case.inertia_ratio)
    jl, kk, ds, bl, r = (true.link_inertia, true.stiffness, true.spring_damping,
                         true.link_damping, true.gear_ratio)
    # link state [th_L, w_L], inputs [th_m/r, w_m/r]
    a = np.array([[0.0, 1.0], [-kk / jl, -(ds + bl) / jl]])
    b = np.array([[0.0, 0.0], [kk / jl, ds / jl]])
    phi, gam = zoh(a, b, controller.period)
    x = np.zeros(2)
    theta_m_prev = 0.0
    out = np.empty(len(ref.t))
    for i in range(len(ref.t)):
        out[i] = x[0]                        # the link at t_i
        theta_f, _ = modified_reference(x[0], x[1], ref.position[i], ref.velocity[i],
                                        ref.acceleration[i], r, assumed.stiffness,
                                        assumed.link_inertia, assumed.link_damping,
                                        controller.slope, k)
        u = np.array([theta_f / r, (theta_f - theta_m_prev) / (r * controller.period)])
        theta_m_prev = theta_f
        x = phi @ x + gam @ u
    return out


def joint_step(out: Path | None, robot: RobotConfig | None = None, methods=METHODS,
               jerk: float = DEFAULT_JERK, figures: bool = True, ratios=RATIOS,
               errors=ERRORS) -> list[dict]:
    """Run the sec. 4.1 grid (``methods`` x load-inertia ``ratios`` x inertia and stiffness
    ``errors``); return one row per case (and write CSV/figures to ``out``)."""
    robot = robot or load_robot()
    joint, controller = robot.joints[0], robot.controller
    ref = axis_reference(joint, controller.period, jerk)
    gains = GainBook(joint, controller)
    cases = grid(methods, ratios, errors)
    link, torque = simulate(cases, joint, controller, gains, ref)
    rows = []
    for i, case in enumerate(progress(cases, desc='sec. 4.1 metrics and damping', unit='case')):
        m = step_metrics(ref.t, ref.position, link[:, i], torque[:, i], ref.duration)
        row = dataclasses.asdict(case)
        row.update(dataclasses.asdict(m))
        row['zeta_min'] = case_damping(case, joint, controller, gains)
        rows.append(row)
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        write_csv(out / 'joint_step.csv', rows)
        if figures:
            from . import figures as fig
            ideal = {c: ideal_motor_run(joint, c, controller, gains.gain('exact', c.inertia_ratio), ref)
                     for c in cases if c.method == 'robust' and c.inertia_error == 0 == c.stiffness_error}
            fig.joint_step_figures(out, ref, cases, link, torque, gains, ideal)
    return rows


def write_csv(path: Path, rows: list[dict], columns=CSV_COLUMNS) -> None:
    """Rows as CSV with ``columns`` (others ignored), floats to 6 significant digits."""
    with open(path, 'w', newline='', encoding='utf-8') as stream:
        writer = csv.DictWriter(stream, fieldnames=columns, extrasaction='ignore')
        writer.writeheader()
        for row in rows:
            writer.writerow({k: (f'{v:.6g}' if isinstance(v, float) else v) for k, v in row.items()})


def _reduction(base: float, value: float) -> float:
    return 100.0 * (1.0 - value / base) if base and math.isfinite(base) and math.isfinite(value) else math.nan


TABLE_METHODS = ('conventional', 'modified', 'robust', 'robust_scheduled', 'robust_aggressive',
                 'robust_ff')


def markdown_table(rows: list[dict], methods=TABLE_METHODS) -> str:
    """Per pose and corner: each method's delay and settling, and reductions against conventional."""
    by_key: dict[tuple, dict[str, dict]] = {}
    for row in rows:
        key = (row['inertia_ratio'], row['inertia_error'], row['stiffness_error'])
        by_key.setdefault(key, {})[row['method']] = row
    others = [m for m in methods if m != 'conventional']
    head = ['J/J_nom', 'dJ', 'dK', 'conv delay ms', 'conv settle ms', 'conv max err deg']
    for m in others:
        head += [f'{m} delay ms (red.)', f'{m} settle ms (red.)', f'{m} max err deg', f'{m} peak Nm']
    lines = ['| ' + ' | '.join(head) + ' |', '|' + '---|' * len(head)]
    for key, group in by_key.items():
        conv = group['conventional']
        cells = [f'{key[0]:g}', f'{key[1]:+.0%}', f'{key[2]:+.0%}', f"{conv['servo_delay_ms']:.1f}",
                 f"{conv['settling_ms']:.0f}", f"{conv['max_error_deg']:.3f}"]
        for m in others:
            r = group[m]
            cells += [f"{r['servo_delay_ms']:.1f} ({_reduction(conv['servo_delay_ms'], r['servo_delay_ms']):.0f}%)",
                      f"{r['settling_ms']:.0f} ({_reduction(conv['settling_ms'], r['settling_ms']):.0f}%)",
                      f"{r['max_error_deg']:.3f}", f"{r['peak_torque_nm']:.1f}"]
        lines.append('| ' + ' | '.join(cells) + ' |')
    return '\n'.join(lines)


def _median_min(values: np.ndarray) -> str:
    """'median % (min %)' over the finite values; 'n/a' when none is (never reached/settled)."""
    finite = values[np.isfinite(values)]
    if not finite.size:
        return 'n/a'
    return f'{np.median(finite):.0f} % ({finite.min():.0f} %)'


def summary_table(rows: list[dict], joint: JointParams, methods=METHODS) -> str:
    """Per method over the grid: median/worst reductions, worst torque, residual, overshoot, damping."""
    conv = {(r['inertia_ratio'], r['inertia_error'], r['stiffness_error']): r
            for r in rows if r['method'] == 'conventional'}
    head = ['method', 'delay red. median (min)', 'settle red. median (min)', 'max settle ms',
            'peak torque max Nm', 'residual max deg', 'oscillation max deg', 'overshoot max deg',
            'zeta_min (grid)']
    lines = ['| ' + ' | '.join(head) + ' |', '|' + '---|' * len(head)]
    for m in methods:
        rs = [r for r in rows if r['method'] == m]
        keys = [(r['inertia_ratio'], r['inertia_error'], r['stiffness_error']) for r in rs]
        def reduction(field):     # against conventional on the same case; nan without it
            return np.array([_reduction(conv[k][field], r[field]) if k in conv else math.nan
                             for k, r in zip(keys, rs)])
        dred, sred = reduction('servo_delay_ms'), reduction('settling_ms')
        settle = max(r['settling_ms'] for r in rs)
        resid, osc = (np.nanmax([r[key] for r in rs]) if any(math.isfinite(r[key]) for r in rs)
                      else math.nan for key in ('residual_deg', 'residual_oscillation_deg'))
        lines.append('| ' + ' | '.join([
            m, _median_min(dred) if m != 'conventional' else '-',
            _median_min(sred) if m != 'conventional' else '-',
            f'{settle:.0f}', f"{max(r['peak_torque_nm'] for r in rs):.1f} (limit {joint.torque_limit:g})",
            f'{resid:.4f}', f'{osc:.4f}', f"{max(r['overshoot_deg'] for r in rs):.3f}",
            f"{min(r['zeta_min'] for r in rs):.2f}"]) + ' |')
    return '\n'.join(lines)
