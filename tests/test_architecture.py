"""The layering rules, checked on the source by a small AST scan of imports:

- the engine (``orchestrator/cosim``) imports neither the papers' experiments, nor the
  CLI, nor ``hw_bridge``: plug-ins reach it only through its registries;
- every plug-in (the experiments, the sweep, ``hw_bridge``) uses only the engine's
  public names: those in ``orchestrator.cosim.__all__`` and the ``commands`` module,
  never another module of the engine or a name outside ``__all__``; ``hw_bridge`` also
  never imports the experiments;
- docs/architecture.md's tables are what the code does, both ways: who imports whom
  among the packages, the engine's layers (each module's imports, only from the rows
  above it), and the entry points of pyproject.toml;
- a clone stands alone: no tracked file points outside the repository for its design."""
from __future__ import annotations

import ast
import re
import subprocess
import tomllib
from pathlib import Path

import pytest

from orchestrator import cosim

ROOT = Path(__file__).resolve().parent.parent
ENGINE = ROOT / "orchestrator" / "cosim"
BRIDGE = ROOT / "hw_bridge"
BRIDGE_MAY_IMPORT = {"orchestrator.cosim", "orchestrator.cosim.commands"}
ARCHITECTURE = ROOT / "docs" / "architecture.md"
# the packages of the "who imports whom" table: folder, and the folder its module names start from
PACKAGE_SOURCES = [(ROOT / "orchestrator", ROOT), (BRIDGE, ROOT),
                   (ROOT / "fmus" / "common" / "fmugen", ROOT / "fmus" / "common")]
PLUGINS = ("orchestrator.experiments", "orchestrator.sweep", "orchestrator.view", "hw_bridge")


def _type_checking_nodes(tree: ast.AST) -> set[int]:
    """ids of the nodes inside ``if TYPE_CHECKING:`` (or ``typing.TYPE_CHECKING``) blocks."""
    inside = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and ast.unparse(node.test) in ("TYPE_CHECKING", "typing.TYPE_CHECKING"):
            inside |= {id(n) for stmt in node.body for n in ast.walk(stmt)}
    return inside


def classified_imports(source: str, module: str) -> list[tuple[str, list[str], bool]]:
    """(absolute module, imported names, for annotations only) of every import in
    `source`, the file of dotted `module` (relative imports resolved against it); an
    import under ``TYPE_CHECKING`` is for annotations only: it never runs."""
    package = module.rsplit(".", 1)[0]
    tree = ast.parse(source)
    typing_only = _type_checking_nodes(tree)
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(alias.name, [], id(node) in typing_only) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module
            out.append((target, [alias.name for alias in node.names], id(node) in typing_only))
    return out


def imports(source: str, module: str) -> list[tuple[str, list[str]]]:
    """(absolute module, imported names) of every import in `source`, the file of
    dotted `module` (relative imports resolved against it)."""
    return [(target, names) for target, names, _ in classified_imports(source, module)]


def engine_violations(source: str, module: str) -> list[str]:
    bad = []
    for target, _ in imports(source, module):
        if target.split(".")[0] == "hw_bridge" or target.startswith(("orchestrator.experiments", "orchestrator.cli")):
            bad.append(f"{module} imports {target}")
    return bad


def bridge_violations(source: str, module: str) -> list[str]:
    bad = []
    for target, names in imports(source, module):
        if target.split(".")[0] != "orchestrator":
            continue
        if target not in BRIDGE_MAY_IMPORT:
            bad.append(f"{module} imports {target}")
        elif target == "orchestrator.cosim":
            bad += [f"{module} imports {n} from orchestrator.cosim, not a public name"
                    for n in names if n not in cosim.__all__]
    return bad


def modules(folder: Path, root: Path = ROOT):
    for path in sorted(folder.rglob("*.py")):
        rel = path.relative_to(root).with_suffix("")
        yield path, ".".join(rel.parts)


def test_the_engine_imports_neither_the_experiments_nor_hw_bridge():
    bad = [v for path, mod in modules(ENGINE) for v in engine_violations(path.read_text(), mod)]
    assert not bad, "\n".join(bad)


def test_hw_bridge_uses_only_the_engines_public_names():
    bad = [v for path, mod in modules(BRIDGE) for v in bridge_violations(path.read_text(), mod)]
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize("line", ["import hw_bridge", "from hw_bridge.plugin import CanBackend",
                                  "from ..experiments import metrics", "from orchestrator.cli import main"])
def test_the_scan_catches_an_engine_import_of_a_plugin(line):
    assert engine_violations(line + "\n", "orchestrator.cosim.graph")


@pytest.mark.parametrize("line", ["from orchestrator.experiments import run", "from orchestrator.cosim.graph import build",
                                  "from orchestrator.cosim import _flatten", "import orchestrator.cosim.master"])
def test_the_scan_catches_a_bridge_import_of_internals(line):
    assert bridge_violations(line + "\n", "hw_bridge.hil")


def test_relative_imports_resolve_against_their_package():
    assert imports("from ..experiments import metrics\n", "orchestrator.cosim.graph") == [
        ("orchestrator.experiments", ["metrics"])]
    assert imports("from . import native\n", "orchestrator.cosim.master") == [("orchestrator.cosim", ["native"])]
    assert imports("from .. import paths\n", "orchestrator.cosim.native.__init__") == [
        ("orchestrator.cosim", ["paths"])]


def test_no_tracked_file_points_outside_the_repository():
    files = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True).stdout.split()
    # spelled from parts, so that this file does not itself hold what it looks for
    outside = "sha" + "red"
    pointers = ("../" + outside, "/work/" + outside, "DESI" + "GN.md")
    hits = [f"{f}: {p}" for f in files if (ROOT / f).is_file()
            for p in pointers if p in (ROOT / f).read_text(errors="replace")]
    assert not hits, "\n".join(hits)


# ---------------------------------------------------------------- docs/architecture.md
def markdown_table(text: str, header: str) -> list[list[list[str]]]:
    """The rows of the table whose header row starts with `header` ("| module | job |"):
    per row, per cell, the `code` spans in it."""
    lines = text.splitlines()
    start = next((i for i, line in enumerate(lines) if line.startswith(header)), None)
    assert start is not None, f"docs/architecture.md has no table headed {header!r}"
    rows = []
    for line in lines[start + 2:]:
        if not line.startswith("|"):
            break
        rows.append([re.findall(r"`([^`]+)`", cell) for cell in line.strip().strip("|").split("|")])
    return rows


def known_modules() -> set[str]:
    """Every module and package of the scanned packages, by dotted name."""
    names = set()
    for folder, root in PACKAGE_SOURCES:
        for _, mod in modules(folder, root):
            parts = mod.split(".")
            names |= {".".join(parts[:k]) for k in range(1, len(parts) + 1)}
    return {n.removesuffix(".__init__") for n in names}


def targets(source: str, module: str, known: set[str]) -> list[tuple[str, str | None, bool]]:
    """(imported module, imported name or None, for annotations only) of every import:
    ``from orchestrator import experiments`` imports the module orchestrator.experiments."""
    out = []
    for target, names, typing_only in classified_imports(source, module):
        if not names:
            out.append((target, None, typing_only))
        for name in names:
            sub = f"{target}.{name}"
            out.append((sub, None, typing_only) if sub in known else (target, name, typing_only))
    return out


def engine_module(target: str) -> str | None:
    """The row of the engine's table that dotted `target` is: ``orchestrator.cosim.native``
    and anything in it is ``native``, the package itself ``__init__``."""
    if target == "orchestrator.cosim":
        return "__init__"
    if target.startswith("orchestrator.cosim."):
        return target.split(".")[2]
    return None


def engine_imports() -> dict[str, tuple[set[str], set[str]]]:
    """Per engine module (a row): the engine modules it imports at run time, and those
    it imports for annotations only (and not at run time too)."""
    known = known_modules()
    out: dict[str, tuple[set[str], set[str]]] = {}
    for path, mod in modules(ENGINE):
        row = engine_module(mod.removesuffix(".__init__"))
        runtime, typing_only = out.setdefault(row, (set(), set()))
        for target, _, annotation in targets(path.read_text(), mod, known):
            other = engine_module(target)
            if other is not None and other != row:
                (typing_only if annotation else runtime).add(other)
    for runtime, typing_only in out.values():
        typing_only -= runtime
    return out


def test_the_engine_table_has_one_row_per_module():
    rows = [cells[0][0] for cells in markdown_table(ARCHITECTURE.read_text(), "| module | job | imports |")]
    assert len(rows) == len(set(rows)), f"rows named twice: {sorted({r for r in rows if rows.count(r) > 1})}"
    assert sorted(rows) == sorted(engine_imports())


def test_each_engine_row_lists_exactly_what_its_module_imports():
    actual = engine_imports()
    bad = []
    for cells in markdown_table(ARCHITECTURE.read_text(), "| module | job | imports |"):
        row, listed, listed_typing = cells[0][0], set(cells[2]), set(cells[3])
        runtime, typing_only = actual.get(row, (set(), set()))
        for what, doc, code in (("imports", listed, runtime), ("in annotations only", listed_typing, typing_only)):
            if doc != code:
                bad.append(f"{row}: {what}: the code has {', '.join(f'`{m}`' for m in sorted(code)) or 'none'}"
                           f" (not listed: {sorted(code - doc)}; not imported: {sorted(doc - code)})")
    assert not bad, "docs/architecture.md's engine table is not what the code imports:\n" + "\n".join(bad)


def test_each_engine_module_imports_at_run_time_only_the_rows_above_it():
    actual = engine_imports()
    order = [cells[0][0] for cells in markdown_table(ARCHITECTURE.read_text(), "| module | job | imports |")]
    bad = [f"{row} imports {other}, a row below it" for k, row in enumerate(order)
           for other in sorted(actual.get(row, (set(), set()))[0]) if other in order[k:]]
    assert not bad, "\n".join(bad)


def package_of(module: str, packages: list[str]) -> str | None:
    matches = [p for p in packages if module == p or module.startswith(p + ".")]
    return max(matches, key=len) if matches else None


def test_the_package_table_lists_exactly_who_imports_whom():
    table = {cells[0][0]: set(cells[1]) for cells in markdown_table(ARCHITECTURE.read_text(), "| package | imports |")}
    known, packages = known_modules(), list(table)
    actual = {p: set() for p in packages}
    unplaced = []
    for folder, root in PACKAGE_SOURCES:
        for path, mod in modules(folder, root):
            own = package_of(mod, packages)
            if own is None:
                unplaced.append(mod)
                continue
            for target, _, _ in targets(path.read_text(), mod, known):
                other = package_of(target, packages)
                if other is not None and other != own:
                    actual[own].add(other)
    assert not unplaced, f"modules of no row of the package table: {unplaced}"
    bad = [f"{p}: the code imports {sorted(actual[p])}, the table lists {sorted(table[p])}"
           for p in packages if actual[p] != table[p]]
    assert not bad, "\n".join(bad)


def internals(source: str, module: str, known: set[str]) -> set[str]:
    """The engine's internals that `source` imports, relative to orchestrator.cosim:
    ``fmu.start_values``, or ``paths`` for a module not in ``__all__``. Public are the
    names in ``__all__`` and the ``commands`` module."""
    out = set()
    for target, name, _ in targets(source, module, known):
        if target == "orchestrator.cosim":
            if name is not None and name not in cosim.__all__:
                out.add(name)
        elif target.startswith("orchestrator.cosim.") and target != "orchestrator.cosim.commands":
            rel = target.removeprefix("orchestrator.cosim.")
            out.add(f"{rel}.{name}" if name else rel)
    return out


def test_no_plugin_imports_an_engine_internal():
    """The engine's public face is whole: a plug-in that needs something of the engine
    gets it from ``__all__`` (or ``commands``), so the engine may reorganize its modules."""
    known, bad = known_modules(), []
    for folder, root in PACKAGE_SOURCES:
        for path, mod in modules(folder, root):
            mod = mod.removesuffix(".__init__")
            if mod.startswith(PLUGINS):
                bad += [f"{mod} imports orchestrator.cosim's {name}, not a public name (add what it needs to "
                        "orchestrator/cosim/__init__.py's __all__)"
                        for name in sorted(internals(path.read_text(), mod, known))]
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize("line, found", [
    ("from orchestrator.cosim.fmu import start_values", {"fmu.start_values"}),
    ("from orchestrator.cosim import paths, Scenario", {"paths"}),
    ("from ..cosim.schema import load_toml", {"schema.load_toml"}),
    ("import orchestrator.cosim.master", {"master"}),
    ("from orchestrator.cosim import Scenario, load_toml", set()),
    ("from orchestrator.cosim.commands import Command", set()),
])
def test_the_scan_names_a_plugins_internals(line, found):
    assert internals(line + "\n", "orchestrator.sweep.spec", known_modules()) == found


def test_imports_under_type_checking_are_for_annotations_only():
    source = ("from typing import TYPE_CHECKING\nfrom .graph import System\n"
              "if TYPE_CHECKING:\n    from .master import Trace\n")
    assert [(t, typing_only) for t, _, typing_only in classified_imports(source, "orchestrator.cosim.x")] == [
        ("typing", False), ("orchestrator.cosim.graph", False), ("orchestrator.cosim.master", True)]


def test_the_entry_point_table_is_pyprojects():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["entry-points"]
    declared = sorted((group, name, obj) for group, points in project.items() for name, obj in points.items())
    rows = markdown_table(ARCHITECTURE.read_text(), "| entry-point group | name | object |")
    assert sorted(tuple(cell[0] for cell in cells) for cells in rows) == declared
