"""``exo-cosim sweep``: a sweep file on a local Dask cluster (one worker per core, or
``--workers N``) or on an existing one (``--scheduler tcp://host:8786``), resumable
(``--resume``)."""
from __future__ import annotations

from pathlib import Path

from ..cosim.commands import Command


class Sweep(Command):
    name, order = "sweep", 25
    help = "run a sweep file (grids, Monte Carlo draws, replicates) as Dask tasks, into one Parquet table"
    description = ("Run every run of a sweep file as a Dask task, on a local cluster (one worker process per core) "
                   "or an existing cluster, into one Parquet table (runs.parquet), its metadata (sweep.json) and "
                   "figures. The schema is in orchestrator/sweep/spec.py and docs/sweeps.md.")

    def add_arguments(self, parser):
        parser.add_argument("spec", type=Path, help="a sweep file (sweeps/*.toml)")
        where = parser.add_mutually_exclusive_group()
        where.add_argument("--workers", type=int, metavar="N", help="worker processes of the local cluster "
                           "(default: one per core)")
        where.add_argument("--scheduler", metavar="ADDRESS", help="an existing Dask cluster, e.g. tcp://10.0.0.5:8786 "
                           "(its workers get the FMUs, scenario files and native library shipped)")
        parser.add_argument("--resume", action="store_true", help="keep the runs already in the table, run the rest")
        parser.add_argument("--out", type=Path, help="results folder (default results/sweeps/<name>)")
        parser.add_argument("--runs-per-task", type=int, metavar="N", help="runs a Dask task carries, one after "
                            "another (default: about four tasks per worker, at most 16 runs; 1 is a task per run)")
        parser.add_argument("--ship", action="store_true", help="ship the files to a local cluster's workers too")
        parser.add_argument("--check", action="store_true", help="expand and validate the matrix, run nothing")
        parser.add_argument("--no-progress", action="store_true", help="no progress bar")

    def run(self, args):
        from ..cosim import escape
        from .run import run_sweep
        from .plan import expand
        from .spec import load_spec
        spec = load_spec(args.spec)
        if args.check:
            plan = expand(spec)
            metrics = "figure metrics checked" if plan.metrics is not None else "figure metrics known after the runs"
            print(f"{escape(args.spec)}: {len(plan.runs)} runs, all valid "
                  f"({escape(', '.join(spec.label_names) or 'no axes')}; {metrics})")
            return 0
        outcome = run_sweep(spec, out=args.out, workers=args.workers, scheduler=args.scheduler, resume=args.resume,
                            progress=not args.no_progress, ship=True if args.ship else None,
                            runs_per_task=args.runs_per_task)
        print(escape(f"{outcome.ran} runs done ({outcome.failed} failed), {outcome.skipped} kept from before; "
                     f"table {outcome.folder / 'runs.parquet'}, metadata {outcome.folder / 'sweep.json'}"
                     + (f", figures {', '.join(p.name for p in outcome.figures)}" if outcome.figures else "")))
        return 0
