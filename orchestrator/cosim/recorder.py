"""Results on disk: CSV of the recorded signals, JSON, figures, each written to a
temporary file and renamed into place (``atomic_path``, the one atomic-write helper),
so a run killed midway leaves no partial results file."""
from __future__ import annotations

import csv
import functools
import io
import json
import os
import shutil
import subprocess
import tempfile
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


def write_csv(path: Path, columns: list[str], data: np.ndarray) -> None:
    """RFC 4180: a matrix element's name (``J[1,2]``) is quoted, so the header keeps one
    field per column for any CSV reader."""
    header = io.StringIO()
    csv.writer(header, lineterminator="").writerow(columns)
    with atomic_path(path) as tmp:
        np.savetxt(tmp, data, delimiter=",", header=header.getvalue(), comments="", fmt="%.17g")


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
