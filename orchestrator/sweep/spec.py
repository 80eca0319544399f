"""Sweep files: a base scenario, its axes, Monte Carlo draws and replicates, expanded
into a run matrix that is validated whole before anything runs.

Schema (every key is checked; an unknown key is an error)::

    [sweep]         name (default: the file's stem), description, scenario (a scenario
                    file or name, or a list of them: then "scenario" is the first axis),
                    regime ("nominal" | "paper": the runs' context, ``run_context``, which
                    paper A's extension reads; orchestrator.experiments.regimes),
                    design_gains (true: a subject whose mass, strength or visual delay
                    the sweep sets gets its own LQR gains, ``gains``), record (false |
                    true | [run indices]: write those runs' traces)
    [set]           PATH = value for every run (PATH as for ``exo-cosim run --set``)
    [[axes]]        name, values = [...], and what each value sets: path = PATH (the
                    value itself), zip.PATH = [one value per axis value], or
                    linear.PATH = [base, slope] | {base, slope, round} (base + slope *
                    value, elementwise for list bases; round: to a multiple of it).
                    Axes combine as a product, in file order (the last varies fastest)
    [monte_carlo]   samples, seed, sorted = [draw names] (sorted ascending in every
                    sample: exchangeable subjects, the first named gets the smallest)
    [monte_carlo.draws.NAME]  distribution = "uniform" (lo, hi) | "normal" (mean, sd)
                    | "lognormal" (median, sigma: of log x), truncated to [lo, hi] when
                    given; round; and path = PATH or linear.PATH as for an axis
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
resolved (the regime, through the extensions' ``configure``, then [set], axes, draws,
seeds, then the designed gains, from the extensions' ``preview``) and checked
by the engine as ``exo-cosim run`` would check it, on the FMUs' declared ports, without
instantiating or stepping anything. A figure's metric must be one the runs will record:
each active extension evaluates a stand-in trace of zeros shaped as the run's recorded
signals, and the names it returns are the table's metric columns. Any error is a
``ScenarioError`` naming this file and the field that caused it.
"""
from __future__ import annotations

import copy
import difflib
import fnmatch
import hashlib
import itertools
import json
import math
import re
import warnings
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from ..cosim import (Preparation, RunContext, Scenario, ScenarioError, Table, Trace, active_extensions, check_scenario,
                     configure, declared_ports, fmu_guid, git_revision, load, load_toml, preview, record_list,
                     scenario_path, split_port_ref, start_values)
from ..cosim import expand as port_names
from . import gains
from .table import flatten

REGIMES = ("nominal", "paper")
DISTRIBUTIONS = {"uniform": ("lo", "hi"), "normal": ("mean", "sd"), "lognormal": ("median", "sigma")}
COLUMNS = ("run", "key", "scenario", "sample", "replicate", "seed", "status", "error", "duration", "worker", "finished")
METRIC_ROOTS = ("mean", "arms")
HUMAN_FMU = "human_hand"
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
            return [_rounded(b + s * x, step) for b, s in zip(base, slope)]
        return _rounded(base + slope * x, step)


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
        return np.array([_rounded(float(v), self.round) for v in x])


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


@dataclass(frozen=True)
class RunSpec:
    """One run of the matrix, resolved."""
    index: int
    key: str
    scenario: str                       # the scenario's name
    labels: dict                        # axis and draw name -> value, sample, replicate
    raw: dict = field(repr=False)       # the resolved scenario table (what the key hashes)
    source: Path = field(repr=False)    # the scenario file (on the client)
    regime: str = "nominal"
    record: bool = False
    guids: dict = field(repr=False, default_factory=dict)


@dataclass
class Plan:
    spec: Spec
    runs: list[RunSpec]
    revision: str
    fmus: dict                          # FMU name -> {"path", "guid", "sha256"}
    metrics: tuple[str, ...] | None = None  # the metric columns the runs will have; None: unknown until they ran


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
    regime = head.string("regime", default="nominal", choices=REGIMES)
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
        _check_path(fixed_table, p)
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


def _check_path(table: Table, text: str, key: str | None = None) -> None:
    """A PATH's shape (its targets are checked on the scenario); `key` is the field that
    holds it, when the path is not the key itself."""
    parts = text.split(".")
    if not text or not all(parts):
        raise table.error(key or text, f"{text!r} is not a dotted path such as instances.ctrl_a.parameters.r")
    fixed = [p for i, p in enumerate(parts) if not (i == 1 and parts[0] == "instances")]
    if any(c in p for p in fixed for c in "*?["):
        raise table.error(key or text, f"{text!r}: only the instance name of a path (instances.NAME...) may be a glob")


def _name(table: Table, key: str, name: str, seen: set) -> str:
    if not _NAME.match(name) or name in COLUMNS or name in METRIC_ROOTS:
        raise table.error(key, f"{name!r} must be an identifier and not one of the table's own columns "
                          f"({', '.join(COLUMNS + METRIC_ROOTS)})")
    if name in seen:
        raise table.error(key, f"the name {name!r} is taken by another axis or draw")
    seen.add(name)
    return name


def _axis(t: Table, seen: set) -> Axis:
    t.only("name", "values", "path", "zip", "linear")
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
        raise t.error("values", "the axis sets nothing: give path, zip or linear")
    return Axis(name, tuple(values), setters, t.where)


def _setters(t: Table, count: int | None, *, numeric: bool) -> tuple[Setter, ...]:
    out = []
    if "path" in t:
        p = t.string("path", nonempty=True)
        _check_path(t, p, "path")
        out.append(Setter(p, t.field("path"), "value"))
    if "zip" in t:
        z = t.table("zip")
        if count is None:
            raise t.error("zip", "a draw sets its paths with path or linear")
        for p, vals in z.value.items():
            _check_path(z, p)
            if not (isinstance(vals, list) and len(vals) == count):
                raise z.error(p, f"must be a list of {count} values (one per axis value), got {vals!r}")
            out.append(Setter(p, z.field(p), "zip", tuple(vals)))
    if "linear" in t:
        lin = t.table("linear")
        if not numeric:
            raise t.error("linear", "needs numeric values")
        for p, spec in lin.value.items():
            _check_path(lin, p)
            out.append(Setter(p, lin.field(p), "linear", _linear(lin, p, spec)))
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


def _draw(t: Table, name: str, seen: set) -> Draw:
    if not _NAME.match(name) or name in COLUMNS or name in METRIC_ROOTS or name in seen:
        raise ScenarioError(t.source, t.where, f"the draw name {name!r} must be a new identifier, not one of "
                            f"{', '.join(COLUMNS + METRIC_ROOTS)} or another axis or draw")
    seen.add(name)
    dist = t.string("distribution", choices=tuple(DISTRIBUTIONS))
    own = DISTRIBUTIONS[dist]
    t.only("distribution", *own, *(k for k in ("lo", "hi") if k not in own), "round", "path", "linear")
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
        raise t.error("path", "the draw sets nothing: give path or linear")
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
        _check_path(t, p)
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


# ---------------------------------------------------------------------- paths
def concrete_paths(text: str, scenario: Scenario, source: Path, where: str) -> list[tuple[str, ...]]:
    """The scenario-table key tuples a sweep PATH stands for in `scenario`."""
    parts = text.split(".")
    if parts[0] != "instances" or len(parts) < 3:
        return [tuple(parts)]
    names = [n for n in scenario.instances if fnmatch.fnmatchcase(n, parts[1])]
    if not names:
        raise ScenarioError(source, where, f"no instance of {scenario.name} matches {parts[1]!r} "
                            f"(instances: {', '.join(scenario.instances)})")
    rest = parts[2:]
    if rest[0] == "parameters" and len(rest) > 1:
        rest = ["parameters", ".".join(rest[1:])]
    return [("instances", n, *rest) for n in names]


def _rounded(x: float, step: float | None) -> float:
    if step is None:
        return float(x)
    return float(f"{round(x / step) * step:.12g}")


# ---------------------------------------------------------------------- expansion
class _Fmus:
    """Per FMU file: its declared ports and GUID (``declared_ports``, nothing
    instantiated) and hash, read once."""

    def __init__(self):
        self._info: dict[Path, tuple[dict, str, str]] = {}

    def info(self, path: Path) -> tuple[dict, str, str]:
        if path not in self._info:
            self._info[path] = (declared_ports(path), fmu_guid(path), hashlib.sha256(path.read_bytes()).hexdigest())
        return self._info[path]

    def catalogue(self) -> dict:
        return {p.stem: {"path": str(p), "guid": g, "sha256": h} for p, (_, g, h) in sorted(self._info.items())}


def canonical(obj) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), ensure_ascii=True, allow_nan=False)


def run_key(raw: dict, regime: str, guids: dict, revision: str, profiles: dict | None = None) -> str:
    """The run's identity: its resolved scenario table (with the extensions' prepared
    parameters when they are known before the run), regime, FMU GUIDs and revision."""
    payload = canonical({"scenario": raw, "regime": regime, "fmus": guids, "revision": revision,
                         "subjects": profiles})
    return hashlib.sha256(payload.encode()).hexdigest()[:24]


def expand(spec: Spec, *, revision: str | None = None) -> Plan:
    """Every run of the matrix, resolved and validated (module docstring)."""
    revision = git_revision() if revision is None else revision
    fmus = _Fmus()
    context = run_context(spec.regime)
    draws = _draw_table(spec)
    bases = []
    for path in spec.scenarios:
        try:
            base = load(path)
        except ScenarioError as e:
            raise ScenarioError(spec.source, "sweep.scenario", str(e)) from None
        bases.append(configure(base, context))
    _check_bounds(spec, bases[0])
    record = spec.record
    runs, seen, metrics, previews = [], {}, _Metrics(fmus), _Previews(context)
    grid = [range(len(a.values)) for a in spec.axes]
    samples = range(spec.samples) if spec.samples else [None]
    reps = range(spec.replicates) if spec.replicates else [None]
    index = 0
    for base in bases:
        for point in itertools.product(*grid):
            for sample in samples:
                for rep in reps:
                    labels, overrides = _run_values(spec, base, point, sample, rep, draws)
                    scenario = _resolve(spec, base, overrides, labels, index)
                    prepared = previews.get(scenario)
                    scenario = _designed(spec, scenario, overrides, labels, index, prepared)
                    guids = {n: fmus.info(i.fmu)[1] for n, i in scenario.instances.items() if i.backend == "fmu"}
                    known = None if prepared.pending else prepared.parameters
                    _validate(spec, scenario, overrides, labels, index, known)
                    metrics.add(scenario)
                    key = run_key(scenario.raw, spec.regime, guids, revision, known)
                    if key in seen:
                        raise ScenarioError(spec.source, "axes", f"runs {seen[key]} and {index} are the same run "
                                            f"({_describe(labels)}): the axes do not change it")
                    seen[key] = index
                    wanted = record is True or (isinstance(record, tuple) and index in record)
                    runs.append(RunSpec(index, key, scenario.name, labels, scenario.raw, scenario.source, spec.regime,
                                        wanted, guids))
                    index += 1
    if isinstance(record, tuple) and record and max(record) >= len(runs):
        raise ScenarioError(spec.source, "sweep.record", f"run {max(record)} does not exist (runs 0-{len(runs) - 1})")
    plan = Plan(spec, runs, revision, fmus.catalogue(), metrics.names())
    _check_figures(spec, plan.metrics)
    return plan


class _Metrics:
    """The metric columns the runs will have: what each active extension's ``evaluate``
    returns for a stand-in trace of zeros, shaped as the run's recorded signals (on the
    FMUs' declared ports), once per scenario file, extension tables and FMUs. Unknown
    (None) if an extension cannot evaluate the stand-in: then only the runs tell."""

    ROWS = 3001  # a few seconds at 1 kHz: the indices' windows (the last 2 s, after the first second) are not empty

    def __init__(self, fmus: "_Fmus"):
        self.fmus = fmus
        self._seen: set[str] = set()
        self._names: dict[str, None] = {}
        self.unknown = False

    def add(self, scenario: Scenario) -> None:
        if self.unknown:
            return
        key = canonical([str(scenario.source), scenario.step_size,
                         {n: str(i.fmu) for n, i in scenario.instances.items()},
                         {k: v for k, v in scenario.raw.items() if k not in ("scenario", "instances")}])
        if key in self._seen:
            return
        self._seen.add(key)
        try:
            columns = []
            for ref in record_list(scenario):
                name, port = split_port_ref(ref)
                columns += [f"{name}.{p}" for p in port_names(self.fmus.info(scenario.instances[name].fmu)[0], port)]
            rows = min(scenario.steps + 1, self.ROWS)
            trace = Trace(columns, np.zeros((rows, len(columns))), scenario.step_size, [], "")
            values: dict = {}
            with np.errstate(all="ignore"), warnings.catch_warnings():
                warnings.simplefilter("ignore")
                for ext in active_extensions(scenario):
                    values.update(ext.evaluate(scenario, trace))
        except Exception:  # an extension that needs a real trace: its figures are checked after the runs
            self.unknown = True
            return
        self._names.update(dict.fromkeys(flatten(values)))

    def names(self) -> tuple[str, ...] | None:
        return None if self.unknown else tuple(self._names)


def _check_figures(spec: Spec, metrics: tuple[str, ...] | None) -> None:
    if metrics is None:
        return
    for fig in spec.figures:
        if fig.metric not in metrics:
            near = difflib.get_close_matches(fig.metric, metrics, n=3)
            hint = f"did you mean {', '.join(near)}? " if near else ""
            shown = ", ".join(metrics[:6]) + (", ..." if len(metrics) > 6 else "")
            raise ScenarioError(spec.source, f"{fig.field}.metric", f"{fig.metric!r} is not a metric the runs record "
                                f"({hint}they record {len(metrics)}: {shown})")


def _draw_table(spec: Spec) -> dict[str, np.ndarray]:
    """Draw name -> one value per sample, from one seeded generator, draws in file order."""
    if not spec.samples:
        return {}
    rng = np.random.default_rng(np.random.SeedSequence(spec.mc_seed))
    table = {d.name: d.sample(rng.random(spec.samples)) for d in spec.draws}
    if spec.sorted_draws:
        block = np.sort(np.column_stack([table[n] for n in spec.sorted_draws]), axis=1)
        for j, n in enumerate(spec.sorted_draws):
            table[n] = block[:, j]
    return table


def _run_values(spec: Spec, base: Scenario, point, sample, rep, draws) -> tuple[dict, dict]:
    labels: dict = {}
    if len(spec.scenarios) > 1:
        labels["scenario"] = base.name
    overrides: dict = {}   # key tuple -> (value, field)

    def put(text, value, where):
        for keys in concrete_paths(text, base, spec.source, where):
            overrides[keys] = (copy.deepcopy(value), where)

    for p, v in spec.fixed.items():
        put(p, v, f"set.{p}")
    for axis, i in zip(spec.axes, point):
        x = axis.values[i]
        labels[axis.name] = x
        for s in axis.setters:
            put(s.path, s.value(x, i), s.field)
    if sample is not None:
        labels["sample"] = sample
        for d in spec.draws:
            x = float(draws[d.name][sample])
            labels[d.name] = x
            for s in d.setters:
                put(s.path, s.value(x), s.field)
        for p, seed in spec.sample_seeds.items():
            put(p, seed + sample, f"monte_carlo.seeds.{p}")
    if rep is not None:
        labels["replicate"] = rep
        for p, seed in spec.replicate_seeds.items():
            put(p, seed + rep, f"replicates.seeds.{p}")
    return labels, overrides


def _describe(labels: dict) -> str:
    return ", ".join(f"{k} = {v:.6g}" if isinstance(v, float) else f"{k} = {v}" for k, v in labels.items()) or "-"


def _engine_error(spec: Spec, e: ScenarioError, overrides: dict, labels: dict, index: int,
                  default_field: str) -> ScenarioError:
    """The engine's error on a resolved run, as an error of the sweep file's field that
    set the offending path."""
    where = default_field
    for keys, (_, origin) in overrides.items():
        dotted = ".".join(keys)
        if e.field == dotted or e.field.startswith(dotted + ".") or e.field.startswith(dotted + "["):
            where = origin
    return ScenarioError(spec.source, where, f"run {index} ({_describe(labels)}): {e.field}: {e.reason} "
                         f"(scenario {Path(e.source).name})")


def _resolve(spec: Spec, base: Scenario, overrides: dict, labels: dict, index: int) -> Scenario:
    try:
        return base.with_overrides({k: v for k, (v, _) in overrides.items()})
    except ScenarioError as e:
        raise _engine_error(spec, e, overrides, labels, index, "set") from None


class _Previews:
    """The extensions' preparation of a run as far as it is known before the run
    (``cosim.preview``), asked once per scenario file, extension tables and instances
    (names and FMUs): the hook's contract is that it does not read parameter values."""

    def __init__(self, context: RunContext):
        self.context = context
        self._made: dict[str, Preparation] = {}

    def get(self, scenario: Scenario) -> Preparation:
        key = canonical([str(scenario.source), {n: str(i.fmu) for n, i in scenario.instances.items()},
                         {k: v for k, v in scenario.raw.items() if k not in ("scenario", "instances")}])
        if key not in self._made:
            self._made[key] = preview(scenario, self.context)
        return copy.deepcopy(self._made[key])


def run_context(regime: str) -> RunContext:
    """What a sweep says about each of its runs to the extensions' hooks: its regime
    (``[sweep] regime``), the same when the matrix is planned and on the worker."""
    return RunContext({"regime": regime})


def _designed(spec: Spec, scenario: Scenario, overrides: dict, labels: dict, index: int,
              prepared: Preparation) -> Scenario:
    """The run with designed gains for every human whose design the sweep changes."""
    if not spec.design_gains:
        return scenario
    touched: dict[str, str] = {}
    for keys, (_, origin) in overrides.items():
        if len(keys) == 4 and keys[0] == "instances" and keys[2] == "parameters" and keys[3] in gains.DEPENDS_ON:
            inst = scenario.instances.get(keys[1])
            if inst is not None and inst.fmu.stem == HUMAN_FMU:
                touched.setdefault(keys[1], origin)
    if not touched:
        return scenario
    if prepared.pending:
        inst, origin = next(iter(touched.items()))
        raise ScenarioError(spec.source, origin, f"run {index}: sets {inst}'s subject, but {scenario.name}'s "
                            f"preparation, which the gains are designed from, is made only when it runs ("
                            f"{prepared.pending}; sort exchangeable draws with monte_carlo.sorted)")
    profiles = prepared.parameters
    designed = {}
    for name, origin in touched.items():
        inst = scenario.instances[name]
        own = inst.parameters
        if own.get("passive") or profiles.get(name, {}).get("passive"):
            continue
        for k in gains.GAINS:
            if ("instances", name, "parameters", k) in overrides:
                raise ScenarioError(spec.source, overrides[("instances", name, "parameters", k)][1],
                                    f"sets {name}.{k}, which design_gains = true designs; set design_gains = false "
                                    "to give the gains yourself")
        values = {k: start_values(inst.fmu, k) for k in gains.DEPENDS_ON}
        values.update({k: v for k, v in profiles.get(name, {}).items() if k in gains.DEPENDS_ON})
        values.update({k: v for k, v in own.items() if k in gains.DEPENDS_ON})
        try:
            K = gains.subject_gains(values)
        except ValueError as e:
            raise ScenarioError(spec.source, origin, f"run {index} ({_describe(labels)}): {name}: {e}") from None
        designed.update({("instances", name, "parameters", k): v for k, v in K.items()})
    return scenario.with_overrides(designed) if designed else scenario


def _validate(spec: Spec, scenario: Scenario, overrides: dict, labels: dict, index: int,
              parameters: dict | None) -> None:
    """The engine's checks of a run, on the declared ports (no instance, no step), with
    the prepared `parameters` when they are known before the run."""
    try:
        check_scenario(scenario, parameters)
    except ScenarioError as e:
        raise _engine_error(spec, e, overrides, labels, index, "axes") from None


def _check_bounds(spec: Spec, base: Scenario) -> None:
    """Each draw's bounds must be valid values themselves (the realized draws are
    checked with their runs; a bound outside a parameter's range is an error even if no
    draw reached it)."""
    for d in spec.draws:
        for bound in d.bounds_given:
            x = getattr(d, bound)
            overrides = {}
            for s in d.setters:
                for keys in concrete_paths(s.path, base, spec.source, s.field):
                    overrides[keys] = (s.value(_rounded(x, d.round)), f"{d.field}.{bound}")
            try:
                scenario = base.with_overrides({k: v for k, (v, _) in overrides.items()})
                check_scenario(scenario)
            except ScenarioError as e:
                raise ScenarioError(spec.source, f"{d.field}.{bound}", f"{x:g} gives {e.field}: {e.reason}") from None
