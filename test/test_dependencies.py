"""Every third-party import has a rosdep key in package.xml and a pin in requirements.txt.

The imports are read with ``ast`` (no code is run) from the package, the benchmarks, the
docs tools, the launch files and the tests. Standard library: ``sys.stdlib_module_names``;
first party: the repository's own packages and the test modules. The maps below are
explicit: import name -> rosdep key, import name -> PyPI distribution (or the reason why
there is none). ``colcon test`` finds pytest through ``setup.py``'s ``extras_require``.
"""
import ast
import importlib.metadata
import re
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SOURCES = ('fj_control', 'fj_msgs_py', 'fj_plant_sim', 'bench', 'docs_tools', 'launch', 'test')
FIRST_PARTY = {'fj_control', 'fj_msgs_py', 'fj_plant_sim', 'bench', 'docs_tools'}

# import name -> rosdep key (ROS packages of Jazzy, or keys of rosdistro rosdep/python.yaml;
# python3-ruckig-pip from rosdep/fj_control.yaml)
ROSDEP = {
    'rclpy': 'rclpy', 'rcl_interfaces': 'rcl_interfaces', 'ament_index_python': 'ament_index_python',
    'builtin_interfaces': 'builtin_interfaces', 'std_msgs': 'std_msgs', 'std_srvs': 'std_srvs',
    'sensor_msgs': 'sensor_msgs', 'trajectory_msgs': 'trajectory_msgs',
    'diagnostic_msgs': 'diagnostic_msgs', 'rosgraph_msgs': 'rosgraph_msgs',
    'action_msgs': 'action_msgs', 'control_msgs': 'control_msgs', 'launch': 'launch',
    'launch_ros': 'launch_ros', 'pinocchio': 'pinocchio',
    'numpy': 'python3-numpy', 'numba': 'python3-numba', 'scipy': 'python3-scipy',
    'cvxpy': 'python3-cvxpy-pip', 'yaml': 'python3-yaml', 'can': 'python3-can',
    'canopen': 'canopen-pip', 'ruckig': 'python3-ruckig-pip', 'matplotlib': 'python3-matplotlib',
    'rosbags': 'python3-rosbags-pip', 'tqdm': 'python3-tqdm',
    'pytest': 'python3-pytest', 'hypothesis': 'python3-hypothesis',
}
TEST_ONLY = {'pytest', 'hypothesis'}          # imported only under test/: a test_depend is enough

# import name -> the requirements.txt distribution that installs it (itself or as a dependency)
DISTRIBUTION = {
    'rclpy': 'ros-jazzy-rclpy', 'rcl_interfaces': 'ros-jazzy-rclpy',
    'ament_index_python': 'ros-jazzy-rclpy', 'builtin_interfaces': 'ros-jazzy-rclpy',
    'action_msgs': 'ros-jazzy-rclpy',
    'std_msgs': 'ros-jazzy-common-interfaces', 'sensor_msgs': 'ros-jazzy-common-interfaces',
    'trajectory_msgs': 'ros-jazzy-common-interfaces',
    'diagnostic_msgs': 'ros-jazzy-common-interfaces',
    'std_srvs': 'ros-jazzy-std-srvs', 'rosgraph_msgs': 'ros-jazzy-rosgraph-msgs',
    'pinocchio': 'pin', 'numpy': 'numpy', 'numba': 'numba', 'scipy': 'scipy', 'cvxpy': 'cvxpy',
    'yaml': 'pyyaml', 'can': 'python-can', 'canopen': 'canopen', 'ruckig': 'ruckig',
    'matplotlib': 'matplotlib', 'rosbags': 'rosbags', 'tqdm': 'tqdm', 'pytest': 'pytest',
    'hypothesis': 'hypothesis',
}
# imports with no PyPI distribution, and why
NOT_ON_PYPI = {
    'control_msgs': 'built from interfaces/control_msgs by make setup (docs/interfaces.md)',
    'launch': 'ros2 launch, only with a ROS 2 installation; its tests skip without it',
    'launch_ros': 'ros2 launch, only with a ROS 2 installation; its tests skip without it',
}
# needed without an import: pytest.ini's `timeout` option
PLUGINS = {'pytest_timeout': ('python3-pytest-timeout', 'pytest-timeout')}


def _norm(name: str) -> str:
    return re.sub(r'[-_.]+', '-', name).lower()


def third_party_imports() -> dict[str, set[str]]:
    """Top-level import name -> the files that import it (absolute imports only)."""
    local = {p.stem for p in (REPO / 'test').glob('*.py')}
    found: dict[str, set[str]] = {}
    for source in SOURCES:
        for path in sorted((REPO / source).rglob('*.py')):
            for node in ast.walk(ast.parse(path.read_text(encoding='utf-8'), str(path))):
                if isinstance(node, ast.Import):
                    names = [alias.name for alias in node.names]
                elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                    names = [node.module]
                else:
                    continue
                for name in names:
                    top = name.split('.')[0]
                    if top in sys.stdlib_module_names or top in FIRST_PARTY or top in local:
                        continue
                    found.setdefault(top, set()).add(str(path.relative_to(REPO)))
    return found


def package_xml() -> dict[str, set[str]]:
    """Dependency tag -> keys."""
    root = ET.parse(REPO / 'package.xml').getroot()
    out: dict[str, set[str]] = {}
    for tag in ('depend', 'build_depend', 'exec_depend', 'test_depend'):
        out[tag] = {e.text.strip() for e in root.findall(tag)}
    return out


def requirements() -> dict[str, str]:
    """Normalised distribution name -> pinned version, from requirements.txt."""
    pins = {}
    for line in (REPO / 'requirements.txt').read_text(encoding='utf-8').splitlines():
        line = line.split('#')[0].strip()
        if not line:
            continue
        match = re.fullmatch(r'([A-Za-z0-9_.-]+)(\[[^\]]*\])?==([^\s;]+)', line)
        assert match, f'requirements.txt: {line!r} is not pinned as name==version'
        pins[_norm(match.group(1))] = match.group(3)
    return pins


def test_every_import_is_mapped():
    imports = third_party_imports()
    assert {'numpy', 'rclpy', 'pinocchio', 'ruckig', 'canopen', 'pytest'} <= set(imports)
    unmapped = {name: sorted(files) for name, files in imports.items() if name not in ROSDEP}
    assert not unmapped, f'imports without a rosdep key in this test: {unmapped}'
    assert set(ROSDEP) == set(DISTRIBUTION) | set(NOT_ON_PYPI)
    assert not set(DISTRIBUTION) & set(NOT_ON_PYPI)


def test_every_import_has_a_package_xml_entry():
    deps = package_xml()
    run = deps['depend'] | deps['exec_depend']
    test = run | deps['test_depend']
    for name, files in third_party_imports().items():
        key = ROSDEP[name]
        only_tests = all(f.startswith('test/') for f in files) or name in TEST_ONLY
        assert key in (test if only_tests else run), \
            f'{name} (imported in {sorted(files)[:3]}) needs <{"test" if only_tests else "exec"}_depend>{key}'
    for key, _ in PLUGINS.values():
        assert key in test


def test_every_import_has_a_pin_in_requirements():
    pins = requirements()
    for name in third_party_imports():
        if name in NOT_ON_PYPI:
            continue
        assert _norm(DISTRIBUTION[name]) in pins, f'{name}: pin {DISTRIBUTION[name]} in requirements.txt'
    for _, dist in PLUGINS.values():
        assert _norm(dist) in pins
    assert (REPO / 'interfaces' / 'control_msgs' / 'package.xml').exists()


def _closure(dist: str) -> set[str]:
    """``dist`` and everything it requires, transitively (markers and extras ignored)."""
    seen, todo = set(), [_norm(dist)]
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        seen.add(name)
        try:
            requires = importlib.metadata.requires(name) or []
        except importlib.metadata.PackageNotFoundError:
            continue
        todo += [_norm(re.match(r'[A-Za-z0-9_.-]+', r).group(0)) for r in requires]
    return seen


def test_the_mapped_distribution_really_provides_the_import():
    """Where the import is installed here: its distribution is the mapped one or one the
    mapped one requires (builtin_interfaces comes with ros-jazzy-rclpy)."""
    providers = importlib.metadata.packages_distributions()
    checked = 0
    for name, dist in DISTRIBUTION.items():
        if name not in providers:      # e.g. pin installs pinocchio outside top_level.txt
            continue
        have = {_norm(d) for d in providers[name]}
        assert have & _closure(dist), f'{name} comes from {sorted(have)}, not from {dist}'
        checked += 1
    assert checked >= 20


def test_a_missing_entry_is_caught(monkeypatch, tmp_path):
    """The checks fail on a package.xml without python3-scipy."""
    text = (REPO / 'package.xml').read_text(encoding='utf-8')
    assert '<exec_depend>python3-scipy</exec_depend>' in text
    fake = tmp_path / 'package.xml'
    fake.write_text(text.replace('<exec_depend>python3-scipy</exec_depend>', ''), encoding='utf-8')
    real = ET.parse
    monkeypatch.setattr(ET, 'parse', lambda path: real(fake if Path(path).name == 'package.xml' else path))
    with pytest.raises(AssertionError, match='python3-scipy'):
        test_every_import_has_a_package_xml_entry()


def test_colcon_test_finds_pytest_in_setup_py():
    """colcon's pytest step runs only if setup.py declares pytest as a test dependency."""
    tree = ast.parse((REPO / 'setup.py').read_text(encoding='utf-8'))
    call = next(n for n in ast.walk(tree) if isinstance(n, ast.Call)
                and getattr(n.func, 'id', None) == 'setup')
    extras = next(k.value for k in call.keywords if k.arg == 'extras_require')
    assert 'pytest' in ast.literal_eval(extras)['test']
    assert 'testpaths = test' in (REPO / 'pytest.ini').read_text(encoding='utf-8')
