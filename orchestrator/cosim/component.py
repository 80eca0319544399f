"""The component interface: what the stepping layer needs from any backend.

An FMU (``fmu.FmuComponent``), a plug-in backend (a bus to hardware, registered
through ``backends``) and test doubles all implement it, so a scenario swaps hardware for simulation without
code changes. Call sequence (as libcosim's slave.hpp):
``set_parameters* -> initialize -> (set_inputs*, step, get_outputs*)* -> terminate``, where
``initialize`` may be split into ``enter_initialization -> (set_inputs | get_outputs)* ->
exit_initialization`` so that a master can propagate consistent initial values.
"""
from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class PortInfo:
    """One scalar port: its name, causality ('input', 'output', 'parameter'),
    unit, declared bounds, start value and FMI type."""
    name: str
    causality: str
    unit: str | None
    min: float | None
    max: float | None
    start: float | None
    type: str = "Real"
    depends_on: tuple[str, ...] = ()  # the inputs an output depends on directly (feedthrough)


class Component(ABC):
    """A co-simulation component with scalar real ports addressed by name."""

    name: str

    @abstractmethod
    def ports(self) -> dict[str, PortInfo]:
        """Every scalar port by its structured name."""

    @abstractmethod
    def resolve(self, names: list[str]) -> object:
        """A handle for a list of port names, resolved once and reused in the hot loop."""

    @abstractmethod
    def set_parameters(self, values: dict[str, float]) -> None:
        """Set parameters before initialization."""

    @abstractmethod
    def initialize(self, start_time: float) -> None:
        """Leave configuration; outputs are valid afterwards."""

    def enter_initialization(self, start_time: float, stop_time: float | None = None) -> None:
        """Begin initialization: inputs set from now on count as initial values.
        Components without an initialization mode initialize in ``exit_initialization``."""
        self._init_times = (start_time, stop_time)

    def exit_initialization(self) -> None:
        """End initialization; outputs are valid afterwards."""
        self.initialize(*getattr(self, "_init_times", (0.0, None)))

    @abstractmethod
    def set_inputs(self, handle: object, values: np.ndarray) -> None:
        """Set the inputs of a resolved handle."""

    @abstractmethod
    def get_outputs(self, handle: object) -> np.ndarray:
        """Read the values of a resolved handle."""

    @abstractmethod
    def step(self, time: float, step_size: float) -> None:
        """Advance from `time` by `step_size`."""

    @abstractmethod
    def terminate(self) -> None:
        """End the run and release resources."""

    def describe(self) -> str:
        """What this component is, for error messages (e.g. the FMU file)."""
        return type(self).__name__

    def missing_port_hint(self, port: str) -> str | None:
        """Why `port` is not a port here, if the component knows (e.g. a hardware
        backend that does not measure what the model it replaces computes)."""
        return None

    def bind(self, inputs: list[str], in_index: np.ndarray, outputs: list[str], signals: np.ndarray,
             out_offset: int) -> "Binding":
        """Hot-loop I/O against the master's signal vector: ``push`` gathers
        ``signals[in_index]`` into `inputs`; ``pull`` writes `outputs` into
        ``signals[out_offset:out_offset + len(outputs)]``. Backends override this with
        a faster path; this one works for any component."""
        return Binding(self, inputs, in_index, outputs, signals, out_offset)


class Binding:
    """A component's hot-loop I/O, resolved once, with preallocated buffers.

    A ``deferred`` binding also has ``begin(time, step_size)`` (e.g. send on a bus) and
    ``finish()`` (wait for the answer, then ``pull``), so that the master can finish its
    step only when its outputs are read."""

    deferred = False

    def __init__(self, component: Component, inputs, in_index, outputs, signals, out_offset):
        self.component = component
        self.out_slots = range(out_offset, out_offset + len(outputs))
        self.in_index = np.asarray(in_index, dtype=np.intp)
        self.in_buffer = np.zeros(len(inputs))
        self._in_handle = component.resolve(list(inputs))
        self._out_handle = component.resolve(list(outputs))
        self._out = signals[out_offset:out_offset + len(outputs)]
        self._signals = signals

    def push(self) -> None:
        if self.in_index.size:
            np.take(self._signals, self.in_index, out=self.in_buffer)
            self.component.set_inputs(self._in_handle, self.in_buffer)

    def pull(self) -> None:
        if self._out.size:
            self._out[:] = self.component.get_outputs(self._out_handle)

    def step(self, time: float, step_size: float) -> None:
        self.component.step(time, step_size)
