"""docs/results.md and the README's summary table against a fresh run of the real code.

A subset of ``make demo``, run in-process with the experiment functions ``fj-experiment``
calls: the sec. 4.1 grid (all 45 poses x corners) for five methods, and the sec. 4.2 path
for four. ``docs_tools.results`` renders their rows into the generated tables' cells;
every cell they give must equal the committed file's. Rows of the other methods are
checked by ``python -m docs_tools.results --results results`` after a full ``make demo``.
"""
import csv
import importlib
import json
import math

import pytest

from docs_tools import results as doc

STEP_METHODS = ('conventional', 'robust', 'robust_aggressive', 'robust_ff', 'ppi_ff')
PATH_METHODS = ('conventional', 'robust', 'robust_ff', 'ppi_ff')


def _module(*names):
    """The first of ``names`` that imports (the experiments are being moved into
    ``fj_control.experiments``; either place runs the same code)."""
    for name in names:
        try:
            return importlib.import_module(name)
        except ModuleNotFoundError as error:
            if not name.startswith(error.name or '\0'):
                raise
    raise ModuleNotFoundError(f'none of {names}')


@pytest.fixture(scope='module')
def texts():
    return {f.name: f.read_text(encoding='utf-8') for f in doc.FILES}


@pytest.fixture(scope='module')
def step_rows(robot):
    grid = _module('fj_control.experiments.grid', 'fj_control.experiment')
    return grid.joint_step(None, robot, methods=STEP_METHODS, figures=False)


@pytest.fixture(scope='module')
def path_rows(robot, model):
    path = _module('fj_control.experiments.path', 'fj_control.path_experiment')
    return path.run_path(None, PATH_METHODS, robot, model, figures=False)


def test_the_files_hold_the_generated_tables(texts):
    assert set(doc.tables_in(texts['results.md'])) == {'step-nominal', 'step-summary', 'path'}
    assert doc.tables_in(texts['README.md']) == ['readme-summary', 'readme-bench']
    for name in ('step-nominal', 'step-summary', 'path'):
        assert len(doc.parse(texts['results.md'], name)) >= 5
    assert set(doc.parse(texts['README.md'], 'readme-summary')) == set(doc.README_METHODS)


@pytest.mark.timeout(1800)
def test_step_tables_match_a_fresh_run(step_rows, robot, texts):
    assert len(step_rows) == 45 * len(STEP_METHODS)
    tables = doc.render(step_rows, None, robot.joints[0].torque_limit)
    # what this subset must fill, so that an empty render cannot pass
    assert set(tables['step-nominal']) == {'0.2', '0.5', '1', '1.5', '2'}
    assert all(None not in cells for cells in tables['step-nominal'].values())
    assert set(tables['step-summary']) == set(STEP_METHODS)
    readme = tables['readme-summary']
    assert set(readme) == set(doc.README_METHODS)
    assert all(None not in cells[:3] and cells[3] is None    # no path rows given
               for cells in readme.values())
    for name, text in texts.items():
        assert doc.mismatches(text, tables) == [], name


@pytest.mark.timeout(1800)
def test_path_table_matches_a_fresh_run(path_rows, step_rows, robot, texts):
    tables = doc.render(step_rows, path_rows, robot.joints[0].torque_limit)
    assert set(tables['path']) == set(PATH_METHODS)
    assert all(None not in cells for cells in tables['path'].values())
    assert all(None not in cells for cells in tables['readme-summary'].values())
    for name, text in texts.items():
        assert doc.mismatches(text, tables) == [], name


def test_performance_table_matches_bench_results(texts):
    """The README's performance table against the committed bench/results.json."""
    bench = json.loads(doc.BENCH_FILE.read_text(encoding='utf-8'))
    tables = doc.render(bench=bench)
    assert list(tables) == ['readme-bench'] and len(tables['readme-bench']) == 9
    assert doc.mismatches(texts['README.md'], tables) == []
    median = bench['core_step_6j_us_median']
    bench['core_step_6j_us_median'] *= 2
    p99 = f"p99 {bench['core_step_6j_us_p99']:.0f} µs"
    assert doc.mismatches(texts['README.md'], doc.render(bench=bench)) == [
        f"readme-bench/core step, 6 joints/column 2: file '{median:.1f} µs median, {p99}', "
        f"results '{2 * median:.1f} µs median, {p99}'"]
    assert doc.parse(texts['README.md'], 'readme-bench')['core step, 6 joints'][1] == '≤ 50 µs: **met**'


def _synthetic_rows():
    """45 corners: conventional delay 100 ms, robust 100 (1 - f) with f = 0.30 ... 0.74
    (median reduction 52 %, min 30 %); settling 200 ms and 150 ms (25 % at every corner)."""
    rows, i = [], 0
    for ratio in doc.RATIOS:
        for ie in (-0.2, 0.0, 0.2):
            for ke in (-0.2, 0.0, 0.2):
                f = 0.30 + 0.01 * i
                i += 1
                base = dict(inertia_ratio=ratio, inertia_error=ie, stiffness_error=ke,
                            peak_torque_nm=10.0 + i, residual_deg=0.01, overshoot_deg=0.001 * i,
                            zeta_min=0.5 - 0.002 * i, residual_oscillation_deg=math.nan,
                            max_error_deg=1.0)
                rows.append(dict(base, method='conventional', servo_delay_ms=100.0, settling_ms=200.0))
                rows.append(dict(base, method='robust', servo_delay_ms=100.0 * (1 - f), settling_ms=150.0))
    return rows


def test_summary_of_known_rows():
    table = doc.step_summary(_synthetic_rows(), torque_limit=75.0)
    assert table['robust'] == ['52 % (30 %)', '25 % (25 %)', '150', '55.0 (limit 75)', '0.0100',
                               'nan', '0.045', '0.41']
    assert table['conventional'][:3] == ['-', '-', '200']
    nominal = doc.step_nominal(_synthetic_rows())
    # the nominal corner of pose 1 is case 22 of 45 (f = 0.52): 48.0 ms
    assert nominal['1'][:2] == ['100.0 / 200', '48.0 / 150']
    assert nominal['1'][2:] == [None, None]       # methods the rows do not have


def test_csv_round_trip_renders_the_same_cells(tmp_path):
    rows = _synthetic_rows()
    path = tmp_path / 'joint_step.csv'
    with open(path, 'w', newline='') as stream:
        writer = csv.DictWriter(stream, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows({k: (f'{v:.6g}' if isinstance(v, float) else v) for k, v in r.items()}
                         for r in rows)
    (tmp_path / 'path').mkdir()
    with open(tmp_path / 'path' / 'path.csv', 'w', newline='') as stream:
        stream.write('method,max_path_error_mm,rms_path_error_mm,duration_s\nrobust,1.23449,0.5,2.3447\n')
    step, path_rows = doc.load_results(tmp_path)
    assert doc.render(step, None, 75.0) == doc.render(rows, None, 75.0)
    assert doc.path_table(path_rows)['robust'] == ['1.234', '0.500', '2.345', None, None, None, None]


def test_a_changed_number_is_caught_and_written_back(texts):
    text = texts['results.md']
    tables = {'path': {'conventional': ['14.999', None, None, None, None, None, None]}}
    problems = doc.mismatches(text, tables)
    assert problems == ["path/conventional/column 2: file '14.307', results '14.999'"]
    fixed = doc.update(text, tables)
    assert doc.mismatches(fixed, tables) == []
    assert doc.parse(fixed, 'path')['conventional'][1:] == doc.parse(text, 'path')['conventional'][1:]
    assert len(fixed) == len(text)                # one cell of the same width changed
    with pytest.raises(doc.DocError):
        doc.parse(text, 'no-such-table')
    missing = doc.mismatches(text, {'path': {'no_method': [None] * 7}})
    assert missing == ['path/no_method: row missing in the file']


def test_the_readme_is_a_front_door_of_at_most_12000_characters():
    text = doc.FILES[1].read_text(encoding="utf-8")
    assert len(text) <= 12_000, len(text)
    assert text.lstrip().startswith('#') and '`make demo`' in text and '`make test`' in text
    assert '../shared' not in text and 'robot-axis-data' not in text


def test_a_cell_on_a_rounding_boundary_may_print_as_either_neighbour():
    assert doc.same_cell('0.937', '0.938') and doc.same_cell('0.938', '0.937')
    assert doc.same_cell('14.3', '14.3') and doc.same_cell('-0.2', '-0.1')
    assert not doc.same_cell('0.937', '0.939') and not doc.same_cell('14.307', '14.999')
    assert not doc.same_cell('0.94', '0.937') and not doc.same_cell('37 %', '38 %')
