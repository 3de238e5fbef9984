"""Import layers of ``ibvt_ctrl`` (issue 11): no import cycle, no import up the layers.

The imports are read from the source with :mod:`ast` (nothing is imported), at module
level and inside functions alike: a function-level import runs later, but it still ties the
two modules together. Relative imports are resolved against the importing module;
``from pkg import x`` imports the submodule ``pkg.x`` where ``x`` is one, and ``pkg``
itself otherwise. Importing ``pkg.sub.mod`` also runs ``pkg/sub/__init__.py`` (unless the
importer lives inside ``pkg.sub`` and so has run it already): such *implied* package
imports count for the cycle check. The layer order is :data:`LAYERS`; ``docs/layers.md``
says what lives in each layer.

The checker is tried on small synthetic packages written to ``tmp_path`` too, so that a
planted up-layer import and a planted cycle are shown to fail.
"""
from __future__ import annotations

import ast
from collections import deque
from dataclasses import dataclass
from pathlib import Path

import pytest

PACKAGE = "ibvt_ctrl"
PACKAGE_DIR = Path(__file__).resolve().parents[1] / PACKAGE

LAYERS = (
    ("errors", "validation", "params", "kernels", "signals", "sensing", "vision"),
    ("model",),
    ("laws",),
    ("scenario", "config"),
    ("blocks", "runtime"),
    ("sim",),
    ("analysis",),
    ("plotting",),
    ("report",),
    ("cli",),
)
"""Layers of ``ibvt_ctrl``, lowest first: each entry names the top-level modules and
subpackages of one layer (a subpackage with everything in it, its ``__init__.py``
included).

A module may import modules of its own layer and of the layers below it, never one above
(the rule is checked by :func:`test_no_import_runs_up_the_layers`), and no chain of imports
may lead back to where it started (:func:`test_no_import_cycle`). The top-level
``ibvt_ctrl/__init__.py`` re-exports the public API: it sits above every layer, so it may
import anything and no module of the package may import it. The order, from issue 11,
agrees with the code as it stands (``docs/layers.md``):

0. ``errors``, ``validation``, ``params``, ``kernels``, ``signals``, ``sensing``, ``vision``:
   exceptions, the checks of scalar inputs, parameters,
   the kernel machinery, signals and camera conditions, and the one-line equations they
   need (``params.depth_of_row``); the rendered camera and its detector;
1. ``model``: the plant's equations;
2. ``laws``: control laws and estimators;
3. ``scenario``, ``config``: scenarios, and scenarios and studies read from mappings;
4. ``blocks``: python-control blocks;
5. ``sim``: simulation engines and their results;
6. ``analysis``: analyses built on the engines;
7. ``plotting``: figures;
8. ``report``: the report's studies, which write files;
9. ``cli``: the command line.
"""


@dataclass(frozen=True)
class Import:
    """One module importing another (a dotted name each).

    Attributes
    ----------
    importer, target : str
        Dotted module names: ``target`` is a module or a package (its ``__init__.py``).
    line : int
        Line of the import statement in ``importer``'s file.
    deferred : bool
        The statement is inside a function: it runs when the function is called.
    implied : bool
        ``target`` is a package whose ``__init__.py`` runs because a submodule of it is
        imported on that line (it is not named there).
    """

    importer: str
    target: str
    line: int
    deferred: bool = False
    implied: bool = False

    def where(self) -> str:
        """``importer:line``, and whether the import is in a function."""
        return f"{self.importer}:{self.line}" + (" (in a function)" if self.deferred else "")


# --------------------------------------------------------------------------- reading
def module_files(package_dir: Path) -> dict[str, Path]:
    """Every module of the package at ``package_dir``, by dotted name.

    A package's ``__init__.py`` is filed under the package's own name.
    """
    package_dir = Path(package_dir)
    modules = {}
    for path in sorted(package_dir.rglob("*.py")):
        parts = (package_dir.name,) + path.relative_to(package_dir).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        modules[".".join(parts)] = path
    return modules


def _ancestors(name: str) -> list[str]:
    """The packages that hold ``name``: ``a.b.c`` gives ``["a", "a.b"]``."""
    parts = name.split(".")
    return [".".join(parts[:i]) for i in range(1, len(parts))]


def _import_nodes(tree: ast.Module):
    """``(node, deferred)`` for every import statement, with ``deferred`` true inside a
    function (a class body runs at import time: not deferred)."""
    stack = [(tree, False)]
    while stack:
        node, deferred = stack.pop()
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.Import, ast.ImportFrom)):
                yield child, deferred
            inner = deferred or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef,
                                                   ast.Lambda))
            stack.append((child, inner))


def read_imports(package_dir: Path) -> list[Import]:
    """Every import between modules of the package at ``package_dir``, read with :mod:`ast`.

    Imports of other packages (numpy, control, ...) are left out. Returns the explicit
    imports and, after each, the package ``__init__`` modules it implies.
    """
    modules = module_files(package_dir)
    top = Path(package_dir).name
    found = []
    for importer, path in modules.items():
        is_package = path.name == "__init__.py"
        home = importer.split(".") if is_package else importer.split(".")[:-1]
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        for node, deferred in _import_nodes(tree):
            if isinstance(node, ast.Import):
                targets = [alias.name for alias in node.names]
            else:
                if node.level:
                    if node.level > len(home):
                        raise ValueError(f"{importer}:{node.lineno}: relative import "
                                         f"beyond the top-level package {top!r}")
                    base = home[:len(home) - node.level + 1]
                    source = ".".join(base + ([node.module] if node.module else []))
                else:
                    source = node.module
                subs = [f"{source}.{alias.name}" for alias in node.names]
                targets = [s for s in subs if s in modules]
                if len(targets) < len(subs):      # names that are not modules: source's
                    targets.insert(0, source)
            explicit = [t for t in dict.fromkeys(targets) if t in modules]
            before = set(_ancestors(importer)) | {importer} | set(explicit)
            for target in explicit:
                found.append(Import(importer, target, node.lineno, deferred))
                for package in _ancestors(target):
                    if package not in before:
                        before.add(package)
                        found.append(Import(importer, package, node.lineno, deferred,
                                            implied=True))
    return found


# --------------------------------------------------------------------------- checking
def layer_of(module: str, layers) -> int | None:
    """Index in ``layers`` of ``module``'s layer; ``len(layers)`` for the top-level
    package (above every layer); ``None`` for a module that is in no layer."""
    parts = module.split(".")
    if len(parts) == 1:
        return len(layers)
    for i, names in enumerate(layers):
        if parts[1] in names:
            return i
    return None


def _layer_name(index: int, layers) -> str:
    if index == len(layers):
        return f"{len(layers)} (the top-level package, above every layer)"
    return f"{index} ({', '.join(layers[index])})"


def layer_violations(imports, layers) -> list[str]:
    """One message for each explicit import that runs up ``layers``, or from or to a
    module that is in no layer."""
    problems = []
    for imp in imports:
        if imp.implied:
            continue          # same layer as the submodule it comes with
        low, high = layer_of(imp.importer, layers), layer_of(imp.target, layers)
        for module, layer in ((imp.importer, low), (imp.target, high)):
            if layer is None:
                problems.append(f"{imp.where()} imports {imp.target}: {module} is in no "
                                f"layer; add {module.split('.')[1]!r} to LAYERS")
        if low is not None and high is not None and high > low:
            problems.append(f"{imp.where()} imports {imp.target}: up the layers, from layer "
                            f"{_layer_name(low, layers)} to layer {_layer_name(high, layers)}")
    return sorted(set(problems))


def _strongly_connected(graph: dict[str, dict[str, Import]]) -> list[list[str]]:
    """Strongly connected components of ``graph`` (Tarjan, iterative)."""
    index, low, on_stack, stack, components = {}, {}, set(), [], []
    for root in sorted(graph):
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
        while work:
            node, successors = work[-1]
            for succ in successors:
                if succ not in index:
                    index[succ] = low[succ] = len(index)
                    stack.append(succ)
                    on_stack.add(succ)
                    work.append((succ, iter(sorted(graph.get(succ, {})))))
                    break
                if succ in on_stack:
                    low[node] = min(low[node], index[succ])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[node])
                if low[node] == index[node]:
                    component = []
                    while True:
                        member = stack.pop()
                        on_stack.discard(member)
                        component.append(member)
                        if member == node:
                            break
                    components.append(sorted(component))
    return components


def _shortest_cycle(graph, members, start) -> list[Import] | None:
    """The imports of a shortest cycle through ``start`` inside ``members`` (breadth
    first), or ``None``."""
    came_from = {start: None}
    queue = deque([start])
    while queue:
        node = queue.popleft()
        if start in graph[node]:
            path = [graph[node][start]]
            while came_from[node] is not None:
                path.append(came_from[node])
                node = came_from[node].importer
            return path[::-1]
        for succ in sorted(graph[node]):
            if succ in members and succ not in came_from:
                came_from[succ] = graph[node][succ]
                queue.append(succ)
    return None


def import_cycles(imports) -> list[tuple[list[Import], list[str]]]:
    """For each group of modules that import each other (directly or through others), a
    shortest import cycle in it (its imports, in order) and the group's members; ``[]``
    without a cycle."""
    graph: dict[str, dict[str, Import]] = {}
    for imp in imports:
        if imp.target != imp.importer:
            graph.setdefault(imp.importer, {}).setdefault(imp.target, imp)
            graph.setdefault(imp.target, {})
    cycles = []
    for component in _strongly_connected(graph):
        if len(component) > 1:
            members = set(component)
            paths = [_shortest_cycle(graph, members, start) for start in component]
            cycles.append((min(paths, key=len), component))
    return cycles


def format_cycle(cycle, members=()) -> str:
    """``import cycle: a:3 -> b:7 (in a function) -> a``: where each module imports the
    next; then the other modules caught in the same tangle, if any."""
    steps = []
    for imp in cycle:
        notes = (["in a function"] if imp.deferred else []) + (
            [f"runs the __init__.py of {imp.target}"] if imp.implied else [])
        steps.append(f"{imp.importer}:{imp.line}" + (f" ({'; '.join(notes)})" if notes else ""))
    text = "import cycle: " + " -> ".join(steps + [cycle[-1].target])
    others = sorted(set(members) - {imp.importer for imp in cycle})
    return text + (f"; also in this tangle: {', '.join(others)}" if others else "")


# --------------------------------------------------------------------------- ibvt_ctrl
@pytest.fixture(scope="module")
def imports():
    return read_imports(PACKAGE_DIR)


def test_layers_name_the_package_modules():
    modules = module_files(PACKAGE_DIR)
    tops = {name.split(".")[1] for name in modules if name != PACKAGE}
    named = [name for layer in LAYERS for name in layer]
    assert len(named) == len(set(named)), f"a name is in two layers of LAYERS: {named}"
    assert not set(named) - tops, f"LAYERS names no module of {PACKAGE}: {set(named) - tops}"
    assert not tops - set(named), f"modules in no layer of LAYERS: {sorted(tops - set(named))}"


def test_imports_are_read(imports):
    # A few imports of the code as it stands, module level, function level and implied;
    # an empty or blind reader would pass the checks below.
    seen = {(i.importer, i.target, i.deferred, i.implied) for i in imports}
    assert ("ibvt_ctrl.model.camera", "ibvt_ctrl.params", False, False) in seen
    assert ("ibvt_ctrl.laws.eso", "ibvt_ctrl.model.robot", True, False) in seen
    assert ("ibvt_ctrl.laws.eso", "ibvt_ctrl.model", True, True) in seen
    assert ("ibvt_ctrl.sim.batch", "ibvt_ctrl.errors", False, False) in seen   # from .. import errors
    assert ("ibvt_ctrl.analysis", "ibvt_ctrl.analysis.linear", False, False) in seen


def test_no_import_runs_up_the_layers(imports):
    problems = layer_violations(imports, LAYERS)
    assert not problems, "imports up the layers (LAYERS, docs/layers.md):\n" + "\n".join(problems)


def test_no_import_cycle(imports):
    cycles = import_cycles(imports)
    assert not cycles, "\n".join(format_cycle(c, members) for c, members in cycles)


# --------------------------------------------------------------------------- the checker
def _write_package(root: Path, files: dict[str, str]) -> Path:
    for name, text in files.items():
        path = root / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text, encoding="utf-8")
    return root / next(iter(files)).split("/")[0]


PLANTED_LAYERS = (("low",), ("mid",), ("high", "sub"))


def test_checker_passes_a_clean_package(tmp_path):
    pkg = _write_package(tmp_path, {
        "pkg/__init__.py": "from . import high\nfrom .low import f\n",
        "pkg/low.py": "import math\n\ndef f():\n    return math.pi\n",
        "pkg/mid.py": "from .low import f\n\ndef g():\n    from . import low\n    return low\n",
        "pkg/high.py": "from . import mid\nfrom .sub import a\n",
        "pkg/sub/__init__.py": "from .a import VALUE\n",
        "pkg/sub/a.py": "from ..mid import g\nfrom . import b\nVALUE = 1\n",
        "pkg/sub/b.py": "import pkg.low\n",
    })
    imports = read_imports(pkg)
    assert ("pkg.sub.a", "pkg.sub.b") in {(i.importer, i.target) for i in imports}
    assert layer_violations(imports, PLANTED_LAYERS) == []
    assert import_cycles(imports) == []


def test_checker_catches_a_planted_up_layer_import_and_cycle(tmp_path):
    pkg = _write_package(tmp_path, {
        "pkg/__init__.py": "VERSION = '1'\nfrom . import high\n",
        "pkg/low.py": "X = 1\n\n\ndef f():\n    from .high import g   # up, and a cycle\n",
        "pkg/mid.py": "from . import low, VERSION   # VERSION is no module: imports pkg\n",
        "pkg/high.py": "from . import low\n\n\ndef g():\n    return low.X\n",
    })
    problems = layer_violations(read_imports(pkg), PLANTED_LAYERS)
    assert problems == [
        "pkg.low:5 (in a function) imports pkg.high: up the layers, from layer 0 (low) "
        "to layer 2 (high, sub)",
        "pkg.mid:1 imports pkg: up the layers, from layer 1 (mid) "
        "to layer 3 (the top-level package, above every layer)",
    ]
    cycles = [format_cycle(c, m) for c, m in import_cycles(read_imports(pkg))]
    assert cycles == ["import cycle: pkg.high:1 -> pkg.low:5 (in a function) -> pkg.high"]


def test_checker_catches_a_cycle_through_a_package_init(tmp_path):
    # a imports sub.b only, but that runs sub/__init__.py, which imports a back.
    pkg = _write_package(tmp_path, {
        "pkg/__init__.py": "",
        "pkg/a.py": "from .sub.b import Y\n",
        "pkg/sub/__init__.py": "from ..a import *\n",
        "pkg/sub/b.py": "Y = 2\n",
    })
    cycles = [format_cycle(c, m) for c, m in import_cycles(read_imports(pkg))]
    assert cycles == ["import cycle: pkg.a:1 (runs the __init__.py of pkg.sub) -> pkg.sub:1 -> pkg.a"]


def test_checker_names_a_module_in_no_layer(tmp_path):
    pkg = _write_package(tmp_path, {
        "pkg/__init__.py": "", "pkg/low.py": "from . import stray\n", "pkg/stray.py": "",
    })
    assert layer_violations(read_imports(pkg), PLANTED_LAYERS) == [
        "pkg.low:1 imports pkg.stray: pkg.stray is in no layer; add 'stray' to LAYERS"]
