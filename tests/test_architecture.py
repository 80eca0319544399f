"""The layering rules, checked on the source by a small AST scan of imports:

- the engine (``orchestrator/cosim``) imports neither the papers' experiments, nor the
  CLI, nor ``hw_bridge``: plug-ins reach it only through its registries;
- ``hw_bridge`` uses only the engine's public names (``orchestrator.cosim`` and its
  ``commands`` module), never the experiments or the engine's internals;
- a clone stands alone: no tracked file points outside the repository for its design."""
from __future__ import annotations

import ast
import subprocess
from pathlib import Path

import pytest

from orchestrator import cosim

ROOT = Path(__file__).resolve().parent.parent
ENGINE = ROOT / "orchestrator" / "cosim"
BRIDGE = ROOT / "hw_bridge"
BRIDGE_MAY_IMPORT = {"orchestrator.cosim", "orchestrator.cosim.commands"}


def imports(source: str, module: str) -> list[tuple[str, list[str]]]:
    """(absolute module, imported names) of every import in `source`, the file of
    dotted `module` (relative imports resolved against it)."""
    package = module.rsplit(".", 1)[0] if not module.endswith("__init__") else module.rsplit(".", 1)[0]
    out = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            out += [(alias.name, []) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module
            out.append((target, [alias.name for alias in node.names]))
    return out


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


def modules(folder: Path):
    for path in sorted(folder.rglob("*.py")):
        rel = path.relative_to(ROOT).with_suffix("")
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
