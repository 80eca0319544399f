"""The co-simulation engine. It knows nothing of exoskeletons: components with ports,
graphs of them, and a master that steps them. Plug-ins (the papers' experiments, the
sweep, the CAN bridge to hardware) extend it by name through its registries, and it
never imports them.

Its modules and their layers, bottom up, with what each imports, are the engine's table
in docs/architecture.md; tests/test_architecture.py checks that table against the code.

The names below are the engine's public interface, with the ``commands`` module for a
plug-in's subcommands. ``hw_bridge`` uses only these. The experiments and the sweep also
import some of the engine's internals today; docs/architecture.md lists them per module
(and the same test checks the list), until a later change gives them public names.
"""
from .backends import Backend, get_backend, register_backend
from .component import Binding, Component, PortInfo
from .errors import ComponentError, CosimError, NotFoundError, PathError, ScenarioError, UnknownPortError, escape
from .execution import RunResult, prepare, record_list, require_simulation, run_scenario, summary
from .extensions import Extension, Preparation, register_extension
from .fmu import FmuComponent, declared_ports, fmu_guid, start_values
from .graph import System, build, check_scenario
from .master import Stepper, Trace, initial_inputs, run
from .observers import Execution, Observer, ProgressBar, TimeSeriesRecorder
from .portnames import PortName, base_name, element_index, expand, port_name, split_port_ref
from .recorder import atomic_path, git_revision, pyplot, save_figure, write_csv, write_json
from .scenario import Instance, PortRef, Scenario, load, parse
from .schema import Table, load_toml
from .userpaths import input_file, output_file, output_folder

__all__ = [
    "Backend", "Binding", "Component", "ComponentError", "CosimError", "Execution", "Extension", "FmuComponent",
    "Instance", "NotFoundError", "Observer", "PathError", "PortInfo", "PortName", "PortRef", "Preparation", "ProgressBar", "RunResult",
    "Scenario", "ScenarioError", "Stepper", "System", "Table", "TimeSeriesRecorder", "Trace", "UnknownPortError",
    "atomic_path", "base_name", "build", "check_scenario", "declared_ports", "element_index", "escape", "expand", "fmu_guid", "get_backend", "git_revision",
    "initial_inputs", "input_file", "load", "load_toml", "output_file", "output_folder", "parse", "port_name",
    "prepare", "pyplot", "record_list", "register_backend", "register_extension", "require_simulation",
    "run", "run_scenario", "save_figure", "split_port_ref", "start_values", "summary", "write_csv", "write_json",
]
