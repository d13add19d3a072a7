"""The import rules of docs/architecture.md hold for every module in the tree."""

from __future__ import annotations

import ast
from pathlib import Path

from tests.helpers.paths import REPO

RULES = {
    "mpc": {"autopilot", "sitl", "drivers"},
    "drivers": {"autopilot", "sitl", "mpc"},
    "autopilot": {"sitl"},
    "sitl": {"autopilot"},
}
ALLOWED = {"autopilot/sim.py": {"sitl"}, "autopilot/bench.py": {"sitl"}}


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module.split(".")[0])
    return out


def test_no_package_imports_what_the_architecture_forbids() -> None:
    """mpc/drivers import neither autopilot nor sitl; autopilot imports sitl only in sim/bench."""
    breaches = []
    for pkg, forbidden in RULES.items():
        for path in sorted((REPO / pkg).rglob("*.py")):
            rel = path.relative_to(REPO).as_posix()
            bad = (_imports(path) & forbidden) - ALLOWED.get(rel, set())
            if bad:
                breaches.append(f"{rel} imports {', '.join(sorted(bad))}")
    assert not breaches, breaches


def _module_name(path: Path, root: Path) -> str:
    """The dotted module name of a file under `root`."""
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _run_at_import(body: list[ast.stmt]) -> list[ast.stmt]:
    """The statements Python executes when it imports the module (not functions, classes'
    methods, or `if TYPE_CHECKING:` blocks), flattened through if/try/with at module level."""
    out: list[ast.stmt] = []
    for node in body:
        if isinstance(node, ast.If):
            test = node.test
            name = test.id if isinstance(test, ast.Name) else (
                test.attr if isinstance(test, ast.Attribute) else "")
            if name == "TYPE_CHECKING":
                out += _run_at_import(node.orelse)
                continue
            out += _run_at_import(node.body) + _run_at_import(node.orelse)
        elif isinstance(node, ast.Try):
            out += _run_at_import(node.body)
            for handler in node.handlers:
                out += _run_at_import(handler.body)
            out += _run_at_import(node.orelse) + _run_at_import(node.finalbody)
        elif isinstance(node, ast.With):
            out += _run_at_import(node.body)
        else:
            out.append(node)
    return out


def module_imports(path: Path, root: Path, modules: set[str]) -> set[str]:
    """The modules among `modules` that `path` imports at import time (module level)."""
    name = _module_name(path, root)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    tree = ast.parse(path.read_text(), filename=str(path))
    found: set[str] = set()
    for node in _run_at_import(tree.body):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")
                anchor = anchor[: len(anchor) - (node.level - 1)]
                base = ".".join([*anchor, base] if base else anchor)
            # `from pkg import mod` imports the module pkg.mod; `from mod import name`, mod.
            targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in modules else base
                       for a in node.names]
        else:
            continue
        found |= {t for t in targets if t in modules and t != name}
    return found


def import_cycles(root: Path, packages: tuple[str, ...]) -> list[list[str]]:
    """Every import cycle among the modules of one package (module-level imports only)."""
    cycles: list[list[str]] = []
    for pkg in packages:
        paths = {_module_name(p, root): p for p in sorted((root / pkg).rglob("*.py"))}
        graph = {m: sorted(module_imports(p, root, set(paths))) for m, p in paths.items()}
        cycles += _cycles(graph)
    return cycles


def _cycles(graph: dict[str, list[str]]) -> list[list[str]]:
    """One cycle per strongly connected component of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph[v]:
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
                out.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_no_import_cycle_inside_a_package() -> None:
    """No module of mpc, drivers, autopilot or sitl imports itself back through others."""
    cycles = import_cycles(REPO, tuple(RULES))
    assert not cycles, [" <-> ".join(c) for c in cycles]


def test_the_cycle_check_finds_a_cycle(tmp_path: Path) -> None:
    """Two modules of one package importing each other at module level are reported."""
    pkg = tmp_path / "pkg"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "sub" / "__init__.py").write_text("")
    (pkg / "a.py").write_text("from pkg.sub import b\n")
    (pkg / "sub" / "b.py").write_text(
        "try:\n    from ..c import x\nexcept ImportError:\n    pass\n")
    (pkg / "c.py").write_text("import pkg.a\nx = 1\n")
    (pkg / "lazy.py").write_text("def f():\n    from pkg import a\n")
    (pkg / "typing_only.py").write_text(
        "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from pkg import lazy\n")
    assert import_cycles(tmp_path, ("pkg",)) == [["pkg.a", "pkg.c", "pkg.sub.b"]]


def _test_imports(path: Path) -> set[str]:
    """Every `tests.*` module a test file imports (anywhere in it)."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module)
        elif isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
    return {m for m in out if m == "tests" or m.startswith("tests.")}


def test_test_modules_share_builders_only_through_helpers() -> None:
    """No test module imports another test module or conftest: shared builders live in
    tests/helpers/, and tests sit in the folder of the package they test."""
    tests = REPO / "tests"
    breaches = []
    for path in sorted(tests.rglob("*.py")):
        rel = path.relative_to(REPO).as_posix()
        if rel.startswith("tests/helpers/"):
            continue
        bad = {m for m in _test_imports(path) if not m.startswith("tests.helpers")}
        if bad:
            breaches.append(f"{rel} imports {', '.join(sorted(bad))}")
    flat = sorted(p.name for p in tests.glob("test_*.py") if p.name != "test_layering.py")
    assert not breaches, breaches
    assert not flat, f"test files outside a package folder: {flat}"


def test_no_module_imports_another_modules_private_names() -> None:
    """Across mpc/, drivers/, autopilot/ and sitl/, `from x import _name` never reaches into
    another module's private state: what is shared is public."""
    breaches = []
    for pkg in RULES:
        for path in sorted((REPO / pkg).rglob("*.py")):
            for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
                if (isinstance(node, ast.ImportFrom) and node.module
                        and node.module.split(".")[0] in RULES):
                    private = [a.name for a in node.names
                               if a.name.startswith("_") and not a.name.startswith("__")]
                    if private:
                        rel = path.relative_to(REPO).as_posix()
                        breaches.append(f"{rel} imports {node.module}.{', '.join(private)}")
    assert not breaches, breaches
