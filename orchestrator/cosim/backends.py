"""The backend registry: what stands behind a scenario instance. ``fmu`` (an FMU
through fmpy) is built in; other backends (the CAN bridge to a real arm) register
under the entry-point group ``exo_cosim.backends`` and are looked up by the name in
the scenario's ``backend`` field.

A backend's options are the instance's table of the same name
(``[instances.arm_a.can]`` for ``backend = "can"``), validated when the scenario loads.
"""
from __future__ import annotations

from typing import TYPE_CHECKING

from .component import Component
from .fmu import FmuComponent
from .registry import Registry
from .schema import Field, Table

if TYPE_CHECKING:
    from .scenario import Instance, Scenario


class Backend:
    """What the engine needs of a backend.

    Attributes
    ----------
    hardware : it drives a physical device; ``run`` refuses such a scenario and names
        ``command`` instead
    command : the command that runs scenarios with this backend (e.g. ``hil``)
    options : the options table as a ``Field`` (its fields, if declared), for the
        scenario file's JSON Schema (``scenario.file_schema``)
    """

    hardware = False
    command: str | None = None
    options = Field("table", "the backend's options (its parse_options checks them)")

    def parse_options(self, table: Table | None, present: bool) -> object:
        """Validate the instance's options table (``instances.NAME.BACKEND``; empty and
        `present` False when the file has none); errors name the field. The built-in
        ``fmu`` backend has no options table (None)."""
        return None

    def create(self, instance: "Instance", scenario: "Scenario") -> Component:
        raise NotImplementedError


class FmuBackend(Backend):
    def create(self, instance, scenario) -> Component:
        return FmuComponent(instance.fmu, instance.name)


BACKENDS: Registry[Backend] = Registry("exo_cosim.backends", "backend")
BACKENDS.register("fmu", FmuBackend())


def register_backend(name: str, backend: Backend) -> None:
    """Register `backend` under `name` in this process (tests, scripts)."""
    BACKENDS.register(name, backend)


def get_backend(name: str) -> Backend | None:
    return BACKENDS.get(name)
