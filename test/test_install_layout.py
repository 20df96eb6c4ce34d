"""The colcon install layout ``ros2 run`` / ``ros2 launch`` rely on, built into a temp folder.

colcon crawls its base paths for packages (the repository's .venv holds many
package.xml files), so the package is copied, without .venv/.git/tests, into a temporary
``src/fj_control`` and built there with build, install and log bases in the same
temporary folder: the repository is left untouched.
"""
import os
import shutil
import signal
import subprocess
import sys
import time
import types
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
COLCON = Path(sys.executable).with_name('colcon')
EXECUTABLES = {'controller_node': 'controller up', 'plant_node': 'plant up',
               'gain_server_node': 'gain server up', 'fj-sim': 'fj-sim up',
               'can_bridge_node': 'can bridge up', 'fj-can': 'fj-can up',
               'can_composed': 'can bridge up'}
IGNORE = shutil.ignore_patterns('.venv', '.git', '.ci', 'build', 'install', 'log', 'results',
                                'test', 'bench', 'docs', '__pycache__', '*.egg-info')


@pytest.fixture(scope='module')
def prefix(tmp_path_factory):
    if not COLCON.exists():
        pytest.skip('colcon is not installed in this environment')
    root = tmp_path_factory.mktemp('colcon')
    before = sorted(p.name for p in REPO.iterdir())
    shutil.copytree(REPO, root / 'src' / 'fj_control', ignore=IGNORE)
    result = subprocess.run(
        [str(COLCON), '--log-base', str(root / 'log'), 'build', '--base-paths', str(root / 'src'),
         '--build-base', str(root / 'build'), '--install-base', str(root / 'install')],
        cwd=root, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stdout + result.stderr
    assert sorted(p.name for p in REPO.iterdir()) == before     # nothing left in the repo
    return root / 'install' / 'fj_control'


def _site_packages(prefix: Path) -> Path:
    return next(prefix.glob('lib/python3*/site-packages'))


def test_layout_has_executables_share_files_and_the_ament_marker(prefix):
    for name in EXECUTABLES:
        path = prefix / 'lib' / 'fj_control' / name
        assert path.is_file() and os.access(path, os.X_OK), name
    share = prefix / 'share' / 'fj_control'
    assert (share / 'package.xml').is_file()
    assert {'robot.yaml', 'controller.yaml', 'plant.yaml'} <= {p.name for p in
                                                              (share / 'config').iterdir()}
    assert (share / 'launch' / 'sim.launch.py').is_file()
    assert (share / 'urdf' / 'fj165.urdf').is_file()     # the coupled plant and gravity model
    assert (prefix / 'share' / 'ament_index' / 'resource_index' / 'packages' /
            'fj_control').is_file()
    assert (_site_packages(prefix) / 'fj_control' / 'core' / 'servo.py').is_file()


def _env(prefix: Path, domain: int) -> dict:
    env = dict(os.environ)
    env.update(PYTHONPATH=str(_site_packages(prefix)), AMENT_PREFIX_PATH=str(prefix),
               ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', ROS_DOMAIN_ID=str(domain),
               RCUTILS_LOGGING_BUFFERED_STREAM='0', PYTHONUNBUFFERED='1')
    return env


def test_each_executable_starts_and_exits_cleanly_on_sigint(prefix, tmp_path):
    base = int(os.environ['ROS_DOMAIN_ID'])
    procs = {}
    for i, name in enumerate(EXECUTABLES):     # in parallel, each in its own DDS domain
        log = open(tmp_path / f'{name}.log', 'w+', encoding='utf-8')
        proc = subprocess.Popen([str(prefix / 'lib' / 'fj_control' / name)], cwd=tmp_path,
                                env=_env(prefix, (base + 11 * (i + 1)) % 230),
                                stdout=log, stderr=subprocess.STDOUT)
        procs[name] = (proc, log)
    try:
        # a liveness bound, not a timing figure: seven executables import numpy/scipy/cvxpy/
        # pinocchio at once on 2 cores, and a loaded machine took > 60 s (bench/ times start-up)
        deadline = time.monotonic() + 240.0
        pending = set(procs)
        while pending and time.monotonic() < deadline:
            for name in list(pending):
                proc, _ = procs[name]
                text = (tmp_path / f'{name}.log').read_text(encoding='utf-8')
                assert proc.poll() is None, f'{name} exited early:\n{text}'
                if EXECUTABLES[name] in text:
                    pending.discard(name)
            time.sleep(0.05)
        assert not pending, f'not up: {pending}'
        for proc, _ in procs.values():
            proc.send_signal(signal.SIGINT)
        for name, (proc, _) in procs.items():
            code = proc.wait(timeout=15)
            text = (tmp_path / f'{name}.log').read_text(encoding='utf-8')
            assert code == 0, f'{name} exited with {code}:\n{text}'
            assert 'Traceback' not in text, text
    finally:
        for proc, log in procs.values():
            if proc.poll() is None:
                proc.kill()
                proc.wait()
            log.close()


def test_installed_modules_are_the_ones_imported(prefix):
    out = subprocess.run([sys.executable, '-c', 'import fj_control.nodes as n; print(n.__file__);'
                          'print(n.default_robot_file())'],
                         env=_env(prefix, 0), cwd=prefix, capture_output=True, text=True,
                         timeout=60)
    lines = out.stdout.split()
    assert lines[0].startswith(str(prefix)) and lines[1].startswith(str(prefix)), out


def test_launch_file_starts_the_three_nodes_with_the_config_files(prefix, monkeypatch):
    """launch/launch_ros are not installed here: stand-ins record what the file asks for."""
    class Action:
        def __init__(self, *args, **kwargs):
            self.args, self.kwargs = args, kwargs

    modules = {'launch': types.ModuleType('launch'),
               'launch.actions': types.ModuleType('launch.actions'),
               'launch.conditions': types.ModuleType('launch.conditions'),
               'launch.substitutions': types.ModuleType('launch.substitutions'),
               'launch_ros': types.ModuleType('launch_ros'),
               'launch_ros.actions': types.ModuleType('launch_ros.actions'),
               'launch_ros.parameter_descriptions':
                   types.ModuleType('launch_ros.parameter_descriptions')}
    modules['launch'].LaunchDescription = lambda actions: list(actions)
    for module, name in (('launch.actions', 'DeclareLaunchArgument'),
                         ('launch.substitutions', 'LaunchConfiguration'),
                         ('launch.substitutions', 'PythonExpression'),
                         ('launch.conditions', 'IfCondition'),
                         ('launch_ros.actions', 'Node'),
                         ('launch_ros.parameter_descriptions', 'ParameterValue')):
        setattr(modules[module], name, type(name, (Action,), {}))
    for name, module in modules.items():
        monkeypatch.setitem(sys.modules, name, module)
    monkeypatch.setenv('AMENT_PREFIX_PATH', str(prefix))
    path = prefix / 'share' / 'fj_control' / 'launch' / 'sim.launch.py'
    namespace: dict = {}
    exec(compile(path.read_text(), str(path), 'exec'), namespace)
    actions = namespace['generate_launch_description']()
    nodes = [a for a in actions if type(a).__name__ == 'Node']
    arguments = {a.args[0] for a in actions if type(a).__name__ == 'DeclareLaunchArgument'}
    assert arguments == {'sim_mode', 'mode', 'recorder', 'record_file', 'composed'}
    # the composed process has no name (a remap would rename both of its nodes)
    assert {n.kwargs.get('name', n.kwargs['executable']) for n in nodes} == {
        'controller', 'plant', 'gain_server', 'recorder', 'sim_composed'}
    for node in nodes:
        assert node.kwargs['package'] == 'fj_control'
        assert (prefix / 'lib' / 'fj_control' / node.kwargs['executable']).is_file()
        if node.kwargs.get('name') == 'recorder':   # only when recorder:=true, no YAML
            assert 'condition' in node.kwargs
            continue
        files = [p for p in node.kwargs['parameters'] if isinstance(p, str)]
        assert files[0].endswith('robot.yaml') and all(Path(f).is_file() for f in files)
