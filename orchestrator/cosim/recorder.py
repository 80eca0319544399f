"""Results on disk: CSV of the recorded signals, JSON, figures, each written to a
temporary file and renamed into place (``atomic_path``, the one atomic-write helper),
so a run killed midway leaves no partial results file."""
from __future__ import annotations

import csv
import functools
import io
import json
import os
import queue
import shutil
import subprocess
import tempfile
import threading
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from .paths import SOURCE_TREE
from .userpaths import partial_prefix, remove_stale_partials


def umask() -> int:
    """The process's umask, read without changing it (os.umask sets it, and another
    thread creating a file meanwhile would get the wrong mode): Linux's /proc first."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


@contextmanager
def atomic_path(path: Path):
    """Yield a temporary path beside `path`; rename it over `path` on success only. The
    file gets the mode a plain open would give it (0666 less the umask), not mkstemp's
    0600."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=path.suffix)
    try:
        os.fchmod(fd, 0o666 & ~umask())
    finally:
        os.close(fd)
    try:
        yield Path(tmp)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


@contextmanager
def fresh_folder(path: Path):
    """Yield a new empty folder beside `path`; on success it replaces `path` whole (a
    directory rename), so a reader never sees one run's results beside another's files;
    on failure or interruption it is removed and `path` is left as it was. The folder is
    named ``.NAME.partial-PID@HOST-XXXXXXXX``: those that a killed process (SIGKILL runs
    no cleanup) left beside `path` are removed here, by the next run."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_partials(path)
    tmp = Path(tempfile.mkdtemp(dir=path.parent, prefix=partial_prefix(path)))
    try:
        os.chmod(tmp, 0o777 & ~umask())  # the folder a plain mkdir makes, not mkdtemp's 0700
        yield tmp
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    old = None
    if path.exists():
        old = Path(tempfile.mkdtemp(dir=path.parent, prefix=f".{path.name}.old-"))
        os.replace(path, old / path.name)
    os.replace(tmp, path)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def _csv_header(columns: list[str]) -> str:
    """RFC 4180: a matrix element's name (``J[1,2]``) is quoted, so the header keeps one
    field per column for any CSV reader."""
    header = io.StringIO()
    csv.writer(header, lineterminator="").writerow(columns)
    return header.getvalue()


def write_csv(path: Path, columns: list[str], data: np.ndarray) -> None:
    """A results.csv: the header (``_csv_header``), then every row at ``%.17g``."""
    with atomic_path(path) as tmp:
        np.savetxt(tmp, data, delimiter=",", header=_csv_header(columns), comments="", fmt="%.17g")


class CsvStream:
    """results.csv written while the run records it, the same bytes ``write_csv`` writes
    for the finished trace: the recorder hands over its finished rows (``write``) and a
    thread formats and writes them, while the master's C loop steps without the GIL.
    The file lives in the run's partial results folder (``fresh_folder``), so a run that
    fails leaves none; ``close`` waits for the last row."""

    # rows formatted per write: one formatting call holds the GIL throughout, and a
    # paced run's loop (hil) must not wait for it (4096 rows held it for ~0.2 s here, and a
    # simulated drive missed its 100 ms heartbeat); 64 rows take ~2 ms
    BLOCK = 64

    def __init__(self, path: Path, step_size: float):
        self.path, self.step_size = Path(path), step_size
        self._queue: queue.Queue = queue.Queue()
        self._thread: threading.Thread | None = None
        self._error: BaseException | None = None
        self._file = None

    def start(self, columns: list[str], stride: int) -> None:
        self._file = open(self.path, "w", encoding="utf-8")
        os.fchmod(self._file.fileno(), 0o666 & ~umask())
        self._file.write(_csv_header(["time", *columns]) + "\n")
        self._stride = stride
        self._thread = threading.Thread(target=self._drain, name="results.csv", daemon=True)
        self._thread.start()

    def write(self, rows: np.ndarray, first: int) -> None:
        """Rows `first` .. `first + len(rows) - 1` of the trace, final from now on."""
        if self._error is not None:
            raise self._error
        self._queue.put((rows, first))

    def _drain(self) -> None:
        try:
            while (item := self._queue.get()) is not None:
                rows, first = item
                line = ",".join(["%.17g"] * (rows.shape[1] + 1)) + "\n"
                for i in range(0, len(rows), self.BLOCK):
                    block = rows[i:i + self.BLOCK]
                    time = np.arange(first + i, first + i + len(block)) * self._stride * self.step_size
                    table = np.column_stack([time, block])
                    self._file.write((line * len(block)) % tuple(table.ravel().tolist()))
        except BaseException as e:  # noqa: BLE001 - raised in the run's thread by write or close
            if isinstance(e, OSError) and e.filename is None:
                e.filename = str(self.path)  # a full disk names the file it was writing
            self._error = e

    def close(self) -> None:
        """Wait for every row handed over and close the file; the writer's error, if any."""
        if self._thread is not None:
            self._queue.put(None)
            self._thread.join()
            self._thread = None
        if self._file is not None:
            self._file.close()
            self._file = None
        if self._error is not None:
            raise self._error


def write_json(path: Path, payload: dict) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(payload, indent=2, sort_keys=True) + "\n")


@functools.lru_cache(maxsize=1)
def git_revision() -> str:
    """The source tree's commit, "-dirty" with uncommitted changes, or "unknown". Looked
    up once per process: two git calls cost ~7 ms, and a sweep worker runs many runs."""
    try:
        root = SOURCE_TREE
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, timeout=10)
        rev = out.stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=root,
                               capture_output=True, text=True, timeout=10).stdout.strip()
        return (rev + ("-dirty" if dirty else "")) if rev else "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def pyplot():
    """matplotlib.pyplot on the file-only Agg backend."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def save_figure(fig, path: Path) -> None:
    """Write `fig` as a PNG at `path` (atomically) and close it."""
    plt = pyplot()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110)
    plt.close(fig)
