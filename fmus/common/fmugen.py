#!/usr/bin/env python3
"""Generate an FMU's modelDescription.xml, C variable header and documentation
from its variable table, and package the built binary into an .fmu archive.

The variable table (``fmus/<name>/variables.toml``) is the single source of an
FMU's interface: the XML, the value-reference enum, the C struct of values and
the start values all come from it, so they cannot drift apart.

Usage::

    fmugen.py variants TABLE                      # print the variant names
    fmugen.py generate TABLE VARIANT OUTDIR       # model_vars.h, modelDescription.xml, index.html
    fmugen.py package TABLE VARIANT GENDIR SO OUT # zip everything into OUT.fmu
"""
from __future__ import annotations

import hashlib
import html
import importlib.util
import itertools
import math
import os
import shutil
import sys
import tempfile
import tomllib
import uuid
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from xml.sax.saxutils import quoteattr

COMMON_DIR = Path(__file__).resolve().parent

# SI base-unit exponents of every unit a table may use (FMI 2.0 UnitDefinitions).
UNITS: dict[str, dict[str, int]] = {
    "s": {"s": 1},
    "m": {"m": 1},
    "m/s": {"m": 1, "s": -1},
    "m/s2": {"m": 1, "s": -2},
    "rad": {"rad": 1},
    "rad/s": {"rad": 1, "s": -1},
    "rad/s2": {"rad": 1, "s": -2},
    "kg": {"kg": 1},
    "kg.m2": {"kg": 1, "m": 2},
    "N": {"kg": 1, "m": 1, "s": -2},
    "N.m": {"kg": 1, "m": 2, "s": -2},
    "N/s": {"kg": 1, "m": 1, "s": -3},
    "N/m": {"kg": 1, "s": -2},
    "N.s/m": {"kg": 1, "s": -1},
    "N.m/rad": {"kg": 1, "m": 2, "s": -2, "rad": -1},
    "N.m.s/rad": {"kg": 1, "m": 2, "s": -1, "rad": -1},
    "Hz": {"s": -1},
    "1/s": {"s": -1},
    "1/s2": {"s": -2},
    "1/s3": {"s": -3},
    "1": {},
}

TYPES = {"Real": ("double", "VT_REAL"), "Integer": ("int", "VT_INTEGER"),
         "Boolean": ("int", "VT_BOOLEAN"), "String": ("char", "VT_STRING")}
STRING_CAPACITY = 256  # bytes per String variable, terminator included (fmu_types.h)
CAUSALITIES = {"parameter", "input", "output", "local"}
VARIABILITIES = {"fixed", "tunable", "continuous", "discrete"}
KNOWN_KEYS = {"name", "type", "dims", "causality", "variability", "unit", "start",
              "min", "max", "description", "feedthrough"}
LOG_CATEGORIES = [
    ("logStatusError", "Calls that return fmi2Error or fmi2Fatal (always logged)"),
    ("logStatusWarning", "Calls that return fmi2Warning or fmi2Discard (always logged)"),
    ("logEvents", "Initialization, resets, state restores and other notable events"),
    ("logCalls", "Every FMI call (verbose)"),
]


class TableError(Exception):
    """A variable table is malformed; the message names the table and the field."""


@dataclass
class Variable:
    name: str           # structured stem, e.g. "tau" or "joint.origin_xyz"
    type: str
    dims: list[int]
    causality: str
    variability: str
    unit: str | None
    start: list        # flat, row-major, len == count (empty for calculated outputs)
    min: float | None
    max: float | None
    description: str
    feedthrough: list[str] = field(default_factory=list)
    first_vr: int = 0

    @property
    def count(self) -> int:
        return math.prod(self.dims) if self.dims else 1

    @property
    def c_name(self) -> str:
        return self.name.replace(".", "_")

    def scalar_names(self) -> list[str]:
        """FMI structured names of the scalar elements, row-major."""
        if not self.dims:
            return [self.name]
        names = []
        for idx in itertools.product(*(range(1, d + 1) for d in self.dims)):
            if "." in self.name:
                # joint.origin_xyz with dims [n, 3] -> joint[i].origin_xyz[k]
                head, tail = self.name.split(".", 1)
                rest = f"[{','.join(map(str, idx[1:]))}]" if len(idx) > 1 else ""
                names.append(f"{head}[{idx[0]}].{tail}{rest}")
            else:
                names.append(f"{self.name}[{','.join(map(str, idx))}]")
        return names

    @property
    def has_start(self) -> bool:
        return self.causality in ("parameter", "input") or self.causality == "local"


@dataclass
class Model:
    table_path: Path
    fmu_dir: Path
    name: str
    variant: str
    description: str
    version: str
    dims: dict[str, int]
    sources: list[str]
    default_experiment: dict
    variables: list[Variable]
    internal_step: str | None
    doc_fragment: str
    nonfinite_inputs: str = "error"

    def scalars(self):
        """(vr, variable, element index, structured name) for every scalar, by vr."""
        for var in self.variables:
            for k, sname in enumerate(var.scalar_names()):
                yield var.first_vr + k, var, k, sname

    @property
    def guid(self) -> str:
        digest = hashlib.sha256(self._interface_text().encode()).hexdigest()
        return "{" + str(uuid.UUID(digest[:32])) + "}"

    def _interface_text(self) -> str:
        return repr([(v.name, v.type, v.dims, v.causality, v.variability, v.unit, v.start,
                      v.min, v.max) for v in self.variables]) + self.variant + self.version


def _fail(table: Path, where: str, why: str) -> None:
    raise TableError(f"{table}: {where}: {why}")


def load_model(table_path: str | os.PathLike, variant: str) -> Model:
    """Read a variable table and resolve it for one variant."""
    table_path = Path(table_path).resolve()
    with open(table_path, "rb") as f:
        try:
            table = tomllib.load(f)
        except tomllib.TOMLDecodeError as e:
            raise TableError(f"{table_path}: not valid TOML: {e}") from e
    fmu = table.get("fmu") or _fail(table_path, "[fmu]", "missing section")
    variants = table.get("variants", {})
    if variant not in variants:
        _fail(table_path, "[variants]", f"no variant {variant!r} (have {sorted(variants)})")
    vcfg = variants[variant]
    dims = dict(vcfg.get("dims", {}))
    starts = dict(vcfg.get("start", {}))
    fmu_dir = table_path.parent
    hook = fmu.get("start_hook")
    if hook:
        spec = importlib.util.spec_from_file_location(f"{fmu['name']}_start_hook", fmu_dir / hook)
        module = importlib.util.module_from_spec(spec)
        sys.modules[spec.name] = module  # dataclasses in the hook look themselves up here
        spec.loader.exec_module(module)
        for key, value in module.start_values(fmu_dir, vcfg).items():
            starts.setdefault(key, value)

    variables: list[Variable] = []
    vr = 0
    seen = set()
    for i, raw in enumerate(table.get("var", [])):
        where = f"var[{i}] ({raw.get('name', '?')})"
        unknown = set(raw) - KNOWN_KEYS
        if unknown:
            _fail(table_path, where, f"unknown keys {sorted(unknown)}")
        name = raw.get("name") or _fail(table_path, where, "missing name")
        if name in seen:
            _fail(table_path, where, "duplicate name")
        seen.add(name)
        vtype = raw.get("type", "Real")
        if vtype not in TYPES:
            _fail(table_path, where, f"type {vtype!r} not in {sorted(TYPES)}")
        causality = raw.get("causality") or _fail(table_path, where, "missing causality")
        if causality not in CAUSALITIES:
            _fail(table_path, where, f"causality {causality!r} not in {sorted(CAUSALITIES)}")
        default_variability = {"parameter": "fixed"}.get(causality, "continuous" if vtype == "Real" else "discrete")
        variability = raw.get("variability", default_variability)
        if variability not in VARIABILITIES:
            _fail(table_path, where, f"variability {variability!r} not in {sorted(VARIABILITIES)}")
        unit = raw.get("unit")
        if unit is not None and unit not in UNITS:
            _fail(table_path, where, f"unit {unit!r} is not in fmugen.UNITS")
        resolved_dims = []
        for d in raw.get("dims", []):
            if isinstance(d, str):
                if d not in dims:
                    _fail(table_path, where, f"dimension {d!r} not defined for variant {variant}")
                d = dims[d]
            resolved_dims.append(int(d))
        var = Variable(name=name, type=vtype, dims=resolved_dims, causality=causality,
                       variability=variability, unit=unit, start=[], min=raw.get("min"),
                       max=raw.get("max"), description=raw.get("description", ""),
                       feedthrough=list(raw.get("feedthrough", [])), first_vr=vr)
        if var.has_start:
            start = starts.get(name, raw.get("start"))
            if start is None:
                _fail(table_path, where, "a parameter or input needs a start value")
            flat = _flatten(start)
            if len(flat) == 1:
                flat = flat * var.count
            if len(flat) != var.count:
                _fail(table_path, where, f"start has {len(flat)} values, expected {var.count}")
            for value in flat if vtype != "String" else []:
                if (var.min is not None and value < var.min) or (var.max is not None and value > var.max):
                    _fail(table_path, where, f"start value {value!r} outside [{var.min}, {var.max}]")
            var.start = flat
        elif "start" in raw:
            _fail(table_path, where, "outputs are calculated and take no start value")
        variables.append(var)
        vr += var.count
    extra = set(starts) - seen
    if extra:
        _fail(table_path, f"variants.{variant}.start", f"start values for unknown variables {sorted(extra)}")
    names = {v.name for v in variables}
    for v in variables:
        for dep in v.feedthrough:
            if dep not in names:
                _fail(table_path, f"var {v.name}", f"feedthrough names unknown variable {dep!r}")
    internal_step = fmu.get("internal_step")
    if internal_step not in names:
        _fail(table_path, "[fmu] internal_step", f"no variable {internal_step!r}")
    nonfinite = fmu.get("nonfinite_inputs", "error")
    if nonfinite not in ("error", "discard"):
        _fail(table_path, "[fmu] nonfinite_inputs", f"{nonfinite!r} is not 'error' or 'discard'")
    doc_path = fmu_dir / fmu.get("doc", "doc.html")
    return Model(table_path=table_path, fmu_dir=fmu_dir, name=fmu["name"], variant=variant,
                 description=vcfg.get("description", fmu.get("description", "")),
                 version=fmu.get("version", "0.1.0"), dims=dims,
                 sources=list(fmu.get("sources", [])),
                 default_experiment=dict(fmu.get("default_experiment", {})),
                 variables=variables, internal_step=internal_step, nonfinite_inputs=nonfinite,
                 doc_fragment=doc_path.read_text() if doc_path.exists() else "")


def _flatten(value) -> list:
    if isinstance(value, (list, tuple)):
        return [x for item in value for x in _flatten(item)]
    if isinstance(value, bool):
        return [int(value)]
    return [value]


def _c_number(value, vtype: str) -> str:
    if vtype == "String":
        return '"' + str(value).replace("\\", "\\\\").replace('"', '\\"') + '"'
    if vtype != "Real":
        return str(int(value))
    if math.isinf(value):
        return "INFINITY" if value > 0 else "-INFINITY"
    return repr(float(value))


def _xml_number(value, vtype: str) -> str:
    if vtype == "String":
        return str(value)
    if vtype == "Boolean":
        return "true" if value else "false"
    if vtype == "Integer":
        return str(int(value))
    return repr(float(value))


# ----------------------------------------------------------------------------- header
def render_header(model: Model) -> str:
    out = [f"/* Generated by fmus/common/fmugen.py from {model.table_path.parent.name}/"
           f"{model.table_path.name}, variant {model.variant}. Do not edit. */",
           "#ifndef MODEL_VARS_H", "#define MODEL_VARS_H", "",
           '#include <math.h>', '#include <stddef.h>', '#include <string.h>', '#include "fmu_types.h"', "",
           f'#define MODEL_IDENTIFIER_STR "{model.variant}"',
           f'#define MODEL_GUID "{model.guid}"']
    for key, value in sorted(model.dims.items()):
        out.append(f"#define DIM_{key} {value}")
    out += ["", "typedef struct {"]
    for v in model.variables:
        ctype = TYPES[v.type][0]
        dims = "".join(f"[{d}]" for d in v.dims) + ("[FMU_STRING_CAPACITY]" if v.type == "String" else "")
        out.append(f"    {ctype} {v.c_name}{dims};  /* {v.unit or '-'}: {v.description} */")
    out += ["} ModelVariables;", "", "enum {"]
    for v in model.variables:
        out.append(f"    VR_{v.c_name} = {v.first_vr},")
    nscalars = sum(v.count for v in model.variables)
    out += [f"    MODEL_NUM_SCALARS = {nscalars}", "};", ""]
    step = model.internal_step.replace(".", "_")
    out.append(f"#define MODEL_INTERNAL_STEP(v) ((v)->{step})")
    out.append(f"#define MODEL_INTERNAL_STEP_VR VR_{step}")
    # a non-finite input: fmi2Error (the instance stops) or fmi2Discard (the value is
    # refused, the last one kept, and the run may go on)
    out.append(f"#define MODEL_NONFINITE_INPUT_DISCARD {int(model.nonfinite_inputs == 'discard')}")
    # the tables are defined once, in the FMI glue's translation unit
    out += ["", "#ifdef MODEL_VARS_DEFINE_TABLES",
            "static const VariableInfo MODEL_VARIABLES[MODEL_NUM_SCALARS] = {"]
    causality_c = {"parameter": "CAUS_PARAMETER", "input": "CAUS_INPUT", "output": "CAUS_OUTPUT",
                   "local": "CAUS_LOCAL"}
    variability_c = {"fixed": "VAR_FIXED", "tunable": "VAR_TUNABLE", "continuous": "VAR_CONTINUOUS",
                     "discrete": "VAR_DISCRETE"}
    for vr, v, k, sname in model.scalars():
        ctype, vt = TYPES[v.type]
        lo = _c_number(v.min if v.min is not None else -math.inf, "Real")
        hi = _c_number(v.max if v.max is not None else math.inf, "Real")
        size = f"sizeof({ctype})" if v.type != "String" else "FMU_STRING_CAPACITY"
        out.append(f'    {{"{sname}", {vt}, {causality_c[v.causality]}, {variability_c[v.variability]}, '
                   f'offsetof(ModelVariables, {v.c_name}) + {k} * {size}, {lo}, {hi}}},')
    out += ["};", "", "static inline void model_set_start_values(ModelVariables *v)", "{"]
    for v in model.variables:
        if not v.start:
            continue
        ctype = TYPES[v.type][0]
        if v.type == "String":
            if v.count != 1 or len(v.start[0].encode()) >= STRING_CAPACITY:
                raise TableError(f"{model.table_path}: var {v.name}: strings are scalars of < {STRING_CAPACITY} bytes")
            out.append(f"    strcpy(v->{v.c_name}, {_c_number(v.start[0], v.type)});")
        elif len(set(v.start)) == 1 and v.count > 1:
            out.append(f"    {{ size_t k; {ctype} *p = ({ctype} *)&v->{v.c_name}; "
                       f"for (k = 0; k < {v.count}; k++) p[k] = {_c_number(v.start[0], v.type)}; }}")
        elif v.count == 1:
            out.append(f"    v->{v.c_name} = {_c_number(v.start[0], v.type)};")
        else:
            values = ", ".join(_c_number(x, v.type) for x in v.start)
            out.append(f"    {{ static const {ctype} s[{v.count}] = {{{values}}}; "
                       f"size_t k; {ctype} *p = ({ctype} *)&v->{v.c_name}; "
                       f"for (k = 0; k < {v.count}; k++) p[k] = s[k]; }}")
    out += ["}", "#endif", "", "#endif", ""]
    return "\n".join(out)


# ----------------------------------------------------------------------------- XML
def render_model_description(model: Model) -> str:
    units = sorted({v.unit for v in model.variables if v.unit})
    scalars = list(model.scalars())
    index_of = {}  # vr -> 1-based ScalarVariable index
    for i, (vr, _, _, _) in enumerate(scalars, start=1):
        index_of[vr] = i
    by_name = {v.name: v for v in model.variables}

    lines = ['<?xml version="1.0" encoding="UTF-8"?>',
             f'<fmiModelDescription fmiVersion="2.0" modelName={quoteattr(model.variant)} '
             f'guid="{model.guid}" description={quoteattr(model.description)} '
             f'version={quoteattr(model.version)} generationTool="exo-cosim fmugen" '
             'variableNamingConvention="structured" numberOfEventIndicators="0">',
             f'  <CoSimulation modelIdentifier={quoteattr(model.variant)} '
             'canHandleVariableCommunicationStepSize="true" canGetAndSetFMUstate="true" '
             'canSerializeFMUstate="true" canInterpolateInputs="false" maxOutputDerivativeOrder="0">',
             '    <SourceFiles>']
    for src in source_c_files(model):
        lines.append(f'      <File name="{src}"/>')
    lines += ['    </SourceFiles>', '  </CoSimulation>', '  <UnitDefinitions>']
    for u in units:
        attrs = " ".join(f'{k}="{e}"' for k, e in sorted(UNITS[u].items()))
        lines.append(f'    <Unit name={quoteattr(u)}><BaseUnit {attrs}/></Unit>' if attrs
                     else f'    <Unit name={quoteattr(u)}/>')
    lines += ['  </UnitDefinitions>', '  <LogCategories>']
    for cat, desc in LOG_CATEGORIES:
        lines.append(f'    <Category name="{cat}" description={quoteattr(desc)}/>')
    lines.append('  </LogCategories>')
    de = model.default_experiment
    if de:
        attrs = " ".join(f'{k}="{de[k]!r}"' for k in ("startTime", "stopTime", "tolerance", "stepSize") if k in de)
        lines.append(f'  <DefaultExperiment {attrs}/>')
    lines.append('  <ModelVariables>')
    for i, (vr, v, k, sname) in enumerate(scalars, start=1):
        attrs = [f'name={quoteattr(sname)}', f'valueReference="{vr}"',
                 f'causality="{v.causality}"', f'variability="{v.variability}"']
        if v.causality == "parameter":
            attrs.append('initial="exact"')
        if v.description:
            attrs.append(f'description={quoteattr(v.description)}')
        tattrs = []
        if v.start:
            tattrs.append(f'start="{_xml_number(v.start[k], v.type)}"')
        if v.type not in ("Boolean", "String"):
            if v.min is not None:
                tattrs.append(f'min="{_xml_number(v.min, v.type)}"')
            if v.max is not None:
                tattrs.append(f'max="{_xml_number(v.max, v.type)}"')
        if v.unit:
            tattrs.append(f'unit={quoteattr(v.unit)}')
        lines.append(f'    <!-- {i} --><ScalarVariable {" ".join(attrs)}><{v.type} {" ".join(tattrs)}/></ScalarVariable>')
    lines += ['  </ModelVariables>', '  <ModelStructure>', '    <Outputs>']
    outputs = [(vr, v) for vr, v, _, _ in scalars if v.causality == "output"]
    for vr, v in outputs:
        deps = []
        for dep in v.feedthrough:
            d = by_name[dep]
            deps += [index_of[d.first_vr + j] for j in range(d.count)]
        kinds = " ".join("dependent" for _ in deps)
        lines.append(f'      <Unknown index="{index_of[vr]}" dependencies="{" ".join(map(str, deps))}"'
                     + (f' dependenciesKind="{kinds}"' if deps else '') + '/>')
    lines += ['    </Outputs>', '    <InitialUnknowns>']
    for vr, v in outputs:
        lines.append(f'      <Unknown index="{index_of[vr]}"/>')
    lines += ['    </InitialUnknowns>', '  </ModelStructure>', '</fmiModelDescription>', '']
    return "\n".join(lines)


# ----------------------------------------------------------------------------- docs
def render_documentation(model: Model) -> str:
    rows = []
    for v in model.variables:
        names = v.scalar_names()
        shown = names[0] if len(names) == 1 else f"{names[0]} … {names[-1]}"
        start = ""
        if v.start:
            start = ", ".join(_xml_number(x, v.type) for x in v.start[:12])
            if len(v.start) > 12:
                start += ", …"
        bounds = f"[{v.min if v.min is not None else '−∞'}, {v.max if v.max is not None else '∞'}]"
        rows.append("<tr>" + "".join(f"<td>{html.escape(str(c))}</td>" for c in
                    (shown, v.causality, v.variability, v.type, v.unit or "", start, bounds, v.description)) + "</tr>")
    dims = ", ".join(f"{k} = {val}" for k, val in sorted(model.dims.items()))
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{html.escape(model.variant)}</title>
<style>body{{font-family:sans-serif;max-width:70em;margin:2em auto}}table{{border-collapse:collapse}}
td,th{{border:1px solid #bbb;padding:2px 6px;font-size:90%}}code{{background:#eee}}</style></head>
<body>
<h1>{html.escape(model.variant)}</h1>
<p>{html.escape(model.description)}</p>
<p>FMI 2.0 co-simulation. GUID <code>{model.guid}</code>. Dimensions: {html.escape(dims)}.</p>
{model.doc_fragment}
<h2>Variables</h2>
<p>Generated from <code>variables.toml</code>, the same table that generates <code>modelDescription.xml</code>
and the C value references.</p>
<table><tr><th>name</th><th>causality</th><th>variability</th><th>type</th><th>unit</th><th>start</th>
<th>bounds</th><th>description</th></tr>
{chr(10).join(rows)}
</table>
</body></html>
"""


# ----------------------------------------------------------------------------- packaging
def source_files(model: Model) -> list[Path]:
    """Every file that goes into the FMU's sources/ folder, flat."""
    common = sorted(p for p in COMMON_DIR.iterdir() if p.suffix in (".c", ".h"))
    own = [model.fmu_dir / s for s in model.sources]
    return common + own


def source_c_files(model: Model) -> list[str]:
    return [p.name for p in source_files(model) if p.suffix == ".c"]


def write_atomic(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name + ".")
    with os.fdopen(fd, "w") as f:
        f.write(text)
    os.replace(tmp, path)


def generate(table: str, variant: str, outdir: str) -> None:
    model = load_model(table, variant)
    out = Path(outdir)
    write_atomic(out / "model_vars.h", render_header(model))
    write_atomic(out / "modelDescription.xml", render_model_description(model))
    write_atomic(out / "documentation" / "index.html", render_documentation(model))


def package(table: str, variant: str, gendir: str, shared_object: str, out_fmu: str) -> None:
    model = load_model(table, variant)
    gen = Path(gendir)
    out = Path(out_fmu)
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=out.parent, prefix=out.name + ".", suffix=".zip")
    os.close(fd)
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.write(gen / "modelDescription.xml", "modelDescription.xml")
        zf.write(shared_object, f"binaries/linux64/{variant}.so")
        zf.write(gen / "documentation" / "index.html", "documentation/index.html")
        zf.write(gen / "model_vars.h", "sources/model_vars.h")
        for src in source_files(model):
            zf.write(src, f"sources/{src.name}")
        resources = model.fmu_dir / "resources"
        if resources.is_dir():
            for p in sorted(resources.rglob("*")):
                if p.is_file():
                    zf.write(p, f"resources/{p.relative_to(resources)}")
    shutil.move(tmp, out)


def main(argv: list[str]) -> int:
    try:
        if len(argv) == 2 and argv[0] == "variants":
            with open(argv[1], "rb") as f:
                print(" ".join(tomllib.load(f).get("variants", {})))
        elif len(argv) == 4 and argv[0] == "generate":
            generate(*argv[1:])
        elif len(argv) == 6 and argv[0] == "package":
            package(*argv[1:])
        else:
            print(__doc__, file=sys.stderr)
            return 2
    except TableError as e:
        print(f"fmugen: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
