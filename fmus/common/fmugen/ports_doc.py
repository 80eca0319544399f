"""The port tables of docs/ports.md, rendered from the variable tables.

docs/ports.md is hand-written prose around one generated table per variant. Each table
stands between two markers, and only the text between them is rewritten::

    <!-- ports:exo_dual begin -->
    ... generated: the variant's ports ...
    <!-- ports:exo_dual end -->

A table lists the variant's inputs, then its outputs, in the order of variables.toml:
the port with its symbolic size (``tau[n]``), the size in this variant, the direction,
the unit, the direct dependencies and the description.

Dependencies, from the same ``Model.dependencies`` that writes the ModelStructure: per
input, ``tau`` is every element of tau, ``tau[i]`` the output element's own index,
``tau[4..5]`` those elements for every output element; where the output's elements
depend on different inputs, ``qdd[1..3]: tau[1..3]`` names them per run of elements.
``at initialization: ...`` follows when initialization mode's dependencies differ.

    python -m fmugen ports-doc DOC            # rewrite DOC's tables in place
    python -m fmugen ports-doc --check DOC    # exit 1 if DOC is not what this writes

Every variant of every ``fmus/*/variables.toml`` must have its region, and every region
must name a variant, so a new variant or port cannot go undocumented.
"""
from __future__ import annotations

import argparse
import difflib
import itertools
import re
import sys
from pathlib import Path

from .package import write_atomic
from .table import Model, TableError, Variable, load_model, read_table, variant_names

FMUS_DIR = Path(__file__).resolve().parent.parent.parent  # fmus/: one folder per FMU
MARKER = re.compile(r"^<!-- ports:(?P<variant>[A-Za-z0-9_]+) (?P<end>begin|end) -->$", re.M)
SUPERSCRIPT = {"2": "²", "3": "³"}


class PortsDocError(Exception):
    """The document's markers are malformed, or name no variant."""


def variant_tables(fmus_dir: Path = FMUS_DIR) -> dict[str, Path]:
    """variant -> its variables.toml, for every table under `fmus_dir`."""
    tables = {}
    for table in sorted(fmus_dir.glob("*/variables.toml")):
        for variant in variant_names(table):
            if variant in tables:
                raise TableError(f"{table}: variant {variant!r} is also {tables[variant]}'s")
            tables[variant] = table
    return tables


# ----------------------------------------------------------------------------- cells
def pretty_unit(unit: str | None) -> str:
    """``N.m`` -> ``N·m``, ``m/s2`` -> ``m/s²``; no unit -> empty."""
    if not unit:
        return ""
    return re.sub(r"(?<=[A-Za-z])([23])", lambda m: SUPERSCRIPT[m.group(1)], unit.replace(".", "·"))


def _cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def _code(text: str) -> str:
    return f"`{text}`"


def _raw_dims(table: dict, variant: str) -> dict[str, list]:
    """name -> dims as written in the table (``["n"]``, ``[3, "n"]``), for `variant`."""
    out = {}
    for raw in table.get("var", []):
        if raw.get("variants") is None or variant in raw["variants"]:
            out[raw["name"]] = list(raw.get("dims", []))
    return out


def _port(var: Variable, raw_dims: list) -> str:
    return var.name + (f"[{','.join(str(d) for d in raw_dims)}]" if raw_dims else "")


def _size(var: Variable) -> str:
    return "×".join(str(d) for d in var.dims) if var.dims else "1"


def _runs(indices: list[int]) -> list[tuple[int, int]]:
    """[1, 2, 3, 5] -> [(1, 3), (5, 5)]: runs of consecutive indices."""
    runs = []
    for _, group in itertools.groupby(enumerate(indices), key=lambda p: p[1] - p[0]):
        members = [i for _, i in group]
        runs.append((members[0], members[-1]))
    return runs


def _elements(var: Variable, indices: list[int]) -> list[str]:
    """Names of some 1-based elements of `var`: runs of a vector as ``v[a..b]``."""
    if len(var.dims) == 1:
        return [f"{var.name}[{a}]" if a == b else f"{var.name}[{a}..{b}]" for a, b in _runs(indices)]
    names = var.scalar_names()
    return [names[i - 1] for i in indices]


def _per_input(model: Model, output: Variable, deps: list[list[int]]) -> tuple[list[str], dict[str, list[set]]]:
    """The dependencies common to every element of `output` (rendered), and per input
    whose elements differ between the output's elements, its elements per output element."""
    common, varying = [], {}
    for var in model.variables:
        if var.causality != "input":
            continue
        own = range(var.first_vr, var.first_vr + var.count)
        subsets = [{vr - var.first_vr + 1 for vr in d if vr in own} for d in deps]
        if not any(subsets):
            continue
        if all(s == set(range(1, var.count + 1)) for s in subsets):
            common.append(_code(var.name))
        elif var.count == output.count > 1 and all(s == {k + 1} for k, s in enumerate(subsets)):
            common.append(_code(f"{var.name}[i]"))
        elif all(s == subsets[0] for s in subsets):
            common += [_code(e) for e in _elements(var, sorted(subsets[0]))]
        else:
            varying[var.name] = subsets
    return common, varying


def dependency_text(model: Model, output: Variable, initial: bool = False) -> str:
    """One output's direct dependencies (at communication points, or in initialization
    mode), in the notation of the module docstring; ``none`` if there are none."""
    deps = model.dependencies(output, initial)
    common, varying = _per_input(model, output, deps)
    parts = [", ".join(common)] if common else []
    if varying:
        by_name = {v.name: v for v in model.variables}
        key = [tuple(tuple(sorted(subsets[k])) for subsets in varying.values()) for k in range(output.count)]
        for _, run in itertools.groupby(range(output.count), key=lambda j: key[j]):
            run = list(run)
            names = [_code(e) for name, subsets in varying.items()
                     for e in _elements(by_name[name], sorted(subsets[run[0]]))]
            heads = _elements(output, [j + 1 for j in run])  # one run: one name, or a matrix's
            head = heads[0] if len(heads) == 1 else f"{heads[0]} … {heads[-1]}"
            parts.append(f"{_code(head)}: {', '.join(names) if names else 'none'}")
    return "; ".join(parts) if parts else "none"


def dependencies_cell(model: Model, output: Variable) -> str:
    """The communication points' dependencies, and initialization mode's where they differ."""
    now = dependency_text(model, output)
    initial = dependency_text(model, output, initial=True)
    return now if initial == now else f"{now}; at initialization: {initial}"


# ----------------------------------------------------------------------------- tables
def render_ports(model: Model, table_path: Path, fmus_dir: Path = FMUS_DIR) -> str:
    """The generated text of one variant's region: a line naming the source and the
    sizes, then the table of its inputs and outputs."""
    raw = _raw_dims(read_table(table_path), model.variant)
    try:
        source = table_path.resolve().relative_to(fmus_dir.resolve().parent)
    except ValueError:
        source = table_path
    sizes = ", ".join(f"`{k}` = {v}" for k, v in model.dims.items())
    lines = [f"Generated from `{source.as_posix()}`, variant `{model.variant}`"
             + (f"; {sizes}." if sizes else "."),
             "",
             "| port | size | dir | unit | depends directly on | description |",
             "|---|---|---|---|---|---|"]
    ports = [v for v in model.variables if v.causality == "input"] + \
            [v for v in model.variables if v.causality == "output"]
    for var in ports:
        direction = "in" if var.causality == "input" else "out"
        deps = dependencies_cell(model, var) if var.causality == "output" else ""
        lines.append("| " + " | ".join((_code(_port(var, raw.get(var.name, []))), _size(var), direction,
                                         pretty_unit(var.unit), deps, _cell(var.full_description))) + " |")
    return "\n".join(lines) + "\n\n"  # a blank line ends the table before the end marker


def regions(text: str) -> list[tuple[str, int, int]]:
    """(variant, start, end) of each region's generated text, in document order."""
    out, open_ = [], None
    for m in MARKER.finditer(text):
        variant, is_end = m.group("variant"), m.group("end") == "end"
        line = text.count("\n", 0, m.start()) + 1
        if not is_end:
            if open_ is not None:
                raise PortsDocError(f"line {line}: ports:{variant} begins inside ports:{open_[0]}")
            open_ = (variant, m.end() + 1)
        else:
            if open_ is None or open_[0] != variant:
                raise PortsDocError(f"line {line}: ports:{variant} ends, but "
                                    + (f"ports:{open_[0]} is open" if open_ else "no region is open"))
            out.append((variant, open_[1], m.start()))
            open_ = None
    if open_ is not None:
        raise PortsDocError(f"ports:{open_[0]} begins and never ends")
    seen = [v for v, _, _ in out]
    twice = sorted({v for v in seen if seen.count(v) > 1})
    if twice:
        raise PortsDocError(f"more than one region for {', '.join(twice)}")
    return out


def render_document(text: str, fmus_dir: Path = FMUS_DIR) -> str:
    """`text` with every region's table rendered afresh; the prose is kept as it is."""
    tables = variant_tables(fmus_dir)
    found = regions(text)
    unknown = sorted({v for v, _, _ in found} - set(tables))
    if unknown:
        raise PortsDocError(f"regions for {', '.join(unknown)}, which no variables.toml under {fmus_dir} defines")
    missing = [v for v in tables if v not in {v for v, _, _ in found}]
    if missing:
        raise PortsDocError(f"no region for {', '.join(missing)} (a region is the lines "
                            f"'<!-- ports:NAME begin -->' and '<!-- ports:NAME end -->')")
    out, last = [], 0
    for variant, start, end in found:
        out += [text[last:start], render_ports(load_model(tables[variant], variant), tables[variant], fmus_dir)]
        last = end
    out.append(text[last:])
    return "".join(out)


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="python -m fmugen ports-doc",
                                     description="Render the port tables of a document from the variable tables.")
    parser.add_argument("doc", type=Path, help="the document, e.g. docs/ports.md")
    parser.add_argument("--check", action="store_true", help="change nothing; exit 1 if the document is stale")
    parser.add_argument("--fmus", type=Path, default=FMUS_DIR, help=f"the FMU folders (default {FMUS_DIR})")
    args = parser.parse_args(argv)
    try:
        text = args.doc.read_text()
        new = render_document(text, args.fmus)
    except (OSError, PortsDocError) as e:
        print(f"fmugen ports-doc: {args.doc}: {e}", file=sys.stderr)
        return 2
    if args.check:
        if new != text:
            diff = difflib.unified_diff(text.splitlines(True), new.splitlines(True), str(args.doc), "generated")
            sys.stderr.writelines(itertools.islice(diff, 60))
            print(f"fmugen ports-doc: {args.doc} is not what the variable tables give; "
                  f"run `make ports-doc` and commit it", file=sys.stderr)
            return 1
        return 0
    if new != text:
        write_atomic(args.doc, new)
    return 0
