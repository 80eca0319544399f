"""Paths the user names: a scenario, sweep or FMU file, an ``--out`` folder, an export's
target. Each is checked before any work, and every refusal of the operating system
(ENAMETOOLONG, ENOTDIR, EACCES, EISDIR, ELOOP, EROFS, ...) is one line, ``PathError``,
naming what the path is for, the path and the reason.

- ``file_problem(path)``: why `path` is not a readable regular file, or None (no
  exception: the caller words the error, e.g. as a ``ScenarioError`` of its field);
- ``input_file(path, what)``: the same as a ``PathError``;
- ``output_folder(path, what, replaced=...)``: a results folder, probed by creating
  what the run will create there (so ``--out /dev/null/x`` fails at once, not after the
  run); ``replaced``: the folder is published whole by a rename from a sibling
  ``.NAME.partial-PID@HOST-XXXXXXXX`` folder (``recorder.fresh_folder``), which must fit
  the file system's name limit too;
- ``output_file(path, what)``: a file written atomically from a sibling temporary;
- ``remove_stale_partials(path)``: the partial folders that processes of this machine
  which no longer exist left beside `path` (a SIGKILL skips every cleanup).

Name lengths are checked against the file system's own limits (``os.pathconf``:
NAME_MAX per name, PATH_MAX in all; 255 and 4096 where it does not say).
"""
from __future__ import annotations

import errno
import hashlib
import os
import re
import shutil
import socket
import stat
import tempfile
from pathlib import Path

from .errors import PathError

DEFAULT_NAME_MAX, DEFAULT_PATH_MAX = 255, 4096
RANDOM_CHARS = 8  # what tempfile adds to a prefix
HOST = hashlib.sha256(socket.gethostname().encode()).hexdigest()[:6]
_PARTIAL = re.compile(r"(\d+)@([0-9a-f]{6})-")


def reason(e: BaseException) -> str:
    """An OSError as its text and errno name: ``File name too long (ENAMETOOLONG)``."""
    if isinstance(e, OSError) and e.errno:
        name = errno.errorcode.get(e.errno)
        text = e.strerror or os.strerror(e.errno)
        return f"{text} ({name})" if name else text
    if isinstance(e, ValueError) and "null" in str(e):
        return "contains a NUL character"
    return str(e).splitlines()[0] if str(e) else type(e).__name__


def name_limits(path: Path) -> tuple[int, int]:
    """NAME_MAX and PATH_MAX of the file system that holds (or would hold) `path`."""
    folder = Path(os.path.abspath(path))
    for place in (folder, *folder.parents):
        try:
            if place.is_dir():
                return (os.pathconf(place, "PC_NAME_MAX") or DEFAULT_NAME_MAX,
                        os.pathconf(place, "PC_PATH_MAX") or DEFAULT_PATH_MAX)
        except (OSError, ValueError):
            continue
    return DEFAULT_NAME_MAX, DEFAULT_PATH_MAX


def check_names(path: Path, what: str, *, sibling: str = "", sibling_extra: int = 0) -> None:
    """Every name of `path` within NAME_MAX and the whole within PATH_MAX; the last name
    also leaves `sibling_extra` bytes for the temporary `sibling` written beside it."""
    path = Path(path)
    name_max, path_max = name_limits(path)
    parts = [p for p in path.parts if p not in ("/", "")]
    for i, part in enumerate(parts):
        size = len(os.fsencode(part))
        extra = sibling_extra if i == len(parts) - 1 else 0
        if size + extra > name_max:
            short = part if len(part) <= 40 else part[:20] + "..." + part[-12:]
            beside = (f"; the {sibling} written beside it adds {extra}" if extra else "")
            raise PathError(path, f"the name {short!r} is {size} bytes{beside}, above the {name_max} this file "
                            "system allows for one name (NAME_MAX)", what)
    total = len(os.fsencode(os.path.abspath(path))) + sibling_extra
    if total > path_max:
        raise PathError(path, f"the path is {total} bytes, above the {path_max} this file system allows (PATH_MAX)",
                        what)


def file_problem(path: Path) -> str | None:
    """Why `path` is not a readable regular file ("does not exist", "is a folder", the
    OS's reason), or None when it is one."""
    try:
        st = os.stat(path)
    except FileNotFoundError:
        return "does not exist"
    except NotADirectoryError:
        return f"does not exist ({_not_a_folder(Path(path))} is not a folder)"
    except (OSError, ValueError) as e:
        return reason(e)
    if stat.S_ISDIR(st.st_mode):
        return "is a folder, not a file"
    if not stat.S_ISREG(st.st_mode):  # a FIFO or a device would block or never end
        return "is not a regular file"
    if os.access(path, os.R_OK):  # one call (a worker checks a run's FMUs each run); open says why not
        return None
    try:
        with open(path, "rb"):
            pass
    except OSError as e:
        return f"cannot be read: {reason(e)}"
    return None


def input_file(path: Path, what: str, missing_hint: str = "") -> Path:
    """`path` if it is a readable regular file, else a ``PathError`` (with
    `missing_hint` when it does not exist)."""
    problem = file_problem(path)
    if problem is not None:
        raise PathError(path, problem + (missing_hint if problem == "does not exist" else ""), what)
    return Path(path)


def exists(path: Path) -> bool:
    """Whether `path` exists; False for a path the OS refuses to look up (too long, a
    loop): the caller's open then says why."""
    try:
        return os.path.exists(path)
    except (OSError, ValueError):
        return False


def partial_prefix(path: Path) -> str:
    """The prefix of the folder a run of this process fills before it becomes `path`."""
    return f".{Path(path).name}.partial-{os.getpid()}@{HOST}-"


def remove_stale_partials(path: Path) -> list[Path]:
    """Remove the ``.NAME.partial-PID@HOST-*`` folders beside `path` whose process (on
    this machine) is gone; those of live processes, of other machines and of the
    earlier naming without a PID are left alone. The folders removed."""
    path = Path(path)
    head = f".{path.name}.partial-"
    removed = []
    try:
        entries = list(os.scandir(path.parent if str(path.parent) else "."))
    except (OSError, ValueError):
        return removed
    for entry in entries:
        if not entry.name.startswith(head):
            continue
        m = _PARTIAL.match(entry.name[len(head):])
        if m is None or m.group(2) != HOST or _alive(int(m.group(1))):
            continue
        try:
            if entry.is_dir(follow_symlinks=False):
                shutil.rmtree(entry.path, ignore_errors=True)
                removed.append(Path(entry.path))
        except OSError:
            continue
    return removed


def output_folder(path: Path, what: str = "--out", *, replaced: bool = True) -> Path:
    """`path` as a results folder, probed before any work: its names fit, it is a
    folder if it exists, its parent folders can be made and written. With `replaced`,
    the run publishes it whole by renaming a sibling partial folder over it (a probe
    folder of that name is made and removed, and stale ones of dead runs are removed);
    without, files are written into it (it is made, and a probe file written in it)."""
    path = Path(path)
    if path.name in ("", ".", ".."):
        raise PathError(path, "must end in a folder's name (not /, . or ..)", what)
    extra = len(partial_prefix(path)) - len(path.name) + RANDOM_CHARS if replaced else 0
    check_names(path, what, sibling="partial folder", sibling_extra=extra)
    _must_be_folder_if_there(path, what)
    _make_folders(path.parent if replaced else path, path, what)
    try:
        if replaced:
            remove_stale_partials(path)
            os.rmdir(tempfile.mkdtemp(dir=path.parent, prefix=partial_prefix(path)))
        else:
            fd, probe = tempfile.mkstemp(dir=path, prefix=".exo-cosim-probe-")
            os.close(fd)
            os.unlink(probe)
    except OSError as e:
        where = path.parent if replaced else path
        raise PathError(path, f"cannot write in {where}: {reason(e)}", what) from None
    return path


def output_file(path: Path, what: str) -> Path:
    """`path` as a file written atomically (``recorder.atomic_path``: a temporary
    ``.NAME.XXXXXXXX.SUFFIX`` beside it, renamed over it), probed before any work."""
    path = Path(path)
    if path.name in ("", ".", ".."):
        raise PathError(path, "must end in a file's name (not /, . or ..)", what)
    check_names(path, what, sibling="temporary file", sibling_extra=2 + RANDOM_CHARS + len(path.suffix))
    try:
        st = os.stat(path)
    except (FileNotFoundError, NotADirectoryError):
        st = None
    except (OSError, ValueError) as e:
        raise PathError(path, reason(e), what) from None
    if st is not None and stat.S_ISDIR(st.st_mode):
        raise PathError(path, "is a folder; give a file's path", what)
    _make_folders(path.parent, path, what)
    try:
        fd, probe = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=path.suffix)
        os.close(fd)
        os.unlink(probe)
    except OSError as e:
        raise PathError(path, f"cannot write in {path.parent}: {reason(e)}", what) from None
    return path


# ---------------------------------------------------------------------- helpers
def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (OSError, OverflowError):  # EPERM: someone else's, alive
        return True
    return True


def _not_a_folder(path: Path) -> Path:
    """The first part of `path` that exists and is not a folder."""
    for place in (*reversed(path.parents), path):
        try:
            if place.exists() and not place.is_dir():
                return place
        except OSError:
            break
    return path


def _must_be_folder_if_there(path: Path, what: str) -> None:
    try:
        st = os.stat(path)
    except FileNotFoundError:
        return
    except NotADirectoryError:
        raise PathError(path, f"{_not_a_folder(path)} is not a folder", what) from None
    except (OSError, ValueError) as e:
        raise PathError(path, reason(e), what) from None
    if not stat.S_ISDIR(st.st_mode):
        raise PathError(path, "exists and is not a folder", what)


def _make_folders(folder: Path, path: Path, what: str) -> None:
    """Make `folder` (and its parents) for `path`, the path the user named."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError):
        raise PathError(path, f"{_not_a_folder(folder)} is not a folder", what) from None
    except (OSError, ValueError) as e:
        failed = getattr(e, "filename", None) or folder
        raise PathError(path, f"cannot make the folder {failed}: {reason(e)}", what) from None
