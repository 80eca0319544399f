"""Observers of a run, in the style of libcosim's observer interface: the recorder,
the progress bar, and the plug-ins' pacing, arming and stopping are observers of one
runner (``master.run``), not flags and hooks on it.

Call sequence: ``initialized(execution)`` once, after the initial values are
propagated and before the first step; ``step_complete(step, time)`` after steps (each
step when any observer sets ``every_step``, which also makes the master step in
Python; otherwise at least once per chunk of steps of the native loop, with the last
step done: ``master.CHUNK`` steps, or fewer when an observer's ``chunk_steps`` asks,
e.g. to react to a signal sooner); ``should_stop()`` after each ``step_complete``; ``finished(error)`` once,
also when the run fails (`error` is the exception, or None).
"""
from __future__ import annotations

import shutil
import tempfile
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from tqdm import tqdm

from .errors import CosimError

if TYPE_CHECKING:
    from .graph import System


@dataclass
class Execution:
    """What observers may read of a run in progress."""
    system: "System"
    signals: np.ndarray                  # the master's signal vector (outputs that are read)
    slot: dict[tuple[str, str], int]     # (instance, output) -> index in `signals`
    steps: int                           # steps the run will take
    step_size: float


class Observer:
    """Base of every observer; each hook does nothing by default."""

    every_step = False
    chunk_steps: int | None = None  # at most this many native steps between two step_complete

    def observed(self, system: "System") -> list[tuple[str, str]]:
        """(instance, output) pairs this observer reads from ``Execution.signals``."""
        return []

    def initialized(self, execution: Execution) -> None:
        pass

    def step_complete(self, step: int, time: float) -> None:
        pass

    def should_stop(self) -> bool:
        return False

    def finished(self, error: BaseException | None) -> None:
        pass

    def metadata(self) -> dict:
        """Entries for the run's metadata.json."""
        return {}

    def files(self) -> dict[str, object]:
        """Extra JSON files of the run (file name -> payload), written atomically with
        the results."""
        return {}


MEMORY_LIMIT = 1 << 30  # bytes of trace kept in memory; a larger trace goes to a file on disk


def trace_buffer(rows: int, columns: int, *, limit: int | None = None, folder: str | None = None) -> np.ndarray:
    """Room for a trace: in memory up to `limit` bytes, else a memory-mapped file in
    `folder` (the temporary folder), which the OS writes out as it fills, so memory stays
    bounded. A trace that does not fit the disk either is refused before the run starts."""
    need = rows * columns * 8
    if need <= (MEMORY_LIMIT if limit is None else limit):
        return np.empty((rows, columns))
    folder = folder or tempfile.gettempdir()
    free = shutil.disk_usage(folder).free
    if need > 0.9 * free:
        raise CosimError(f"the run would record {rows} steps x {columns} signals = {need / 2**30:.1f} GiB, more "
                         f"than the {free / 2**30:.1f} GiB free in {folder}: shorten the run, record fewer signals, "
                         "or lengthen the step")
    handle = tempfile.NamedTemporaryFile(dir=folder, prefix="exo_cosim_trace_", suffix=".f64", delete=True)
    return np.memmap(handle, dtype=np.float64, mode="w+", shape=(rows, columns))  # the file goes with the array


class TimeSeriesRecorder(Observer):
    """Records signals (``instance.port``; inputs resolve to their sources) at every
    `stride`-th communication point: row k is ``t = k * stride * step_size``. The trace
    holds only those rows: its memory is the recorded rows', not the run's steps'. With
    stride 1 the native loop writes rows straight into the trace (``rows``); otherwise
    into a chunk's scratch rows, of which every `stride`-th is kept."""

    HAND_OVER = 1024  # rows gathered before they go to the sink

    def __init__(self, refs, stride: int = 1, sink=None):
        self.refs = list(refs)
        self.stride = stride
        self.sink = sink  # gets the finished rows as they come (recorder.ResultStream: the results file during the run)
        self._handed = 0
        self.columns: list[str] = []
        self.data = np.zeros((1, 0))
        self.index = np.zeros(0, dtype=np.intp)
        self._filled = 0
        self._signals = None
        self._sources = None
        self._scratch = (0, np.zeros((0, 0)))  # the first step of the chunk the native loop fills, its rows

    def sources(self, system: "System") -> dict[str, tuple[str, str]]:
        """label -> (instance, output), in recording order (resolved once per system:
        the master asks three times a run)."""
        if self._sources is None or self._sources[0] is not system:
            self._sources = (system, dict(item for ref in self.refs for item in system.signal(ref)))
        return dict(self._sources[1])

    def observed(self, system: "System") -> list[tuple[str, str]]:
        return list(self.sources(system).values())

    def initialized(self, execution: Execution) -> None:
        recorded = self.sources(execution.system)
        self.columns = list(recorded)
        self.index = np.array([execution.slot[s] for s in recorded.values()], dtype=np.intp)
        self.data = trace_buffer(execution.steps // self.stride + 1, len(recorded))
        self._signals = execution.signals
        np.take(self._signals, self.index, out=self.data[0])
        self._filled = self._handed = 0
        if self.sink is not None:
            self.sink.start(self.columns, self.stride)

    def index_for(self, system: "System", slot: dict) -> np.ndarray:
        """The slots of the recorded signals (before ``initialized``)."""
        return np.array([slot[s] for s in self.sources(system).values()], dtype=np.intp)

    def rows(self, first: int, count: int) -> np.ndarray:
        """The rows of steps first+1 .. first+count, for the native loop to fill: the
        trace's own, or (stride > 1) scratch rows that ``filled_native`` thins out."""
        if self.stride == 1:
            return self.data[first + 1:first + 1 + count]
        scratch = self._scratch[1]
        if scratch.shape != (count, self.index.size):
            scratch = np.empty((count, self.index.size))
        self._scratch = (first, scratch)
        return scratch

    def step_complete(self, step: int, time: float) -> None:
        if step > self._filled:
            if step == self._filled + 1 and step % self.stride == 0:  # stepped in Python: copy this row
                np.take(self._signals, self.index, out=self.data[step // self.stride])
            self._filled = step
            self._hand_over(self.HAND_OVER)

    def _hand_over(self, at_least: int) -> None:
        """Give the sink the rows finished since the last time, once there are `at_least`."""
        done = self._filled // self.stride + 1
        if self.sink is not None and done - self._handed >= max(at_least, 1):
            self.sink.write(self.data[self._handed:done], self._handed)
            self._handed = done

    def filled_native(self, last_step: int) -> None:
        """The native loop has written every row up to `last_step`."""
        if self.stride > 1:
            first, scratch = self._scratch
            kept = np.arange(-first % self.stride or self.stride, last_step - first + 1, self.stride)  # steps - first
            self.data[(first + kept) // self.stride] = scratch[kept - 1]
        self._filled = last_step
        self._hand_over(self.HAND_OVER)

    @property
    def steps(self) -> int:
        """The steps recorded so far (all of the run's, once it completes)."""
        return self._filled

    def finished(self, error: BaseException | None) -> None:
        self.data = self.data[:self._filled // self.stride + 1]
        if error is None:
            self._hand_over(1)


class ProgressBar(Observer):
    """A tqdm bar over the run's steps."""

    def __init__(self, label: str):
        self.label = label
        self._bar = None
        self._done = 0

    def initialized(self, execution: Execution) -> None:
        self._bar = tqdm(total=execution.steps, desc=self.label, unit="step", unit_scale=True,
                         mininterval=0.5, leave=False)

    def step_complete(self, step: int, time: float) -> None:
        if step - self._done >= 500 or step == self._bar.total:
            self._bar.update(step - self._done)
            self._done = step

    def finished(self, error: BaseException | None) -> None:
        if self._bar is not None:
            self._bar.close()
