"""Scenario extensions: top-level tables of a scenario file that a plug-in owns.

The engine reads ``[scenario]``, ``[instances]``, ``[wiring]`` and ``[record]``. Any
other table belongs to an extension registered under the entry-point group
``exo_cosim.extensions`` (the papers' experiments own ``[subjects]``, ``[arms]`` and
``[metrics]``). An extension validates its tables when the scenario loads, and takes
part in every run through the one pipeline (``execution``): it prepares parameters
(e.g. subject profiles), names signals to record, evaluates the trace, and writes its
files.
"""
from __future__ import annotations

import argparse
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Callable

from .registry import Registry

if TYPE_CHECKING:
    from .execution import RunResult
    from .graph import System
    from .master import Trace
    from .scenario import Scenario
    from .schema import Field, Table


@dataclass
class Preparation:
    """What an extension adds before a run: parameters per instance (applied before the
    scenario's own, which win) and metadata for the results. A preparation planned
    before the run (``Extension.preview``) says in `pending` what only the run makes
    (empty: it is the run's whole preparation)."""
    parameters: dict[str, dict] = field(default_factory=dict)
    metadata: dict = field(default_factory=dict)
    pending: str = ""


@dataclass(frozen=True)
class RunContext:
    """What the caller of a run says about it besides its scenario, for the extensions'
    hooks (``configure``, ``prepare``, ``preview``): named options. The papers' experiments
    read ``regime`` (a regime, or its name) and ``variant`` (a sensitivity variant). The
    engine passes the context on and reads none of it; an extension ignores the options
    it does not know."""
    options: dict = field(default_factory=dict)

    def get(self, name: str, default=None):
        return self.options.get(name, default)

    def __contains__(self, name: str) -> bool:
        return name in self.options


NO_CONTEXT = RunContext()


def _never(parameters: dict) -> bool:
    return False


@dataclass(frozen=True)
class ParameterDesign:
    """Parameters of an FMU's instances that an extension designs from others of their
    parameters (paper A: a human's tracking gains from its mass, strength and delay). A
    sweep that sets some of the `inputs` of an instance designs its `outputs` for that run
    (``[sweep] design_gains``)."""
    fmu: str                                # the FMU's name (its file's stem)
    inputs: tuple[str, ...]                 # the parameters the design reads
    outputs: tuple[str, ...]                # the parameters it designs
    design: Callable[[dict], dict]          # {input: value} -> {output: value}; ValueError: no design
    skip: Callable[[dict], bool] = _never   # an instance's parameters -> True: it is not designed


class Extension:
    """Base of an extension. Every hook has a no-op default, and the engine calls every
    hook of every extension directly (a plug-in's extension subclasses this): a plug-in
    overrides only the hooks it needs."""

    tables: tuple[str, ...] = ()
    # the tables' fields, table -> Field ("table" or "tables"), for the scenario file's
    # JSON Schema (``scenario.file_schema``); a table not here is an object the extension checks
    fields: dict[str, "Field"] = {}

    def context_values(self) -> dict[str, tuple]:
        """The values of the run-context options the extension reads, per option, the
        first the default: what a sweep file may set for its runs (``[sweep] regime``).
        None by default."""
        return {}

    def metric_roots(self) -> tuple[str, ...]:
        """The top-level names of what ``evaluate`` returns (a sweep's table has a column
        per leaf under them, so its axes may not take these names). None by default."""
        return ()

    def parameter_maps(self) -> dict[str, dict[str, tuple]]:
        """Named linear maps of one number onto an instance's parameters, name ->
        {parameter: (base, slope, round)} (base + slope * x, to a multiple of round unless
        it is None): what a sweep's axis or draw sets by name (``map``; paper A: a subject's
        FIM deficit onto the human's parameters). None by default."""
        return {}

    def designs(self) -> tuple[ParameterDesign, ...]:
        """Parameters the extension designs from others (``ParameterDesign``). None by
        default."""
        return ()

    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        """Options the extension adds to every command that loads a scenario
        (``commands.add_scenario_arguments``), e.g. the experiments' ``--group``. None by
        default."""

    def overrides(self, args: argparse.Namespace, scenario: "Scenario") -> dict:
        """Scenario overrides (dotted path -> value, as ``--set``) from the extension's
        options in `args`, applied with ``--set``'s when the scenario loads
        (``commands.load_scenario``). None by default."""
        return {}

    def parse(self, tables: dict[str, "Table"], scenario: "Scenario") -> object:
        """Validate the extension's tables present in the file (name -> Table). The
        scenario's engine part is already validated."""
        return None

    def without(self, tables: dict[str, dict], instance: str) -> dict[str, dict]:
        """The raw tables with every reference to `instance` dropped (graph edits)."""
        return tables

    def configure(self, scenario: "Scenario", context: RunContext) -> "Scenario":
        """The scenario as the run's `context` sets it (e.g. a regime's parameters), before
        it is prepared, checked or run (``execution.configure``)."""
        return scenario

    def prepare(self, scenario: "Scenario", *, progress: bool = False, context: RunContext = NO_CONTEXT) -> Preparation:
        """Parameters and metadata of a run of the configured scenario in `context`."""
        return Preparation()

    def preview(self, scenario: "Scenario", context: RunContext) -> Preparation:
        """The preparation as far as it is known without running or instantiating
        anything: what a sweep checks, keys and designs its runs with before they run.
        An extension whose ``prepare`` is cheap and needs no run returns it; the default
        says that only the run knows (``Preparation.pending``). It may read the
        scenario's tables, its instances' names and FMUs, and the context, but not its
        parameter values: a sweep asks once for all runs that differ only in those."""
        return Preparation(pending="its extension prepares it only when it runs")

    def check(self, scenario: "Scenario", system: "System") -> None:
        """Check the tables against the wired system (port sizes are known only now),
        before the first step; raise ``ScenarioError`` naming the field."""

    def record(self, scenario: "Scenario") -> list[str]:
        """Signals (``instance.port``) the extension reads from the trace."""
        return []

    def evaluate(self, scenario: "Scenario", trace: "Trace") -> dict:
        """Results of one run (written as metrics.json)."""
        return {}

    def save(self, result: "RunResult", out_dir: Path) -> None:
        """Extra files of one run (e.g. a figure, only if ``result.figures``), written
        atomically."""

    def summary(self, result: "RunResult") -> list[str]:
        """Lines the ``run`` command prints."""
        return []


EXTENSIONS: Registry[Extension] = Registry("exo_cosim.extensions", "extension")


def register_extension(name: str, extension: Extension) -> None:
    EXTENSIONS.register(name, extension)


def owners() -> dict[str, tuple[str, Extension]]:
    """Top-level table name -> (extension name, extension)."""
    out = {}
    for name, ext in EXTENSIONS.all().items():
        for table in ext.tables:
            out[table] = (name, ext)
    return out


def registered_extensions() -> list[Extension]:
    """Every registered extension, in registry order."""
    return list(EXTENSIONS.all().values())


def active_extensions(scenario: "Scenario") -> list[Extension]:
    """The extensions whose tables the scenario uses, in registry order."""
    all_ = EXTENSIONS.all()
    return [all_[name] for name in all_ if name in scenario.extensions]
