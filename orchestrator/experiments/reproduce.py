"""``exo-cosim reproduce``: paper A's EX1-EX4 for the three groups, beside the paper's
Tables III and IV, plus the sensitivity variants that decide the shape of the results.

Every variant runs in every regime (``regimes``: nominal, and paper A's own regime
calibrated on EX1). Writes into the output folder: ``metrics.json``
(``{"EX1": {"group1": {...}}}``, the nominal baseline), the same for every other regime in
``<regime>_regime/``, ``sensitivity.json`` (regime -> variant -> table), ``report.md`` with
the tables and figures, one run folder per experiment of group 1 and regime (results,
metadata, figure), and the summary figures."""
from __future__ import annotations

from pathlib import Path

from tqdm import tqdm

from ..cosim import atomic_path, load, write_json
from . import experiment
from .experiment import Variant, paper_data, subjects_of
from .figures import bar_figure
from .regimes import NOMINAL, Regime, all_regimes
from .report import EXPERIMENTS, PAPER_TABLE_III, report

GROUPS = (1, 2, 3)
VARIANTS = Variant.all(paper_data("paper_a"))


def run_table(variant, regime: Regime = NOMINAL, *, progress: bool, out_dir: Path | None = None) -> dict:
    """{EX: {groupN: {metric: mean over arms, ..., "arms": {role: {...}}}}} of one variant
    in one regime; with `out_dir`, group 1's runs are written to ``out_dir/runs/EX``."""
    table = {}
    jobs = [(ex, g) for ex in EXPERIMENTS for g in GROUPS]
    for ex, g in tqdm(jobs, desc=f"reproduce [{regime.name}: {variant.name}]", unit="run", disable=not progress,
                      leave=False):
        scenario = load(ex).with_overrides({"subjects.group": g})
        run_dir = out_dir / "runs" / ex if (out_dir is not None and g == 1) else None
        result = experiment.run(scenario, out_dir=run_dir, progress=False, variant=variant, regime=regime)
        entry = dict(result.metrics["mean"])
        entry["arms"] = result.metrics["arms"]
        entry["subjects"] = subjects_of(result)
        table.setdefault(ex, {})[f"group{g}"] = entry
    return table


def regime_dir(out_dir: Path, regime: Regime) -> Path:
    """Where a regime's files go: the nominal one at the top (as before regimes existed)."""
    return out_dir if regime.name == NOMINAL.name else out_dir / f"{regime.name}_regime"


def reproduce(out_dir: Path, *, progress: bool = True, variants: list | None = None,
              regimes: list | None = None) -> dict:
    """Run every variant in every regime; write metrics.json (the nominal baseline),
    ``<regime>_regime/metrics.json`` for the others, sensitivity.json, report.md and the
    figures. Returns the tables, regime name -> variant name -> table."""
    out_dir = Path(out_dir)
    variants = VARIANTS if variants is None else variants
    regimes = all_regimes() if regimes is None else regimes
    tables: dict[str, dict] = {}
    jobs = [(r, v) for r in regimes for v in variants]
    for regime, variant in tqdm(jobs, desc="regimes x variants", unit="table", disable=not progress or len(jobs) == 1):
        folder = regime_dir(out_dir, regime) if variant.name == "baseline" else None
        tables.setdefault(regime.name, {})[variant.name] = run_table(variant, regime, progress=progress,
                                                                     out_dir=folder)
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
