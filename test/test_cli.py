"""Command-line habits (issue 17): progress only on a terminal, subsets, --help with an
example for every console command, exit codes 0 / 1 / 2 (docs/commands.md)."""
import csv
import io
import re
from pathlib import Path

import pytest

from fj_control import progress as progress_module
from fj_control.experiments import cli
from fj_control.experiments import grid as ex

ROOT = Path(__file__).resolve().parent.parent
SHORT = dict(methods=('conventional',), ratios=(1.0,), errors=(0.0,), figures=False)


class Terminal(io.StringIO):
    """A stream that says it is a terminal."""

    def isatty(self):
        return True


def _short_grid(monkeypatch, robot, stream):
    monkeypatch.delenv('FJ_PROGRESS', raising=False)
    monkeypatch.setattr('sys.stderr', stream)
    return ex.joint_step(None, robot, **SHORT)


def test_grid_prints_no_progress_when_stderr_is_not_a_terminal(monkeypatch, robot):
    stream = io.StringIO()
    rows = _short_grid(monkeypatch, robot, stream)
    assert len(rows) == 1 and rows[0]['method'] == 'conventional'
    # a real run, not an empty one: the conventional loop's delay at the nominal pose (~106 ms)
    assert 50 < rows[0]['servo_delay_ms'] < 200
    assert stream.getvalue() == ''


def test_grid_shows_progress_on_a_terminal(monkeypatch, robot):
    stream = Terminal()
    _short_grid(monkeypatch, robot, stream)
    text = stream.getvalue()
    assert 'sec. 4.1 grid, 1 cases' in text and 'tick' in text


def test_fj_progress_overrides_the_terminal_check(monkeypatch):
    monkeypatch.setenv('FJ_PROGRESS', '1')
    assert progress_module.shown(io.StringIO())
    monkeypatch.setenv('FJ_PROGRESS', '0')
    assert not progress_module.shown(Terminal())
    monkeypatch.delenv('FJ_PROGRESS')
    assert progress_module.shown(Terminal()) and not progress_module.shown(io.StringIO())
    assert not progress_module.shown(object())         # no isatty at all: quiet


def _rows(path):
    with open(path, newline='') as stream:
        return list(csv.DictReader(stream))


def test_joint_step_runs_the_subset_of_methods_and_poses(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr('sys.stderr', io.StringIO())
    code = cli.main(['joint-step', '--out', str(tmp_path), '--methods', 'robust',
                     '--poses', '0.5', '2', '--errors', '0', '--no-figures'])
    assert code == 0
    rows = _rows(tmp_path / 'joint_step.csv')
    # conventional always runs (the baseline of the reductions): 2 methods x 2 poses x 1 x 1
    assert sorted((r['method'], float(r['inertia_ratio'])) for r in rows) == [
        ('conventional', 0.5), ('conventional', 2.0), ('robust', 0.5), ('robust', 2.0)]
    assert {(float(r['inertia_error']), float(r['stiffness_error'])) for r in rows} == {(0.0, 0.0)}
    assert '4 cases' in capsys.readouterr().out


@pytest.mark.parametrize('argv', [
    [],                                                  # no command
    ['joint-step', '--methods', 'nope'],                 # unknown method
    ['joint-step', '--poses', '-1'],                     # not a positive ratio
    ['joint-step', '--poses', '9'],                      # outside the inertia range
    ['joint-step', '--errors', '1.5'],
    ['joint-step', '--config', '/nonexistent/robot.yaml'],
    ['tune-robust', '--slopes', 'x'],
    ['path', '--methods', 'nope'],
    ['path', '--gravity', 'sideways'],
])
def test_bad_usage_exits_2_before_any_work(argv, tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(argv + ['--out', str(tmp_path)] if argv[:1] == ['path'] else argv)
    assert exc.value.code == 2
    assert 'error' in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_a_failed_run_exits_1_with_one_line(tmp_path, capsys):
    blocker = tmp_path / 'file'
    blocker.write_text('not a folder')
    code = cli.main(['joint-step', '--out', str(blocker / 'out'), '--methods', 'conventional',
                     '--poses', '1', '--errors', '0', '--no-figures'])
    assert code == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith('fj-experiment joint-step: failed:')


def _console_scripts():
    text = (ROOT / 'setup.py').read_text()
    return dict(re.findall(r"'([\w-]+) = ([\w.]+:main)'", text))


def test_every_console_command_has_help_with_an_example(capsys):
    import importlib
    scripts = _console_scripts()
    assert {'fj-experiment', 'fj-sim', 'fj-can', 'fj-identify', 'controller_node',
            'recorder_node'} <= set(scripts)
    for name, target in scripts.items():
        module, _ = target.split(':')
        main = importlib.import_module(module).main
        argv = ['--help']
        with pytest.raises(SystemExit) as exc:
            if name.endswith('_node'):
                main([name, '--help'])           # rclpy-style argv: program name first
            else:
                main(argv)
        out = capsys.readouterr().out
        assert exc.value.code == 0, name
        assert 'example' in out and 'exit status' in out, name
        assert name in out, name


def test_exit_codes_are_documented():
    text = (ROOT / 'docs' / 'commands.md').read_text()
    for name in _console_scripts():
        assert f'`{name}`' in text, name
    for code in ('0', '1', '2'):
        assert f'| {code} |' in text
