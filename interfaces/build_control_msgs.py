"""Build the control_msgs interfaces into a pip-installed ROS 2 (the venv) with colcon.

    python interfaces/build_control_msgs.py          # run by `make setup`

Where a ROS 2 distribution provides control_msgs (a robot PC with /opt/ros/jazzy sourced)
it is importable already: nothing is built. Otherwise the package in
interfaces/control_msgs is built with rosidl from the PyPI wheels and installed into the
venv's prefix (merge install), where the wheels' own interfaces live: its Python
package lands in site-packages, its libraries in <venv>/lib (on the loader path the
wheels' bootstrapper sets up) and its share/ and ament index entries beside theirs.

Two things the wheels need first (both checked on this machine):
- their CMake exports of the Python generator name the include directories of the
  machine that built the wheels (/opt/python/cp311-cp311/include/python3.11 and numpy's
  include below it); they are rewritten to this interpreter's and this numpy's;
- the generator runs with -DBUILD_TESTING=OFF (the lint tests need ament_cppcheck & co).
"""
import importlib.util
import os
import subprocess
import sys
import sysconfig
from pathlib import Path

HERE = Path(__file__).resolve().parent
PACKAGE = 'control_msgs'
WHEEL_BUILD_PYTHON = '/opt/python/cp311-cp311'


def system_control_msgs() -> str | None:
    """The location of a control_msgs that this interpreter imports from outside the venv."""
    spec = importlib.util.find_spec(PACKAGE)
    if spec is None or spec.origin is None:
        return None
    origin = Path(spec.origin).resolve()
    return None if Path(sys.prefix).resolve() in origin.parents else str(origin)


def local_include_dirs() -> dict[str, str]:
    """Wheel-build-machine include directories -> this machine's (Python, numpy)."""
    import numpy
    py = f'python{sys.version_info.major}.{sys.version_info.minor}'
    return {
        f'{WHEEL_BUILD_PYTHON}/lib/{py}/site-packages/numpy/_core/include': numpy.get_include(),
        f'{WHEEL_BUILD_PYTHON}/include/{py}': sysconfig.get_paths()['include'],
    }


def patch_cmake_exports(prefix: Path) -> list[Path]:
    """Rewrite the foreign include paths in <prefix>/share/*/cmake/*.cmake; the files changed."""
    replacements = local_include_dirs()
    changed = []
    for path in sorted(prefix.glob('share/*/cmake/*.cmake')):
        text = path.read_text(encoding='utf-8')
        if WHEEL_BUILD_PYTHON not in text:
            continue
        for old, new in replacements.items():      # numpy's first: it is the longer path
            text = text.replace(old, new)
        if WHEEL_BUILD_PYTHON in text:
            raise RuntimeError(f'{path}: a path under {WHEEL_BUILD_PYTHON} this script '
                               'does not know how to map')
        path.write_text(text, encoding='utf-8')
        changed.append(path)
    return changed


def build(prefix: Path) -> None:
    """colcon build of interfaces/control_msgs, merge-installed into ``prefix``."""
    work = prefix / 'interfaces'
    env = dict(os.environ)
    env['PATH'] = os.pathsep.join([str(prefix / 'bin'), env.get('PATH', '')])
    for var in ('AMENT_PREFIX_PATH', 'CMAKE_PREFIX_PATH'):
        env[var] = os.pathsep.join(p for p in [str(prefix), env.get(var, '')] if p)
    env['LD_LIBRARY_PATH'] = os.pathsep.join(
        p for p in [str(prefix / 'lib'), env.get('LD_LIBRARY_PATH', '')] if p)
    command = [str(prefix / 'bin' / 'colcon'), '--log-base', str(work / 'log'), 'build',
               '--base-paths', str(HERE), '--packages-select', PACKAGE,
               '--build-base', str(work / 'build'), '--install-base', str(prefix),
               '--merge-install', '--event-handlers', 'console_direct-',
               '--cmake-args', '-DBUILD_TESTING=OFF', f'-DPython3_EXECUTABLE={sys.executable}',
               f'-DPYTHON_EXECUTABLE={sys.executable}']
    result = subprocess.run(command, env=env, capture_output=True, text=True)
    if result.returncode != 0:
        sys.stderr.write(result.stdout + result.stderr)
        raise SystemExit(f'control_msgs build failed (logs in {work / "log"})')


def main() -> None:
    found = system_control_msgs()
    if found:
        print(f'control_msgs from the ROS 2 installation ({found}): nothing to build')
        return
    prefix = Path(sys.prefix)
    header = Path(sysconfig.get_paths()['include']) / 'Python.h'
    if not header.is_file():
        raise SystemExit(f'{header} is missing: the Python C headers are needed to build '
                         'control_msgs (Debian: apt-get install python3-dev)')
    patched = patch_cmake_exports(prefix)
    if patched:
        print(f'pointed {len(patched)} CMake exports at this Python and numpy')
    build(prefix)
    print(f'built control_msgs into {prefix}')


if __name__ == '__main__':
    main()
