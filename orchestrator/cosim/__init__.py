"""The co-simulation engine. It knows nothing of exoskeletons: components with ports,
graphs of them, and a master that steps them. Plug-ins (the papers' experiments, the
sweep, the CAN bridge to hardware) extend it by name through its registries, and it
never imports them.

Its modules and their layers, bottom up, with what each imports, are the engine's table
in docs/architecture.md; tests/test_architecture.py checks that table against the code.

The names below are the engine's public interface, with the ``commands`` module for a
plug-in's subcommands. Every plug-in (the experiments, the sweep, ``hw_bridge``) uses
only these; tests/test_architecture.py fails on a plug-in import of anything else of the
engine. What a plug-in needs beyond running scenarios:

- an FMU without an instance: ``declared_ports``, ``fmu_guid``, ``start_values`` (its
  model description only), and ``check_scenario``, a run's checks on those ports;
- port names: ``split_port_ref`` (``instance.port``), ``field_path`` (a dotted path to a
  scenario field), ``resolve`` (a name against declared ports, with near misses),
  ``port_name`` / ``PortName``, ``base_name``, ``element_index`` and ``expand`` (module
  ``portnames``);
- a run's files: ``save`` (what ``run_scenario`` writes, for a result made elsewhere);
- where files are found: ``fmu_dir``, ``scenario_dir``, ``scenario_path`` (a name in the
  scenario folder), ``native_library``, ``native_source``, ``NATIVE_LIBRARY`` and
  ``search_environment`` (the variables that point a worker at other folders);
- user paths: ``file_problem`` and ``os_error_reason`` (an OS error as one line);
- the extensions a scenario uses: ``active_extensions``; every registered one:
  ``registered_extensions`` (what a sweep asks of them before any scenario loads: their
  context options' values, their metrics' roots); a design of parameters from others
  that a sweep redoes for each run: ``ParameterDesign``.
"""
from .backends import Backend, get_backend, register_backend
from .component import Binding, Component, PortInfo
from .errors import ComponentError, CosimError, NotFoundError, PathError, ScenarioError, UnknownPortError, escape
from .execution import RunResult, prepare, record_list, require_simulation, run_scenario, save, summary
from .extensions import Extension, ParameterDesign, Preparation, active_extensions, register_extension
from .fmu import FmuComponent, declared_ports, fmu_guid, start_values
from .graph import System, build, check_scenario
from .execution import configure, preview
from .extensions import RunContext, registered_extensions
from .master import Stepper, Trace, initial_inputs, run
from .observers import Execution, Observer, ProgressBar, TimeSeriesRecorder
from .paths import NATIVE_LIBRARY, fmu_dir, native_library, native_source, scenario_dir, search_environment
from .portnames import PortName, base_name, element_index, expand, field_path, port_name, resolve, split_port_ref
from .recorder import (RESULT_FILES, atomic_path, fresh_folder, git_revision, pyplot, results_file, save_figure,
                       write_csv, write_json)
from .scenario import Instance, PortRef, Scenario, load, parse
from .scenario import resolve_path as scenario_path
from .schema import Field, Table, load_toml
from .userpaths import file_problem, input_file, output_file, output_folder
from .userpaths import reason as os_error_reason

__all__ = [
    "Backend", "Binding", "Component", "ComponentError", "CosimError", "Execution", "Extension", "FmuComponent",
    "Instance", "NATIVE_LIBRARY", "NotFoundError", "Observer", "PathError", "PortInfo", "PortName", "PortRef",
    "Preparation", "ProgressBar", "RunResult", "Scenario", "ScenarioError", "Stepper", "System", "Table",
    "TimeSeriesRecorder", "Trace", "UnknownPortError",
    "active_extensions", "atomic_path", "base_name", "build", "check_scenario", "declared_ports", "element_index",
    "escape", "expand", "file_problem", "fmu_dir", "fmu_guid", "fresh_folder", "get_backend", "git_revision",
    "initial_inputs",
    "input_file", "load", "load_toml", "native_library", "native_source", "os_error_reason", "output_file",
    "output_folder", "parse", "port_name", "prepare", "pyplot", "record_list", "register_backend",
    "register_extension", "require_simulation", "run", "run_scenario", "save", "save_figure", "scenario_dir",
    "scenario_path", "search_environment", "split_port_ref", "start_values", "summary", "write_csv", "write_json",
]
__all__ += ["RunContext", "configure", "preview"]  # a run's context for the extensions' hooks
__all__ += ["ParameterDesign", "registered_extensions"]  # what a sweep asks of the extensions
__all__ += ["RESULT_FILES", "results_file"]  # a run's results file, CSV or Parquet
__all__ += ["field_path", "resolve"]  # references resolved against a model description
__all__ += ["Field"]  # a table's keys as data: checked by Table.read, written as JSON Schema
