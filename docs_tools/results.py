"""The generated tables of ``docs/results.md`` and ``README.md``, rendered from result rows.

A generated table sits between two markers in a markdown file::

    <!-- results:NAME (any note) -->
    | key | column | ... |
    |---|---|...|
    | conventional | 47.0 / 72 | ... |
    <!-- /results:NAME -->

The markers start their lines. Each row is keyed by its first cell. :func:`render` turns
result rows -- the CSV rows of ``fj-experiment joint-step`` (``results/joint_step.csv``)
and of ``fj-experiment path`` (``results/path/path.csv``), or the same rows straight from
the experiment functions -- and ``bench/results.json`` (``make bench``, committed) -- into
cells per table and key; a cell the rows cannot give (``path.csv`` has four of the path
table's columns) is ``None`` and left as it is. :func:`mismatches` lists every rendered
cell that differs from the file, :func:`update` writes them in.

Command line (after ``make demo``)::

    python -m docs_tools.results --results results            # check: exit 1 on a mismatch
    python -m docs_tools.results --results results --write    # rewrite the tables

Only the rows the results cover are checked: a subset run (a few methods) checks those
methods' rows; ``test/test_results_doc.py`` runs such a subset with the real code.
"""
from __future__ import annotations

import argparse
import csv
import json
import math
import re
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
FILES = (REPO / 'docs' / 'results.md', REPO / 'README.md')

RATIOS = (0.2, 0.5, 1.0, 1.5, 2.0)        # the sec. 4.1 poses (J / J_nom)
CORNERS = 9                               # inertia x stiffness error corners per pose
NOMINAL_METHODS = ('conventional', 'robust', 'robust_aggressive', 'robust_ff')
SUMMARY_METHODS = ('conventional', 'modified', 'robust', 'robust_scheduled', 'robust_aggressive',
                   'robust_ff', 'ppi_ff', 'shaper_zv', 'shaper_zvd')
README_METHODS = ('conventional', 'robust', 'robust_ff', 'ppi_ff')
TEXT_FIELDS = ('method',)

Cells = list  # list[str | None]


class DocError(ValueError):
    """A generated table is missing, malformed, or lacks a row the results have."""


# --- reading rows -------------------------------------------------------------------------

def read_csv(path: Path) -> list[dict]:
    """CSV rows with every column but ``method`` as float (``inf``/``nan`` as written)."""
    with open(path, newline='', encoding='utf-8') as stream:
        return [{k: (v if k in TEXT_FIELDS else float(v)) for k, v in row.items()}
                for row in csv.DictReader(stream)]


def load_results(results: Path) -> tuple[list[dict] | None, list[dict] | None]:
    """``(step rows, path rows)`` from a ``make demo`` output folder; None where absent."""
    step, path = results / 'joint_step.csv', results / 'path' / 'path.csv'
    return (read_csv(step) if step.exists() else None,
            read_csv(path) if path.exists() else None)


# --- rendering ----------------------------------------------------------------------------

def _reduction(base: float, value: float) -> float:
    """100 (1 - value/base) in %; nan unless both are finite."""
    if base and math.isfinite(base) and math.isfinite(value):
        return 100.0 * (1.0 - value / base)
    return math.nan


def _median_min(values) -> str:
    """'median % (min %)' over the finite values; 'n/a' when none is finite."""
    values = np.asarray(values, dtype=float)
    finite = values[np.isfinite(values)]
    if not finite.size:
        return 'n/a'
    return f'{np.median(finite):.0f} % ({finite.min():.0f} %)'


def _key(row: dict) -> tuple:
    return (row['inertia_ratio'], row['inertia_error'], row['stiffness_error'])


def _by_method(rows: list[dict]) -> dict[str, list[dict]]:
    out: dict[str, list[dict]] = {}
    for row in rows:
        out.setdefault(row['method'], []).append(row)
    return out


def _complete(rows: list[dict]) -> bool:
    """All 45 poses x corners of the sec. 4.1 grid."""
    return len({_key(r) for r in rows}) == len(RATIOS) * CORNERS


def _reductions(rows: list[dict], conventional: dict[tuple, dict], field: str) -> list[float]:
    return [_reduction(conventional[_key(r)][field], r[field]) if _key(r) in conventional
            else math.nan for r in rows]


def step_nominal(rows: list[dict]) -> dict[str, Cells]:
    """Per pose, nominal plant (no model error): 'delay / settle' in ms per method."""
    table: dict[str, Cells] = {}
    nominal = {(r['inertia_ratio'], r['method']): r for r in rows
               if r['inertia_error'] == 0 and r['stiffness_error'] == 0}
    for ratio in RATIOS:
        cells = [nominal.get((ratio, m)) for m in NOMINAL_METHODS]
        if any(c is not None for c in cells):
            table[f'{ratio:g}'] = [None if r is None else
                                   f"{r['servo_delay_ms']:.1f} / {r['settling_ms']:.0f}"
                                   for r in cells]
    return table


def step_summary(rows: list[dict], torque_limit: float) -> dict[str, Cells]:
    """Per method over the whole grid (only methods with all 45 cases; reductions need
    conventional's 45 too): delay and settling reduction median (min) against conventional
    in the same case, max settling, max peak torque, max residual, max oscillation, max
    overshoot, min zeta_min."""
    methods = _by_method(rows)
    conventional = {_key(r): r for r in methods.get('conventional', [])}
    have_conv = _complete(methods.get('conventional', []))
    table: dict[str, Cells] = {}
    for m in SUMMARY_METHODS:
        rs = methods.get(m, [])
        if not _complete(rs):
            continue
        first = m == 'conventional'
        def worst(field, pick=np.nanmax, digits=4):
            values = [r[field] for r in rs]
            return f'{pick(values):.{digits}f}' if any(map(math.isfinite, values)) else 'nan'
        table[m] = [
            '-' if first else (_median_min(_reductions(rs, conventional, 'servo_delay_ms'))
                               if have_conv else None),
            '-' if first else (_median_min(_reductions(rs, conventional, 'settling_ms'))
                               if have_conv else None),
            f"{max(r['settling_ms'] for r in rs):.0f}",
            f"{max(r['peak_torque_nm'] for r in rs):.1f} (limit {torque_limit:g})",
            worst('residual_deg'), worst('residual_oscillation_deg'),
            f"{max(r['overshoot_deg'] for r in rs):.3f}",
            f"{min(r['zeta_min'] for r in rs):.2f}"]
    return table


def _cell(row: dict, field: str, fmt: str) -> str | None:
    return fmt.format(row[field]) if field in row and row[field] is not None else None


def path_table(rows: list[dict]) -> dict[str, Cells]:
    """Per method on the sec. 4.2 path: max and RMS path error, duration, error at the end
    of the hold, command off the path [mm], peak torque / limit, coupled loop zeta_min (Hz)."""
    table: dict[str, Cells] = {}
    for row in rows:
        zeta = (f"{row['zeta_min']:.3f} ({row['zeta_hz']:.1f})"
                if 'zeta_min' in row and 'zeta_hz' in row else None)
        table[row['method']] = [
            _cell(row, 'max_path_error_mm', '{:.3f}'), _cell(row, 'rms_path_error_mm', '{:.3f}'),
            _cell(row, 'duration_s', '{:.3f}'), _cell(row, 'end_path_error_mm', '{:.3f}'),
            _cell(row, 'command_path_error_mm', '{:.3f}'), _cell(row, 'peak_torque_ratio', '{:.2f}'),
            zeta]
    return table


def readme_summary(step_rows: list[dict] | None, path_rows: list[dict] | None) -> dict[str, Cells]:
    """The README's table, per method: sec. 4.1 delay and settling at the nominal pose and
    plant, the grid's median (worst) delay reduction, the sec. 4.2 max path error."""
    step_rows, path_rows = step_rows or [], path_rows or []
    methods = _by_method(step_rows)
    conventional = {_key(r): r for r in methods.get('conventional', [])}
    nominal = {r['method']: r for r in step_rows
               if r['inertia_ratio'] == 1.0 and r['inertia_error'] == 0 == r['stiffness_error']}
    path = {r['method']: r for r in path_rows}
    table: dict[str, Cells] = {}
    for m in README_METHODS:
        rs = methods.get(m, [])
        cells = [
            f"{nominal[m]['servo_delay_ms']:.1f}" if m in nominal else None,
            f"{nominal[m]['settling_ms']:.0f}" if m in nominal else None,
            ('-' if m == 'conventional' else _median_min(_reductions(rs, conventional, 'servo_delay_ms')))
            if _complete(rs) and _complete(methods.get('conventional', [])) else None,
            f"{path[m]['max_path_error_mm']:.1f}" if m in path else None]
        if any(c is not None for c in cells):
            table[m] = cells
    return table


BENCH_FILE = REPO / 'bench' / 'results.json'


def bench_table(bench: dict) -> dict[str, Cells]:
    """The README's performance table from ``bench/results.json`` (``make bench``): the
    measured cell per figure (the target column is text, not generated)."""
    b = bench
    return {
        'core step, 6 joints': [f"{b['core_step_6j_us_median']:.1f} µs median, p99 {b['core_step_6j_us_p99']:.0f} µs", None],
        '1 kHz loop over ROS, 2 processes': [
            f"encoder→torque p50 {b['ros_loop_latency_p50_ms']:.2f} ms, p99 {b['ros_loop_latency_p99_ms']:.2f} ms; "
            f"{b['ros_loop_late_periods']:,} late of {b['ros_loop_periods']:,} periods", None],
        'lockstep over ROS, 6 joints': [f"{b['lockstep_ros_realtime_factor']:.1f}× real time", None],
        'offline, 6 joints': [f"{b['offline_fused_realtime_factor']:.0f}× real time fused, "
                              f"{b['offline_realtime_factor']:.0f}× tick by tick", None],
        'offline six-axis coupled robot': [f"{b['robot_coupled_realtime_factor']:.1f}× real time", None],
        'robust-gain LMI / gain lookup': [f"{b['lmi_solve_ms_median']:.1f} ms / {b['gain_lookup_us_median']:.2f} µs", None],
        'CAN layout, composed (shipped), 1 kHz': [
            f"encoder→torque p99 {b['can_loop_composed_p99_ms']:.2f} ms, {b['can_loop_composed_missed_periods']:,} "
            f"periods missed of {b['can_loop_composed_periods'] + max(b['can_loop_composed_tick_lost_periods'], 0):,}; "
            f"floor (2 processes) p99 {b['floor_p99_ms']:.2f} ms, {b['floor_missed_periods']:,} missed", None],
        'gain server start, cache warm': [
            f"{b['gain_server_first_gains_warm_s']:.2f} s (cold {b['gain_server_first_gains_cold_s']:.0f} s)", None],
        'torque gap, 100k-point trajectory / goal': [
            f"{b['safety_gap_process_200000_100000_points_periods']:.0f} / "
            f"{b['safety_gap_process_200000_action_goal_100000_points_periods']:.0f} periods; "
            f"quiet {b['safety_gap_process_200000_quiet_periods']:.0f}", None],
    }


def render(step_rows: list[dict] | None = None, path_rows: list[dict] | None = None,
           torque_limit: float | None = None, bench: dict | None = None) -> dict[str, dict[str, Cells]]:
    """Every generated table the rows (and ``bench``, the dict of bench/results.json) can
    fill: name -> key -> cells."""
    if step_rows and torque_limit is None:
        from fj_control.core.params import load_robot
        torque_limit = load_robot().joints[0].torque_limit
    tables: dict[str, dict[str, Cells]] = {}
    if step_rows:
        tables['step-nominal'] = step_nominal(step_rows)
        tables['step-summary'] = step_summary(step_rows, torque_limit)
    if path_rows:
        tables['path'] = path_table(path_rows)
    if step_rows or path_rows:
        tables['readme-summary'] = readme_summary(step_rows, path_rows)
    if bench:
        tables['readme-bench'] = bench_table(bench)
    return {name: t for name, t in tables.items() if t}


# --- the markdown files -------------------------------------------------------------------

def _block(text: str, name: str) -> tuple[int, int]:
    """Character span of the table lines between NAME's markers."""
    start = re.search(rf'^<!-- results:{re.escape(name)}\b[^>]*-->\n', text, re.M)
    end = re.search(rf'^<!-- /results:{re.escape(name)} -->', text, re.M)
    if not start or not end or end.start() < start.end():
        raise DocError(f'no generated table {name!r} (markers <!-- results:{name} --> ... '
                       f'<!-- /results:{name} -->)')
    return start.end(), end.start()


def _split(line: str) -> list[str]:
    return [c.strip() for c in line.strip().strip('|').split('|')]


def parse(text: str, name: str) -> dict[str, list[str]]:
    """The rows of table NAME: key (first cell) -> the other cells."""
    lo, hi = _block(text, name)
    lines = [ln for ln in text[lo:hi].splitlines() if ln.strip()]
    if len(lines) < 2 or not set(lines[1].replace('|', '').strip()) <= set('-: '):
        raise DocError(f'table {name!r} has no header and separator line')
    return {cells[0].strip('`'): cells[1:] for cells in map(_split, lines[2:])}


def tables_in(text: str) -> list[str]:
    """Names of the generated tables (markers at the start of a line) in ``text``."""
    return re.findall(r'^<!-- results:([\w-]+)', text, re.M)


def same_cell(have: str, want: str) -> bool:
    """Equal cells, or numbers printed to the same decimals that differ by at most one unit
    of the last one: a value on a rounding boundary (0.9375 printed to 3 decimals) prints
    as either neighbour when the last bits of a run differ."""
    if have == want:
        return True
    try:
        a, b = float(have), float(want)
    except ValueError:
        return False
    decimals = [len(c.split('.')[1]) if '.' in c else 0 for c in (have, want)]
    if decimals[0] != decimals[1]:
        return False
    return abs(a - b) <= 1.000001 * 10.0 ** -decimals[0]


def mismatches(text: str, tables: dict[str, dict[str, Cells]]) -> list[str]:
    """'table/key/column: file X, results Y' for every rendered cell that differs; the
    tables of ``tables`` that the text does not hold are skipped."""
    problems = []
    for name in tables_in(text):
        if name not in tables:
            continue
        doc = parse(text, name)
        for key, cells in tables[name].items():
            if key not in doc:
                problems.append(f'{name}/{key}: row missing in the file')
                continue
            if len(doc[key]) != len(cells):
                problems.append(f'{name}/{key}: {len(doc[key])} cells in the file, {len(cells)} rendered')
                continue
            for i, (have, want) in enumerate(zip(doc[key], cells)):
                if want is not None and not same_cell(have, want):
                    problems.append(f'{name}/{key}/column {i + 2}: file {have!r}, results {want!r}')
    return problems


def update(text: str, tables: dict[str, dict[str, Cells]]) -> str:
    """``text`` with every rendered cell written into its table (other cells kept)."""
    for name in tables_in(text):
        if name not in tables:
            continue
        lo, hi = _block(text, name)
        lines = text[lo:hi].splitlines()
        out = []
        for line in lines:
            cells = _split(line) if line.strip().startswith('|') else None
            key = cells[0].strip('`') if cells else None
            if key in tables[name] and len(cells) == len(tables[name][key]) + 1:
                new = [cells[0]] + [w if w is not None else h
                                    for h, w in zip(cells[1:], tables[name][key])]
                line = '| ' + ' | '.join(new) + ' |'
            out.append(line)
        text = text[:lo] + '\n'.join(out) + '\n' + text[hi:]
    return text


def main(argv: list[str] | None = None) -> int:
    """Check (exit 1 on a mismatch) or ``--write`` the generated tables; exit 2 on bad usage."""
    parser = argparse.ArgumentParser(
        prog='python -m docs_tools.results',
        description='Check or rewrite the generated tables of docs/results.md and README.md '
                    'from the CSVs of make demo.',
        epilog='example: make demo && python -m docs_tools.results --results results')
    parser.add_argument('--results', type=Path, default=Path('results'),
                        help='make demo output folder (joint_step.csv, path/path.csv)')
    parser.add_argument('--write', action='store_true', help='rewrite the tables in place')
    args = parser.parse_args(argv)
    step, path = load_results(args.results)
    if step is None and path is None:
        parser.error(f'no joint_step.csv or path/path.csv under {args.results}: run make demo')
    tables = render(step, path, bench=json.loads(BENCH_FILE.read_text(encoding='utf-8')))
    failed = False
    for file in FILES:
        text = file.read_text(encoding='utf-8')
        if args.write:
            file.write_text(update(text, tables), encoding='utf-8')
            print(f'{file.relative_to(REPO)}: tables {", ".join(t for t in tables_in(text) if t in tables)} written')
            continue
        for problem in mismatches(text, tables):
            failed = True
            print(f'{file.relative_to(REPO)}: {problem}')
    if not args.write:
        print('mismatches found' if failed else 'all generated tables match the results')
    return 1 if failed else 0


if __name__ == '__main__':
    sys.exit(main())
