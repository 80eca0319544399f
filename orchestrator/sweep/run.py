"""Running a sweep: its matrix (``plan.expand``), the runs as Dask tasks
(``engine.Cluster``), the rows into the table as they finish (``table``), the traces
asked for, and the figures.

Each run has its own key, row and error. A Dask task carries a few consecutive runs
(``engine.batch_size``: about four tasks per worker, at most 16 runs; ``--runs-per-task``
sets it), because a task costs the scheduler and the transfer ~1.5 ms, a third of a
short run. A run on a worker: the resolved scenario table is parsed there (against the
worker's copies of the files), the run goes through the engine's one pipeline in the
sweep's context (``plan.run_context``: the regime, for every extension's ``prepare``), and
it returns its row. A run that fails is a row with its
error; the sweep goes on. A task lost with its worker is redone whole by Dask; its runs
reach the table only from the task that finished, so each is there once.
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

from ..cosim import CosimError, PathError, ScenarioError, escape, output_folder, parse, require_simulation, run_scenario
from ..cosim import save
from . import figures, table
from .engine import Cluster, batch_size
from .plan import Plan, RunSpec, canonical, expand, run_context
from .spec import MAX_RUNS, Spec, load_spec
from .worker import POOL, check_setup, local_folder, shipped_fmus, worker_name

RESULTS = Path("results") / "sweeps"


@dataclass(frozen=True)
class Task:
    """What a worker needs for one run (the client's paths are mapped on the worker)."""
    index: int
    key: str
    raw: dict
    folder: str
    filename: str
    regime: str
    record: bool
    fmus: dict      # instance -> (its FMU's SHA-256, file name): the worker's cached copy (worker.shipped_fmus)


def task_of(run: RunSpec) -> Task:
    return Task(run.index, run.key, run.raw, str(run.source.parent), run.source.name, run.regime, run.record,
                {name: (digest, path.name) for name, (path, digest) in run.fmus.items()})


def one_line(e: BaseException) -> str:
    text = escape(" ".join(str(e).split()))
    return f"{type(e).__name__}: {text}" if text else type(e).__name__


def run_task(task: Task):
    """One run, on a worker: (its outcome, and the RunResult when its trace is wanted)."""
    t0, result = time.perf_counter(), None
    out = {"status": "ok", "error": None, "metrics": {}, "seed": None}
    try:
        check_setup()
        scenario = parse(shipped_fmus(task.raw, task.fmus), local_folder(task.folder) / task.filename)
        require_simulation(scenario)
        # the raw table is the scenario configured in the sweep's context (plan.expand); every
        # extension prepares the run in that context
        result = run_scenario(scenario, progress=False, context=run_context(task.regime))
        out["metrics"] = result.metrics
        out["seed"] = canonical({f"{inst}.{k}": v for inst, p in result.metadata.get("seeds", {}).items()
                                 for k, v in p.items()})
    except Exception as e:  # the run's failure is its row; the sweep goes on
        POOL.clear()
        out.update(status="error", error=one_line(e))
        result = None
    out.update(duration=time.perf_counter() - t0, worker=worker_name(),
               finished=datetime.now(timezone.utc).isoformat(timespec="milliseconds"))
    return out, (result if task.record else None)


def results_folder(out: Path | None, spec: Spec) -> Path:
    """The sweep's folder (`out`, or ``results/sweeps/<name>``), made and probed before
    anything else: a table, its metadata or the traces' folder that could not be
    written is refused now, not after the runs."""
    what = "--out" if out is not None else "results folder"
    if out is None and (spec.name in (".", "..") or any(c in spec.name for c in "/\\\0")):
        raise ScenarioError(spec.source, "sweep.name", f"{spec.name!r} cannot name the results folder "
                            "results/sweeps/<name> (one name: no /, not . or ..); give --out")
    folder = output_folder(Path(out) if out is not None else RESULTS / spec.name, what, replaced=False)
    for name, writes in ((table.TABLE, "its table"), (table.METADATA, "its metadata")):
        if (folder / name).is_dir():
            raise PathError(folder / name, f"is a folder; the sweep writes {writes} there", what)
    traces = folder / "runs"
    if traces.exists() and not traces.is_dir():
        raise PathError(traces, "is not a folder; the sweep writes its traces there", what)
    return folder


def expected_row(run: RunSpec, spec: Spec) -> dict:
    """What a table's row of `run` must hold besides its key (``table.load``)."""
    row = {"run": run.index, "scenario": run.scenario}
    row.update({name: run.labels.get(name) for name in spec.label_names if name != "scenario"})
    row.update({name: run.labels.get(name) for name in ("sample", "replicate")})
    return row


def row_of(run: RunSpec, outcome: dict, spec: Spec) -> dict:
    row = {"run": run.index, "key": run.key, "scenario": run.scenario}
    for name in spec.label_names:
        row[name] = run.labels.get(name)
    for name in ("sample", "replicate"):
        row[name] = run.labels.get(name)
    row.update({k: outcome.get(k) for k in ("seed", "status", "error", "duration", "worker", "finished")})
    row.update(table.flatten(outcome.get("metrics") or {}))
    return row


def label_types(spec: Spec) -> dict[str, str]:
    out = {"scenario": "str"}
    for a in spec.axes:
        v = a.values[0]
        out[a.name] = "bool" if isinstance(v, bool) else "str" if isinstance(v, str) else \
            "int" if all(isinstance(x, int) for x in a.values) else "float"
    out.update({d.name: "float" for d in spec.draws})
    return out


@dataclass
class Outcome:
    folder: Path
    plan: Plan
    ran: int
    skipped: int
    failed: int
    figures: list


def run_sweep(spec: Spec | str | Path, *, out: Path | None = None, workers: int | None = None,
              scheduler: str | None = None, resume: bool = False, progress: bool = True, ship: bool | None = None,
              timeout: float | None = None, echo=print, cluster: Cluster | None = None,
              runs_per_task: int | None = None) -> Outcome:
    """Run a sweep file (or a loaded spec) and write its table, metadata and figures.

    Parameters
    ----------
    spec : the sweep file, or its ``Spec``
    out : the results folder (default ``results/sweeps/<name>``)
    workers : worker processes of the local cluster (default: one per core)
    scheduler : an existing Dask cluster's scheduler address, instead of a local cluster
    resume : keep the runs of an earlier, interrupted run of the same sweep
    progress : a progress bar
    ship : ship the files to the workers (default: only to an existing cluster)
    timeout : give up (TimeoutError) when the runs take longer than this, s
    echo : where the status lines go
    cluster : a ``Cluster`` already entered, instead of one for this sweep
    runs_per_task : runs a Dask task carries (default ``engine.batch_size``); each run
        keeps its own key, row and error whatever the task it ran in
    """
    if runs_per_task is not None and runs_per_task < 1:
        raise CosimError(f"--runs-per-task must be at least 1, got {runs_per_task}")
    spec = spec if isinstance(spec, Spec) else load_spec(spec)
    folder = results_folder(out, spec)
    results = table.ResultsTable(folder, spec.label_names, label_types(spec))
    previous = results.read_previous(spec.name, max_rows=MAX_RUNS) if resume else []  # before the matrix
    plan = expand(spec)
    if resume:
        kept, dropped = results.load(previous, {r.key: expected_row(r, spec) for r in plan.runs})
        echo(f"resume: {kept} of {len(plan.runs)} runs already done" +
             (f"; {dropped} rows of another matrix or revision dropped" if dropped else ""))
    todo = [r for r in plan.runs if r.key not in results.rows]
    started = datetime.now(timezone.utc).isoformat(timespec="seconds")
    meta = {"sweep": spec.name, "description": spec.description, "file": str(spec.source), "spec": spec.raw,
            "git_revision": plan.revision, "fmus": plan.fmus, "runs": len(plan.runs), "regime": spec.regime,
            "scenarios": [str(p) for p in spec.scenarios], "labels": spec.label_names, "started": started}
    folders = sorted({str(r.source.parent) for r in plan.runs})
    fmu_files = sorted({path for r in todo for path, _ in r.fmus.values()})
    failed = sum(1 for r in results.rows.values() if r.get("status") != "ok")
    if todo:
        with cluster or Cluster(workers=workers, scheduler=scheduler, ship=ship, folders=folders,
                                fmus=fmu_files) as cluster:
            cluster.ship_fmus(fmu_files)  # a caller's cluster, entered before this sweep's FMUs were known
            cluster.wait_for_workers(1)  # the runs per task count the workers there are
            info = cluster.describe()
            batch = runs_per_task or batch_size(len(todo), info["workers"])
            echo(f"sweep {escape(spec.name)}: {len(todo)} runs to do ({len(plan.runs)} in the matrix) on "
                 f"{'a local cluster' if info['local'] else info['scheduler']} with {info['workers']} workers; "
                 f"dashboard {info['dashboard'] or 'not available'}")
            meta["cluster"] = {**info, "runs_per_task": batch}
            results.write_metadata(meta)
            def status() -> dict:
                return {"done": len(results.rows), "failed": failed, "left": len(plan.runs) - len(results.rows)}
            try:
                for i, result in cluster.runs(run_task, [task_of(r) for r in todo],
                                              keys=[f"exo-cosim-run-{r.key}" for r in todo], timeout=timeout,
                                              batch=batch, desc=f"sweep {escape(spec.name)}", progress=progress,
                                              status=status, leave=True):
                    run = todo[i]
                    if isinstance(result, BaseException):
                        outcome, recorded = {"status": "error", "error": f"lost: {one_line(result)}",
                                             "duration": None, "worker": None,
                                             "finished": datetime.now(timezone.utc).isoformat()}, None
                    else:
                        outcome, recorded = result
                    results.add(row_of(run, outcome, spec))
                    if outcome["status"] != "ok":
                        failed += 1
                    if recorded is not None:
                        save(recorded, folder / "runs" / f"{run.index:05d}")
                    results.write_if_due()
            finally:
                results.write()
    else:
        echo(f"sweep {escape(spec.name)}: all {len(plan.runs)} runs are done already")
        results.write()
    meta["finished"] = datetime.now(timezone.utc).isoformat(timespec="seconds")
    meta["status"] = {"ok": sum(1 for r in results.rows.values() if r.get("status") == "ok"), "error": failed}
    results.write_metadata(meta)
    rows = sorted(results.rows.values(), key=lambda r: r["run"])
    if rows and not any(r.get("status") == "ok" for r in rows):  # the figures would only miss their metrics
        raise CosimError(f"{spec.source}: every one of the {len(rows)} runs failed; run {rows[0]['run']}: "
                         f"{rows[0]['error']} (each run's error is in {folder / table.TABLE})")
    drawn = _figures(spec, results, folder)
    return Outcome(folder, plan, len(todo), len(plan.runs) - len(todo), failed, drawn)


def _figures(spec: Spec, results: table.ResultsTable, folder: Path) -> list[Path]:
    rows = sorted(results.rows.values(), key=lambda r: r["run"])
    wanted = list(spec.figures) or figures.default_figures(spec, results.metric_names)
    drawn = []
    for fig in wanted:
        path = figures.draw(fig, rows, spec, folder)
        if path is None and fig.field != "default":
            raise CosimError(f"{spec.source}: {fig.field}.metric: no run has the metric {fig.metric!r} "
                             f"(metrics: {', '.join(results.metric_names[:8])}, ...)")
        if path is not None:
            drawn.append(path)
    return drawn

