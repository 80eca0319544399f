"""The component interface: what the stepping layer needs from any backend.

An FMU (``fmu_backend.FmuComponent``), the CAN bridge to a real arm and test
doubles all implement it, so a scenario swaps hardware for simulation without
code changes. Call sequence (as libcosim's slave.hpp):
``set_parameters* -> initialize -> (set_inputs*, step, get_outputs*)* -> terminate``.
"""
from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class PortInfo:
    """One scalar port: its name, causality ('input', 'output', 'parameter'),
    unit, declared bounds and start value."""
    name: str
    causality: str
    unit: str | None
    min: float | None
    max: float | None
    start: float | None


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
