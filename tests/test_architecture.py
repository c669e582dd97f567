"""The house rules of ../DESIGN.md's layering, over the import graph of bedtask/ and drivers/ (read with ``ast``,
imports inside functions included): no import runs up the layers, no two modules import each other (directly or
round a circle), no private name (``_x``) is used outside its module (a private module outside its package), bedtask
never imports the drivers, and each module and function stays a room of one concept (line limits below).

``python tests/test_architecture.py`` prints the figures: modules, lines, the largest module and function, and
every violation.
"""

from __future__ import annotations

import ast
import functools
import sys
from dataclasses import dataclass, field
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
#: the repository's folders and the import names they install as
ROOTS = {"bedtask": "bedtask", "drivers": "bedtask_drivers"}
MAX_MODULE_LINES = 500
MAX_FUNCTION_LINES = 60

#: DESIGN.md's layers, lowest first. A module may import its own layer and those below, never one above. A name
#: is placed by its longest listed prefix; the two package roots (the public facades) are placed exactly.
LAYERS: list[tuple[str, tuple[str, ...]]] = [
    ("foundations", ("bedtask.errors", "bedtask.types", "bedtask.fileio", "bedtask.imageio", "bedtask.registry",
                     "bedtask.nodespec", "bedtask.version")),
    ("geometry, coverage and the robot interface", ("bedtask.geometry", "bedtask.coverage", "bedtask.media",
                                                    "bedtask.manipulator", "bedtask.pulltarget")),
    ("networks and datasets", ("bedtask.learning",)),
    ("strategies and checkers", ("bedtask.pickpoints", "bedtask.checkers")),
    ("behaviours", ("bedtask.behaviours",)),
    ("trees", ("bedtask.trees",)),
    ("runs", ("bedtask.run",)),
    ("the testing kit and the learning pipelines that drive runs or write datasets",
     ("bedtask.testing", "bedtask.learning.collect", "bedtask.learning.robot_collect", "bedtask.learning.evaluate",
      "bedtask.learning.bags")),
    ("commands and the facade", ("bedtask.cli", "bedtask.reproduce", "bedtask.calibrate", "=bedtask")),
    ("drivers", ("bedtask_drivers.stub", "bedtask_drivers.sim", "=bedtask_drivers")),
    ("ROS drivers", ("bedtask_drivers.ros",)),
]


def layer_of(module: str) -> int:
    best, best_len = None, -1
    for i, (_, prefixes) in enumerate(LAYERS):
        for p in prefixes:
            if p.startswith("="):
                if module == p[1:] and len(p) > best_len:
                    best, best_len = i, len(p)
            elif (module == p or module.startswith(p + ".")) and len(p) > best_len:
                best, best_len = i, len(p)
    if best is None:
        raise KeyError(f"{module} is in no layer of tests/test_architecture.py's LAYERS (and DESIGN.md's)")
    return best


def _is_private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


@dataclass
class Module:
    name: str
    path: Path
    is_package: bool
    tree: ast.Module
    lines: int
    #: imported module -> first line importing it
    imports: dict[str, int] = field(default_factory=dict)
    #: (line, what) for each private name of another module used here
    private_uses: list[tuple[int, str]] = field(default_factory=list)


def load_modules() -> dict[str, Module]:
    mods: dict[str, Module] = {}
    for folder, import_name in ROOTS.items():
        for path in sorted((REPO / folder).rglob("*.py")):
            parts = [import_name, *path.relative_to(REPO / folder).with_suffix("").parts]
            is_package = parts[-1] == "__init__"
            if is_package:
                parts = parts[:-1]
            text = path.read_text()
            mods[".".join(parts)] = Module(".".join(parts), path, is_package, ast.parse(text), text.count("\n") + 1)
    for m in mods.values():
        _read_imports(m, mods)
    return mods


def _known(name: str, mods: dict[str, Module]) -> str | None:
    """The longest prefix of a dotted name that is one of our modules."""
    while name and name not in mods:
        name = name.rpartition(".")[0]
    return name or None


def _package_of(module: Module) -> str:
    return module.name if module.is_package else module.name.rpartition(".")[0]


def _private_module_outside(target: str, user: Module) -> str | None:
    """The private component of ``target``'s dotted name when ``user`` is outside the package that holds it."""
    parts = target.split(".")
    for i, part in enumerate(parts):
        if _is_private(part):
            holder = ".".join(parts[:i])
            pkg = _package_of(user)
            if not (pkg == holder or pkg.startswith(holder + ".")):
                return ".".join(parts[: i + 1])
    return None


def _read_imports(m: Module, mods: dict[str, Module]) -> None:
    aliases: dict[str, str] = {}  # local name -> one of our modules
    for node in ast.walk(m.tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                target = _known(a.name, mods)
                if target is None:
                    continue
                m.imports.setdefault(target, node.lineno)
                if a.asname:
                    aliases[a.asname] = target
                if (p := _private_module_outside(target, m)) is not None:
                    m.private_uses.append((node.lineno, p))
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                pkg = _package_of(m).split(".")
                pkg = pkg[: len(pkg) - (node.level - 1)]
                base = ".".join(pkg + ([base] if base else []))
            if _known(base, mods) is None:
                continue
            for a in node.names:
                full = f"{base}.{a.name}"
                if full in mods:  # a module
                    target = full
                    aliases[a.asname or a.name] = full
                else:  # a name in the module ``base``
                    target = _known(base, mods)
                    if _is_private(a.name) and target != m.name:
                        m.private_uses.append((node.lineno, full))
                m.imports.setdefault(target, node.lineno)
                if (p := _private_module_outside(target, m)) is not None:
                    m.private_uses.append((node.lineno, p))
    for node in ast.walk(m.tree):
        if (isinstance(node, ast.Attribute) and _is_private(node.attr) and isinstance(node.value, ast.Name)
                and node.value.id in aliases and aliases[node.value.id] != m.name):
            m.private_uses.append((node.lineno, f"{aliases[node.value.id]}.{node.attr}"))
    m.imports.pop(m.name, None)


def upward_imports(mods: dict[str, Module]) -> list[str]:
    out = []
    for m in mods.values():
        for target, line in m.imports.items():
            if layer_of(target) > layer_of(m.name):
                out.append(f"{m.path.relative_to(REPO)}:{line}: {m.name} ({LAYERS[layer_of(m.name)][0]}) imports "
                           f"{target} ({LAYERS[layer_of(target)][0]})")
    return sorted(out)


def circles(mods: dict[str, Module]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan's algorithm)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in mods[v].imports:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.append(sorted(comp))

    sys.setrecursionlimit(max(10_000, sys.getrecursionlimit()))
    for v in sorted(mods):
        if v not in index:
            visit(v)
    return sorted(found)


def private_uses(mods: dict[str, Module]) -> list[str]:
    return sorted(f"{m.path.relative_to(REPO)}:{line}: {what}" for m in mods.values()
                  for line, what in sorted(set(m.private_uses)))


def function_sizes(mods: dict[str, Module]) -> list[tuple[int, str]]:
    out = []
    for m in mods.values():
        for node in ast.walk(m.tree):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                out.append((node.end_lineno - node.lineno + 1, f"{m.path.relative_to(REPO)}:{node.lineno} {node.name}"))
    return sorted(out, reverse=True)


@functools.cache
def modules() -> dict[str, Module]:
    """Every module of bedtask and its drivers, parsed once, when a test first asks (not at collection: each
    of the suite's workers collects this file)."""
    return load_modules()


def test_every_module_has_a_layer():
    for name in modules():
        layer_of(name)


def test_no_import_runs_up_the_layers():
    assert upward_imports(modules()) == []


def test_no_circle_between_modules():
    assert circles(modules()) == []


def test_bedtask_never_imports_the_drivers():
    bad = [f"{m.name} -> {t}" for m in modules().values() if m.name.split(".")[0] == "bedtask"
           for t in m.imports if t.split(".")[0] == "bedtask_drivers"]
    assert bad == []


def test_no_private_name_is_used_outside_its_module():
    assert private_uses(modules()) == []


def test_modules_are_rooms_of_one_concept():
    big = sorted((m.lines, str(m.path.relative_to(REPO))) for m in modules().values() if m.lines > MAX_MODULE_LINES)
    assert big == []


def test_functions_are_short():
    assert [f for f in function_sizes(modules()) if f[0] > MAX_FUNCTION_LINES] == []


def test_every_package_is_in_the_wheel():
    """pyproject.toml lists its packages one by one (drivers/ installs as bedtask_drivers): a new package left
    out of the list would be missing from an installed bedtask, though an editable install finds it."""
    import tomllib

    listed = set(tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    assert listed == {m.name for m in modules().values() if m.is_package}


def test_the_checker_sees_what_it_must():
    """The analysis itself: a relative import, a function-level import and a private name are all seen."""
    runner = modules()["bedtask.run.runner"]
    assert "bedtask.version" in runner.imports or "bedtask" in runner.imports
    assert any(t.startswith("bedtask.pickpoints") for t in modules()["bedtask.checkers"].imports)
    fake = ast.parse("from bedtask.run import runner as r\nx = r._private\nfrom bedtask.geometry import _hidden\n"
                     "def f():\n    import bedtask.cli\n")
    m = Module("bedtask.errors", REPO / "bedtask" / "errors.py", False, fake, 5)
    _read_imports(m, modules())
    assert {"bedtask.run.runner", "bedtask.geometry", "bedtask.cli"} <= set(m.imports)
    assert {w for _, w in m.private_uses} == {"bedtask.run.runner._private", "bedtask.geometry._hidden"}
    assert upward_imports({"bedtask.errors": m, **{k: v for k, v in modules().items() if k != "bedtask.errors"}})


def main() -> None:
    lines = sum(m.lines for m in modules().values())
    fns = function_sizes(modules())
    big_mod = max(modules().values(), key=lambda m: m.lines)
    print(f"{len(modules())} modules, {lines} lines; largest module {big_mod.path.relative_to(REPO)} "
          f"({big_mod.lines} lines); largest function {fns[0][1]} ({fns[0][0]} lines)")
    print(f"modules over {MAX_MODULE_LINES} lines: {sum(m.lines > MAX_MODULE_LINES for m in modules().values())}; "
          f"over 400: {sum(m.lines > 400 for m in modules().values())}")
    print(f"functions over {MAX_FUNCTION_LINES} lines: {sum(n > MAX_FUNCTION_LINES for n, _ in fns)}")
    ups, circ, priv = upward_imports(modules()), circles(modules()), private_uses(modules())
    print(f"upward imports: {len(ups)}; circles: {len(circ)}; private names used outside their module: {len(priv)}")
    for line in [*ups, *(" <-> ".join(c) for c in circ), *priv]:
        print("  ", line)
    for m in sorted(modules().values(), key=lambda m: -m.lines):
        if m.lines > MAX_MODULE_LINES:
            print(f"   {m.lines:5d} {m.path.relative_to(REPO)}")
    for n, where in fns:
        if n > MAX_FUNCTION_LINES:
            print(f"   {n:5d} {where}")


if __name__ == "__main__":
    main()
