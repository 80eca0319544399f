"""The second reading as engine components: the same ports as the FMUs they stand in for
(read from the FMU's model description), so that a scenario runs them in the FMUs' place
and the engine steps them in the same order."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from orchestrator.cosim import Component, declared_ports

from . import bimanual, estimator


class _Reference(Component):
    """A sampled law with ports: outputs from the state and the current inputs, the state
    advanced by ``step`` with the inputs held."""

    def __init__(self, name: str, fmu: Path, params):
        self.name = name
        self._ports = dict(declared_ports(fmu))
        self.params = params
        self._inputs = {p: (info.start or 0.0) for p, info in self._ports.items() if info.causality == "input"}
        self.time = 0.0
        self.state = None
        self.initializing = True
        self._cache = None   # the outputs at the current inputs and state
        self._names = {}     # output -> its scalar port names

    def ports(self):
        return dict(self._ports)

    def resolve(self, names):
        return list(names)

    def set_parameters(self, values):
        for name, value in values.items():
            base, _, index = name.partition("[")
            if base == "mode":
                assert int(value) == self.expected_mode, f"{self.name}: the second reading has mode {self.expected_mode} only"
                continue
            current = getattr(self.params, base)
            if index:
                current = np.array(current, dtype=float)
                current[int(index.rstrip("]")) - 1] = value
                setattr(self.params, base, current)
            elif isinstance(current, np.ndarray):
                setattr(self.params, base, np.full_like(current, float(value)))
            else:
                setattr(self.params, base, float(value))

    def initialize(self, start_time, stop_time=None):
        self.time = start_time
        self.initializing = False

    def set_inputs(self, handle, values):
        self._inputs.update(zip(handle, map(float, values)))
        self._cache = None

    def get_outputs(self, handle):
        if self._cache is None:
            self._cache = self.flat_outputs()
        return np.array([self._cache[p] for p in handle])

    def flat_outputs(self) -> dict[str, float]:
        flat = {}
        for base, value in self.outputs().items():
            names = self._names.get(base)
            if names is None:
                size = np.size(value)
                names = self._names[base] = [base] if size == 1 and base in self._ports else \
                    [f"{base}[{i + 1}]" for i in range(size)]
            flat.update(zip(names, np.atleast_1d(value).tolist()))
        return flat

    def step(self, time, step_size):
        self.initializing = False
        self._cache = None
        substeps = int(round(step_size / self.params.solver_step))
        for k in range(substeps):
            self.advance(time + k * self.params.solver_step)
        self.time = time + step_size

    def terminate(self):
        pass


class ReferenceEstimator(_Reference):
    """paper B (12)-(19), in the intention_estimator FMU's place (its mode 1)."""
    expected_mode = 1

    def __init__(self, name: str, fmu: Path, params: estimator.EstimatorParameters | None = None):
        super().__init__(name, fmu, params or estimator.EstimatorParameters())

    def _vectors(self):
        v = self._inputs
        return [np.array([v[f"{b}[{i}]"] for i in (1, 2)]) for b in ("x", "xd", "f_sensor")]

    def _state(self):
        if self.state is None or self.initializing:
            # while initializing, X^_r(0) follows the initial X_m (t_hat's initial dependency)
            self.state = estimator.initial_state(self.params, self._vectors()[0])
        return self.state

    def outputs(self):
        state = self._state()
        return estimator.outputs(self.params, state, estimator.rates(self.params, state, self.time, *self._vectors()))

    def advance(self, t):
        state = self._state()
        self.state = estimator.advance(self.params, state, estimator.rates(self.params, state, t, *self._vectors()))


class ReferenceController(_Reference):
    """paper B (23)-(33), in the blf_dual FMU's place (its mode 4)."""
    expected_mode = 4

    def __init__(self, name: str, fmu: Path, params: bimanual.ControllerParameters | None = None):
        super().__init__(name, fmu, params or bimanual.ControllerParameters())
        self.state = bimanual.ControllerState()
        self._law = None

    def _evaluated(self, t):
        """The law at the current inputs, evaluated once per sample for the outputs and the step."""
        if self._law is None:
            u = bimanual.Inputs.from_ports(self._inputs)
            self._law = (u, bimanual.law(self.params, self.state, t, u))
        return self._law

    def set_inputs(self, handle, values):
        super().set_inputs(handle, values)
        self._law = None

    def outputs(self):
        u, evaluated = self._evaluated(self.time)
        return bimanual.outputs(self.params, self.state, u, evaluated)

    def advance(self, t):
        _, evaluated = self._evaluated(t)
        self.state = bimanual.advance(self.params, self.state, evaluated)
        self._law = None
