"""Run one FMU on input profiles (``exo-cosim simulate``), without a scenario.

Time is an integer step count times the step size; inputs are sampled at the
start of each step and held over it (zero-order hold), as a 1 kHz controller does.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from .errors import CosimError
from .fmu import FmuComponent
from .portnames import base_name, resolve
from .recorder import git_revision, pyplot, save_figure, write_json, write_results

_SAFE = {name: getattr(np, name) for name in ("sin", "cos", "tan", "exp", "sqrt", "abs", "tanh", "sign",
                                               "minimum", "maximum", "clip", "where")}
_SAFE.update(pi=math.pi, e=math.e)


class InputExpressionError(CosimError):
    """An input profile expression is malformed."""


@dataclass
class InputProfile:
    """`port = expression of t` (numpy functions and pi allowed)."""
    port: str
    expression: str
    _code: object = field(init=False, repr=False)

    def __post_init__(self):
        try:
            self._code = compile(self.expression, f"--input {self.port}", "eval")
        except SyntaxError as e:
            raise InputExpressionError(f"--input {self.port}={self.expression}: not an expression ({e.msg})") from None
        names = set(self._code.co_names) - set(_SAFE) - {"t"}
        if names:
            raise InputExpressionError(f"--input {self.port}={self.expression}: unknown names {sorted(names)}; "
                                       f"use t, pi and {sorted(k for k in _SAFE if k not in ('pi', 'e'))}")

    @classmethod
    def parse(cls, text: str) -> "InputProfile":
        port, sep, expr = text.partition("=")
        if not sep or not port.strip() or not expr.strip():
            raise InputExpressionError(f"--input {text!r}: expected PORT=EXPRESSION, e.g. 'u[1]=3*sin(2*pi*t)'")
        return cls(port.strip(), expr.strip())

    def __call__(self, t: float) -> float:
        with np.errstate(all="ignore"):  # a non-finite result is reported below, by name
            value = float(eval(self._code, {"__builtins__": {}}, {**_SAFE, "t": t}))  # noqa: S307 - names checked
        if not math.isfinite(value):
            raise InputExpressionError(f"--input {self.port}={self.expression} is {value} at t = {t}")
        return value


def simulate(fmu_path: Path, *, stop_time: float, step_size: float = 1e-3, inputs: list[InputProfile] = (),
             parameters: dict[str, float] | None = None, record: list[str] | None = None,
             out_dir: Path | None = None, progress: bool = True,
             result_format: str = "csv") -> tuple[list[str], np.ndarray]:
    """Simulate one FMU from 0 to `stop_time`.

    Parameters
    ----------
    fmu_path : the .fmu to run
    stop_time : end time, s (> 0)
    step_size : communication step, s (> 0)
    inputs : input profiles, sampled at the start of every step
    parameters : start values of parameters or inputs
    record : outputs to record (default: every output)
    out_dir : where to write the results file, metadata.json and outputs.png (None: nowhere)
    progress : show a progress bar
    result_format : the results file's format (``recorder.RESULT_FILES``: results.csv or
        results.parquet)

    Returns
    -------
    the recorded column names and the data (one row per communication point, time first)
    """
    if not stop_time > 0:
        raise CosimError(f"stop time must be > 0 s, got {stop_time}")
    if not step_size > 0:
        raise CosimError(f"step size must be > 0 s, got {step_size}")
    steps = int(round(stop_time / step_size))
    if abs(steps * step_size - stop_time) > 1e-9 * stop_time:
        raise CosimError(f"stop time {stop_time} s is not a whole number of {step_size} s steps")
    fmu = FmuComponent(fmu_path, Path(fmu_path).stem)
    try:
        ports = fmu.ports()
        record = ([n for ref in record for n in _scalars(ports, ref, "output", "--record", fmu_path)] if record
                  else [n for n, p in ports.items() if p.causality == "output"])
        # a vector's base name is each of its elements, on the same profile (as a scenario expands it)
        driven = [(n, profile) for profile in inputs for n in _scalars(ports, profile.port, "input", "--input", fmu_path)]
        fmu.set_parameters(dict(parameters or {}))
        fmu.initialize(0.0, stop_time)
        in_handle = fmu.resolve([n for n, _ in driven])
        out_handle = fmu.resolve(record)
        data = np.empty((steps + 1, len(record) + 1))
        data[0, 0], data[0, 1:] = 0.0, fmu.get_outputs(out_handle)
        for k in tqdm(range(steps), desc=f"simulating {Path(fmu_path).name}", unit="step", disable=not progress,
                      mininterval=0.5, unit_scale=True):
            t = k * step_size
            if driven:
                fmu.set_inputs(in_handle, [profile(t) for _, profile in driven])
            fmu.step(t, step_size)
            data[k + 1, 0] = (k + 1) * step_size
            data[k + 1, 1:] = fmu.get_outputs(out_handle)
    finally:
        fmu.terminate()
    columns = ["time"] + record
    if out_dir is not None:
        out_dir = Path(out_dir)
        write_results(out_dir, result_format, columns, data)
        write_json(out_dir / "metadata.json", {
            "fmu": str(fmu_path), "guid": fmu.guid, "step_size": step_size, "stop_time": stop_time,
            "steps": steps, "master": "single component, zero-order-hold inputs",
            "inputs": {p.port: p.expression for p in inputs}, "parameters": dict(parameters or {}),
            "git_revision": git_revision()})
        plot_outputs(out_dir / "outputs.png", columns, data)
    return columns, data


def _scalars(ports, name: str, causality: str, flag: str, fmu_path: Path) -> list[str]:
    """The scalar ports of `name` (``portnames.resolve``), each of `causality`."""
    try:
        names = resolve(ports, name, (causality,))
    except ValueError as e:
        raise CosimError(f"{flag} {name}: {Path(fmu_path).name} has {e}") from None
    wrong = [n for n in names if ports[n].causality != causality]
    if wrong:
        raise CosimError(f"{flag} {name}: {wrong[0]} is not an {causality} (its causality is "
                         f"{ports[wrong[0]].causality})")
    return names


def plot_outputs(path: Path, columns: list[str], data: np.ndarray, *, most: int = 12) -> None:
    """Every recorded output against time (the first `most`), one panel per port."""
    plt = pyplot()
    groups: dict[str, list[int]] = {}
    for i, c in enumerate(columns[1:], 1):
        groups.setdefault(base_name(c), []).append(i)
    names = list(groups)[:most]
    if not names:
        return
    cols = min(3, len(names))
    rows = (len(names) + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(4.5 * cols, 2.8 * rows), squeeze=False)
    for ax, name in zip(axes.flat, names):
        for i in groups[name]:
            ax.plot(data[:, 0], data[:, i], lw=0.9, label=columns[i])
        ax.set(xlabel="time [s]", title=name)
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[len(names):]:
        ax.set_visible(False)
    fig.tight_layout()
    save_figure(fig, path)
