"""Checks that the project's imports run down its floors (``docs/ARCHITECTURE.md``, layout).

Every folder stands on a floor; a module may import its own floor and those below it. The
checker reads every import of the project's modules (at module level and inside functions),
and prints, one line each:

* ``upward``: an import of a higher floor;
* ``hidden``: a project import inside a function or method body, outside the entry points of
  the top floor (an import put there to dodge a circle stays invisible at module level);
* ``dynamic``: ``importlib.import_module("...")`` or ``__import__("...")`` of one of the
  project's modules by name (an import the lines above would not see);
* ``circle``: folders, or modules, that import each other, directly or round a loop.

Exit status 1 when it printed any, else 0. Run it as ``python tools/check_layers.py [ROOT]``.
"""

from __future__ import annotations

import ast
import sys
from dataclasses import dataclass
from pathlib import Path

# Bottom first. ``runtime`` (an exported SDF run with numpy and ONNX Runtime) stands on nothing
# of ours, so that it can be copied onto a robot alone. The contract (``core``: the types a method
# sees, errors, seeds, files, metrics; ``schemas``: the JSON Schemas) holds up everything else;
# the entry points stand on top.
FLOORS: tuple[tuple[str, ...], ...] = (
    ("runtime",),
    ("core",),
    ("schemas",),
    ("generators",),
    ("dataset",),
    ("baselines",),
    ("benchmark",),
    ("pictures",),
    ("leaderboard",),
    ("commands", "cli"),
)


@dataclass(frozen=True)
class Import:
    """One import statement: ``importer`` imports ``target`` (dotted module names) at ``line``;
    ``nested`` when it stands inside a function or method body."""

    importer: str
    target: str
    path: str
    line: int
    nested: bool
    dynamic: bool = False


def floor_of(module: str) -> int | None:
    top = module.split(".")[0]
    return next((i for i, names in enumerate(FLOORS) if top in names), None)


def module_name(root: Path, path: Path) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def project_files(root: Path) -> list[Path]:
    """Every module of the floors' folders, and the top-level entry scripts they name."""
    files = []
    for names in FLOORS:
        for name in names:
            if (root / f"{name}.py").is_file():
                files.append(root / f"{name}.py")
            if (root / name).is_dir():
                files += sorted(p for p in (root / name).rglob("*.py") if "__pycache__" not in p.parts)
    return files


def _targets(node: ast.AST, importer: str, is_package: bool) -> list[str]:
    """The dotted names an import statement may mean (a module, or a name inside one)."""
    if isinstance(node, ast.Import):
        return [a.name for a in node.names]
    parts = importer.split(".") if is_package else importer.split(".")[:-1]
    if node.level:                                   # from . import x, from ..a import b
        parts = parts[:len(parts) - (node.level - 1)] + ([node.module] if node.module else [])
    else:
        parts = [node.module]
    prefix = ".".join(parts)
    return [prefix] + [f"{prefix}.{a.name}" for a in node.names]


def imports_of(root: Path, path: Path, known: set[str]) -> list[Import]:
    """The project imports of one file, each resolved to the longest known module name."""
    importer = module_name(root, path)
    tree = ast.parse(path.read_text(), str(path))
    found: list[Import] = []

    def visit(node: ast.AST, nested: bool) -> None:
        for child in ast.iter_child_nodes(node):
            inner = nested or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda))
            named = _imported_by_name(child)
            if named and named.split(".")[0] in {k.split(".")[0] for k in known}:
                found.append(Import(importer, named, str(path.relative_to(root)), child.lineno, nested, True))
            if isinstance(child, (ast.Import, ast.ImportFrom)):
                resolved = set()
                for name in _targets(child, importer, path.name == "__init__.py"):
                    parts = name.split(".")
                    hit = next((".".join(parts[:k]) for k in range(len(parts), 0, -1) if ".".join(parts[:k]) in known), None)
                    if hit and hit != importer:
                        resolved.add(hit)
                found.extend(Import(importer, t, str(path.relative_to(root)), child.lineno, nested) for t in sorted(resolved))
            visit(child, inner)

    visit(tree, False)
    return found


def _imported_by_name(node: ast.AST) -> str | None:
    """The module a call ``import_module("a.b")`` / ``importlib.import_module("a.b")`` /
    ``__import__("a.b")`` names (a string literal), else ``None``."""
    if not (isinstance(node, ast.Call) and node.args and isinstance(node.args[0], ast.Constant)
            and isinstance(node.args[0].value, str)):
        return None
    func = node.func
    name = func.attr if isinstance(func, ast.Attribute) else func.id if isinstance(func, ast.Name) else None
    return node.args[0].value if name in ("import_module", "__import__") else None


def folder_of(module: str, packages: set[str]) -> str:
    """The folder (package) a module lies in: itself for a package, else its parent."""
    return module if module in packages else module.rpartition(".")[0] or module


def circles(edges: set[tuple[str, str]]) -> list[list[str]]:
    """The strongly connected groups of more than one node (Tarjan), each sorted."""
    graph: dict[str, set[str]] = {}
    for a, b in edges:
        graph.setdefault(a, set()).add(b)
        graph.setdefault(b, set())
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    groups: list[list[str]] = []

    def connect(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                connect(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            group = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                group.append(w)
                if w == v:
                    break
            if len(group) > 1:
                groups.append(sorted(group))

    for v in sorted(graph):
        if v not in index:
            connect(v)
    return sorted(groups)


def check(root: Path) -> list[str]:
    """Every upward import, hidden import and circle between folders under ``root``, one line each."""
    files = project_files(root)
    known = {module_name(root, p) for p in files}
    packages = {module_name(root, p) for p in files if p.name == "__init__.py"}
    top = len(FLOORS) - 1
    problems, edges, module_edges = [], set(), set()
    for path in files:
        for imp in imports_of(root, path, known):
            if imp.dynamic:
                problems.append(f"dynamic {imp.path}:{imp.line}: {imp.importer} imports {imp.target} by name")
                continue
            if imp.target in known:
                module_edges.add((imp.importer, imp.target))
            here, there = floor_of(imp.importer), floor_of(imp.target)
            if there > here:
                problems.append(f"upward  {imp.path}:{imp.line}: {imp.importer} (floor {here}) imports "
                                f"{imp.target} (floor {there})")
            if imp.nested and here != top:
                problems.append(f"hidden  {imp.path}:{imp.line}: {imp.importer} imports {imp.target} inside a function")
            a, b = folder_of(imp.importer, packages), folder_of(imp.target, packages)
            if a != b and not b.startswith(a + "."):          # a package may use its own sub-folders
                edges.add((a, b))
    problems += [f"circle  {' <-> '.join(group)}" for group in circles(edges)]
    problems += [f"circle  {' <-> '.join(group)} (modules)" for group in circles(module_edges)
                 if len({folder_of(m, packages) for m in group}) == 1]     # across folders: the line above
    return problems


def main(argv: list[str]) -> int:
    root = Path(argv[1] if len(argv) > 1 else Path(__file__).resolve().parent.parent)
    problems = check(root)
    for line in problems:
        print(line)
    print(f"{len(problems)} layer problems in {len(project_files(root))} modules")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
