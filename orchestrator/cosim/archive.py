"""FMU archives: checked before anything is extracted, extracted once per process and
shared by every instance of the same file, removed when the last instance ends (and at
exit, on every path).

Checks, each a one-line ``ArchiveError`` naming the file:
- it is a zip archive, with a ``modelDescription.xml`` that parses;
- no member has an absolute path, a ``..`` part or is a symbolic link (zip slip);
- the uncompressed total, from the archive's headers, stays under ``MAX_UNCOMPRESSED``
  (a 2 MB archive that expands to 2 GiB is refused before one byte is written);
- before an instance is made, it has the binary for this platform
  (``binaries/linux64/<modelIdentifier>.so``; the message names the platform folders it
  has), and its model identifier is a C identifier (it names that file);
- extraction reads each member to the size its header gives, no further, so a member
  whose header understates its size stays bounded; its data then fails the CRC check,
  and that, or any other corrupt member (zlib's errors, a truncated archive, an
  unknown compression method, an encrypted member), is an ``ArchiveError`` naming it.
"""
from __future__ import annotations

import atexit
import os
import shutil
import stat
import tempfile
import re
import threading
import zipfile
import zlib
from pathlib import Path, PurePosixPath

import fmpy
from fmpy import read_model_description

from .errors import CosimError, one_line, schema_error
from .userpaths import reason

MAX_UNCOMPRESSED = 512 * 2**20  # bytes: our FMUs are under 1 MB; a model with large tables fits
# what a corrupt member raises while it is read: a bad CRC or a truncated archive (BadZipFile,
# EOFError), bad deflate data (zlib.error), an unknown method (NotImplementedError), a
# password (RuntimeError), a bad header (ValueError)
CORRUPT = (zipfile.BadZipFile, zlib.error, EOFError, NotImplementedError, RuntimeError, ValueError)
_IDENTIFIER = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


class ArchiveError(CosimError):
    """An FMU file is not a usable archive; the message names the file and why."""


def check(path: Path) -> int:
    """Validate the archive at `path` (see the module doc); its uncompressed size."""
    try:
        with zipfile.ZipFile(path) as z:
            infos = z.infolist()
    except zipfile.BadZipFile:
        raise ArchiveError(f"{path}: not an FMU (not a zip archive)") from None
    except OSError as e:
        raise ArchiveError(f"{path}: cannot read: {reason(e)}") from None
    except CORRUPT as e:
        raise ArchiveError(f"{path}: not a readable zip archive: {reason(e)}") from None
    total = 0
    names = set()
    for info in infos:
        member = PurePosixPath(info.filename.replace("\\", "/"))
        if member.is_absolute() or ".." in member.parts or (info.filename[1:2] == ":"):
            raise ArchiveError(f"{path}: member {info.filename!r} would be extracted outside the FMU's folder")
        if stat.S_ISLNK(info.external_attr >> 16):
            raise ArchiveError(f"{path}: member {info.filename!r} is a symbolic link")
        total += info.file_size
        names.add(info.filename)
    if total > MAX_UNCOMPRESSED:
        raise ArchiveError(f"{path}: expands to {total / 2**20:.0f} MiB, above the limit of "
                           f"{MAX_UNCOMPRESSED / 2**20:.0f} MiB (orchestrator.cosim.archive.MAX_UNCOMPRESSED)")
    if "modelDescription.xml" not in names:
        raise ArchiveError(f"{path}: not an FMU (no modelDescription.xml)")
    return total


def model_description(path: Path):
    """fmpy's model description of a checked archive; malformed XML is an ArchiveError."""
    check(path)
    try:
        return read_model_description(str(path))
    except Exception as e:  # lxml's and fmpy's own validation errors
        raise ArchiveError(f"{path}: modelDescription.xml: {_parse_error(e)}") from None


def _parse_error(e: Exception) -> str:
    """The one line a parse error of a model description gets: fmpy's schema error's
    first entry, or lxml's message, with its line and column."""
    if (schema := schema_error(e)) is not None:
        return f"not valid against the FMI schema: {schema}"
    return one_line(e)


def require_binary(path: Path, model_identifier: str, fmi_version: int = 2) -> str:
    """The member of this platform's binary, or an ArchiveError that says which platform
    folder is expected and which the archive has (FMI 2.0's ``linux64``, FMI 3.0's
    ``x86_64-linux``)."""
    if not isinstance(model_identifier, str) or not _IDENTIFIER.fullmatch(model_identifier):
        raise ArchiveError(f"{path}: modelDescription.xml: the model identifier {model_identifier!r} is not a C "
                           "identifier (it names the binary's file)")
    platform = fmpy.platform_tuple if fmi_version == 3 else fmpy.platform
    folder = f"binaries/{platform}"
    member = f"{folder}/{model_identifier}{fmpy.sharedLibraryExtension}"
    try:
        with zipfile.ZipFile(path) as z:
            names = [i.filename.replace("\\", "/") for i in z.infolist() if not i.is_dir()]
    except (OSError, *CORRUPT) as e:
        raise ArchiveError(f"{path}: cannot read: {reason(e)}") from None
    if member in names:
        return member
    in_folder = [n[len(folder) + 1:] for n in names if n.startswith(folder + "/")]
    platforms = sorted({n.split("/")[1] for n in names if n.startswith("binaries/") and n.count("/") >= 2})
    if in_folder:
        has = f"{folder}/ holds {', '.join(in_folder)}"
    elif platforms:
        has = f"it has binaries for {', '.join(platforms)} only"
    else:
        has = "it has no binaries/ folder"
    sources = any(n.startswith("sources/") for n in names)
    raise ArchiveError(f"{path}: no binary for this platform ({platform}): expected {member}; {has}"
                       + ("; it carries its sources: `fmpy compile` builds one" if sources else ""))


def _extract(path: Path, folder: str) -> None:
    """Every member of the checked archive at `path` into `folder`, one at a time, so
    that a corrupt one is named."""
    with zipfile.ZipFile(path) as z:
        for info in z.infolist():
            try:
                z.extract(info, folder)
            except CORRUPT as e:
                raise ArchiveError(f"{path}: member {info.filename!r} is corrupt: {reason(e)}") from None
            except OSError as e:
                raise ArchiveError(f"{path}: member {info.filename!r} cannot be extracted to {folder}: "
                                   f"{reason(e)}") from None


class _Extractions:
    """Extracted archives by (path, size, mtime), with a count of their users."""

    def __init__(self):
        self._lock = threading.Lock()
        self._dirs: dict[tuple, list] = {}  # key -> [folder, users]

    def acquire(self, path: Path) -> tuple[tuple, str]:
        st = path.stat()
        key = (str(path.resolve()), st.st_size, st.st_mtime_ns)
        with self._lock:
            entry = self._dirs.get(key)
            if entry is None:
                check(path)
                folder = tempfile.mkdtemp(prefix="exo_cosim_fmu_")
                try:
                    _extract(path, folder)
                except BaseException:
                    shutil.rmtree(folder, ignore_errors=True)
                    raise
                entry = self._dirs[key] = [folder, 0]
            entry[1] += 1
            return key, entry[0]

    def release(self, key: tuple) -> None:
        with self._lock:
            entry = self._dirs.get(key)
            if entry is None:
                return
            entry[1] -= 1
            if entry[1] <= 0:
                del self._dirs[key]
                shutil.rmtree(entry[0], ignore_errors=True)

    def clear(self) -> None:
        with self._lock:
            for folder, _ in self._dirs.values():
                shutil.rmtree(folder, ignore_errors=True)
            self._dirs.clear()

    def folders(self) -> list[str]:
        with self._lock:
            return [folder for folder, _ in self._dirs.values() if os.path.isdir(folder)]


EXTRACTIONS = _Extractions()
atexit.register(EXTRACTIONS.clear)
