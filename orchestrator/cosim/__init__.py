"""The co-simulation engine. It knows nothing of exoskeletons: components with ports,
graphs of them, and a master that steps them. Plug-ins (the papers' experiments, the
CAN bridge to hardware) extend it by name through its registries, and it never
imports them.

Layers, bottom up:

- ``errors``, ``schema`` (the one validation helper for files), ``paths`` (where FMUs,
  scenarios and the native library are found), ``registry``;
- ``component`` (the interface every backend satisfies), ``fmu`` (FMUs through fmpy),
  ``backends`` (the backend registry: ``fmu`` built in, others by entry point);
- ``scenario`` (files, overrides, graph edits), ``extensions`` (plug-ins' scenario
  tables), ``graph`` (wiring, checks, Gauss-Seidel order);
- ``master`` + ``native`` (stepping, integer time), ``observers`` (recorder,
  progress; plug-ins add pacing, arming, stopping);
- ``execution`` (the one run pipeline), ``recorder`` (atomic files), ``ssp`` (SSP 1.0
  export), ``simulate`` (one FMU on input profiles);
- ``commands`` (the engine's subcommands; the CLI composes them with the plug-ins').

The names below are the engine's public interface; plug-ins use only these.
"""
from .backends import Backend, get_backend, register_backend
from .component import Binding, Component, PortInfo
from .errors import ComponentError, CosimError, NotFoundError, ScenarioError, UnknownPortError
from .execution import RunResult, prepare, record_list, require_simulation, run_scenario, summary
from .extensions import Extension, Preparation, register_extension
from .fmu import FmuComponent
from .graph import System, build, expand
from .master import Stepper, Trace, initial_inputs, run
from .observers import Execution, Observer, ProgressBar, TimeSeriesRecorder
from .recorder import atomic_path, git_revision, pyplot, save_figure, write_csv, write_json
from .scenario import Instance, PortRef, Scenario, load, parse
from .schema import Table, load_toml

__all__ = [
    "Backend", "Binding", "Component", "ComponentError", "CosimError", "Execution", "Extension", "FmuComponent",
    "Instance", "NotFoundError", "Observer", "PortInfo", "PortRef", "Preparation", "ProgressBar", "RunResult",
    "Scenario", "ScenarioError", "Stepper", "System", "Table", "TimeSeriesRecorder", "Trace", "UnknownPortError",
    "atomic_path", "build", "expand", "get_backend", "git_revision", "initial_inputs", "load", "load_toml",
    "parse", "prepare", "pyplot", "record_list", "register_backend", "register_extension", "require_simulation",
    "run", "run_scenario", "save_figure", "summary", "write_csv", "write_json",
]
