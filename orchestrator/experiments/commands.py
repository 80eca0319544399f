"""The experiments' subcommand: ``exo-cosim reproduce``."""
from __future__ import annotations

from pathlib import Path

from ..cosim.commands import Command


class Reproduce(Command):
    name, order = "reproduce", 20
    help = "paper A's EX1-EX4 for the three groups, in the nominal and the paper regime, with the sensitivity variants"

    def add_arguments(self, parser):
        parser.add_argument("--out", type=Path, default=Path("results/reproduce"), help="report folder")
        parser.add_argument("--baseline-only", action="store_true", help="skip the sensitivity variants")
        parser.add_argument("--no-progress", action="store_true")

    def run(self, args):
        from .report import format_console
        from .reproduce import VARIANTS, reproduce
        tables = reproduce(args.out, progress=not args.no_progress,
                           variants=VARIANTS[:1] if args.baseline_only else None)
        for regime, table in tables.items():
            print(f"{regime} regime:")
            print(format_console(table["baseline"]))
        print(f"report: {args.out / 'report.md'} (metrics.json, figures and per-run results beside it)")
        return 0
