"""Sweep files, read and validated: a base scenario, its axes, Monte Carlo draws and
replicates, the ``Spec`` that ``plan`` expands into a run matrix, validated whole before
anything runs.

Schema (every key is checked; an unknown key is an error)::

    [sweep]         name (default: the file's stem), description, scenario (a scenario
                    file, TOML or an SSP archive, or a name, or a list of them: then
                    "scenario" is the first axis),
                    regime (the runs' context, ``plan.run_context``: one of the values
                    the registered extensions read, ``Extension.context_values``, the
                    first by default), design_gains (true: the parameters an extension
                    designs from others the sweep sets, ``Extension.designs``, are
                    designed for each run, e.g. a drawn human's gains; ``design``),
                    record (false | true | [run indices]: write those runs' traces)
    [set]           PATH = value for every run (PATH as for ``exo-cosim run --set``)
    [[axes]]        name, values = [...], and what each value sets: path = PATH (the
                    value itself), zip.PATH = [one value per axis value], or
                    linear.PATH = [base, slope] | {base, slope, round} (base + slope *
                    value, elementwise for list bases; round: to a multiple of it), or
                    map."instances.NAME" = MAP (an extension's named linear map of the
                    value onto those instances' parameters, ``Extension.parameter_maps``).
                    Axes combine as a product, in file order (the last varies fastest)
    [monte_carlo]   samples, seed, sorted = [draw names] (sorted ascending in every
                    sample: exchangeable subjects, the first named gets the smallest)
    [monte_carlo.draws.NAME]  distribution = "uniform" (lo, hi) | "normal" (mean, sd)
                    | "lognormal" (median, sigma: of log x), truncated to [lo, hi] when
                    given; round; and path = PATH, linear.PATH or map as for an axis
    [monte_carlo.seeds]   PATH = base: sample i sets base + i
    [replicates]    count, and [replicates.seeds] PATH = base: replicate k sets base + k
    [[figures]]     metric (a column, e.g. "mean.L2_e"), x (an axis or draw), lines (a
                    second axis: one line per value) or y (a second axis: a heat map),
                    kind = "lines" | "heatmap" | "distribution" (by = an axis), scale,
                    label, select = {axis = value} (only those runs)

A PATH is a dotted path into the scenario table (``scenario.stop_time``,
``subjects.roles``, ``instances.ctrl_a.parameters.r``). In
``instances.NAME.parameters.PARAMETER`` the parameter name may itself hold dots
(``joint.viscous``), and NAME may be a glob (``ctrl_*``: every matching instance).

The matrix is scenario x axes x Monte Carlo samples x replicates. Its size is the
product of those counts, computed from the file before anything is expanded, and a
matrix above ``MAX_RUNS`` runs, or an axis of more than ``MAX_AXIS_VALUES`` values, is
refused at once (docs/sweeps.md says why these numbers). Every run is
resolved and checked by ``plan`` (with ``checks``), as ``exo-cosim run`` would check it,
on the FMUs' declared ports, without instantiating or stepping anything; a figure's
metric must be one the runs will record. Any error is a ``ScenarioError`` naming this
file and the field that caused it.
"""
from __future__ import annotations

import copy
import math
import re
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from ..cosim import ScenarioError, Table, load_toml, registered_extensions, scenario_path
from .paths import check_path

DISTRIBUTIONS = {"uniform": ("lo", "hi"), "normal": ("mean", "sd"), "lognormal": ("median", "sigma")}
COLUMNS = ("run", "key", "scenario", "sample", "replicate", "seed", "status", "error", "duration", "worker", "finished")
_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
# The largest matrix, and the most values of one axis (docs/sweeps.md, "Limits"). On this
# machine the matrix takes ~2 ms and ~9 kB a run to expand and check (20,000 runs: ~45 s
# and ~200 MB before the first run), a table row ~3 kB in memory, and a rewrite of the
# table (once a second while runs finish) ~10 us a row: 0.2 s at 20,000 rows, 2 s at
# 10^5, when it would take the client all the time. The figures visit every row once
# per value of an axis: 1,000 values x 20,000 rows stays a few seconds.
MAX_RUNS = 20_000
MAX_AXIS_VALUES = 1_000


# ---------------------------------------------------------------------- the parsed file
@dataclass(frozen=True)
class Setter:
    """What one axis value or draw sets: a path, and the value for it."""
    path: str
    field: str              # where in the sweep file (for errors)
    kind: str               # "value" | "zip" | "linear"
    data: object = None     # zip: the values; linear: (base, slope, round)

    def value(self, x, index: int | None = None):
        if self.kind == "value":
            return x
        if self.kind == "zip":
            return copy.deepcopy(self.data[index])
        base, slope, step = self.data
        if isinstance(base, list):
            return [rounded(b + s * x, step) for b, s in zip(base, slope)]
        return rounded(base + slope * x, step)


@dataclass(frozen=True)
class Axis:
    name: str
    values: tuple
    setters: tuple[Setter, ...]
    field: str


@dataclass(frozen=True)
class Draw:
    name: str
    distribution: str
    parameters: dict
    lo: float
    hi: float
    round: float | None
    setters: tuple[Setter, ...]
    field: str
    bounds_given: tuple[str, ...] = ()

    def sample(self, u: np.ndarray) -> np.ndarray:
        """Inverse-CDF draws from uniforms `u`, truncated to [lo, hi], rounded."""
        from scipy import stats
        p = self.parameters
        dist = {"uniform": lambda: stats.uniform(p["lo"], p["hi"] - p["lo"]),
                "normal": lambda: stats.norm(p["mean"], p["sd"]),
                "lognormal": lambda: stats.lognorm(p["sigma"], scale=p["median"])}[self.distribution]()
        a, b = dist.cdf(self.lo), dist.cdf(self.hi)
        x = np.clip(dist.ppf(a + u * (b - a)), self.lo, self.hi)
        return np.array([rounded(float(v), self.round) for v in x])


@dataclass(frozen=True)
class Figure:
    metric: str
    x: str | None
    second: str | None      # lines (kind "lines") or y (kind "heatmap") or by ("distribution")
    kind: str
    scale: float
    label: str
    field: str
    select: tuple = ()      # (label, value) pairs: only these runs


@dataclass(frozen=True)
class Spec:
    source: Path
    name: str
    description: str
    scenarios: tuple[Path, ...]
    regime: str
    design_gains: bool
    record: bool | tuple[int, ...]
    fixed: dict                          # path -> value
    axes: tuple[Axis, ...]
    samples: int                         # 0: no Monte Carlo
    mc_seed: int
    draws: tuple[Draw, ...]
    sorted_draws: tuple[str, ...]
    sample_seeds: dict                   # path -> base
    replicates: int                      # 0: no replicate axis
    replicate_seeds: dict                # path -> base
    figures: tuple[Figure, ...]
    raw: dict = field(repr=False, default_factory=dict)

    @property
    def label_names(self) -> list[str]:
        """The table's label columns: the scenario (if an axis), axes, draws."""
        return (["scenario"] if len(self.scenarios) > 1 else []) + [a.name for a in self.axes] + \
            [d.name for d in self.draws]



# ---------------------------------------------------------------------- loading
def load_spec(path: str | Path) -> Spec:
    """Read and validate a sweep file (the schema is in the module docstring)."""
    path = Path(path)
    raw = load_toml(path, "a sweep file")
    top = Table(raw, path)
    top.only("sweep", "set", "axes", "monte_carlo", "replicates", "figures")
    head = top.table("sweep", required=True)
    head.only("name", "description", "scenario", "regime", "design_gains", "record")
    name = head.string("name", default=path.stem, nonempty=True)
    description = head.string("description", default="")
    scen = head.value.get("scenario")
    if isinstance(scen, str):
        names = [scen]
    elif isinstance(scen, list) and scen and all(isinstance(s, str) for s in scen):
        names = list(scen)
    else:
        raise head.error("scenario", f"must be a scenario file or name, or a non-empty list of them, got {scen!r}")
    scenarios = tuple(_scenario_path(path, n, head.field("scenario")) for n in names)
    if len(set(scenarios)) != len(scenarios):
        raise head.error("scenario", "names a scenario twice")
    regime = _context_option(head, "regime")
    design_gains = head.value.get("design_gains", True)
    if not isinstance(design_gains, bool):
        raise head.error("design_gains", f"must be true or false, got {design_gains!r}")
    record = head.value.get("record", False)
    if not (isinstance(record, bool) or (isinstance(record, list) and all(
            isinstance(i, int) and not isinstance(i, bool) and i >= 0 for i in record))):
        raise head.error("record", f"must be true, false or a list of run indices, got {record!r}")
    record = record if isinstance(record, bool) else tuple(record)

    fixed = {}
    fixed_table = top.table("set")
    for p, v in fixed_table.value.items():
        check_path(fixed_table, p)
        fixed[p] = v

    names_seen = {"scenario"} if len(scenarios) > 1 else set()
    axes = []
    axes_raw = raw.get("axes", [])
    if not isinstance(axes_raw, list):
        raise top.error("axes", "must be an array of tables ([[axes]])")
    for i, item in enumerate(axes_raw):
        axes.append(_axis(Table(item, path, f"axes[{i}]"), names_seen))

    draws, samples, mc_seed, sorted_draws, sample_seeds = [], 0, 0, (), {}
    if "monte_carlo" in top:
        mc = top.table("monte_carlo")
        mc.only("samples", "seed", "sorted", "draws", "seeds")
        samples = mc.integer("samples", lo=1, hi=MAX_RUNS)
        mc_seed = mc.integer("seed", lo=0, hi=2**63 - 1)
        table = mc.table("draws", required=True)
        if not table.value:
            raise mc.error("draws", "no draws")
        for dname in table.keys():
            draws.append(_draw(table.table(dname), dname, names_seen))
        sorted_draws = tuple(mc.strings("sorted", default=[]))
        _check_sorted(mc, sorted_draws, draws)
        sample_seeds = _seeds(mc.table("seeds"))
    replicates, replicate_seeds = 0, {}
    if "replicates" in top:
        rep = top.table("replicates")
        rep.only("count", "seeds")
        replicates = rep.integer("count", lo=1, hi=MAX_RUNS)
        replicate_seeds = _seeds(rep.table("seeds", required=True))
        if not replicate_seeds:
            raise rep.error("seeds", "no seed paths: replicates differ only by their seeds")

    _check_size(path, head, scenarios, axes, samples, replicates)
    spec = Spec(path, name, description, scenarios, regime, design_gains, record, fixed, tuple(axes), samples,
                mc_seed, tuple(draws), sorted_draws, sample_seeds, replicates, replicate_seeds, (), copy.deepcopy(raw))
    figures_raw = raw.get("figures", [])
    if not isinstance(figures_raw, list):
        raise top.error("figures", "must be an array of tables ([[figures]])")
    figures = tuple(_figure(Table(item, path, f"figures[{i}]"), spec) for i, item in enumerate(figures_raw))
    _check_conflicts(spec)
    return replace(spec, figures=figures)


def matrix_size(scenarios, axes, samples: int, replicates: int) -> int:
    """The number of runs: scenarios x the axes' values x samples x replicates."""
    return math.prod([len(scenarios), *(len(a.values) for a in axes), max(samples, 1), max(replicates, 1)])


def _check_size(path: Path, head: Table, scenarios, axes, samples: int, replicates: int) -> None:
    """Refuse a matrix above MAX_RUNS from its factors, before anything is expanded; the
    field named is the largest factor's."""
    total = matrix_size(scenarios, axes, samples, replicates)
    if total <= MAX_RUNS:
        return
    factors = [(len(scenarios), head.field("scenario"), "scenarios")]
    factors += [(len(a.values), f"{a.field}.values", f"values of {a.name}") for a in axes]
    factors += [(samples, "monte_carlo.samples", "samples")] if samples else []
    factors += [(replicates, "replicates.count", "replicates")] if replicates else []
    shown = " x ".join(f"{n:,} {what}" for n, _, what in factors if n > 1) or "1"
    largest = max(factors, key=lambda f: f[0])[1]
    raise ScenarioError(path, largest, f"the matrix would have {total:,} runs ({shown}), above the limit of "
                        f"{MAX_RUNS:,} (orchestrator.sweep.spec.MAX_RUNS, docs/sweeps.md); split it into "
                        "several sweeps")


def _scenario_path(spec_file: Path, text: str, where: str) -> Path:
    candidate = Path(text)
    if not candidate.is_absolute() and (spec_file.parent / candidate).is_file():
        return (spec_file.parent / candidate).resolve()
    found = scenario_path(text)
    if not found.is_file():
        raise ScenarioError(spec_file, where, f"scenario {text!r} not found (a file relative to the sweep file, "
                            "or a name in the scenario folder; see `exo-cosim list`)")
    return found.resolve()


def _context_option(head: Table, option: str) -> str:
    """A run-context option of every run: one of the values the registered extensions read
    (``Extension.context_values``), the first by default; "" if none reads it."""
    values = tuple(dict.fromkeys(v for ext in registered_extensions() for v in ext.context_values().get(option, ())))
    if not values:
        if option in head:
            raise head.error(option, "no registered extension reads this option of a run's context")
        return ""
    return head.string(option, default=values[0], choices=values)


def reserved_names() -> tuple[str, ...]:
    """The table's own columns and the roots of its metric columns (``Extension.metric_roots``):
    names an axis or draw may not take."""
    return tuple(dict.fromkeys([*COLUMNS, *(r for ext in registered_extensions() for r in ext.metric_roots())]))


def _name(table: Table, key: str, name: str, seen: set) -> str:
    reserved = reserved_names()
    if not _NAME.match(name) or name in reserved:
        raise table.error(key, f"{name!r} must be an identifier and not one of the table's own columns "
                          f"({', '.join(reserved)})")
    if name in seen:
        raise table.error(key, f"the name {name!r} is taken by another axis or draw")
    seen.add(name)
    return name


def _axis(t: Table, seen: set) -> Axis:
    t.only("name", "values", "path", "zip", "linear", "map")
    name = _name(t, "name", t.string("name"), seen)
    values = t.value.get("values")
    if isinstance(values, list) and len(values) > MAX_AXIS_VALUES:  # before any check that visits them
        raise t.error("values", f"{len(values):,} values, above the limit of {MAX_AXIS_VALUES:,} for one axis "
                      "(orchestrator.sweep.spec.MAX_AXIS_VALUES, docs/sweeps.md)")
    if not (isinstance(values, list) and values and all(isinstance(v, (bool, int, float, str)) for v in values)):
        raise t.error("values", f"must be a non-empty list of numbers, strings or booleans, got {values!r}")
    kinds = {type(v) if not isinstance(v, (int, float)) or isinstance(v, bool) else float for v in values}
    if len(kinds) != 1:
        raise t.error("values", f"mixes types: {values!r}")
    if any(isinstance(v, float) and not math.isfinite(v) for v in values):
        raise t.error("values", f"must be finite, got {values!r}")
    if len(set(map(repr, values))) != len(values):
        raise t.error("values", f"repeats a value: {values!r}")
    setters = _setters(t, len(values), numeric=kinds == {float})
    if not setters:
        raise t.error("values", "the axis sets nothing: give path, zip, linear or map")
    return Axis(name, tuple(values), setters, t.where)


def _setters(t: Table, count: int | None, *, numeric: bool) -> tuple[Setter, ...]:
    out = []
    if "path" in t:
        p = t.string("path", nonempty=True)
        check_path(t, p, "path")
        out.append(Setter(p, t.field("path"), "value"))
    if "zip" in t:
        z = t.table("zip")
        if count is None:
            raise t.error("zip", "a draw sets its paths with path, linear or map")
        for p, vals in z.value.items():
            check_path(z, p)
            if not (isinstance(vals, list) and len(vals) == count):
                raise z.error(p, f"must be a list of {count} values (one per axis value), got {vals!r}")
            out.append(Setter(p, z.field(p), "zip", tuple(vals)))
    if "linear" in t:
        lin = t.table("linear")
        if not numeric:
            raise t.error("linear", "needs numeric values")
        for p, spec in lin.value.items():
            check_path(lin, p)
            out.append(Setter(p, lin.field(p), "linear", _linear(lin, p, spec)))
    if "map" in t:
        if not numeric:
            raise t.error("map", "needs numeric values")
        out += _mapped(t.table("map"))
    paths = [s.path for s in out]
    if len(set(paths)) != len(paths):
        raise t.error("path", f"sets a path twice: {sorted(p for p in paths if paths.count(p) > 1)[0]}")
    return tuple(out)


def _linear(t: Table, key: str, spec) -> tuple:
    step = None
    if isinstance(spec, dict):
        inner = Table(spec, t.source, t.field(key))
        inner.only("base", "slope", "round")
        base, slope = inner.value.get("base"), inner.value.get("slope")
        step = inner.number("round", positive=True) if "round" in inner else None
    elif isinstance(spec, list) and len(spec) == 2:
        base, slope = spec
    else:
        raise t.error(key, f"must be [base, slope] or {{base, slope, round}}, got {spec!r}")

    def numbers(v):
        return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
    ok = (numbers(base) and numbers(slope)) or (
        isinstance(base, list) and isinstance(slope, list) and len(base) == len(slope) and base
        and all(map(numbers, base + slope)))
    if not ok:
        raise t.error(key, f"base and slope must be numbers, or lists of numbers of one length, got {spec!r}")
    if isinstance(base, list):
        return [float(b) for b in base], [float(s) for s in slope], step
    return float(base), float(slope), step


def _mapped(t: Table) -> list[Setter]:
    """The setters of ``map``: one linear setter per parameter of the named map, for each
    instance path (``instances.NAME``, NAME a glob)."""
    maps = {}
    for ext in registered_extensions():
        maps.update(ext.parameter_maps())
    out = []
    for prefix, name in t.value.items():
        parts = prefix.split(".")
        if len(parts) != 2 or parts[0] != "instances":
            raise t.error(prefix, f"{prefix!r} must name instances (instances.NAME, NAME may be a glob)")
        check_path(t, prefix)
        if not isinstance(name, str) or name not in maps:
            raise t.error(prefix, f"{name!r} is not a map of a registered extension (maps: "
                          f"{', '.join(maps) or 'none'})")
        out += [Setter(f"{prefix}.parameters.{parameter}", t.field(prefix), "linear",
                       (float(base), float(slope), step)) for parameter, (base, slope, step) in maps[name].items()]
    return out


def _draw(t: Table, name: str, seen: set) -> Draw:
    reserved = reserved_names()
    if not _NAME.match(name) or name in reserved or name in seen:
        raise ScenarioError(t.source, t.where, f"the draw name {name!r} must be a new identifier, not one of "
                            f"{', '.join(reserved)} or another axis or draw")
    seen.add(name)
    dist = t.string("distribution", choices=tuple(DISTRIBUTIONS))
    own = DISTRIBUTIONS[dist]
    t.only("distribution", *own, *(k for k in ("lo", "hi") if k not in own), "round", "path", "linear", "map")
    params = {k: t.number(k) for k in own}
    if dist == "uniform":
        lo, hi = params["lo"], params["hi"]
    else:
        positive = dist == "lognormal"
        lo = t.number("lo", default=0.0 if positive else -math.inf, lo=0.0 if positive else -math.inf)
        hi = t.number("hi", default=math.inf)
        scale = params["sd" if dist == "normal" else "sigma"]
        if not scale > 0:
            raise t.error("sd" if dist == "normal" else "sigma", f"must be > 0, got {scale}")
        if dist == "lognormal" and not params["median"] > 0:
            raise t.error("median", f"must be > 0, got {params['median']}")
    if not lo < hi:
        raise t.error("hi", f"must be above lo ({lo:g}), got {hi:g}")
    step = t.number("round", positive=True) if "round" in t else None
    setters = _setters(t, None, numeric=True)
    if not setters:
        raise t.error("path", "the draw sets nothing: give path, linear or map")
    return Draw(name, dist, params, lo, hi, step, setters, t.where, tuple(b for b in ("lo", "hi") if b in t))


def _check_sorted(mc: Table, names: tuple[str, ...], draws: list[Draw]) -> None:
    by_name = {d.name: d for d in draws}
    for n in names:
        if n not in by_name:
            raise mc.error("sorted", f"{n!r} is not a draw (draws: {', '.join(by_name)})")
    if names:
        first = by_name[names[0]]
        for n in names[1:]:
            d = by_name[n]
            if (d.distribution, d.parameters, d.lo, d.hi, d.round) != (first.distribution, first.parameters, first.lo,
                                                                        first.hi, first.round):
                raise mc.error("sorted", f"{n!r} and {names[0]!r} have different distributions; only exchangeable "
                               "draws can be sorted")


def _seeds(t: Table) -> dict:
    out = {}
    for p in t.keys():
        check_path(t, p)
        out[p] = t.integer(p, lo=0, hi=2**31 - 1)
    return out


def _figure(t: Table, spec: Spec) -> Figure:
    t.only("metric", "x", "lines", "y", "by", "kind", "scale", "label", "select")
    metric = t.string("metric", nonempty=True)
    names = spec.label_names
    kind = t.string("kind", default="heatmap" if "y" in t else "lines", choices=("lines", "heatmap", "distribution"))
    allowed = {"lines": ("lines",), "heatmap": ("y",), "distribution": ("by",)}[kind]
    for key in ("lines", "y", "by"):
        if key in t and key not in allowed:
            raise t.error(key, f"a {kind} figure takes {' or '.join(allowed)}, not {key}")
    x = t.string("x", default="") or None
    if kind != "distribution" and x is None:
        raise t.error("x", "missing (an axis or draw name)")
    second = next((t.string(k) for k in allowed if k in t), None)
    if kind == "heatmap" and second is None:
        raise t.error("y", "missing: a heat map needs two axes")
    for key, value in (("x", x), (allowed[0], second)):
        if value is not None and value not in names:
            raise t.error(key, f"{value!r} is not an axis or draw (known: {', '.join(names) or 'none'})")
    select = t.table("select")
    for key, value in select.value.items():
        if key not in names:
            raise select.error(key, f"is not an axis or draw (known: {', '.join(names) or 'none'})")
        if not isinstance(value, (bool, int, float, str)):
            raise select.error(key, f"must be one value of the axis, got {value!r}")
    return Figure(metric, x, second, kind, t.number("scale", default=1.0, positive=True),
                  t.string("label", default=metric), t.where, tuple(select.value.items()))


def _check_conflicts(spec: Spec) -> None:
    """A path set by two sources (set, an axis, a draw, seeds) is an error."""
    owners: dict[str, str] = {}
    sources = [(p, f"set.{p}") for p in spec.fixed]
    sources += [(s.path, s.field) for a in spec.axes for s in a.setters]
    sources += [(s.path, s.field) for d in spec.draws for s in d.setters]
    sources += [(p, f"monte_carlo.seeds.{p}") for p in spec.sample_seeds]
    sources += [(p, f"replicates.seeds.{p}") for p in spec.replicate_seeds]
    for p, where in sources:
        if p in owners:
            raise ScenarioError(spec.source, where, f"{p} is also set by {owners[p]}")
        owners[p] = where


def rounded(x: float, step: float | None) -> float:
    if step is None:
        return float(x)
    return float(f"{round(x / step) * step:.12g}")

