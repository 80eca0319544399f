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
only the rest.
"""
from __future__ import annotations

import json
import time
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from ..cosim import atomic_path, write_json

TABLE, METADATA = "runs.parquet", "sweep.json"
HEAD = ("run", "key", "scenario")
TAIL = ("sample", "replicate", "seed", "status", "error", "duration", "worker", "finished")
INTEGER_COLUMNS = ("run", "sample", "replicate")
FLOAT_COLUMNS = ("duration",)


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
    if isinstance(v, bool):
        return float(v)
    if isinstance(v, (int, float)):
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
            pq.write_table(table, tmp)
        self._written = time.monotonic()
        self._dirty = False

    def write_if_due(self) -> bool:
        if self._dirty and time.monotonic() - self._written >= self.every:
            self.write()
            return True
        return False

    def load(self, keep: set[str]) -> tuple[int, int]:
        """The rows of an earlier run of this sweep whose keys are in `keep`; the rows
        kept and the rows dropped (another revision, another matrix)."""
        if not self.path.is_file():
            return 0, 0
        kept = dropped = 0
        for row in pq.read_table(self.path).to_pylist():
            if row.get("key") in keep:
                self.add({k: v for k, v in row.items() if v is not None or k in HEAD or k in TAIL})
                kept += 1
            else:
                dropped += 1
        self._dirty = dropped > 0
        return kept, dropped

    def write_metadata(self, payload: dict) -> None:
        write_json(self.folder / METADATA, payload)


def read(folder: Path) -> list[dict]:
    """The rows of a sweep's table, by run index."""
    return sorted(pq.read_table(Path(folder) / TABLE).to_pylist(), key=lambda r: r["run"])


def read_metadata(folder: Path) -> dict:
    return json.loads((Path(folder) / METADATA).read_text())
