"""The core's modules form layers: imports run one way, no module-level cycle.

Every ``from .x import`` of a core module counts, at module level or inside
a function (a deferred import is a cycle too, only hidden), so the modules
can be read bottom-up: tolerances, polyhedron, critical points, the graph,
search and squeeze, tunnels, caging sets, the enumeration, the planner.
"""

import ast
from pathlib import Path
import subprocess
import sys

CORE = Path(__file__).resolve().parents[1] / 'cage_planner' / 'core'
MODULES = sorted(p.stem for p in CORE.glob('*.py') if p.stem != '__init__')


def core_imports(module: str) -> set[str]:
    """Core modules that ``module`` imports anywhere in its text (relative imports)."""
    tree = ast.parse((CORE / f'{module}.py').read_text())
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.level == 1:
            if node.module is not None:
                found.add(node.module.split('.')[0])
            else:  # from . import x
                found.update(alias.name for alias in node.names)
    return found & set(MODULES)


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """Return one cycle of a directed graph as a list of nodes, or None."""
    state = {}  # node -> 'open' while on the stack, 'done' after

    def visit(node, path):
        state[node] = 'open'
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 'open':
                return path[path.index(nxt):] + [nxt]
            if nxt not in state:
                cycle = visit(nxt, path + [nxt])
                if cycle:
                    return cycle
        state[node] = 'done'
        return None

    for start in sorted(graph):
        if start not in state:
            cycle = visit(start, [start])
            if cycle:
                return cycle
    return None


def test_cycle_finder_finds_a_cycle():
    # the checker is not vacuous: it sees a planted cycle and passes a chain
    assert find_cycle({'a': {'b'}, 'b': {'c'}, 'c': {'a'}}) == ['a', 'b', 'c', 'a']
    assert find_cycle({'a': {'b'}, 'b': {'c'}, 'c': set()}) is None


def test_core_imports_have_no_cycle():
    graph = {m: core_imports(m) for m in MODULES}
    assert graph['planner'] >= {'caging_sets', 'immobilizing', 'tunnels'}  # parsed at all
    cycle = find_cycle(graph)
    assert cycle is None, 'import cycle: ' + ' -> '.join(cycle)


ALONE = """
import importlib, sys, types
root, modules = sys.argv[1], sys.argv[2:]
for module in modules:
    for name in [n for n in sys.modules if n.startswith('cage_planner')]:
        del sys.modules[name]
    # the packages without their __init__ (which imports every module): only
    # this module and what it imports itself are loaded, in its own order
    for name, path in (('cage_planner', root + '/cage_planner'),
                       ('cage_planner.core', root + '/cage_planner/core')):
        package = types.ModuleType(name)
        package.__path__ = [path]
        sys.modules[name] = package
    importlib.import_module('cage_planner.core.' + module)
    print(module)
"""


def test_each_core_module_imports_alone():
    done = subprocess.run([sys.executable, '-c', ALONE, str(CORE.parents[1]), *MODULES],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == MODULES
