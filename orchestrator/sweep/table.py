"""A sweep's results: one Parquet table, a row per run, and its metadata beside it.

``runs.parquet`` has, per run: ``run`` (its index in the matrix), ``key`` (its hash),
``scenario``, the axis and draw values, ``sample`` and ``replicate``, ``seed`` (the
run's seed parameters, as JSON), every metric flattened (``mean.L2_e``,
``arms.a.L2_e``), ``status`` ("ok" or "error"), ``error``, ``duration`` (s, on the
worker), ``worker`` and ``finished`` (UTC). ``sweep.json`` holds the sweep file, the
revision, the FMUs (GUID and hash) and the cluster.

The table is rewritten whole and atomically (``atomic_path``) when the first run
finishes, then at most once a second, and at the end, so a sweep killed at any point
leaves a complete table of the runs finished by its last write, and ``--resume`` runs
only the rest. Its pages carry CRCs. A metric that is not a finite number (paper B's
indices over samples its law refused) is an empty cell.

``--resume`` trusts a table only after ``read_previous`` and ``load`` have checked it,
before any cluster starts, each failure a one-line ``ScenarioError`` naming the file
and what is wrong: a regular file (not a symbolic link, a folder, empty), readable as
Parquet with its page CRCs, no more rows than a matrix may have, this sweep's
``sweep.json`` beside it, the columns and types this sweep writes, every key a run key
and unique, every status "ok" or "error", and in a row marked ok a finite duration and
finite metrics; a row whose key is in the matrix must have that run's index, scenario
and labels. Rows of keys not in the matrix (another revision, an edited axis) are
dropped and counted.
"""
from __future__ import annotations

import json
import math
import os
import re
import stat
import time
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from ..cosim import ScenarioError, atomic_path, os_error_reason, write_json

TABLE, METADATA = "runs.parquet", "sweep.json"
HEAD = ("run", "key", "scenario")
TAIL = ("sample", "replicate", "seed", "status", "error", "duration", "worker", "finished")
INTEGER_COLUMNS = ("run", "sample", "replicate")
FLOAT_COLUMNS = ("duration",)
STATUSES = ("ok", "error")
KEY = re.compile(r"[0-9a-f]{24}")   # plan.run_key
RESUME_HINT = "move it away, or run without --resume"


def flatten(metrics: dict, prefix: str = "") -> dict[str, float]:
    """{"mean": {"L2_e": x}} -> {"mean.L2_e": x}; lists get [1], [2] ..."""
    out = {}
    for k, v in metrics.items():
        name = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(flatten(v, name + "."))
        elif isinstance(v, (list, tuple)):
            out.update({f"{name}[{i + 1}]": _number(x) for i, x in enumerate(v)})
        else:
            out[name] = _number(v)
    return out


def _number(v) -> float | None:
    """A metric's cell: a finite number, or None (empty) for anything else, NaN and
    infinities included."""
    if isinstance(v, bool):
        return float(v)
    if isinstance(v, (int, float)) and math.isfinite(v):
        return float(v)
    return None


class ResultsTable:
    """The rows of one sweep, kept in memory and written to ``folder``."""

    def __init__(self, folder: Path, labels: list[str], label_types: dict[str, str], *, every: float = 1.0):
        self.folder = Path(folder)
        self.labels = [name for name in labels if name not in HEAD]  # "scenario" is a column anyway
        self.label_types = dict(label_types)
        self.rows: dict[str, dict] = {}   # key -> row
        self.metric_names: list[str] = []
        self.every = every
        self._written = -float("inf")   # the first finished run is written at once
        self._dirty = False

    @property
    def path(self) -> Path:
        return self.folder / TABLE

    # ------------------------------------------------------------------ rows
    def add(self, row: dict) -> None:
        for name in row:
            if name not in HEAD and name not in TAIL and name not in self.labels and name not in self.metric_names:
                self.metric_names.append(name)
        self.rows[row["key"]] = row
        self._dirty = True

    def columns(self) -> list[str]:
        return [*HEAD, *self.labels, *TAIL, *self.metric_names]

    def arrow(self) -> pa.Table:
        rows = sorted(self.rows.values(), key=lambda r: r["run"])
        arrays, fields = [], []
        for name in self.columns():
            values = [r.get(name) for r in rows]
            kind = self._type(name)
            if kind == pa.float64():
                values = [None if v is None else float(v) for v in values]
            arrays.append(pa.array(values, type=kind))
            fields.append(pa.field(name, kind))
        return pa.Table.from_arrays(arrays, schema=pa.schema(fields))

    def _type(self, name: str):
        if name in INTEGER_COLUMNS:
            return pa.int64()
        if name in FLOAT_COLUMNS or name in self.metric_names:
            return pa.float64()
        if name in self.labels:
            return {"float": pa.float64(), "int": pa.int64(), "bool": pa.bool_()}.get(self.label_types.get(name),
                                                                                     pa.string())
        return pa.string()

    # ------------------------------------------------------------------ files
    def write(self) -> None:
        table = self.arrow()
        with atomic_path(self.path) as tmp:
            pq.write_table(table, tmp, write_page_checksum=True)
        self._written = time.monotonic()
        self._dirty = False

    def write_if_due(self) -> bool:
        if self._dirty and time.monotonic() - self._written >= self.every:
            self.write()
            return True
        return False

    def read_previous(self, sweep: str, *, max_rows: int) -> list[dict]:
        """The rows an earlier run of the sweep named `sweep` left in the folder (none if
        there is no table), checked whole (module docstring) before anything runs."""
        path = self.path
        try:
            st = os.lstat(path)
        except FileNotFoundError:
            return []
        except (OSError, ValueError) as e:
            raise self._error("file", os_error_reason(e))
        if stat.S_ISLNK(st.st_mode):
            raise self._error("file", "is a symbolic link; --resume reads only a table the sweep wrote there")
        if stat.S_ISDIR(st.st_mode):
            raise self._error("file", "is a folder, not the sweep's Parquet table")
        if not stat.S_ISREG(st.st_mode):
            raise self._error("file", "is not a regular file")
        if st.st_size == 0:
            raise self._error("file", "is empty (0 bytes), not a Parquet table")
        self._check_metadata(sweep)
        try:
            parquet = pq.ParquetFile(path, page_checksum_verification=True)
            count = parquet.metadata.num_rows
            if count > max_rows:
                raise self._error("file", f"has {count:,} rows, more than a sweep's {max_rows:,} runs")
            data = parquet.read()
        except ScenarioError:
            raise
        except Exception as e:  # pyarrow's ArrowInvalid, OSError (a CRC, a truncated page), thrift's errors
            raise self._error("file", f"not a readable Parquet table ({_first_line(e)})") from None
        self._check_schema(data.schema)
        rows = data.to_pylist()
        self._check_rows(rows)
        return rows

    def load(self, rows: list[dict], expected: dict[str, dict]) -> tuple[int, int]:
        """Keep the `rows` (``read_previous``) whose keys are in `expected` (key -> the
        run's index, scenario and labels, which the row must have); the rows kept and
        the rows dropped (another revision, another matrix)."""
        kept = dropped = 0
        for row in rows:
            want = expected.get(row["key"])
            if want is None:
                dropped += 1
                continue
            for name, value in want.items():
                if not _same(row.get(name), value):
                    raise self._error(name, f"the row of key {row['key']} (run {row['run']}) has {row.get(name)!r}, "
                                      f"but that run of the matrix has {value!r}: the table was changed")
            self.add({k: v for k, v in row.items() if v is not None or k in HEAD or k in TAIL})
            kept += 1
        self._dirty = dropped > 0
        return kept, dropped

    # ------------------------------------------------------------------ checks of a previous table
    def _error(self, field_name: str, why: str) -> ScenarioError:
        return ScenarioError(self.path, field_name, f"{why}; {RESUME_HINT}")

    def _check_metadata(self, sweep: str) -> None:
        path = self.folder / METADATA
        try:
            meta = json.loads(path.read_text())
        except FileNotFoundError:
            raise self._error("file", f"has no {METADATA} beside it: not a table this sweep wrote") from None
        except (OSError, ValueError) as e:
            raise self._error("file", f"its {METADATA} cannot be read ({_first_line(e)})") from None
        name = meta.get("sweep") if isinstance(meta, dict) else None
        if name != sweep:
            raise self._error("file", f"belongs to the sweep {name!r} ({METADATA}), not to {sweep!r}")
        labels = meta.get("labels")
        if not isinstance(labels, list) or [n for n in labels if n not in HEAD] != self.labels:
            raise self._error("file", f"was written for the axes and draws {labels!r} ({METADATA}), this sweep "
                              f"has {self.labels!r}")

    def _check_schema(self, schema: pa.Schema) -> None:
        names = schema.names
        if len(set(names)) != len(names):
            raise self._error("file", "has a column twice")
        for name in (*HEAD, *self.labels, *TAIL):
            if name not in names:
                raise self._error(name, f"no such column: not this sweep's table (its columns: "
                                  f"{', '.join(names[:12])}{', ...' if len(names) > 12 else ''})")
            if schema.field(name).type != self._type(name):
                raise self._error(name, f"is {schema.field(name).type}, this sweep writes {self._type(name)}")
        for name in names:
            if name not in HEAD and name not in TAIL and name not in self.labels and \
                    schema.field(name).type != pa.float64():
                raise self._error(name, f"is {schema.field(name).type}, and a metric is double (float64)")

    def _check_rows(self, rows: list[dict]) -> None:
        own = (*HEAD, *self.labels, *TAIL)
        seen = set()
        for row in rows:
            key, run = row.get("key"), row.get("run")
            if not isinstance(key, str) or not KEY.fullmatch(key):
                raise self._error("key", f"{key!r} (run {run}) is not a run key (24 hex digits)")
            if key in seen:
                raise self._error("key", f"{key} is there twice")
            seen.add(key)
            if not isinstance(run, int) or run < 0:
                raise self._error("run", f"{run!r} (key {key}) is not a run index")
            status = row.get("status")
            if status not in STATUSES:
                raise self._error("status", f"run {run}: {status!r} is not one of {', '.join(STATUSES)}")
            if status != "ok":
                continue
            duration = row.get("duration")
            if not (isinstance(duration, float) and math.isfinite(duration) and duration >= 0):
                raise self._error("duration", f"run {run} is marked ok, but its duration is {duration!r}")
            for name, value in row.items():
                if name not in own and value is not None and not math.isfinite(value):
                    raise self._error(name, f"run {run} is marked ok, but its value is {value}: a run's metrics "
                                      "are finite numbers (or empty)")

    def write_metadata(self, payload: dict) -> None:
        write_json(self.folder / METADATA, payload)


def read(folder: Path) -> list[dict]:
    """The rows of a sweep's table, by run index."""
    return sorted(pq.read_table(Path(folder) / TABLE).to_pylist(), key=lambda r: r["run"])


def read_metadata(folder: Path) -> dict:
    return json.loads((Path(folder) / METADATA).read_text())


def _first_line(e: BaseException) -> str:
    text = str(e).strip()
    return text.splitlines()[0] if text else type(e).__name__


def _same(a, b) -> bool:
    """Equal as a table cell: 1 and 1.0 are (an int axis value in a float column), True
    and 1 are not."""
    return a == b and isinstance(a, bool) == isinstance(b, bool) and isinstance(a, str) == isinstance(b, str)
