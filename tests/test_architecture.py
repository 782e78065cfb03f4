"""Architecture rules, read from the source with ``ast`` (nothing is imported):

(a) no import cycle among pbd_bt / pbd_bt_skills modules. An edge is an explicit import executed
    when the module is imported: statements at module level and in class bodies, including
    ``if`` / ``try`` blocks, but not ``if TYPE_CHECKING:`` blocks and not imports inside
    functions (those run on first call, after every module is loaded, and are how heavy or
    optional dependencies stay lazy). ``from pkg import name`` is an edge to ``pkg.name`` when
    that is a module, else to ``pkg``. The implicit import of a parent package is not an edge (a
    package ``__init__`` that re-exports its submodules is not a cycle by itself);
(b) no module uses another module's private names: no ``from X import _name`` and no
    ``X._name`` where ``X`` is an imported module (dunder names such as ``__version__`` are
    public, and so are the few standard-library functions documented with an underscore, such
    as ``os._exit``), anywhere in pbd_bt/ and skills/, function bodies included;
(c) every package under pbd_bt/ (and skills/) opens with a docstring saying what it owns.
"""

from __future__ import annotations

import ast
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
ROOTS = {"pbd_bt": REPO / "pbd_bt", "pbd_bt_skills": REPO / "skills"}


def _modules() -> dict[str, Path]:
    out: dict[str, Path] = {}
    for package, root in ROOTS.items():
        for path in sorted(root.rglob("*.py")):
            rel = path.relative_to(root).with_suffix("")
            parts = [package, *rel.parts]
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = path
    return out


MODULES = _modules()
TREES = {name: ast.parse(path.read_text(encoding="utf-8"), str(path))
         for name, path in MODULES.items()}


def _is_package(name: str) -> bool:
    return MODULES[name].name == "__init__.py"


def _absolute(module: str, node: ast.ImportFrom) -> str:
    if not node.level:
        return node.module or ""
    base = module.split(".")
    if not _is_package(module):
        base = base[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def _targets(module: str, node: ast.stmt) -> list[str]:
    """Modules of ours that an import statement binds or executes."""
    found: list[str] = []
    if isinstance(node, ast.Import):
        for alias in node.names:
            if alias.name in MODULES:
                found.append(alias.name)
    elif isinstance(node, ast.ImportFrom):
        base = _absolute(module, node)
        for alias in node.names:
            full = f"{base}.{alias.name}"
            if full in MODULES:
                found.append(full)
            elif base in MODULES:
                found.append(base)
    return found


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def _import_time_statements(body: list[ast.stmt]):
    for node in body:
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            yield node
        elif isinstance(node, ast.If):
            if not _is_type_checking(node.test):
                yield from _import_time_statements(node.body)
            yield from _import_time_statements(node.orelse)
        elif isinstance(node, ast.Try):
            for block in (node.body, node.orelse, node.finalbody, *[h.body for h in node.handlers]):
                yield from _import_time_statements(block)
        elif isinstance(node, (ast.With, ast.ClassDef)):
            yield from _import_time_statements(node.body)


def import_graph() -> dict[str, set[str]]:
    graph: dict[str, set[str]] = {name: set() for name in MODULES}
    for name, tree in TREES.items():
        for stmt in _import_time_statements(tree.body):
            graph[name].update(t for t in _targets(name, stmt) if t != name)
    return graph


def find_cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Every strongly connected component with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    cycles: list[list[str]] = []
    counter = [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                cycles.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return cycles


def test_the_checker_finds_a_cycle_and_a_private_import():
    # the rules are only worth something if they can fail
    assert find_cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    tree = ast.parse("from pbd_bt.tree.spec import _x\nimport pbd_bt.tree.spec as s\ns._y\n")
    assert [p for p, _ in _private_uses("pbd_bt.probe", tree)] == ["_x", "_y"]
    assert _targets("pbd_bt.tree.kinds", ast.parse("from . import spec").body[0]) == \
        ["pbd_bt.tree.spec"]


def test_no_import_cycles():
    cycles = find_cycles(import_graph())
    assert not cycles, "import cycles (module-level imports):\n" + "\n".join(
        " <-> ".join(c) for c in cycles)


# Standard-library functions documented as public despite the underscore.
DOCUMENTED_PUBLIC = {("os", "_exit"), ("sys", "_getframe"), ("sys", "_current_frames")}


def _private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def _private_uses(module: str, tree: ast.Module) -> list[tuple[str, int]]:
    out: list[tuple[str, int]] = []
    module_names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                module_names.add(alias.asname or alias.name.split(".")[0])
        elif isinstance(node, ast.ImportFrom):
            base = _absolute(module, node)
            for alias in node.names:
                if _private(alias.name):
                    out.append((alias.name, node.lineno))
                elif f"{base}.{alias.name}" in MODULES:
                    module_names.add(alias.asname or alias.name)
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and _private(node.attr):
            root = node.value
            while isinstance(root, ast.Attribute):
                if _private(root.attr):
                    break
                root = root.value
            if isinstance(root, ast.Name) and root.id in module_names \
                    and (root.id, node.attr) not in DOCUMENTED_PUBLIC:
                out.append((node.attr, node.lineno))
    return out


def test_no_private_names_of_other_modules():
    problems = [f"{MODULES[name].relative_to(REPO)}:{line}: {attr}"
                for name, tree in TREES.items() for attr, line in _private_uses(name, tree)]
    assert not problems, "private names used across modules:\n" + "\n".join(problems)


def test_every_package_has_a_docstring():
    missing = [str(MODULES[name].relative_to(REPO)) for name, tree in TREES.items()
               if _is_package(name) and not (ast.get_docstring(tree) or "").strip()]
    assert not missing, f"packages without a docstring: {missing}"
