"""The layers of lct_ff: one direction of imports, and no ROS in the pure packages.

Floors from the bottom (docs/architecture.md): the ground (``lct_ff``, ``lct_ff.errors``,
``lct_ff.env``, ``lct_ff.realtime``) -> ``core`` -> ``sim`` -> ``drivers``, ``bag`` (one floor)
-> ``ros`` (the node framework) -> ``nodes`` -> ``bench`` -> ``cli``. A module imports only
from its own floor or below. Checked statically for every module of the package, every import
it makes wherever it stands (module level or inside a function), relative imports resolved, and
module names given as whole strings (``importlib.import_module('lct_ff....')``, ``python -m
lct_ff....``, ``'lct_ff.x:Class'`` entries) counted as imports too. A test proves the checker
fails on deliberately wrong imports in a copy of the tree.

core, sim, drivers and bag run in processes without rclpy (offline tools, the emulators, the
bag reader): checked statically and at run time, package by package. Modules of those packages
listed in ``GLUE`` would be left out of both ROS checks; there are none now (the registration of
the hardware backends with the nodes lives in ``lct_ff.nodes.hardware_backends``).
"""
import ast
import functools
import inspect
import json
from pathlib import Path
import re
import shutil
import subprocess
import sys
import textwrap

import pytest

PKG = Path(__file__).resolve().parents[1] / 'lct_ff'
PURE_PACKAGES = ['core', 'sim', 'drivers', 'bag']
# modules of the pure packages allowed to reach ROS lazily (none: the node glue moved to nodes/)
GLUE: set[str] = set()
ROS_PREFIXES = ('rclpy', 'rosidl', 'rcl_interfaces', 'builtin_interfaces', 'rosgraph_msgs',
                'ament_index_python', 'launch', 'rmw')


def _is_ros_module(name: str) -> bool:
    top = name.split('.')[0]
    return top.startswith(ROS_PREFIXES) or top.endswith('_msgs') or top.endswith('_srvs')


def _pure_files(package: str) -> list[Path]:
    return [p for p in sorted((PKG / package).rglob('*.py'))
            if p.relative_to(PKG).as_posix() not in GLUE]


def _module_name(path: Path) -> str:
    rel = path.relative_to(PKG.parent).with_suffix('').as_posix().replace('/', '.')
    return rel.removesuffix('.__init__')


# Imports the modules one by one in a fresh interpreter and prints, as JSON, every ROS module
# that got loaded and, for each top-level one, the chain of lct_ff imports (module:line, outer
# first) that was running when it was first asked for: the culprit, even when it is reached
# through another package.
_PROBE = '''
import importlib, json, sys
ROS_PREFIXES = {prefixes!r}
{detector}
culprits = {{}}

class Spy:
    def find_spec(self, name, path=None, target=None):
        if _is_ros_module(name) and name.split('.')[0] not in culprits:
            chain, f = [], sys._getframe(1)
            while f is not None:
                if f.f_globals.get('__name__', '').startswith('lct_ff'):
                    chain.insert(0, f'{{f.f_globals["__name__"]}}:{{f.f_lineno}}')
                f = f.f_back
            culprits[name.split('.')[0]] = ' -> '.join(chain) or '?'
        return None

sys.meta_path.insert(0, Spy())
for m in {modules!r}:
    importlib.import_module(m)
print(json.dumps({{'loaded': sorted(m for m in sys.modules if _is_ros_module(m)),
                  'culprits': culprits}}))
'''


@pytest.mark.parametrize('path', [p for pkg in PURE_PACKAGES for p in _pure_files(pkg)],
                         ids=lambda p: str(p.relative_to(PKG)))
def test_pure_module_has_no_ros_import(path):
    tree = ast.parse(path.read_text(), filename=str(path))
    for node in ast.walk(tree):
        names = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module]
        for name in names:
            assert not _is_ros_module(name), f'{path}:{node.lineno} imports {name}'


@pytest.mark.parametrize('package', PURE_PACKAGES, ids=lambda p: f'lct_ff.{p}')
def test_importing_pure_package_loads_no_ros_module(package):
    modules = [_module_name(p) for p in _pure_files(package)]
    code = _PROBE.format(prefixes=ROS_PREFIXES, detector=inspect.getsource(_is_ros_module),
                         modules=modules)
    proc = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                          cwd=PKG.parent)
    assert proc.returncode == 0, f'importing lct_ff.{package} failed:\n{proc.stderr}'
    report = json.loads(proc.stdout.splitlines()[-1])
    assert not report['loaded'], (
        f'lct_ff.{package} pulled in ROS modules: '
        + ', '.join(f'{ros} (first imported from {where})'
                    for ros, where in sorted(report['culprits'].items()))
        + f'; all loaded: {report["loaded"]}')


def test_every_pure_module_is_checked():
    modules = {_module_name(p) for pkg in PURE_PACKAGES for p in _pure_files(pkg)}
    assert {'lct_ff.core', 'lct_ff.core.quaternion', 'lct_ff.sim.truth', 'lct_ff.drivers',
            'lct_ff.drivers.frames', 'lct_ff.drivers.hil', 'lct_ff.drivers.emulators',
            'lct_ff.bag.reader', 'lct_ff.sim.streams', 'lct_ff.sim.offline'} <= modules
    # the registration glue left drivers/ for nodes/: every drivers module is checked now
    assert not (PKG / 'drivers' / 'node_backends.py').exists()
    assert (PKG / 'nodes' / 'hardware_backends.py').is_file()
    assert all((PKG / g).is_file() for g in GLUE)


def test_detector_recognises_ros_modules():
    assert _is_ros_module('rclpy.node')
    assert _is_ros_module('geometry_msgs.msg')
    assert _is_ros_module('std_srvs.srv')
    assert not _is_ros_module('numpy')
    assert not _is_ros_module('scipy.signal')
    assert not _is_ros_module('mcap_ros2.decoder')      # the pure-Python MCAP decoder


# --------------------------------------------------------------------------------------------
# one direction of imports
# --------------------------------------------------------------------------------------------
#: floor of each top-level name of the package (ground = 0); a module imports only from its
#: own floor or below
FLOORS = {'__init__': 0, 'errors': 0, 'env': 0, 'realtime': 0, 'core': 1, 'sim': 2,
          'drivers': 3, 'bag': 3, 'ros': 4, 'nodes': 5, 'bench': 6, 'cli': 7}
# a whole string naming a module of the package ('lct_ff.ros.convert', 'lct_ff.x.y:Class')
_MODULE_STRING = re.compile(r'^(?P<mod>[A-Za-z_]\w*(?:\.[A-Za-z_]\w*)+)(?::[A-Za-z_]\w*)?$')


def _floor(package: str, name: str, top_levels: set[str]) -> tuple[int, str] | None:
    """(floor, top-level name) of module ``name`` if it belongs to ``package``, else None."""
    parts = name.split('.')
    if parts[0] != package:
        return None
    if len(parts) == 1:
        return 0, '__init__'
    top = parts[1]
    if top in FLOORS:
        return FLOORS[top], top
    if top in top_levels:
        raise AssertionError(f'{package}.{top} has no floor in FLOORS: give it one '
                             f'(docs/architecture.md)')
    return 0, '__init__'                # an attribute of the package itself (LctFfError)


def _imported_names(tree: ast.AST, module: str, is_package: bool, package: str):
    """(line, module name, how) for every import of ``tree``, relative ones resolved."""
    here = module.split('.') if is_package else module.split('.')[:-1]
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield node.lineno, a.name, 'import'
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = here[:len(here) - node.level + 1]
                mod = '.'.join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ''
            yield node.lineno, mod, 'from-import'
            for a in node.names:        # ``from lct_ff import nodes`` imports lct_ff.nodes
                if a.name != '*':
                    yield node.lineno, f'{mod}.{a.name}', 'from-import'
        elif isinstance(node, ast.Constant) and isinstance(node.value, str):
            m = _MODULE_STRING.match(node.value)
            if m and m['mod'].split('.')[0] == package:
                yield node.lineno, m['mod'], 'module named in a string'


def layering_violations(root: Path, package: str = 'lct_ff') -> list[str]:
    """Every import in ``root/package`` that reaches a higher floor, as readable lines."""
    pkg_dir = Path(root) / package
    top_levels = {p.stem for p in pkg_dir.iterdir()
                  if (p.suffix == '.py') or (p.is_dir() and (p / '__init__.py').is_file())}
    out = []
    for path in sorted(pkg_dir.rglob('*.py')):
        out += _file_violations(str(path.relative_to(Path(root))), path.read_text(), package,
                                frozenset(top_levels))
    return sorted(set(out))


@functools.cache
def _file_violations(rel: str, text: str, package: str, top_levels: frozenset) -> tuple:
    """:func:`layering_violations` of one file (``rel``: its path from the root), memoised on
    its text: the checker's tests run it on copies of the tree with one file changed, and
    parsing every file again for each took most of their time."""
    module = '.'.join(Path(rel).with_suffix('').parts).removesuffix('.__init__')
    own = _floor(package, module, top_levels)
    tree = ast.parse(text, filename=rel)
    out = []
    for line, name, how in _imported_names(tree, module, Path(rel).name == '__init__.py',
                                          package):
        target = _floor(package, name, top_levels)
        if target is not None and target[0] > own[0]:
            out.append(f'{rel}:{line}: {module} (floor {own[0]}, {own[1]}) imports {name} '
                       f'(floor {target[0]}, {target[1]}) [{how}]')
    return tuple(out)


def test_every_top_level_module_has_a_floor():
    tops = {p.stem for p in PKG.iterdir()
            if p.suffix == '.py' or (p.is_dir() and (p / '__init__.py').is_file())}
    assert tops <= set(FLOORS), f'no floor for {sorted(tops - set(FLOORS))}'
    assert {'core', 'sim', 'drivers', 'bag', 'ros', 'nodes', 'bench', 'cli'} <= tops


def test_imports_go_one_direction():
    """Every module of the tree imports only from its own floor or below."""
    violations = layering_violations(PKG.parent)
    assert not violations, 'imports against the floors:\n' + '\n'.join(violations)


def _tree_copy(tmp_path: Path) -> Path:
    """A copy of the package's Python files under ``tmp_path`` (the checker's input)."""
    shutil.copytree(PKG, tmp_path / 'lct_ff', ignore=lambda d, names: [
        n for n in names if not (n.endswith('.py') or (Path(d) / n).is_dir())
        or n == '__pycache__'])
    return tmp_path


@pytest.mark.parametrize('where, source, target', [
    # a pure module reaching up to the nodes, at module level
    ('core/_bad.py', 'from lct_ff.ros import convert\n', 'lct_ff.ros'),
    # lazily, inside a function (the old sim -> cli circle)
    ('sim/_bad.py', 'def f():\n    from lct_ff.cli.simulate import load_scenario_file\n'
     '    return load_scenario_file\n', 'lct_ff.cli.simulate'),
    # a plain import statement, drivers -> nodes
    ('drivers/_bad.py', 'import lct_ff.nodes.backend_registry\n',
     'lct_ff.nodes.backend_registry'),
    # relative, bag -> bench
    ('bag/_bad.py', 'from ..bench import run_bench\n', 'lct_ff.bench'),
    # a subpackage imported as a name of the package, nodes -> cli
    ('nodes/_bad.py', 'from lct_ff import cli\n', 'lct_ff.cli'),
    # by name, through importlib, bench -> cli
    ('bench/_bad.py', 'import importlib\nimportlib.import_module("lct_ff.cli.bench")\n',
     'lct_ff.cli.bench'),
    # the ground floor importing a package (appended to lct_ff/errors.py)
    ('errors.py', 'from lct_ff.core import quaternion\n', 'lct_ff.core'),
])
def test_checker_fails_on_a_wrong_import(tmp_path, where, source, target):
    root = _tree_copy(tmp_path)
    assert layering_violations(root) == []           # the copy is as clean as the tree
    with open(root / 'lct_ff' / where, 'a') as f:         # a new module, or one more line
        f.write(textwrap.dedent(source))
    violations = layering_violations(root)
    assert len(violations) >= 1, 'the checker missed a wrong import'
    assert all(v.startswith(f'lct_ff/{where}:') for v in violations), violations
    assert any(f' imports {target} ' in v for v in violations), violations


@pytest.mark.parametrize('where, source', [
    ('drivers/_ok.py', 'from lct_ff.bag.reader import iter_raw\n'),     # the same floor
    ('bag/_ok.py', 'from ..drivers import frames\n'),                    # same floor, relative
    ('cli/_ok.py', 'from lct_ff.bench import run_bench\nimport lct_ff.core.fsm\n'),
    ('core/_ok.py', 'from lct_ff.errors import LctFfError\nfrom lct_ff import env\n'),
    ('sim/_ok.py', 'x = "lct_ff is not a module name"\n'),
])
def test_checker_accepts_imports_downwards(tmp_path, where, source):
    root = _tree_copy(tmp_path)
    (root / 'lct_ff' / where).write_text(source)
    assert layering_violations(root) == []


def test_checker_refuses_a_package_without_a_floor(tmp_path):
    root = _tree_copy(tmp_path)
    (root / 'lct_ff' / 'extra').mkdir()
    (root / 'lct_ff' / 'extra' / '__init__.py').write_text('')
    (root / 'lct_ff' / 'cli' / '_x.py').write_text('import lct_ff.extra\n')
    with pytest.raises(AssertionError, match='lct_ff.extra has no floor'):
        layering_violations(root)


# --------------------------------------------------------------------------------------------
# no import circles between files
# --------------------------------------------------------------------------------------------
def import_graph(root: Path, package: str = 'lct_ff') -> dict[str, dict[str, str]]:
    """``{module: {imported module: 'file:line'}}`` for every module of ``root/package``.

    Every ``import`` statement counts, at module level or inside a function (a lazy import
    that closes a circle still ties the two files: neither can be understood, tested or moved
    without the other), relative imports resolved. ``from pkg import name`` is an edge to
    ``pkg.name`` when that is a module, else to ``pkg``; an import names the deepest module of
    the package it reaches (``lct_ff.ros.convert``, not also ``lct_ff.ros``: a package's
    ``__init__`` running first is Python's order, not a dependency of the importer). Module
    names in strings (a registry's plugin list) do not count here: they are loaded at run time
    by the registry, the inversion that keeps the registry free of its plugins (the floors
    still check them, :func:`layering_violations`).
    """
    root = Path(root)
    files = {'.'.join(p.relative_to(root).with_suffix('').parts).removesuffix('.__init__'): p
             for p in sorted((root / package).rglob('*.py'))}
    graph: dict[str, dict[str, str]] = {}
    for module, path in files.items():
        rel = str(path.relative_to(root))
        graph[module] = {}
        for line, name in _file_imports(rel, path.read_text(), path.name == '__init__.py'):
            while name and name not in files:   # an attribute (``lct_ff.errors.LctFfError``)
                name = name.rpartition('.')[0]
            if name and name != module and name.split('.')[0] == package:
                graph[module].setdefault(name, f'{rel}:{line}')
    return graph


@functools.cache
def _file_imports(rel: str, text: str, is_package: bool) -> tuple:
    """(line, module name) of every import statement in one file, relative ones resolved."""
    module = '.'.join(Path(rel).with_suffix('').parts).removesuffix('.__init__')
    here = module.split('.') if is_package else module.split('.')[:-1]
    out = []
    for node in ast.walk(ast.parse(text, filename=rel)):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = here[:len(here) - node.level + 1]
                mod = '.'.join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ''
            # the submodule when ``name`` is one (resolved against the files by the caller:
            # ``pkg.name`` falls back to ``pkg`` when ``name`` is an attribute)
            out += [(node.lineno, f'{mod}.{a.name}' if a.name != '*' else mod)
                    for a in node.names]
    return tuple(out)


def import_circles(root: Path, package: str = 'lct_ff') -> list[str]:
    """Every set of modules that import each other in a circle (the strongly connected
    components of :func:`import_graph` with more than one module), each as a readable line
    naming the modules and the import that ties each to the next in the set."""
    graph = import_graph(root, package)
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    components = []
    # Tarjan's algorithm, iterative (the graph is a few hundred modules deep at most, but
    # recursion limits are no business of a layering test)
    for start in graph:
        if start in index:
            continue
        work = [(start, iter(graph[start]))]
        index[start] = low[start] = len(index)
        stack.append(start)
        on_stack.add(start)
        while work:
            v, successors = work[-1]
            w = next(successors, None)
            if w is not None:
                if w not in index:
                    index[w] = low[w] = len(index)
                    stack.append(w)
                    on_stack.add(w)
                    work.append((w, iter(graph[w])))
                elif w in on_stack:
                    low[v] = min(low[v], index[w])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                component = []
                while True:
                    w = stack.pop()
                    on_stack.discard(w)
                    component.append(w)
                    if w == v:
                        break
                if len(component) > 1:
                    components.append(sorted(component))
    out = []
    for component in sorted(components):
        ties = [f'{a} -> {b} ({where})' for a in component
                for b, where in sorted(graph[a].items()) if b in component]
        out.append(f'{len(component)} modules in a circle: {", ".join(component)}; '
                   + '; '.join(ties))
    return out


def test_no_import_circles():
    """No two files of the package import each other, directly or through others."""
    circles = import_circles(PKG.parent)
    assert not circles, 'import circles:\n' + '\n'.join(circles)


def test_import_graph_sees_the_imports_it_must():
    graph = import_graph(PKG.parent)
    # module level, from-import of a submodule, function-local, relative-free package names
    assert 'lct_ff.ros.convert' in graph['lct_ff.nodes.gyro_driver']
    assert 'lct_ff.ros.timing' in graph['lct_ff.ros.runner']           # inside a function
    assert 'lct_ff.ros.runner' in graph['lct_ff.ros.node']             # inside a function
    assert 'lct_ff.errors' in graph['lct_ff.core.validation']          # an attribute's module
    assert 'lct_ff.ros' not in graph['lct_ff.nodes.gyro_driver']       # the deepest module only


@pytest.mark.parametrize('files, circle', [
    # two files, each importing the other inside a function (the old base <-> runner)
    ({'ros/_a.py': 'def f():\n    from lct_ff.ros._b import g\n    return g\n',
      'ros/_b.py': 'def g():\n    from lct_ff.ros import _a\n    return _a\n'},
     ['lct_ff.ros._a', 'lct_ff.ros._b']),
    # three files, relative imports, one at module level (the old sim circle's shape)
    ({'sim/_a.py': 'from ._b import x\n', 'sim/_b.py': 'from . import _c\nx = 1\n',
      'sim/_c.py': 'def h():\n    import lct_ff.sim._a\n'},
     ['lct_ff.sim._a', 'lct_ff.sim._b', 'lct_ff.sim._c']),
    # an existing module made to import one that imports it (appended: sim.truth uses
    # core.validation; core.validation now reaches sim.truth lazily)
    ({'core/validation.py': 'def _late():\n    from lct_ff.sim import truth\n    return truth\n'},
     ['lct_ff.core.validation', 'lct_ff.sim.truth']),
])
def test_circle_checker_finds_a_circle(tmp_path, files, circle):
    root = _tree_copy(tmp_path)
    assert import_circles(root) == []                  # the copy is as clean as the tree
    for where, source in files.items():
        with open(root / 'lct_ff' / where, 'a') as f:
            f.write(source)
    circles = import_circles(root)
    assert len(circles) == 1, circles
    assert circles[0].startswith(f'{len(circle)} modules in a circle: {", ".join(circle)};'), \
        circles


def test_circle_checker_accepts_a_chain_and_string_names(tmp_path):
    root = _tree_copy(tmp_path)
    (root / 'lct_ff' / 'sim' / '_a.py').write_text('from lct_ff.sim import _b\n')
    (root / 'lct_ff' / 'sim' / '_b.py').write_text('from lct_ff.sim._c import x\n')
    # _c names _a only in a string (a plugin list): no circle
    (root / 'lct_ff' / 'sim' / '_c.py').write_text("x = 1\nPLUGINS = ('lct_ff.sim._a',)\n")
    assert import_circles(root) == []


# --------------------------------------------------------------------------------------------
# a node is readable in one sitting
# --------------------------------------------------------------------------------------------
NODE_MAX_LINES = 300
WHY_LONGER = 'Why this file is longer than 250 lines:'


def long_node_files(root: Path) -> list[str]:
    """Files under ``root/lct_ff/nodes`` over :data:`NODE_MAX_LINES` lines whose module
    docstring does not say why (a paragraph opening with :data:`WHY_LONGER`)."""
    out = []
    for path in sorted((Path(root) / 'lct_ff' / 'nodes').glob('*.py')):
        text = path.read_text()
        n = len(text.splitlines())
        if n > NODE_MAX_LINES and WHY_LONGER not in (ast.get_docstring(ast.parse(text)) or ''):
            out.append(f'{path.name}: {n} lines')
    return out


def test_long_node_files_say_why():
    long = long_node_files(PKG.parent)
    assert not long, (f'node files over {NODE_MAX_LINES} lines without a "{WHY_LONGER}" '
                      'paragraph in the module docstring (move helpers down to lct_ff/ros or '
                      'lct_ff/core, or say why):\n' + '\n'.join(long))


def test_long_node_check_fails_on_a_long_file(tmp_path):
    nodes = tmp_path / 'lct_ff' / 'nodes'
    nodes.mkdir(parents=True)
    body = 'x = 1\n' * NODE_MAX_LINES
    (nodes / 'short.py').write_text('"""A node."""\n' + 'x = 1\n' * (NODE_MAX_LINES - 1))
    (nodes / 'long.py').write_text('"""A node."""\n' + body)
    (nodes / 'said.py').write_text(f'"""A node.\n\n{WHY_LONGER} it must."""\n' + body)
    # the phrase in a comment is not the docstring
    (nodes / 'comment.py').write_text(f'"""A node."""\n# {WHY_LONGER}\n' + body)
    assert long_node_files(tmp_path) == [f'comment.py: {NODE_MAX_LINES + 2} lines',
                                         f'long.py: {NODE_MAX_LINES + 1} lines']
