"""``exo-cosim reproduce``: paper A's EX1-EX4 for the three groups, beside the paper's
Tables III and IV, plus the sensitivity variants that decide the shape of the results.

Every variant runs in every regime (``regimes``: nominal, and paper A's own regime
calibrated on EX1). Writes into the output folder: ``metrics.json``
(``{"EX1": {"group1": {...}}}``, the nominal baseline), the same for every other regime in
``<regime>_regime/``, ``sensitivity.json`` (regime -> variant -> table), ``report.md`` with
the tables and figures, one run folder per experiment of group 1 and regime (results,
metadata, figure), and the summary figures."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ..cosim import atomic_path, load, start_values, write_json
from ..cosim import save
from . import experiment
from .experiment import Variant, paper_data, subjects_of, tables_of
from .figures import bar_figure
from .regimes import NOMINAL, Regime, all_regimes
from .report import EXPERIMENTS, PAPER_TABLE_III, report
from .subjects import subject_groups

VARIANTS = Variant.all(paper_data("paper_a"))


# ---------------------------------------------------------------------- runs, as Dask tasks
@dataclass(frozen=True)
class Job:
    """One run of a table: an experiment and group under a variant in a regime; `keep`
    returns its whole result (group 1's runs are written out)."""
    experiment: str
    group: int
    variant: Variant
    regime: Regime
    keep: bool = False


def run_job(job: Job):
    """A task on a worker: the run's table entry, and its result if kept."""
    scenario = load(job.experiment).with_overrides({"subjects.group": job.group})
    result = experiment.run(scenario, progress=False, variant=job.variant, regime=job.regime)
    entry = dict(result.metrics["mean"])
    entry["arms"] = result.metrics["arms"]
    entry["subjects"] = subjects_of(result)
    for name in ("K_s", "r", "r_safe"):  # what the report names the variants and regions by
        entry[name] = controller_parameter(result.scenario, name)
    return entry, (result if job.keep else None)


def controller_parameter(scenario, name: str):
    """The value of a controller parameter the run's arms ran with (the scenario's after
    the regime and variant, else the FMU's default), so that the report names a variant
    by what it set; refused if the arms' controllers differ."""
    values = []
    for arm in tables_of(scenario).arms.values():
        inst = scenario.instances[arm["controller"]]
        values.append(inst.parameters[name] if name in inst.parameters else start_values(inst.fmu, name))
    if not values:
        raise ValueError(f"{scenario.source}: no [arms] table names a controller whose {name} the report could give")
    if any(v != values[0] for v in values):
        raise ValueError(f"the arms' controllers run with different {name}: {values}")
    return values[0]


def run_tables(tables: list, *, progress: bool, cluster=None, workers: int | None = None,
               scheduler: str | None = None) -> list[dict]:
    """The tables of (variant, regime, run folder or None) triples, every run a task on
    one Dask cluster (``orchestrator.sweep.engine``: a local one, one worker per core,
    unless `cluster` or `scheduler` is given); a table as ``run_table`` gives it."""
    from ..sweep.engine import Cluster
    jobs, places = [], []
    for t, (variant, regime, out_dir) in enumerate(tables):
        for ex in EXPERIMENTS:
            for g in subject_groups():
                keep = out_dir is not None and g == 1
                jobs.append(Job(ex, g, variant, regime, keep))
                places.append((t, ex, g, Path(out_dir) / "runs" / ex if keep else None))
    entries = [None] * len(jobs)
    with cluster or Cluster(workers=workers, scheduler=scheduler) as cluster:
        for i, outcome in cluster.runs(run_job, jobs, desc="reproduce", progress=progress, errors="raise"):
            entries[i], result = outcome
            if result is not None:
                save(result, places[i][3])
    out = [{} for _ in tables]
    for (t, ex, g, _), entry in zip(places, entries):  # in job order, as the runs were done one by one before
        out[t].setdefault(ex, {})[f"group{g}"] = entry
    return out


def run_table(variant, regime: Regime = NOMINAL, *, progress: bool, out_dir: Path | None = None) -> dict:
    """{EX: {groupN: {metric: mean over arms, ..., "arms": {role: {...}}}}} of one variant
    in one regime; with `out_dir`, group 1's runs are written to ``out_dir/runs/EX``."""
    return run_tables([(variant, regime, out_dir)], progress=progress)[0]


def regime_dir(out_dir: Path, regime: Regime) -> Path:
    """Where a regime's files go: the nominal one at the top (as before regimes existed)."""
    return out_dir if regime.name == NOMINAL.name else out_dir / f"{regime.name}_regime"


def reproduce(out_dir: Path, *, progress: bool = True, variants: list | None = None,
              regimes: list | None = None, workers: int | None = None, scheduler: str | None = None) -> dict:
    """Run every variant in every regime; write metrics.json (the nominal baseline),
    ``<regime>_regime/metrics.json`` for the others, sensitivity.json, report.md and the
    figures. Returns the tables, regime name -> variant name -> table. The runs are Dask
    tasks on a local cluster with one worker per core (`workers` to choose), or on an
    existing cluster (`scheduler`); their results do not depend on where they ran."""
    out_dir = Path(out_dir)
    variants = VARIANTS if variants is None else variants
    regimes = all_regimes() if regimes is None else regimes
    tables: dict[str, dict] = {}
    pairs = [(r, v) for r in regimes for v in variants]
    done = run_tables([(v, r, regime_dir(out_dir, r) if v.name == "baseline" else None) for r, v in pairs],
                      progress=progress, workers=workers, scheduler=scheduler)
    for (regime, variant), table in zip(pairs, done):
        tables.setdefault(regime.name, {})[variant.name] = table
    for regime in regimes:
        base, folder = tables[regime.name]["baseline"], regime_dir(out_dir, regime)
        write_json(folder / "metrics.json", base)
        bar_figure(folder / "tracking_error.png", _scaled(base, "L2_e", 1e3), "L2_e",
                   "L2[e] against the target [mm]", f"Tracking error per experiment and group ({regime.name} regime)",
                   {k: v[0] for k, v in PAPER_TABLE_III.items()})
        bar_figure(folder / "control_effort.png", base, "L2_tau", "L2[tau] [N.m]",
                   f"Control effort ({regime.name} regime)", {k: v[1] for k, v in PAPER_TABLE_III.items()})
    write_json(out_dir / "sensitivity.json", {r: {k: v for k, v in t.items() if k != "baseline"}
                                              for r, t in tables.items()})
    with atomic_path(out_dir / "report.md") as tmp:
        tmp.write_text(report(tables, variants, regimes))
    return tables


def _scaled(table, key, factor):
    return {ex: {g: {key: v[key] * factor} for g, v in groups.items()} for ex, groups in table.items()}
