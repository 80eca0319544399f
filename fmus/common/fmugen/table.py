"""Load and validate a variable table (``fmus/<name>/variables.toml``) for one variant.

The table is the single source of an FMU's interface; everything rendered from it
(render.py) works on the :class:`Model` returned by :func:`load_model`, so a table
that loads is a table that renders. Every :class:`TableError` names the table file
and the field (``var[3] (mode): values: ...``).

Named values: an Integer variable may name its values, ``values = { region_blf = 0,
impedance = 1 }``. The names are C identifiers, distinct even ignoring case; the values
are distinct integers within [min, max], and every start value is one of them.
model_vars.h gets one constant per name, the variable's C name and the value's name in
upper case (``mode``, ``pd`` -> ``MODE_PD``); a constant may not repeat another or
start with a prefix the generated header or the glue uses (VR_, DIM_, MODEL_, ...).

Dependencies: an output's ``feedthrough`` lists the inputs it depends on directly at
communication points, and ``initial_feedthrough`` those it depends on in initialization
mode (where the initial state may come from the inputs); without it, the initial
dependencies are the ``feedthrough`` ones. An entry ``"tau"`` is every element of
``tau``; ``"tau[i]"`` is the element with the output element's own index (the two have
the same size). They become the ModelStructure's Outputs and InitialUnknowns.

``[fmu] sampled = true`` says the model's sub-step is one sample of a discrete-time
system: the glue takes it only at the grid points t_start + k solver_step, so a
communication step that ends between two grid points runs the samples inside it and
holds the state in between. Otherwise (the default) the model is continuous and such a
step ends with a partial sub-step (fmu_glue.c, fmi2DoStep).

Variants: ``[variants.NAME]`` gives a variant its ``dims``, ``start`` values and
``description``; it may also replace the ``[fmu]`` table's ``start_hook`` and ``sources``
with its own (a variant whose model is built from other files). A variable with
``variants = ["a", "b"]`` exists in those variants only; without the key it exists in
every variant. Each name must be a variant of the table. A dependency on a variable
that exists in other variants only is dropped in this one (one ``feedthrough`` list
serves every variant); a name that no variant has is an error.

Per-element dependencies: where an output's elements depend on different inputs (two
arms in one FMU: the left arm's qdd on the left torques only), the variant's
``feedthrough`` table gives, per output, one list of scalar input names per element,
``[variants.NAME.feedthrough] qdd = [["tau[1]", "tau[2]"], ["tau[3]"]]``; it replaces
that output's ``feedthrough`` and ``initial_feedthrough`` in this variant.

The GUID is a SHA-256 of the exchanged interface, taken from the validated table,
not from the rendered files: the variant, the version and, per variable, its name,
type, dims, causality, variability, unit, start values, min and max. Descriptions and
named values (``values``) are documentation: they do not change what a master
exchanges with the FMU, so they do not change the GUID. The same table and variant
always give the same GUID.
"""
from __future__ import annotations

import hashlib
import importlib.util
import itertools
import math
import os
import re
import sys
import tomllib
import uuid
from dataclasses import dataclass, field
from pathlib import Path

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
              "min", "max", "description", "feedthrough", "initial_feedthrough", "values",
              "variants"}
C_IDENTIFIER = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")
# prefixes of the identifiers model_vars.h, fmu_types.h and fmu_glue.h define: a
# named-value constant may not start with one
RESERVED_PREFIXES = ("VR_", "DIM_", "MODEL_", "FMU_", "VT_", "CAUS_", "VAR_", "ST_", "LOG_", "RNG_")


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
    feedthrough: list[str] = field(default_factory=list)         # at communication points
    initial_feedthrough: list[str] | None = None                # in initialization mode (None: feedthrough)
    first_vr: int = 0
    values: dict[str, int] = field(default_factory=dict)  # an Integer's named values, {name: value} by value
    element_feedthrough: list[list[str]] | None = None    # per element, scalar input names (a variant's table)

    @property
    def count(self) -> int:
        return math.prod(self.dims) if self.dims else 1

    @property
    def c_name(self) -> str:
        return self.name.replace(".", "_")

    def value_constant(self, value_name: str) -> str:
        """The C constant of one named value: variable mode, value pd -> MODE_PD."""
        return f"{self.c_name}_{value_name}".upper()

    @property
    def full_description(self) -> str:
        """The description, followed by the named values if there are any."""
        if not self.values:
            return self.description
        named = ", ".join(f"{value} = {name}" for name, value in self.values.items())
        return f"{self.description} [named values: {named}]" if self.description else f"[named values: {named}]"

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
        return self.causality in ("parameter", "input", "local")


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
    sampled: bool = False
    fmu_state: bool = True         # canGetAndSetFMUstate and canSerializeFMUstate
    common_sources: bool = True    # the FMU's sources include fmus/common's C files
    guid_extra: str = ""           # more of the interface to hash (a generated FMU's wiring)

    def dependencies(self, output: Variable, initial: bool = False) -> list[list[int]]:
        """Per scalar element of `output`, the value references of the inputs it depends
        on directly (in initialization mode if `initial`), sorted."""
        if output.element_feedthrough is not None:
            vr_of = {sname: vr for vr, _, _, sname in self.scalars()}
            return [sorted(vr_of[name] for name in names) for names in output.element_feedthrough]
        entries = output.feedthrough if not initial or output.initial_feedthrough is None \
            else output.initial_feedthrough
        by_name = {v.name: v for v in self.variables}
        deps = [set() for _ in range(output.count)]
        for entry in entries:
            name, same = _dependency_entry(entry)
            var = by_name[name]
            for k in range(output.count):
                deps[k].update([var.first_vr + k] if same else range(var.first_vr, var.first_vr + var.count))
        return [sorted(d) for d in deps]

    def scalars(self):
        """(vr, variable, element index, structured name) for every scalar, by vr."""
        for var in self.variables:
            for k, sname in enumerate(var.scalar_names()):
                yield var.first_vr + k, var, k, sname

    @property
    def guid(self) -> str:
        """Deterministic: a hash of the exchanged interface (see the module docstring)."""
        digest = hashlib.sha256(self._interface_text().encode()).hexdigest()
        return "{" + str(uuid.UUID(digest[:32])) + "}"

    def _interface_text(self) -> str:
        return repr([(v.name, v.type, v.dims, v.causality, v.variability, v.unit, v.start,
                      v.min, v.max) for v in self.variables]) + self.variant + self.version + self.guid_extra


def _fail(table: Path, where: str, why: str) -> None:
    raise TableError(f"{table}: {where}: {why}")


def read_table(table_path: str | os.PathLike) -> dict:
    """The raw TOML of a variable table (variants and their settings, e.g. ``urdf``)."""
    table_path = Path(table_path).resolve()
    with open(table_path, "rb") as f:
        try:
            return tomllib.load(f)
        except tomllib.TOMLDecodeError as e:
            raise TableError(f"{table_path}: not valid TOML: {e}") from e


def variant_names(table_path: str | os.PathLike) -> list[str]:
    return list(read_table(table_path).get("variants", {}))


def load_model(table_path: str | os.PathLike, variant: str) -> Model:
    """Read a variable table and resolve it for one variant."""
    table_path = Path(table_path).resolve()
    table = read_table(table_path)
    fmu = table.get("fmu") or _fail(table_path, "[fmu]", "missing section")
    variants = table.get("variants", {})
    if variant not in variants:
        _fail(table_path, "[variants]", f"no variant {variant!r} (have {sorted(variants)})")
    vcfg = variants[variant]
    dims = dict(vcfg.get("dims", {}))
    starts = dict(vcfg.get("start", {}))
    fmu_dir = table_path.parent
    hook = vcfg.get("start_hook", fmu.get("start_hook"))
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
        if not _in_variant(table_path, f"var[{i}] ({raw.get('name', '?')})", raw, variants, variant):
            continue
        var = _load_variable(table_path, f"var[{i}] ({raw.get('name', '?')})", raw, dims, starts, variant, vr)
        if var.name in seen:
            _fail(table_path, f"var[{i}] ({var.name})", "duplicate name")
        seen.add(var.name)
        variables.append(var)
        vr += var.count
    extra = set(starts) - seen
    if extra:
        _fail(table_path, f"variants.{variant}.start", f"start values for unknown variables {sorted(extra)}")
    by_name = {v.name: v for v in variables}
    elsewhere = {raw.get("name") for raw in table.get("var", [])} - set(by_name)  # other variants' only
    for v in variables:
        for key in ("feedthrough", "initial_feedthrough"):
            entries = getattr(v, key)
            if entries is not None:
                entries[:] = [e for e in entries if _dependency_entry(e)[0] not in elsewhere]
            for entry in entries or []:
                name, same = _dependency_entry(entry)
                dep = by_name.get(name)
                if dep is None:
                    _fail(table_path, f"var {v.name}", f"{key} names unknown variable {name!r}")
                if v.causality != "output" or dep.causality != "input":
                    _fail(table_path, f"var {v.name}", f"{key}: an output depends on inputs ({name} is a "
                          f"{dep.causality}, {v.name} an {v.causality})")
                if same and dep.count != v.count:
                    _fail(table_path, f"var {v.name}", f"{key}: {entry!r} pairs elements, but {name} has "
                          f"{dep.count} and {v.name} {v.count}")
    _element_feedthrough(table_path, variant, vcfg.get("feedthrough", {}), by_name)
    _check_value_constants(table_path, variables, dims)
    internal_step = fmu.get("internal_step")
    if internal_step not in seen:
        _fail(table_path, "[fmu] internal_step", f"no variable {internal_step!r}")
    nonfinite = fmu.get("nonfinite_inputs", "error")
    if nonfinite not in ("error", "discard"):
        _fail(table_path, "[fmu] nonfinite_inputs", f"{nonfinite!r} is not 'error' or 'discard'")
    sampled = fmu.get("sampled", False)
    if not isinstance(sampled, bool):
        _fail(table_path, "[fmu] sampled", f"{sampled!r} is not true or false")
    doc_path = fmu_dir / fmu.get("doc", "doc.html")
    return Model(table_path=table_path, fmu_dir=fmu_dir, name=fmu["name"], variant=variant,
                 description=vcfg.get("description", fmu.get("description", "")),
                 version=fmu.get("version", "0.1.0"), dims=dims,
                 sources=list(vcfg.get("sources", fmu.get("sources", []))),
                 default_experiment=dict(fmu.get("default_experiment", {})),
                 variables=variables, internal_step=internal_step, nonfinite_inputs=nonfinite, sampled=sampled,
                 doc_fragment=doc_path.read_text() if doc_path.exists() else "")


def _element_feedthrough(table_path: Path, variant: str, table, by_name: dict) -> None:
    """A variant's per-element dependencies: {output: [[scalar input names] per element]}."""
    where = f"variants.{variant}.feedthrough"
    if not isinstance(table, dict):
        _fail(table_path, where, "must be a table of output = [[input names] per element]")
    inputs = {sname for v in by_name.values() if v.causality == "input" for sname in v.scalar_names()}
    for name, per_element in table.items():
        var = by_name.get(name)
        if var is None or var.causality != "output":
            _fail(table_path, f"{where}.{name}", "is not an output of this variant")
        if not isinstance(per_element, list) or len(per_element) != var.count or \
                not all(isinstance(e, list) for e in per_element):
            _fail(table_path, f"{where}.{name}", f"needs one list of input names per element ({var.count})")
        for names in per_element:
            for n in names:
                if n not in inputs:
                    _fail(table_path, f"{where}.{name}", f"{n!r} is not a scalar input of this variant")
        var.element_feedthrough = [list(e) for e in per_element]


def _in_variant(table_path: Path, where: str, raw: dict, variants: dict, variant: str) -> bool:
    """Whether a variable belongs to `variant` (its ``variants`` list, or every variant)."""
    names = raw.get("variants")
    if names is None:
        return True
    if not isinstance(names, list) or not names or not all(isinstance(n, str) for n in names):
        _fail(table_path, f"{where}: variants", "must be a non-empty list of variant names")
    unknown = sorted(set(names) - set(variants))
    if unknown:
        _fail(table_path, f"{where}: variants", f"no variant {unknown[0]!r} (have {sorted(variants)})")
    return variant in names


def _load_variable(table_path: Path, where: str, raw: dict, dims: dict, starts: dict,
                   variant: str, vr: int) -> Variable:
    unknown = set(raw) - KNOWN_KEYS
    if unknown:
        _fail(table_path, where, f"unknown keys {sorted(unknown)}")
    name = raw.get("name") or _fail(table_path, where, "missing name")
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
                   feedthrough=list(raw.get("feedthrough", [])), first_vr=vr,
                   initial_feedthrough=list(raw["initial_feedthrough"]) if "initial_feedthrough" in raw else None)
    if "values" in raw:
        var.values = _load_values(table_path, where, var, raw["values"])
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
            if var.values and value not in var.values.values():
                _fail(table_path, where, f"start value {value!r} is none of the named values "
                      f"{sorted(var.values.values())}")
        if vtype == "String" and (var.count != 1 or len(str(flat[0]).encode()) >= STRING_CAPACITY):
            _fail(table_path, where, f"strings are scalars of < {STRING_CAPACITY} bytes")
        var.start = flat
    elif "start" in raw:
        _fail(table_path, where, "outputs are calculated and take no start value")
    return var


def _load_values(table_path: Path, where: str, var: Variable, values) -> dict[str, int]:
    """Validate an Integer's named values: {name: value}, returned sorted by value."""
    where = f"{where}: values"
    if var.type != "Integer":
        _fail(table_path, where, f"only Integer variables take named values, not {var.type}")
    if not isinstance(values, dict) or not values:
        _fail(table_path, where, "must be a non-empty table of name = integer")
    by_value: dict[int, str] = {}
    upper: dict[str, str] = {}
    for vname, value in values.items():
        if not C_IDENTIFIER.match(vname):
            _fail(table_path, where, f"name {vname!r} is not a C identifier")
        if vname.upper() in upper:
            _fail(table_path, where, f"names {upper[vname.upper()]!r} and {vname!r} give the same constant")
        upper[vname.upper()] = vname
        if isinstance(value, bool) or not isinstance(value, int):
            _fail(table_path, where, f"{vname} = {value!r} is not an integer")
        if value in by_value:
            _fail(table_path, where, f"{vname} and {by_value[value]} both have the value {value}")
        by_value[value] = vname
        if (var.min is not None and value < var.min) or (var.max is not None and value > var.max):
            _fail(table_path, where, f"{vname} = {value} outside [{var.min}, {var.max}]")
    return {by_value[v]: v for v in sorted(by_value)}


def _check_value_constants(table_path: Path, variables: list[Variable], dims: dict) -> None:
    """The C constants of the named values are unique and clash with nothing in model_vars.h."""
    taken = {f"VR_{v.c_name}" for v in variables} | {f"DIM_{k}" for k in dims}
    owner: dict[str, str] = {}
    for v in variables:
        for vname in v.values:
            const = v.value_constant(vname)
            where = f"var {v.name}: values: {vname}"
            if const.startswith(RESERVED_PREFIXES) or const in taken:
                _fail(table_path, where, f"constant {const} clashes with the generated header's names")
            if const in owner:
                _fail(table_path, where, f"constant {const} is also {owner[const]}'s")
            owner[const] = f"{v.name}.{vname}"


def _dependency_entry(entry: str) -> tuple[str, bool]:
    """``"tau"`` -> ("tau", False), every element; ``"tau[i]"`` -> ("tau", True), the same element."""
    return (entry[:-3], True) if entry.endswith("[i]") else (entry, False)


def _flatten(value) -> list:
    if isinstance(value, (list, tuple)):
        return [x for item in value for x in _flatten(item)]
    if isinstance(value, bool):
        return [int(value)]
    return [value]
