"""The package layout (issue 17): no import circle inside fj_control, and the experiments stay
split by concern (no module in fj_control/experiments over MAX_EXPERIMENT_LINES lines).

The import graph is read from the source with ``ast`` (nothing is imported): an edge
``a -> b`` for every ``import``/``from ... import`` in ``a`` that names a module ``b`` of
fj_control, at module level or inside a function (a lazy import that closes a circle is a
circle all the same); imports under ``if TYPE_CHECKING:`` are skipped (they never run).
``from pkg import name`` is an edge to ``pkg.name`` when that is a module, else to ``pkg``.
The parent packages a dotted import loads implicitly are not edges (Python initialises a
package before its submodules, so ``pkg/__init__`` importing ``pkg.a`` which imports
``pkg.b`` is no circle).
"""
import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = 'fj_control'
MAX_EXPERIMENT_LINES = 550


def module_files(root: Path = ROOT, package: str = PACKAGE) -> dict[str, Path]:
    """Dotted module name -> file, for every .py under ``root/package``."""
    files = {}
    for path in sorted((root / package).rglob('*.py')):
        parts = list(path.relative_to(root).with_suffix('').parts)
        if parts[-1] == '__init__':
            parts = parts[:-1]
        files['.'.join(parts)] = path
    return files


def _is_type_checking(node: ast.If) -> bool:
    test = node.test
    return ((isinstance(test, ast.Name) and test.id == 'TYPE_CHECKING')
            or (isinstance(test, ast.Attribute) and test.attr == 'TYPE_CHECKING'))


def _imports(tree: ast.AST):
    """Every Import / ImportFrom node outside ``if TYPE_CHECKING:`` blocks."""
    stack = [tree]
    while stack:
        node = stack.pop()
        if isinstance(node, ast.If) and _is_type_checking(node):
            stack.extend(node.orelse)
            continue
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            yield node
        stack.extend(ast.iter_child_nodes(node))


def import_graph(files: dict[str, Path]) -> dict[str, set[str]]:
    """Module -> the fj_control modules it imports (see the module docstring)."""
    graph = {name: set() for name in files}
    for name, path in files.items():
        is_package = path.name == '__init__.py'
        for node in _imports(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                targets = [alias.name for alias in node.names]
            else:
                if node.level:
                    base = name.split('.') if is_package else name.split('.')[:-1]
                    base = base[:len(base) - (node.level - 1)]
                    base = '.'.join(base + ([node.module] if node.module else []))
                else:
                    base = node.module
                targets = [f'{base}.{a.name}' if f'{base}.{a.name}' in files else base
                           for a in node.names]
            graph[name].update(t for t in targets if t in files and t != name)
    return graph


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import circle ``[a, b, ..., a]`` of ``graph``, or None (depth-first search)."""
    state: dict[str, int] = {}     # 1: on the current path, 2: done
    path: list[str] = []

    def visit(node):
        state[node] = 1
        path.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                return path[path.index(nxt):] + [nxt]
            if nxt not in state:
                found = visit(nxt)
                if found:
                    return found
        path.pop()
        state[node] = 2
        return None

    for start in sorted(graph):
        if start not in state:
            found = visit(start)
            if found:
                return found
    return None


def test_find_cycle_finds_a_circle_and_passes_a_tree():
    assert find_cycle({'a': {'b'}, 'b': {'c'}, 'c': {'a'}, 'd': {'a'}}) == ['a', 'b', 'c', 'a']
    assert find_cycle({'a': {'b', 'c'}, 'b': {'c'}, 'c': set()}) is None


def test_import_graph_resolves_relative_lazy_and_type_checking_imports(tmp_path):
    pkg = tmp_path / 'pkg'
    (pkg / 'sub').mkdir(parents=True)
    (pkg / '__init__.py').write_text('')
    (pkg / 'sub' / '__init__.py').write_text('from .a import x\n')
    (pkg / 'sub' / 'a.py').write_text('def f():\n    from ..b import y\n')
    (pkg / 'b.py').write_text('from typing import TYPE_CHECKING\nfrom pkg import sub\n'
                              'if TYPE_CHECKING:\n    from pkg.sub.a import f\n')
    graph = import_graph(module_files(tmp_path, 'pkg'))
    assert graph == {'pkg': set(), 'pkg.sub': {'pkg.sub.a'}, 'pkg.sub.a': {'pkg.b'},
                     'pkg.b': {'pkg.sub'}}
    assert find_cycle(graph) == ['pkg.b', 'pkg.sub', 'pkg.sub.a', 'pkg.b']


def test_no_import_circle_in_fj_control():
    graph = import_graph(module_files())
    assert 'fj_control.experiments.path.run' in graph      # the walk sees the packages
    assert 'fj_control.experiments.grid' in graph['fj_control.experiments.path.run']
    cycle = find_cycle(graph)
    assert cycle is None, 'import circle: ' + ' -> '.join(cycle)


@pytest.mark.parametrize('path', sorted((ROOT / PACKAGE / 'experiments').rglob('*.py')),
                         ids=lambda p: str(p.relative_to(ROOT)))
def test_experiment_modules_stay_small(path):
    lines = len(path.read_text().splitlines())
    assert lines <= MAX_EXPERIMENT_LINES, f'{path.name}: {lines} lines (split it by concern)'


def test_moved_modules_have_no_shims_at_the_old_paths():
    old = ['experiment.py', 'path_experiment.py', 'figures.py', 'tuning.py', 'bringup.py',
           'bringup_can.py']
    assert [name for name in old if (ROOT / PACKAGE / name).exists()] == []
