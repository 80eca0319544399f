"""The stepping layer: a fixed-step co-simulation master with integer time.

Time is ``t_k = k * h`` for an integer step count k; it is never accumulated.

- **Gauss-Seidel** (default): at each macro step the components are stepped one by one
  in the order the graph gives (``graph.derive_order``); each one first reads the
  latest outputs of its sources, which for components earlier in the order are
  already at ``t_{k+1}``.
- **Jacobi**: every component reads its sources' outputs at ``t_k``, then all step.

Before the first step, inside the components' initialization mode, inputs and outputs
are propagated through the order until a pass changes no signal (at least two passes, at
most one per component more), then every input is set once more, so that initial states
that depend on inputs (a delay buffer filled with what its input has been) and
direct-feedthrough outputs at t = 0 are consistent.

The algorithm is C, in one place: ``native/stepper.c`` (``stepper_initialize``,
``stepper_run``), which the scenario FMU (``fmu_export``) compiles too. When every
component is an FMU, this module only drives it: in chunks of steps (the native engine)
or one step at a time (the Python loop, for observers that need every step). A system
with a component that is not an FMU (the CAN bridge, a test double), or a run without
the native library (it is optional, ``paths.native_library``), is stepped by the Python
copy at the end of this module instead: calling such a component back from C would let
a signal vanish (a KeyboardInterrupt raised as a ctypes callback is entered is printed
and dropped, and hil's safe stop on Ctrl-C then never comes).
tests/test_paper_reference_master.py holds the copy to the C, bit for bit, on every
shipped scenario.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import native
from .fmu import FmuBinding
from .graph import System
from .observers import Execution, ProgressBar, TimeSeriesRecorder
from .portnames import base_name, split_instance
from .recorder import recorded_times


@dataclass
class Trace:
    """Recorded signals: one row per recorded communication point, every `stride`-th
    (``[record] interval``), ``time[k] = (k * stride) * step_size``, the master's integer
    time. `steps` is the master's steps done."""
    columns: list[str]
    data: np.ndarray
    step_size: float
    order: list[str]
    algorithm: str
    order_note: str = ""
    engine: str = "python"
    stride: int = 1
    steps: int | None = None

    @property
    def time(self) -> np.ndarray:
        return recorded_times(0, self.data.shape[0], self.stride, self.step_size)

    def __getitem__(self, ref: str) -> np.ndarray:
        """``trace["arm.x"]`` -> (rows, 2); ``trace["ctrl.P"]`` or ``trace["arm.x[1]"]`` -> (rows,).
        A view of the trace's data where the columns are adjacent (they are, as recorded)."""
        if ref in self._index:
            return self.data[:, self._index[ref]]
        cols = [i for c, i in self._index.items() if _column_base(c) == ref]
        if not cols:
            raise KeyError(f"{ref!r} was not recorded (recorded: {', '.join(sorted(self._base))})")
        if cols == list(range(cols[0], cols[-1] + 1)):  # a vector's elements side by side: a view, as
            return self.data[:, cols[0]:cols[-1] + 1]    # a scalar's is (a copy of 600 001 rows is 10 MB)
        return self.data[:, cols]

    def __post_init__(self):
        self._index = {c: i for i, c in enumerate(self.columns)}
        self._base = {_column_base(c) for c in self.columns}


def _column_base(column: str) -> str:
    """``arm.joint[2].q0`` -> ``arm.joint.q0``: the instance, then its port's base name."""
    instance, port = split_instance(column)
    return f"{instance}.{base_name(port)}"


def run(system: System, record=(), *, observers=(), stop_time: float | None = None, progress: bool = False,
        label: str | None = None, engine: str = "auto", sink=None) -> Trace:
    """Step `system` from 0 to the scenario's stop time (or `stop_time`) and record the
    signals named in `record` (``instance.port``; inputs resolve to their sources).

    Parameters
    ----------
    system : a wired system from ``graph.build`` (not yet initialized)
    record : signals to record (a ``TimeSeriesRecorder`` observer)
    observers : further observers of the run (``observers.Observer``), called in order
        after the recorder
    stop_time : override the scenario's stop time, s
    progress : show a progress bar (a ``ProgressBar`` observer)
    label : the progress bar's label
    engine : "native" (``native/stepper.c`` over chunks of steps; FMU components only,
        observers told once per chunk), "python" (any component, observers told every
        step: FMUs only, the same C one step at a time; otherwise, or without the native
        library, the Python copy below), or "auto" (native when it can)
    sink : given the recorded rows as they are finished (``recorder.ResultStream``)

    Returns
    -------
    The recorded trace; after an observer's ``should_stop``, it holds the steps done.
    """
    scenario = system.scenario
    h = scenario.step_size
    t_end = scenario.stop_time if stop_time is None else stop_time
    steps = int(round(t_end / h))
    recorder = TimeSeriesRecorder(record, scenario.record_stride, sink)
    watchers = [recorder, *observers]
    if progress:
        watchers.append(ProgressBar(label or f"running {scenario.name}"))
    observed = {pair for o in watchers for pair in o.observed(system)}
    bindings, signals, slot, loop = _initialize(system, observed, t_end)
    every_step = any(o.every_step for o in watchers)
    all_native = all(_native(b) for b in bindings)
    if engine == "auto":
        engine = "native" if all_native and loop is not None and not every_step else "python"
    if engine == "native" and not all_native:
        raise ValueError("the native engine drives FMU components (and the HIL core's arms) only")
    if engine == "native" and every_step:
        raise ValueError("an observer needs every step; the native engine reports once per chunk")
    if engine == "native" and loop is None:
        raise ValueError("the native engine needs the native library (libstepper.so: make fmus)")
    if loop is not None:
        loop.record(recorder.index_for(system, slot))
    execution = Execution(system, signals, slot, steps, h)
    error = None
    try:
        for o in watchers:
            o.initialized(execution)
        if loop is not None:  # the Python loop over FMUs: stepper.c's steps one at a time
            chunk = min([CHUNK] + [o.chunk_steps for o in watchers if o.chunk_steps]) if engine == "native" else 1
            _native_steps(loop, recorder, watchers, steps, h, chunk)
        else:
            _python_steps(bindings, watchers, steps, h, scenario.algorithm == "jacobi")
    except BaseException as e:
        error = e
        raise
    finally:
        _finish(watchers, error)
    return Trace(recorder.columns, recorder.data, h, list(system.order), scenario.algorithm, system.order_note, engine,
                 recorder.stride, recorder.steps)


def _finish(watchers, error: BaseException | None) -> None:
    """Tell every observer the run ended, even if one of them fails doing so (a safe
    stop must not be skipped); the first failure is raised after all were told."""
    failure = None
    for o in watchers:
        try:
            o.finished(error)
        except BaseException as e:  # noqa: BLE001 - re-raised below, after the others
            failure = failure or e
    if failure is not None and error is None:
        raise failure


CHUNK = 500  # steps the native loop takes between two calls to the observers


def _native_steps(loop, recorder: TimeSeriesRecorder, watchers, steps: int, h: float, chunk: int = CHUNK) -> None:
    """`chunk` steps of ``stepper_run`` between two calls to the observers (fewer when a
    slot ends the run: the observers are told the steps done, and asked to stop)."""
    for k0 in range(0, steps, chunk):
        n = min(chunk, steps - k0)
        done = loop.run(k0, n, h, recorder.rows(k0, n))
        recorder.filled_native(k0 + done)
        for o in watchers:
            o.step_complete(k0 + done, (k0 + done) * h)
        if any(o.should_stop() for o in watchers) or done < n:
            return


# The Python copy of stepper.c (_python_steps, _python_initialize, _macro_step,
# _deferred_needs), for a system with a component that is not an FMU and for a run
# without the native library (the module's docstring says why). Keep it stepper.c's
# algorithm: tests/test_paper_reference_master.py runs every shipped scenario through
# both and compares every signal at every step, bit for bit. Deferred bindings exist
# only here: only a component that is not an FMU can be one.
def _python_steps(bindings, watchers, steps: int, h: float, jacobi: bool) -> None:
    """``stepper_run`` in Python, one step at a time, observers told after each."""
    needs = _deferred_needs(bindings)
    for k in range(steps):
        _macro_step(bindings, k * h, h, jacobi, needs)
        for o in watchers:
            o.step_complete(k + 1, (k + 1) * h)
        if any(o.should_stop() for o in watchers):
            return


def _initialize(system: System, observed: set, t_end: float):
    """Bind every component to one signal vector, and propagate initial values inside
    initialization mode. Returns the bindings in order, the signals, their slots, and
    the C loop over the bindings (None if a component is not an FMU, or without the
    native library: the Python copy then steps)."""
    # each component's outputs that are read by someone, as one contiguous slice
    needed = {(s, o) for s, o, _, _ in system.connections} | observed
    slot: dict[tuple[str, str], int] = {}
    layout = {}
    for name in system.order:
        outs = [p for p in system.ports[name] if (name, p) in needed]
        layout[name] = (len(slot), outs)
        for p in outs:
            slot[(name, p)] = len(slot)
    signals = np.zeros(max(len(slot), 1))
    for name in system.order:
        system.components[name].enter_initialization(0.0, t_end)
    bindings = []
    for name in system.order:
        ins = [(i, slot[(s, o)]) for s, o, d, i in system.connections if d == name]
        offset, outs = layout[name]
        bindings.append(system.components[name].bind([i for i, _ in ins], [k for _, k in ins], outs,
                                                      signals, offset))
    jacobi = system.scenario.algorithm == "jacobi"
    needs = _deferred_needs(bindings)
    loop = native.NativeLoop(bindings, signals, jacobi=jacobi,
                             schedule=None if needs is None or jacobi else needs.schedule) \
        if native.available() and all(_native(b) for b in bindings) else None
    if loop is not None:
        loop.initialize()  # inside initialization mode, to a fixed point (stepper.c)
    else:
        _python_initialize(bindings, signals)
    for name in system.order:
        system.components[name].exit_initialization()
    if loop is not None:
        loop.read_outputs()
    else:
        for b in bindings:
            b.pull()
    return bindings, signals, slot, loop


def initial_inputs(system: System) -> dict[tuple[str, str], float]:
    """The value every connected input has at t = 0 after the master's initial
    propagation (for runners that do not propagate, e.g. as SSP start values).
    Initializes the system's components; terminate them afterwards."""
    _, signals, slot, _ = _initialize(system, set(), system.scenario.step_size)
    return {(d, i): float(signals[slot[(s, o)]]) for s, o, d, i in system.connections}


def _python_initialize(bindings, signals) -> None:
    """``stepper_initialize``: inside initialization mode, so that initial inputs are seen
    as such, propagate until no signal changes (a fixed point; ``==``, so 0.0 equals -0.0),
    at least twice, at most once per component more; then set every input once more."""
    for sweep in range(max(2, len(bindings) + 1)):
        before = signals.copy()
        for b in bindings:
            b.push()
            b.pull()
        if sweep >= 1 and np.array_equal(before, signals):
            break
    for b in bindings:  # every input now holds its source's latest output
        b.push()


def _macro_step(bindings, t, h, jacobi, needs: DeferredNeeds | None = None):
    """One macro step. In Gauss-Seidel with deferred bindings (one that waits on
    something outside the process, like a bus), in the order ``gauss_seidel_schedule``
    gives, the one stepper.c's scheduled_step runs too."""
    if jacobi:
        for b in bindings:
            b.push()
        for b in bindings:
            b.step(t, h)
        for b in bindings:
            b.pull()
    elif not needs:
        for b in bindings:
            b.push()
            b.step(t, h)
            b.pull()
    else:
        for call, i in needs.schedule:
            b = bindings[i]
            if call == SET:
                b.push()
            elif call == STEP:
                b.begin(t, h) if b.deferred else b.step(t, h)
            else:
                b.finish() if b.deferred else b.pull()


SET, STEP, GET = 0, 1, 2  # stepper.c's CALL_SET, CALL_STEP, CALL_GET


def gauss_seidel_schedule(bindings, needs: DeferredNeeds) -> list[tuple[int, int]]:
    """One Gauss-Seidel step's calls, (call, binding index) in order, for a system with
    deferred bindings: a deferred binding begins its step (``STEP``: its SYNC) at the
    step's start when nothing before it in the order drives its inputs or reads its
    outputs (``DeferredNeeds.early``: every bus's cycle begins before any other
    component's work), else in order, and finishes it (``GET``: waits for its answers)
    only when a later binding reads its outputs, or at the end of the step: the same
    values reach the same readers, and the wait overlaps the other components' work."""
    ops, pending = [], list(needs.early)
    for i in pending:
        ops += [(SET, i), (STEP, i)]
    for i, b in enumerate(bindings):
        if i in needs.early:
            continue
        for p in [p for p in pending if p in needs.reads[i]]:
            ops.append((GET, p))
            pending.remove(p)
        ops += [(SET, i), (STEP, i)]
        if b.deferred:
            pending.append(i)
        else:
            ops.append((GET, i))
    return ops + [(GET, p) for p in pending]


@dataclass(frozen=True)
class DeferredNeeds:
    """The deferred bindings of a system, by index: those each binding reads (``reads``),
    and those that begin at the step's start (``early``): nothing before them in the
    order drives their inputs or reads their outputs, so beginning them first changes
    no value (with two CAN arms, arm_b's SYNC no longer waits for arm_a's answers and
    controller, docs/hardware.md)."""
    reads: list[set[int]]
    early: tuple[int, ...]  # in the order
    schedule: tuple[tuple[int, int], ...] = ()  # gauss_seidel_schedule's


def _deferred_needs(bindings) -> DeferredNeeds | None:
    """The deferred bindings' place in the step (``DeferredNeeds``); None without any."""
    if not any(b.deferred for b in bindings):
        return None
    owner = {}
    for i, b in enumerate(bindings):
        if b.deferred:
            owner.update({slot: i for slot in b.out_slots})
    reads = [{owner[int(s)] for s in b.in_index if int(s) in owner} for b in bindings]
    early, written, read = [], set(), set()  # the slots the bindings so far write and read
    for i, b in enumerate(bindings):
        if b.deferred and not written & {int(s) for s in b.in_index} and not read & set(b.out_slots):
            early.append(i)
        written.update(b.out_slots)
        read.update(int(s) for s in b.in_index)
    needs = DeferredNeeds(reads, tuple(early))
    return DeferredNeeds(reads, needs.early, tuple(gauss_seidel_schedule(bindings, needs)))


def _native(binding) -> bool:
    """stepper.c can drive it: an FMU's binding, or one that fills its own slot."""
    return isinstance(binding, FmuBinding) or native.is_slot(binding)


class Stepper:
    """One macro step at a time, for a loop that something else paces (the simulated
    device steps its physics once per SYNC). Same algorithm as ``run``."""

    def __init__(self, system: System, observed: list[tuple[str, str]]):
        self.system = system
        scenario = system.scenario
        self.h, self.jacobi, self.k = scenario.step_size, scenario.algorithm == "jacobi", 0
        self._bindings, self.signals, self._slot, self._loop = _initialize(system, set(observed), scenario.stop_time)
        self._needs = _deferred_needs(self._bindings) if self._loop is None else None
        self._rows = np.zeros((1, 0))

    def step(self) -> None:
        if self._loop is not None:
            self._loop.run(self.k, 1, self.h, self._rows)
        else:
            _macro_step(self._bindings, self.k * self.h, self.h, self.jacobi, self._needs)
        self.k += 1

    @property
    def native(self):
        """stepper.c's loop over the system (``native.NativeLoop``), or None when it steps in Python."""
        return self._loop

    def index(self, instance: str, ports: list[str]) -> np.ndarray:
        """Slots of observed outputs in ``signals``."""
        return np.array([self._slot[(instance, p)] for p in ports], dtype=np.intp)
