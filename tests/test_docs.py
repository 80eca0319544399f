"""The design notes stay true where they restate the code: docs/ports.md's port tables are
what fmugen renders from the variable tables (fmus/common/fmugen/ports_doc.py), one per
variant of the Makefile, and their dependency column says exactly what the
ModelStructure says. (docs/architecture.md's tables are checked in test_architecture.py.)"""
from __future__ import annotations

import os
import re
import subprocess
import sys

import pytest

from conftest import ALL_FMUS, FOLDER, ROOT, fmugen
from fmugen import ports_doc

DOC = ROOT / "docs" / "ports.md"


def table_model(name):
    return fmugen.load_model(ROOT / "fmus" / FOLDER[name] / "variables.toml", name)


def run_ports_doc(*args):
    env = {**os.environ, "PYTHONPATH": str(ROOT / "fmus" / "common")}
    return subprocess.run([sys.executable, "-m", "fmugen", "ports-doc", *map(str, args)], cwd=ROOT, env=env,
                          capture_output=True, text=True)


def test_ports_md_is_what_the_variable_tables_give():
    text = DOC.read_text()
    assert ports_doc.render_document(text) == text, \
        "docs/ports.md's port tables are stale: run `make ports-doc` and commit docs/ports.md"


def test_ports_md_has_one_table_per_variant_the_makefile_builds():
    assert sorted(v for v, _, _ in ports_doc.regions(DOC.read_text())) == sorted(ALL_FMUS)
    assert sorted(ports_doc.variant_tables()) == sorted(ALL_FMUS)


def test_check_fails_on_a_stale_copy_and_the_rewrite_mends_it(tmp_path):
    stale = tmp_path / "ports.md"
    stale.write_text(DOC.read_text().replace("| `tau[n]` | 2 | in |", "| `tau[n]` | 3 | in |", 1))
    proc = run_ports_doc("--check", stale)
    assert proc.returncode == 1 and "make ports-doc" in proc.stderr and "-| `tau[n]` | 3 | in |" in proc.stderr
    assert run_ports_doc(stale).returncode == 0
    assert stale.read_text() == DOC.read_text()
    assert run_ports_doc("--check", stale).returncode == 0


def test_the_rewrite_keeps_the_prose_and_replaces_only_the_regions(tmp_path):
    text = ("# Title\nprose *before*\n<!-- ports:target begin -->\nanything old\n<!-- ports:target end -->\n"
            "prose after, with a `<!-- ports:target begin -->` quoted inline\n")
    variants = {v: p for v, p in ports_doc.variant_tables().items() if v == "target"}
    fmus = tmp_path / "fmus"
    (fmus / "target").mkdir(parents=True)
    (fmus / "target" / "variables.toml").write_text(variants["target"].read_text())
    out = ports_doc.render_document(text, fmus)
    head, rest = out.split("<!-- ports:target begin -->\n", 1)
    body, tail = rest.split("<!-- ports:target end -->\n", 1)
    assert head == "# Title\nprose *before*\n"
    assert tail == "prose after, with a `<!-- ports:target begin -->` quoted inline\n"
    assert "anything old" not in body and "| `tdd[m]` | 2 | out | m/s² | none |" in body
    assert ports_doc.render_document(out, fmus) == out


@pytest.mark.parametrize("text, message", [
    ("<!-- ports:target begin -->\n", "begins and never ends"),
    ("<!-- ports:target end -->\n", "no region is open"),
    ("<!-- ports:target begin -->\n<!-- ports:exo_arm begin -->\n", "begins inside ports:target"),
    ("<!-- ports:target begin -->\n<!-- ports:target end -->\n" * 2, "more than one region for target"),
    ("<!-- ports:nosuch begin -->\n<!-- ports:nosuch end -->\n", "nosuch, which no variables.toml"),
    ("<!-- ports:target begin -->\n<!-- ports:target end -->\n", "no region for blf_controller"),
])
def test_malformed_markers_are_named(text, message):
    with pytest.raises(ports_doc.PortsDocError, match=re.escape(message)):
        ports_doc.render_document(text)


def test_units_are_written_as_in_print():
    assert [ports_doc.pretty_unit(u) for u in ("N.m", "m/s2", "kg.m2", "1/s3", "N.m.s/rad", "1", None)] == \
        ["N·m", "m/s²", "kg·m²", "1/s³", "N·m·s/rad", "1", ""]


# ---------------------------------------------------------------- the dependency column
def _elements(var, text: str) -> list[int]:
    """0-based elements of `var` named by `text`: NAME, NAME[a..b], NAME[a], NAME[r,c]."""
    names = var.scalar_names()
    if text == var.name:
        return list(range(var.count))
    if text in names:
        return [names.index(text)]
    m = re.fullmatch(rf"{re.escape(var.name)}\[(\d+)\.\.(\d+)\]", text)
    assert m, f"cannot read {text!r} as elements of {var.name}"
    return list(range(int(m.group(1)) - 1, int(m.group(2))))


def read_dependencies(model, output, text: str) -> list[set[str]]:
    """Per element of `output`, the scalar inputs that the column's `text` names."""
    by_name = {v.name: v for v in model.variables}
    deps = [set() for _ in range(output.count)]

    def names(items: str, elements):
        for item in ([] if items == "none" else items.split(", ")):
            item = item.strip("`")
            same = item.endswith("[i]")
            base = item[:-3] if same else re.sub(r"\[.*", "", item)
            var = by_name[base]
            assert var.causality == "input", item
            scalars = var.scalar_names()
            for j in elements:
                deps[j] |= {scalars[j]} if same else {scalars[k] for k in _elements(var, item)}

    for part in text.split("; "):
        head, sep, items = part.partition(": ")
        if sep and head.startswith(f"`{output.name}"):
            head = head.strip("`")
            if " … " in head:
                first, last = head.split(" … ")
                elements = range(_elements(output, first)[0], _elements(output, last)[0] + 1)
            else:
                elements = _elements(output, head)
            names(items, elements)
        else:
            names(part, range(output.count))
    return deps


@pytest.mark.parametrize("name", ALL_FMUS)
def test_the_dependency_column_says_what_the_model_structure_says(name):
    model = table_model(name)
    scalar = {vr: sname for vr, _, _, sname in model.scalars()}
    for output in (v for v in model.variables if v.causality == "output"):
        cell = ports_doc.dependencies_cell(model, output)
        now, _, initial = cell.partition("; at initialization: ")
        for text, is_initial in ((now, False), (initial or now, True)):
            declared = [{scalar[vr] for vr in d} for d in model.dependencies(output, is_initial)]
            assert read_dependencies(model, output, text) == declared, f"{name}.{output.name}: {cell!r}"


def test_per_element_dependencies_are_named_per_run_of_elements():
    dual, hand = table_model("exo_dual"), table_model("human_hand")
    by_name = {v.name: v for v in dual.variables}
    assert ports_doc.dependencies_cell(dual, by_name["qdd"]) == "`qdd[1..3]`: `tau[1..3]`; `qdd[4..5]`: `tau[4..5]`"
    assert ports_doc.dependencies_cell(dual, by_name["board_force"]) == "`tau[4..5]`"
    assert ports_doc.dependencies_cell(dual, by_name["tau_applied"]) == "`tau[i]`"
    perceived = next(v for v in hand.variables if v.name == "t_perceived")
    assert ports_doc.dependencies_cell(hand, perceived) == "none; at initialization: `t[i]`"
    intention = next(v for v in hand.variables if v.name == "intention")
    assert ports_doc.dependencies_cell(hand, intention) == "`t[i]`; at initialization: `t[i]`, `td[i]`, `tdd[i]`"
