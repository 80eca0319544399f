"""``exo-cosim reproduce``: paper A's EX1-EX4 for the three groups, beside the paper's
Tables III and IV, plus the sensitivity variants that decide the shape of the results.

Writes into the output folder: ``metrics.json`` (``{"EX1": {"group1": {...}}}``),
``report.md`` with the tables and figures, one run folder per experiment of group 1
(results, metadata, figure), and the summary figures."""
from __future__ import annotations

from pathlib import Path

from tqdm import tqdm

from ..cosim import atomic_path, load, write_json
from . import experiment
from .experiment import Variant, paper_data, subjects_of
from .figures import bar_figure
from .report import EXPERIMENTS, PAPER_TABLE_III, report

GROUPS = (1, 2, 3)
VARIANTS = Variant.all(paper_data("paper_a"))


def run_table(variant, *, progress: bool, out_dir: Path | None = None) -> dict:
    """{EX: {groupN: {metric: mean over arms, ..., "arms": {role: {...}}}}}."""
    table = {}
    jobs = [(ex, g) for ex in EXPERIMENTS for g in GROUPS]
    for ex, g in tqdm(jobs, desc=f"reproduce [{variant.name}]", unit="run", disable=not progress, leave=False):
        scenario = load(ex).with_overrides({"subjects.group": g})
        run_dir = out_dir / "runs" / ex if (out_dir is not None and g == 1) else None
        result = experiment.run(scenario, out_dir=run_dir, progress=False, variant=variant)
        entry = dict(result.metrics["mean"])
        entry["arms"] = result.metrics["arms"]
        entry["subjects"] = subjects_of(result)
        table.setdefault(ex, {})[f"group{g}"] = entry
    return table


def reproduce(out_dir: Path, *, progress: bool = True, variants: list | None = None) -> dict:
    """Run everything and write metrics.json, report.md and the figures. Returns the tables."""
    out_dir = Path(out_dir)
    variants = VARIANTS if variants is None else variants
    tables = {}
    for variant in tqdm(variants, desc="variants", unit="variant", disable=not progress or len(variants) == 1):
        tables[variant.name] = run_table(variant, progress=progress,
                                         out_dir=out_dir if variant.name == "baseline" else None)
    base = tables["baseline"]
    write_json(out_dir / "metrics.json", base)
    write_json(out_dir / "sensitivity.json", {k: v for k, v in tables.items() if k != "baseline"})
    bar_figure(out_dir / "tracking_error.png", _scaled(base, "L2_e", 1e3), "L2_e", "L2[e] against the target [mm]",
               "Tracking error per experiment and group", {k: v[0] for k, v in PAPER_TABLE_III.items()})
    bar_figure(out_dir / "control_effort.png", base, "L2_tau", "L2[tau] [N.m]", "Control effort",
               {k: v[1] for k, v in PAPER_TABLE_III.items()})
    with atomic_path(out_dir / "report.md") as tmp:
        tmp.write_text(report(tables, variants))
    return tables


def _scaled(table, key, factor):
    return {ex: {g: {key: v[key] * factor} for g, v in groups.items()} for ex, groups in table.items()}


