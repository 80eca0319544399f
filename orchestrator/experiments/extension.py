"""The papers' experiments as an extension of the engine: the ``[subjects]``,
``[arms]`` and ``[metrics]`` tables of a scenario, the subjects' profiles before a run,
the signals the metrics read, the metrics after it, and the run's figure. Registered
under the entry-point group ``exo_cosim.extensions`` as ``experiments``; every run
of such a scenario, through ``exo-cosim run``, ``reproduce`` or a plug-in's command
(``hil``), gets its metrics this way."""
from __future__ import annotations

import argparse
from pathlib import Path

from ..cosim import CosimError, Extension, ParameterDesign, Preparation, RunContext, RunResult, Scenario, Trace
from . import experiment, gains, tables
from .figures import run_figure
from .profiles import deficit_maps
from .regimes import REGIME_NAMES
from .subjects import subject_groups, subjects_file

HUMAN_FMU = "human_hand"
# A human's tracking gains of paper A eq. (1), designed by LQR from its mass, strength and
# visual delay (``gains``); a passive human tracks nothing and keeps them.
HUMAN_GAINS = ParameterDesign(HUMAN_FMU, gains.DEPENDS_ON, gains.GAINS, gains.subject_gains,
                              lambda parameters: bool(parameters.get("passive")))


class PaperExperiments(Extension):
    fields = tables.FIELDS  # the module's: [subjects], [arms], [metrics]
    tables = tuple(fields)

    def context_values(self) -> dict[str, tuple]:
        return {"regime": REGIME_NAMES}  # a context's variant is an object: no file names it

    def metric_roots(self) -> tuple[str, ...]:
        return ("mean", "arms")  # experiment.compute_metrics

    def parameter_maps(self) -> dict[str, dict[str, tuple]]:
        return deficit_maps(experiment.paper_data().get("profile_maps", {}))  # the FIM-deficit map

    def designs(self) -> tuple[ParameterDesign, ...]:
        return (HUMAN_GAINS,)

    def parse(self, raw_tables, scenario: Scenario):
        return tables.parse(raw_tables, scenario)

    def without(self, raw_tables, instance: str):
        return tables.without(raw_tables, instance)

    def configure(self, scenario: Scenario, context: RunContext) -> Scenario:
        return experiment.configure(scenario, *experiment.context_of(context))

    def prepare(self, scenario: Scenario, *, progress: bool = False, context: RunContext = RunContext()) -> Preparation:
        return experiment.prepare_run(scenario, progress=progress, context=context)

    def preview(self, scenario: Scenario, context: RunContext) -> Preparation:
        subjects = experiment.tables_of(scenario).subjects
        if subjects is not None and subjects.roles == "auto":
            return Preparation(pending='roles = "auto": a calibration run assigns the group\'s subjects; set '
                                       'subjects.roles = "fixed" to give them')
        return self.prepare(scenario, context=context)

    def check(self, scenario: Scenario, system) -> None:
        tables.check(experiment.tables_of(scenario), scenario, system)

    def record(self, scenario: Scenario) -> list[str]:
        return experiment.record_list(scenario)

    def evaluate(self, scenario: Scenario, trace: Trace) -> dict:
        return experiment.compute_metrics(scenario, trace)

    def save(self, result: RunResult, out_dir: Path) -> None:
        if result.figures:
            run_figure(out_dir / "figure.png", experiment.tables_of(result.scenario), result)

    def summary(self, result: RunResult) -> list[str]:
        return [f"{role:10s} L2[e] {m['L2_e'] * 1e3:8.3f} mm (vs own reference {m['L2_e_ref'] * 1e3:.3f} mm)  "
                f"L2[tau] {m['L2_tau']:.4f} N.m  in human region {m['fraction_in_human_region']:.0%}  "
                f"barrier violations {m['barrier_violations']}"
                for role, m in result.metrics.get("arms", {}).items()]

    # options of every command that loads a scenario
    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        parser.add_argument("--group", type=int, help="the subject group of subjects.toml (overrides the file)")

    def overrides(self, args: argparse.Namespace, scenario: Scenario) -> dict:
        if getattr(args, "group", None) is None:
            return {}
        if experiment.tables_of(scenario).subjects is None:
            raise CosimError(f"{scenario.source}: --group needs a [subjects] table in the scenario")
        if args.group not in subject_groups():  # read when asked: the profiles live in the scenario folder
            raise CosimError(f"--group {args.group}: {subjects_file()} has the groups "
                             f"{', '.join(map(str, subject_groups()))}")
        return {"subjects.group": args.group}
