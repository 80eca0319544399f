"""The one reader of the results ``exo-cosim view`` shows: a new result format changes
this module only.

- **a run folder** (``run_scenario``'s files): ``results.csv`` or ``results.parquet``
  (``[record] format``; a ``time`` column, then one column per recorded signal, found by
  ``cosim.results_file``), ``metadata.json``, ``metrics.json`` and, after a
  hardware-in-the-loop run, ``events.json`` (the supervisor's events). Only the header
  (Parquet: the schema) is read when the folder opens; a signal's column is read when it
  is asked for (``Run.signals``, pyarrow's CSV or Parquet reader, only the columns asked
  for) and kept;
- **a sweep folder**: ``runs.parquet`` (a row per run) and ``sweep.json``, read with the
  sweep's own reader (``orchestrator.sweep.table``), and the runs it kept in ``runs/NNNNN``;
- **a reproduce folder**: ``report.md`` (paper A's, and paper B's section) and the figures
  it links. The tables that put the papers' values beside ours are read from the report's
  Markdown, which is the one place both papers' values stand together.

Anything else, or a file that is not what its name says (a truncated Parquet table, a
CSV row with a missing column), is a ``ResultError``: one line naming the file and what
is wrong."""
from __future__ import annotations

import csv
import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..cosim import RESULT_FILES, CosimError, file_problem, results_file
from ..sweep import table as sweep_table

METADATA, METRICS, EVENTS = "metadata.json", "metrics.json", "events.json"
RESULTS = " or ".join(RESULT_FILES.values())  # as a message names a run's results file
REPORT = "report.md"
# recorded signals whose rise is an event of the run: the controllers' barrier violation,
# paper B's safe mode, the torque saturation (blf_controller, blf_dual)
FLAG_SIGNALS = ("violation", "safe_mode", "saturated")


class ResultError(CosimError):
    """A path that is not a result ``view`` can show; the message names it and why."""

    def __init__(self, path, why: str):
        super().__init__(f"{path}: {why}")


@dataclass(frozen=True)
class Event:
    """A moment of a run marked on its time axis."""
    time: float
    kind: str
    detail: str


# ---------------------------------------------------------------------- a run
class Run:
    """One run folder; signals are read on demand, by name."""

    def __init__(self, folder: Path, name: str | None = None):
        self.folder = Path(folder)
        self.name = name or self.folder.name
        self.path = results_file(self.folder)
        if self.path is None:
            raise ResultError(self.folder, f"not a run's results folder: no {RESULTS}")
        if (why := file_problem(self.path)) is not None:
            raise ResultError(self.folder, f"not a run's results folder: {self.path.name} {why}")
        self.columns = _header(self.path)
        if not self.columns or self.columns[0] != "time":
            raise ResultError(self.path, f"its first column is {self.columns[:1] or 'missing'}, not 'time': "
                              "not a run's results")
        self.signal_names = self.columns[1:]
        self.metadata = _json(self.folder / METADATA)
        self.metrics = _json(self.folder / METRICS)
        self._events_file = _json(self.folder / EVENTS)
        self._columns: dict[str, np.ndarray] = {}

    @property
    def time(self) -> np.ndarray:
        return self.signals(["time"])["time"]

    def signals(self, names: list[str]) -> dict[str, np.ndarray]:
        """The columns `names`, each float64. Those not read yet are read in one pass over
        the file (only they are converted), so ask for every column needed at once."""
        unknown = [n for n in names if n not in self.columns]
        if unknown:
            raise ResultError(self.path, f"no signal {unknown[0]!r}")
        missing = [n for n in dict.fromkeys(["time", *names]) if n not in self._columns]
        if missing:
            self._columns.update(read_columns(self.path, missing, len(self.columns)))
        return {n: self._columns[n] for n in names}

    @property
    def flag_names(self) -> list[str]:
        return [n for n in self.signal_names if n.rsplit(".", 1)[-1] in FLAG_SIGNALS]

    def events(self) -> list[Event]:
        """The supervisor's events (``events.json``) and the rises of the flag signals."""
        out = [Event(float(e["time"]), e.get("kind", "event") + (" (trip)" if e.get("trip") else ""),
                     f"{e.get('arm', '')} {e.get('detail', '')}".strip())
               for e in self._events_file.get("events", []) if isinstance(e, dict) and "time" in e]
        flags = self.flag_names
        if flags:
            data = self.signals(flags)
            t = self.time
            for name in flags:
                on = data[name] > 0.5
                rises = np.flatnonzero(on[1:] & ~on[:-1]) + 1
                if on[0]:
                    rises = np.r_[0, rises]
                out += [Event(float(t[i]), name.rsplit(".", 1)[-1], name) for i in rises]
        return sorted(out, key=lambda e: e.time)

    def summary(self) -> dict[str, str]:
        """The metadata worth reading beside the plot, as text."""
        m = self.metadata
        keys = ("scenario", "source", "description", "step_size", "stop_time", "steps", "algorithm", "engine",
                "git_revision")
        out = {k: str(m[k]) for k in keys if k in m}
        if "order" in m:
            out["order"] = " → ".join(map(str, m["order"]))
        out.update({f"metric {k}": _short(v) for k, v in _flat(self.metrics).items()})
        return out


def _header(path: Path) -> list[str]:
    """The column names of a results file."""
    if path.suffix == ".parquet":
        import pyarrow as pa
        import pyarrow.parquet as pq
        try:
            return pq.read_schema(path).names
        except (pa.ArrowException, OSError) as e:
            raise ResultError(path, f"not a readable Parquet file ({_first_line(e)[:200]})") from None
    try:
        with open(path, newline="") as f:
            return next(csv.reader([f.readline()]), [])
    except (OSError, UnicodeDecodeError, csv.Error) as e:
        raise ResultError(path, f"cannot be read ({_first_line(e)})") from None


def read_columns(path: Path, names: list[str], width: int) -> dict[str, np.ndarray]:
    """The columns `names` of a run's results file (CSV or Parquet, of `width` columns),
    each float64."""
    if path.suffix == ".parquet":
        out = _parquet_columns(path, names)
    else:
        out = _csv_columns(path, names, width)
    if len(out["time"] if "time" in out else next(iter(out.values()))) == 0:
        raise ResultError(path, "has a header and no rows")
    return out


def _parquet_columns(path: Path, names: list[str]) -> dict[str, np.ndarray]:
    import pyarrow as pa
    import pyarrow.parquet as pq
    try:
        table = pq.read_table(path, columns=names)
    except (pa.ArrowException, OSError) as e:
        raise ResultError(path, f"not a readable Parquet file ({_first_line(e)[:200]})") from None
    wrong = [f for f in table.schema if f.type != pa.float64()]
    if wrong:
        raise ResultError(path, f"column {wrong[0].name!r} is {wrong[0].type}, not float64: not a run's results")
    return {n: table.column(n).to_numpy() for n in names}


def _csv_columns(path: Path, names: list[str], width: int) -> dict[str, np.ndarray]:
    import pyarrow as pa
    import pyarrow.csv as pacsv
    try:
        table = pacsv.read_csv(path, convert_options=pacsv.ConvertOptions(
            include_columns=names, column_types={n: pa.float64() for n in names}))
    except (pa.ArrowInvalid, OSError) as e:
        text = _first_line(e)
        if "columns" in text and "got" in text:  # "Expected 12 columns, got 11: ..."
            got = re.search(r"got (\d+)", text)
            raise ResultError(path, f"a row has {got.group(1) if got else 'another number of'} fields, the header "
                              f"{width}: the file is truncated or a column is missing") from None
        raise ResultError(path, f"not a readable CSV of numbers ({text[:200]})") from None
    return {n: table.column(n).to_numpy() for n in names}


def _json(path: Path) -> dict:
    if not path.exists():
        return {}
    try:
        payload = json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise ResultError(path, f"not readable JSON ({_first_line(e)})") from None
    if not isinstance(payload, dict):
        raise ResultError(path, "is not a JSON object")
    return payload


# ---------------------------------------------------------------------- a sweep
@dataclass
class Sweep:
    folder: Path
    name: str
    labels: list[str]          # the axes and draws
    rows: list[dict]
    metrics: list[str]
    kept: dict[int, Path] = field(default_factory=dict)   # run index -> its results folder

    def run(self, index: int) -> Run:
        return Run(self.kept[index], name=f"{self.name} run {index}")


def read_sweep(path: Path) -> Sweep:
    folder = path.parent if path.name == sweep_table.TABLE else path
    table_path = folder / sweep_table.TABLE
    if (why := file_problem(table_path)) is not None:
        raise ResultError(folder, f"not a sweep's folder: {sweep_table.TABLE} {why}")
    try:
        rows = sweep_table.read(folder)
    except Exception as e:  # pyarrow's ArrowInvalid / OSError on a truncated or foreign file
        raise ResultError(table_path, f"not a readable Parquet table ({_first_line(e)})") from None
    try:
        meta = sweep_table.read_metadata(folder)
    except FileNotFoundError:
        meta = {}
    except (OSError, ValueError) as e:
        raise ResultError(folder / sweep_table.METADATA, f"not readable JSON ({_first_line(e)})") from None
    columns = list(rows[0]) if rows else []
    for need in ("run", "status"):
        if rows and need not in columns:
            raise ResultError(table_path, f"has no column {need!r}: not a sweep's table")
    labels = [n for n in meta.get("labels", []) if n in columns] or \
        [n for n in columns if n not in (*sweep_table.HEAD, *sweep_table.TAIL) and
         not all(isinstance(r[n], float) or r[n] is None for r in rows)]
    fixed = {*sweep_table.HEAD, *sweep_table.TAIL, *labels}
    metrics = [n for n in columns if n not in fixed]
    kept = {r["run"]: folder / "runs" / f"{r['run']:05d}" for r in rows
            if results_file(folder / "runs" / f"{r['run']:05d}") is not None}
    return Sweep(folder, meta.get("sweep", folder.name), labels, rows, metrics, kept)


# ---------------------------------------------------------------------- reproduce
# Our column beside a column of the paper's values, where the report does not name them
# alike (paper A's Table III: our means over the groups beside the mean of its Table IV);
# the rest pair by name (below, ``_pairs``).
NAMED_PAIRS = {"paper A Table IV, mean of groups (mm)": "L2[e] vs target (mm)", "paper A input (A)": "L2[tau] (N.m)"}


@dataclass
class Comparison:
    """One of the papers' tables: label columns, then per quantity ours, the paper's
    and ours / paper."""
    title: str
    columns: list[str]
    rows: list[list]


@dataclass
class Reproduce:
    folder: Path
    tables: list[Comparison]
    figures: list[tuple[str, Path]]   # (caption, PNG file)


def read_reproduce(folder: Path) -> Reproduce:
    report = folder / REPORT
    if not report.is_file() and (folder / "paperB" / REPORT).is_file():
        report = folder / "paperB" / REPORT
    try:
        text = report.read_text()
    except (OSError, UnicodeDecodeError) as e:
        raise ResultError(report, f"cannot be read ({_first_line(e)})") from None
    tables = [t for t in _markdown_tables(text) if t is not None]
    figures = []
    for alt, ref in re.findall(r"!\[([^\]]*)\]\(([^)\s]+)\)", text):
        png = report.parent / ref
        if png.is_file() and (alt, png) not in figures:
            figures.append((alt, png))
    if not tables and not figures:
        raise ResultError(report, "has no table beside a paper's values and no figure: not a reproduce report")
    return Reproduce(folder, tables, figures)


def _markdown_tables(text: str):
    """Every Markdown table of `text` with a paper's values in it, as a Comparison titled
    by the headings above it."""
    headings: dict[int, str] = {}
    lines = text.splitlines()
    i = 0
    while i < len(lines):
        line = lines[i]
        if (m := re.match(r"(#+)\s+(.*)", line)):
            level = len(m.group(1))
            headings = {k: v for k, v in headings.items() if k < level}
            headings[level] = m.group(2).strip()
        if line.startswith("|") and i + 1 < len(lines) and re.match(r"\|[-| :]+\|$", lines[i + 1].strip()):
            block = [line]
            i += 2
            while i < len(lines) and lines[i].startswith("|"):
                block.append(lines[i])
                i += 1
            yield _comparison(" / ".join(headings[k] for k in sorted(headings)), block)
            continue
        i += 1


def _cells(line: str) -> list[str]:
    return [c.strip() for c in line.strip().strip("|").split("|")]


def _comparison(title: str, block: list[str]) -> Comparison | None:
    header, body = _cells(block[0]), [_cells(b) for b in block[1:]]
    pairs = _pairs(header)
    if not pairs:
        return None
    used = {i for p in pairs for i in p[1:] if i is not None}
    labels = [k for k, h in enumerate(header) if k not in used and not _numeric_column(body, k)]
    columns = [header[k] for k in labels]
    for quantity, *_ in pairs:
        columns += [f"{quantity}: {what}" if quantity else what for what in ("ours", "paper", "ours / paper")]
    rows = []
    for cells in body:
        row = [cells[k] if k < len(cells) else "" for k in labels]
        for _, ours_col, paper_col in pairs:
            if paper_col is None:   # one column of "ours / paper" cells
                parts = cells[ours_col].split("/") if ours_col < len(cells) else []
                ours, paper = (_number(parts[0]), _number(parts[1])) if len(parts) == 2 else (None, None)
            else:
                ours = _number(cells[ours_col]) if ours_col < len(cells) else None
                paper = _number(cells[paper_col]) if paper_col < len(cells) else None
            ratio = ours / paper if ours is not None and paper not in (None, 0.0) else None
            row += [ours, paper, ratio]
        rows.append(row)
    return Comparison(title, columns, rows)


def _pairs(header: list[str]) -> list[tuple[str, int, int | None]]:
    """(quantity, our column, the paper's column, or None for "ours / paper" cells)."""
    out = []
    for k, h in enumerate(header):
        if "ours / paper" in h:
            out.append((h.replace("ours / paper", "").replace("  ", " ").strip(), k, None))
        elif h.startswith("paper"):
            rest = h.removeprefix("paper").strip()
            ours = NAMED_PAIRS.get(h)
            candidates = [ours] if ours else [rest, f"this run {rest}".strip()]
            match = next((header.index(c) for c in candidates if c and c in header), None)
            if match is not None:   # named after our column, or "[s]" for a "this run [s]" beside "paper [s]"
                out.append((header[match] if ours else rest, match, k))
    return out


def _numeric_column(body: list[list[str]], k: int) -> bool:
    values = [r[k] for r in body if k < len(r) and r[k] not in ("", "n/a", "-")]
    return bool(values) and all(_number(v) is not None for v in values)


def _number(text: str) -> float | None:
    try:
        v = float(text.strip())
    except ValueError:
        return None
    return v if math.isfinite(v) else None


# ---------------------------------------------------------------------- any path
def open_result(path: Path):
    """A Run, a Sweep or a Reproduce, by what the path holds; else a ResultError."""
    path = Path(path)
    if not path.exists():
        raise ResultError(path, "does not exist")
    if path.is_file():
        if path.name == sweep_table.TABLE:
            return read_sweep(path)
        if path.name in RESULT_FILES.values():
            return Run(path.parent)
        raise ResultError(path, f"is a file, not a result: give a run's folder ({RESULTS}), a sweep's folder "
                          f"({sweep_table.TABLE}) or a reproduce folder ({REPORT})")
    if results_file(path) is not None:
        return Run(path)
    if (path / sweep_table.TABLE).exists():
        return read_sweep(path)
    if (path / REPORT).exists() or (path / "paperB" / REPORT).exists():
        return read_reproduce(path)
    raise ResultError(path, f"not a result: no {RESULTS} (a run), {sweep_table.TABLE} (a sweep) or {REPORT} "
                      "(reproduce) in it")


def is_result(path: Path) -> bool:
    return any((path / name).is_file() for name in (*RESULT_FILES.values(), sweep_table.TABLE, REPORT))


def found_under(folder: Path) -> list[Path]:
    """The results in `folder` and one level further (``results/EX2``,
    ``results/sweeps/NAME``), for a ``view`` without paths; a ResultError if none."""
    found = [p for p in sorted(Path(folder).glob("*")) if p.is_dir() and is_result(p)]
    found += [p for p in sorted(Path(folder).glob("*/*")) if p.is_dir() and is_result(p) and not is_result(p.parent)]
    if not found:
        raise ResultError(folder, "holds no run, sweep or reproduce folder: name the results to show")
    return found


def _flat(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def _short(v) -> str:
    return f"{v:.6g}" if isinstance(v, float) else str(v)


def _first_line(e: BaseException) -> str:
    text = str(e).strip()
    return text.splitlines()[0] if text else type(e).__name__
