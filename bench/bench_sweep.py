"""Sweep throughput on Dask, and where a run's time goes.

1. 64 runs of EX2 at 5 s (a replicate axis over the target's seed): serial in this
   process (the engine as ``reproduce`` used it before: fresh FMU instances per run;
   then with the workers' FMU pool), then as a sweep (``run_sweep``: tasks, rows, the
   Parquet table) on a local Dask cluster of 1 and of 2 worker processes. Each is the
   best of three passes (the machine is shared). Throughput in runs/s; parallel
   efficiency per worker = throughput / (workers x pooled serial throughput). Cluster
   start-up is timed apart. Beside it, what the machine gives two processes right now:
   two pure-Python loops at once against one alone. Two workers are also timed with one
   task per run (``--runs-per-task 1``), the engine before it batched runs.
2. The per-run overhead, everything but the C stepping loop, by phase (build = load +
   instantiate + wire + parameters; initialize; metrics; metadata; end of run; the rest:
   parse, subjects, recorder), for a 1 s run before and after the pool, and what a Dask
   task adds (the time per run on one worker less the run's own time there).
"""
from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):  # as Dask sets them in its workers,
    os.environ.setdefault(_var, "1")                                          # so that serial compares fairly

import statistics  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from datetime import datetime  # noqa: E402
from pathlib import Path  # noqa: E402

from orchestrator.cosim import execution, graph, master, native  # noqa: E402
from orchestrator.experiments.extension import PaperExperiments  # noqa: E402
from orchestrator.sweep import table  # noqa: E402
from orchestrator.sweep.engine import Cluster  # noqa: E402
from orchestrator.sweep.run import run_sweep, run_task, task_of  # noqa: E402
from orchestrator.sweep.plan import expand  # noqa: E402
from orchestrator.sweep.spec import load_spec  # noqa: E402
from orchestrator.sweep.worker import POOL, use_pool  # noqa: E402

RUNS, SECONDS, SHORT, PASSES = 64, 5.0, 1.0, 3
BURN = ("import time\nt = time.perf_counter()\ns = 0\nfor i in range(4_000_000): s += i * i\n"
        "print(time.perf_counter() - t)")


def spec_file(folder: Path, runs: int, seconds: float) -> Path:
    path = folder / f"bench_{runs}x{seconds:g}s.toml"
    path.write_text(f"""[sweep]
name = "bench"
description = "{runs} runs of EX2 at {seconds:g} s"
scenario = "EX2"
[set]
"scenario.stop_time" = {seconds}
[replicates]
count = {runs}
seeds = {{ "instances.target.parameters.seed" = 1 }}
""")
    return path


class Phases:
    """Wall time per phase of the run pipeline, by wrapping the functions it calls."""

    TARGETS = [(graph, "build", "build"), (master, "_initialize", "initialize"), (native.NativeLoop, "run", "stepping"),
               (PaperExperiments, "evaluate", "metrics"), (execution, "_metadata", "metadata"),
               (graph.System, "terminate", "end of run")]

    def __init__(self):
        self.total = {name: 0.0 for *_, name in self.TARGETS}
        self._saved = []

    def __enter__(self):
        for owner, attr, name in self.TARGETS:
            original = getattr(owner, attr)
            self._saved.append((owner, attr, original))
            setattr(owner, attr, self._timed(original, name))
        return self

    def _timed(self, fn, name):
        def wrapper(*a, **k):
            t0 = time.perf_counter()
            try:
                return fn(*a, **k)
            finally:
                self.total[name] += time.perf_counter() - t0
        return wrapper

    def __exit__(self, *exc):
        for owner, attr, original in reversed(self._saved):
            setattr(owner, attr, original)


def serial(tasks) -> tuple[float, dict]:
    """Best of PASSES: seconds for the tasks one after another in this process, and the
    phases of that pass."""
    run_task(tasks[0])  # warm: imports, first loads
    best = (float("inf"), {})
    for _ in range(PASSES):
        with Phases() as p:
            t0 = time.perf_counter()
            for task in tasks:
                outcome, _ = run_task(task)
                assert outcome["status"] == "ok", outcome["error"]
            wall = time.perf_counter() - t0
        best = min(best, (wall, p.total), key=lambda b: b[0])
    return best


def on_cluster(spec_path: Path, workers: int, out: Path, runs_per_task: int | None = None) -> dict:
    """Best of PASSES sweeps on one local cluster: the span from the first run's start
    to the last row, the mean run time on the workers, and the runs per task."""
    t0 = time.perf_counter()
    with Cluster(workers=workers) as cluster:
        cluster.wait_for_workers(workers)
        startup = time.perf_counter() - t0
        passes = []
        for k in range(PASSES):
            t1 = time.perf_counter()
            outcome = run_sweep(spec_path, out=out / f"pass{k}", progress=False, echo=lambda *_: None, cluster=cluster,
                                runs_per_task=runs_per_task)
            wall = time.perf_counter() - t1
            rows = table.read(out / f"pass{k}")
            assert outcome.failed == 0 and len(rows) == len(outcome.plan.runs)
            ends = [datetime.fromisoformat(r["finished"]).timestamp() for r in rows]
            span = max(ends) - min(e - r["duration"] for e, r in zip(ends, rows))
            passes.append({"span": span, "wall": wall, "run": statistics.mean(r["duration"] for r in rows),
                           "batch": table.read_metadata(out / f"pass{k}")["cluster"]["runs_per_task"]})
    best = min(passes, key=lambda p: p["span"])
    return {**best, "startup": startup}


def machine_parallelism() -> float:
    """How many processes' worth of CPU two pure-Python loops get at once, now."""
    def burn(n):
        procs = [subprocess.Popen([sys.executable, "-c", BURN], stdout=subprocess.PIPE, text=True) for _ in range(n)]
        return [float(p.communicate(timeout=120)[0]) for p in procs]
    alone = min(burn(1)[0] for _ in range(2))
    together = min(max(burn(2)) for _ in range(2))
    return 2 * alone / together


def phase_line(phases: dict, n: int, per: float) -> str:
    named = ("build", "initialize", "metrics", "metadata", "end of run")
    rest = per - sum(phases[k] for k in (*named, "stepping")) / n
    items = [(k, phases[k] / n) for k in named] + [("parse, subjects, recorder, rest", rest)]
    return "      " + ", ".join(f"{k} {v * 1e3:.2f}" for k, v in items) + " ms"


def main() -> int:
    with tempfile.TemporaryDirectory(prefix="bench_sweep_") as tmp:
        tmp = Path(tmp)
        long_spec, short_spec = spec_file(tmp, RUNS, SECONDS), spec_file(tmp, RUNS, SHORT)
        long_tasks = [task_of(r) for r in expand(load_spec(long_spec)).runs]
        short_tasks = [task_of(r) for r in expand(load_spec(short_spec)).runs]
        fresh_long, _ = serial(long_tasks)
        fresh_short, fresh_phases = serial(short_tasks)
        use_pool()
        pooled_long, long_phases = serial(long_tasks)
        pooled_short, short_phases = serial(short_tasks)
        POOL.clear()
        clusters = {w: on_cluster(long_spec, w, tmp / f"long{w}") for w in (1, 2)}
        single = on_cluster(long_spec, 2, tmp / "single", runs_per_task=1)
        short1 = on_cluster(short_spec, 1, tmp / "short1")
        parallel = machine_parallelism()

    base = RUNS / pooled_long
    print(f"Sweep: {RUNS} runs of EX2 at {SECONDS:g} s (best of {PASSES})")
    print(f"  serial, fresh FMUs per run:   {RUNS / fresh_long:6.2f} runs/s")
    print(f"  serial, FMU pool:             {base:6.2f} runs/s (the reference for the efficiency)")
    for w, c in [*clusters.items(), (2, single)]:
        rate = RUNS / c["span"]
        print(f"  {w} worker{'s' if w > 1 else ' '} (Dask LocalCluster, {c['batch']:2d} runs/task): {rate:6.2f} runs/s, "
              f"parallel efficiency per worker {rate / (w * base):.0%}  (a run takes {c['run'] * 1e3:.1f} ms on its "
              f"worker; cluster start-up {c['startup']:.1f} s apart)")
    print(f"  this machine, now: two pure-Python processes at once get {parallel:.2f} processes' worth of CPU "
          f"(2.00 on an idle machine); the efficiency of 2 workers is bounded by {parallel / 2:.0%}")
    step_long = long_phases["stepping"] / RUNS
    per_long = clusters[1]["span"] / RUNS
    print(f"  per-run overhead on 1 worker, {SECONDS:g} s run: {(per_long - step_long) * 1e3:.2f} ms of "
          f"{per_long * 1e3:.2f} ms ({(per_long - step_long) / per_long:.0%}; goal < 5 %); "
          f"stepping {step_long * 1e3:.2f} ms")
    serial_long = pooled_long / RUNS
    print(f"  what the sweep adds to the same run in a loop (1 worker against serial with the pool): "
          f"{(per_long - serial_long) * 1e3:.2f} ms of {per_long * 1e3:.2f} ms ({(per_long - serial_long) / per_long:.1%})")
    print(f"  ... of which recording and metrics grow with the run: serial {SECONDS:g} s run "
          f"{pooled_long / RUNS * 1e3:.2f} ms vs {SHORT:g} s run {pooled_short / RUNS * 1e3:.2f} ms")
    print(f"Per-run overhead of a {SHORT:g} s run (everything but the C stepping loop):")
    for label, wall, phases in (("before (fresh FMUs)", fresh_short, fresh_phases),
                                ("after (FMU pool)   ", pooled_short, short_phases)):
        per, step = wall / RUNS, phases["stepping"] / RUNS
        print(f"  {label}: {per * 1e3:7.2f} ms per run, stepping {step * 1e3:.2f} ms, overhead "
              f"{(per - step) * 1e3:.2f} ms ({(per - step) / per:.0%} of the run)")
        print(phase_line(phases, RUNS, per))
    span1, run1 = short1["span"] / RUNS, short1["run"]
    print(f"  in a sweep on 1 worker ({short1['batch']} runs/task): {span1 * 1e3:.2f} ms per run, of which the run "
          f"itself {run1 * 1e3:.2f} ms: {(span1 - run1) * 1e3:.2f} ms per run for scheduling, transfer and the table")
    return 0


if __name__ == "__main__":
    sys.exit(main())
