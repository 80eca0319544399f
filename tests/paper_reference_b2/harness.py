"""Running the second reading beside the FMUs: open loop (one component fed a recorded
input sequence, sample by sample) and closed loop (a scenario with the reference
components in the FMUs' places, stepped by the engine's master)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from orchestrator.cosim import Component, FmuComponent, build, prepare, run


def drive(component: Component, inputs: dict[str, np.ndarray], outputs: list[str],
          parameters: dict[str, float], step_size: float) -> np.ndarray:
    """Feed `component` the input sequences (port -> values per sample): at each sample
    set the inputs, read `outputs`, step. Returns (samples, len(outputs))."""
    names = list(inputs)
    series = np.column_stack([inputs[n] for n in names])
    component.set_parameters(parameters)
    component.enter_initialization(0.0)
    component.set_inputs(component.resolve(names), series[0])
    component.exit_initialization()
    in_handle, out_handle = component.resolve(names), component.resolve(outputs)
    rows = []
    try:
        for k, u in enumerate(series):
            component.set_inputs(in_handle, u)
            rows.append(component.get_outputs(out_handle))
            component.step(k * step_size, step_size)
    finally:
        component.terminate()
    return np.array(rows)


def drive_fmu(fmu: Path, inputs, outputs, parameters, step_size) -> np.ndarray:
    return drive(FmuComponent(fmu, "under_test"), inputs, outputs, parameters, step_size)


def run_with(scenario, record: list[str], components: dict[str, Component] | None = None):
    """Run `scenario` (its extensions' preparation applied, as `exo-cosim run` does) with
    `components` in some instances' places; the recorded trace."""
    system = build(scenario, prepare(scenario).parameters, components)
    try:
        return run(system, record, engine="python")
    finally:
        system.terminate()


def columns(trace, base: str) -> np.ndarray:
    """A recorded vector port as (samples, elements), a scalar as (samples, 1)."""
    values = trace[base]
    return values.reshape(len(values), -1)
