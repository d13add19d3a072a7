#!/usr/bin/env python3
"""Lay tests/ out by package, and keep it so: re-run it after merging branches that add flat files.

    python tools/relayout_tests.py            # move flat tests/test_*.py, rewrite imports
    python tools/relayout_tests.py --dry-run  # print what it would do, change nothing

`git mv` stages each rename with the file's old content and the rewrites below only touch the
work tree, so a plain `git commit` right after a run records the pure renames (rename detection
follows them), and `git commit -a` then records the rewrites.

What it does, in order (every step is idempotent: a second run does nothing):

1. Each flat ``tests/test_*.py`` (and the old flat helper files) is moved with ``git mv`` to
   the folder its name maps to by EXACT and then the ordered PREFIX rules below, e.g.
   ``tests/test_drivers_nmea.py`` -> ``tests/drivers/test_nmea.py``. Folders get an
   ``__init__.py``. A flat file no rule maps is reported and left where it is (exit code 1).
2. In a moved file, every ``Path(__file__)...parent``/``parents[N]`` chain is deepened by the
   levels the file went down, so paths to the repository still resolve.
3. In every file under tests/, ``from tests.<old module> import a, b`` is rewritten to the
   module each name lives in now (the shared helpers in tests/helpers/, or the test module's
   new place); a name imported from another test module that is not a known helper is
   reported, since test modules must not import from each other.
4. ``ruff check --select I --fix`` re-sorts the imports of the files it changed.
5. ``tests/<old flat name>.py`` in README.md, docs/, benchmarks/, the Makefile and the tests
   (docstrings, comments) is rewritten
   to the file's new path (globs such as ``tests/test_fuzz_*.py`` are left for a human).
"""

from __future__ import annotations

import argparse
import ast
import re
import shutil
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
TESTS = REPO / "tests"

# Flat files that stay in tests/ (cross-package checks that start no process).
KEEP = {"conftest.py", "__init__.py", "test_layering.py"}

# Exact stem -> destination (relative to tests/), checked before the prefix rules.
EXACT: dict[str, str] = {
    # end-to-end: processes, ptys, the whole daemon against the simulator
    "test_sim_e2e": "system/test_sim_e2e.py",
    "test_serve_two_processes": "system/test_serve_two_processes.py",
    "test_daemon_ptys": "system/test_daemon_ptys.py",
    "test_soak": "system/test_soak.py",
    "test_crash_safety": "system/test_crash_safety.py",
    "test_faults": "system/test_faults.py",
    "test_autopilot_loss_of_everything": "system/test_loss_of_everything.py",
    # mpc
    "test_bompc": "mpc/test_bompc.py",
    "test_guidance": "mpc/test_guidance.py",
    "test_target_filter": "mpc/test_target_filter.py",
    # sitl (the ship model's CLI and the manoeuvres it runs live in sitl/)
    "test_ship_cli": "sitl/test_ship_cli.py",
    "test_ship_manoeuvres": "sitl/test_ship_manoeuvres.py",
    "test_fuzz_vessel_scenario_files": "sitl/test_fuzz_vessel_scenario_files.py",
    # autopilot
    "test_failsafes": "autopilot/test_failsafes.py",
    "test_navigation": "autopilot/test_navigation.py",
    "test_targets": "autopilot/test_targets.py",
    "test_vtime": "autopilot/test_vtime.py",
    "test_fuzz_config": "autopilot/test_fuzz_config.py",
    "test_fuzz_vehicle_core": "autopilot/test_fuzz_vehicle_core.py",
    "test_fuzz_gcs_link": "autopilot/gcs/test_fuzz_gcs_link.py",
}

# Ordered (stem regex, destination template); the first that matches wins.
PREFIX: list[tuple[str, str]] = [
    (r"test_system_(.+)", r"system/test_\1.py"),
    (r"test_drivers_(.+)", r"drivers/test_\1.py"),
    (r"test_mpc_(.+)", r"mpc/test_\1.py"),
    (r"test_(pid_.+)", r"mpc/test_\1.py"),
    (r"test_(ship_.+)", r"mpc/test_\1.py"),
    (r"test_sitl_(.+)", r"sitl/test_\1.py"),
    (r"test_(scenario_.+)", r"sitl/test_\1.py"),
    (r"test_(eval_.+)", r"sitl/test_\1.py"),
    (r"test_gcs_(.+)", r"autopilot/gcs/test_\1.py"),
    (r"test_(security_.+)", r"autopilot/gcs/test_\1.py"),
    (r"test_autopilot_(.+)", r"autopilot/test_\1.py"),
    (r"test_(config.*)", r"autopilot/test_\1.py"),
    (r"test_(params_.+)", r"autopilot/test_\1.py"),
]

# Old flat helper files -> their place in the fixtures package.
HELPER_FILES: dict[str, str] = {
    "test_gcs_support.py": "helpers/gcs.py",
    "test_fuzz_support.py": "helpers/fuzz.py",
    "gcs_fake.py": "helpers/fake_vehicle.py",
}

# Where a name imported from an old module lives now: {old module: {name or "*": new module}}.
# "*" covers every other name of a module that moved whole.
NAMES: dict[str, dict[str, str]] = {
    "tests.conftest": {"REPO": "tests.helpers.paths", "free_udp_port": "tests.helpers.paths"},
    "tests.test_gcs_support": {"free_udp_port": "tests.helpers.paths", "*": "tests.helpers.gcs"},
    "tests.test_fuzz_support": {"*": "tests.helpers.fuzz"},
    "tests.gcs_fake": {"*": "tests.helpers.fake_vehicle"},
    "tests.test_navigation": dict.fromkeys(
        ["ORIGIN", "RATE_HZ", "Truth", "_cfg", "_position", "_velocity", "_stream", "_feed"],
        "tests.helpers.nav"),
    "tests.test_failsafes": dict.fromkeys(["Rig", "CONFIG"], "tests.helpers.rig"),
    "tests.test_faults": dict.fromkeys(
        ["_run", "_events", "_failsafes", "_modes", "FAULT_T", "FAULT_D", "DURATION"],
        "tests.helpers.faults"),
    "tests.test_crash_safety": {
        "BIN": "tests.helpers.paths",
        **dict.fromkeys(["_config", "_gcs", "_heartbeat", "_param"], "tests.helpers.daemon"),
    },
    "tests.test_serve_two_processes": {
        "BIN": "tests.helpers.paths",
        **dict.fromkeys(["_config", "_stop", "SIM_CONFIG"], "tests.helpers.serve"),
    },
    "tests.test_security_signing": dict.fromkeys(
        ["KEY", "_ack", "_arm_msg", "_signed_packet"], "tests.helpers.signing"),
}


def destination(name: str) -> str | None:
    """Where the flat file `name` goes, relative to tests/ (None: no rule, or it stays)."""
    if name in KEEP:
        return None
    if name in HELPER_FILES:
        return HELPER_FILES[name]
    stem = name.removesuffix(".py")
    if stem in EXACT:
        return EXACT[stem]
    for pattern, template in PREFIX:
        m = re.fullmatch(pattern, stem)
        if m:
            return m.expand(template)
    return None


def module_of(rel: str) -> str:
    """The dotted module name of tests/<rel>."""
    return "tests." + rel.removesuffix(".py").replace("/", ".")


def new_module(old: str) -> str:
    """Where the old flat module `tests.<stem>` lives now (itself if it did not move)."""
    parts = old.split(".")
    if len(parts) == 2 and parts[0] == "tests":
        dest = destination(parts[1] + ".py")
        if dest is not None:
            return module_of(dest)
    return old


_FILE_PATH = re.compile(
    r"Path\(__file__\)(?P<resolve>\.resolve\(\))?(?P<chain>(?:\.parent(?!s))+|\.parents\[(\d+)\])")


def deepen_paths(text: str, levels: int) -> str:
    """Every `Path(__file__)` parent chain climbs `levels` more directories."""
    def repl(m: re.Match[str]) -> str:
        chain = m.group("chain")
        up = int(m.group(3)) + 1 if m.group(3) is not None else chain.count(".parent")
        return f"Path(__file__){m.group('resolve') or ''}.parents[{up - 1 + levels}]"
    return _FILE_PATH.sub(repl, text)


def rewrite_imports(text: str, where: str, warnings: list[str]) -> str:
    """`from tests.<old> import ...` pointed at the module each name lives in now."""
    try:
        tree = ast.parse(text)
    except SyntaxError as exc:
        warnings.append(f"{where}: cannot parse ({exc}); imports not rewritten")
        return text
    lines = text.splitlines(keepends=True)
    edits: list[tuple[int, int, str]] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.startswith("tests.") and new_module(alias.name) != alias.name:
                    warnings.append(f"{where}:{node.lineno}: `import {alias.name}`: "
                                    "rewrite by hand")
            continue
        if not isinstance(node, ast.ImportFrom) or node.level or not node.module:
            continue
        old = node.module
        table = NAMES.get(old, {})
        moved = new_module(old)
        if not table and moved == old:
            if old.startswith("tests.") and old.split(".")[-1].startswith("test_"):
                warnings.append(f"{where}:{node.lineno}: imports from test module {old}; "
                                "move what it needs to tests/helpers/")
            continue
        groups: dict[str, list[str]] = {}
        for alias in node.names:
            target = table.get(alias.name) or table.get("*") or moved
            if target.split(".")[-1].startswith("test_"):
                warnings.append(f"{where}:{node.lineno}: `{alias.name}` comes from test module "
                                f"{target}; move it to tests/helpers/")
            text_alias = alias.name + (f" as {alias.asname}" if alias.asname else "")
            groups.setdefault(target, []).append(text_alias)
        indent = " " * node.col_offset
        new = "".join(f"{indent}from {mod} import {', '.join(names)}\n"
                      for mod, names in groups.items())
        assert node.end_lineno is not None
        edits.append((node.lineno - 1, node.end_lineno, new))
    for start, end, new in sorted(edits, reverse=True):
        lines[start:end] = [new]
    return "".join(lines)


DOCS = ["README.md", "Makefile", "docs/**/*.md", "benchmarks/**/*.py", "tests/**/*.py"]
_DOC_PATH = re.compile(r"\btests/((?:test_\w+|gcs_fake)\.py)\b")


def rewrite_docs(text: str) -> str:
    """`tests/<old flat file>` named at its new place."""
    def repl(m: re.Match[str]) -> str:
        dest = destination(m.group(1))
        return f"tests/{dest}" if dest else m.group(0)
    return _DOC_PATH.sub(repl, text)


def git(*args: str, dry: bool) -> None:
    print("git", *args)
    if not dry:
        subprocess.run(["git", *args], cwd=REPO, check=True)


def ensure_package(folder: Path, dry: bool) -> None:
    """`folder` and each folder between it and tests/ hold an __init__.py, added to git."""
    while folder != TESTS:
        init = folder / "__init__.py"
        if not init.exists():
            print(f"create {init.relative_to(REPO)}")
            if not dry:
                folder.mkdir(parents=True, exist_ok=True)
                init.write_text("")
                subprocess.run(["git", "add", str(init)], cwd=REPO, check=True)
        folder = folder.parent


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--dry-run", action="store_true", help="print the plan, change nothing")
    args = ap.parse_args(argv)
    dry = args.dry_run
    warnings: list[str] = []
    moved: list[tuple[Path, int]] = []

    for src in sorted(TESTS.glob("*.py")):
        dest_rel = destination(src.name)
        if dest_rel is None:
            if src.name not in KEEP:
                warnings.append(f"tests/{src.name}: no rule places it; left in tests/")
            continue
        dest = TESTS / dest_rel
        if dest.exists():
            warnings.append(f"tests/{src.name}: tests/{dest_rel} exists already; not moved")
            continue
        ensure_package(dest.parent, dry)
        git("mv", str(src.relative_to(REPO)), str(dest.relative_to(REPO)), dry=dry)
        moved.append((dest, dest_rel.count("/")))

    changed: list[Path] = []
    for dest, levels in moved:
        path = dest
        if dry:
            continue
        text = path.read_text()
        new = deepen_paths(text, levels)
        if new != text:
            print(f"deepen Path(__file__) in {path.relative_to(REPO)} by {levels}")
            if not dry:
                path.write_text(new)
                changed.append(path)

    for path in sorted(TESTS.rglob("*.py")):
        text = path.read_text()
        new = rewrite_imports(text, str(path.relative_to(REPO)), warnings)
        if new != text:
            print(f"rewrite imports in {path.relative_to(REPO)}")
            if not dry:
                path.write_text(new)
                changed.append(path)
        if "os.path.dirname(__file__)" in new:
            warnings.append(f"{path.relative_to(REPO)}: os.path.dirname(__file__): check by hand")

    ruff = shutil.which("ruff") or str(Path(sys.executable).parent / "ruff")
    if changed and not dry and Path(ruff).exists():
        subprocess.run([ruff, "check", "--quiet", "--select", "I", "--fix",
                        *map(str, sorted(set(changed)))], cwd=REPO, check=False)

    for pattern in DOCS:
        for path in sorted(REPO.glob(pattern)):
            text = path.read_text()
            new = rewrite_docs(text)
            if new != text:
                print(f"rewrite test paths in {path.relative_to(REPO)}")
                if not dry:
                    path.write_text(new)

    for w in warnings:
        print("warning:", w, file=sys.stderr)
    return 1 if warnings else 0


if __name__ == "__main__":
    sys.exit(main())
