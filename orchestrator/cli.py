"""Command line: ``exo-cosim simulate FMU``, ``exo-cosim describe FMU``.

Errors are one line naming what is wrong, with exit code 2."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .errors import CosimError
from .fmu_backend import FmuComponent
from .simulate import InputProfile, simulate


def _parameter(text: str) -> tuple[str, float]:
    name, sep, value = text.partition("=")
    if not sep:
        raise argparse.ArgumentTypeError(f"{text!r}: expected NAME=VALUE")
    try:
        return name.strip(), float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: {value!r} is not a number") from None


def _positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"{text} must be > 0")
    return value


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="exo-cosim", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    sim = sub.add_parser("simulate", help="run one FMU on input profiles and write results")
    sim.add_argument("fmu", type=Path)
    sim.add_argument("--stop-time", type=_positive, default=10.0, help="s (default 10)")
    sim.add_argument("--step-size", type=_positive, default=1e-3, help="communication step, s (default 0.001)")
    sim.add_argument("--input", action="append", default=[], metavar="PORT=EXPR",
                     help="input profile as an expression of t, e.g. 'u[1]=3*cos(2*pi*0.5*t)'")
    sim.add_argument("--param", action="append", default=[], type=_parameter, metavar="NAME=VALUE")
    sim.add_argument("--out", type=Path, default=Path("results/simulate"), help="results folder")
    sim.add_argument("--no-progress", action="store_true")
    desc = sub.add_parser("describe", help="list an FMU's ports with units, bounds and start values")
    desc.add_argument("fmu", type=Path)
    return parser


def describe(fmu_path: Path) -> None:
    fmu = FmuComponent(fmu_path, fmu_path.stem)
    try:
        md = fmu.model_description
        print(f"{md.modelName}: {md.description}\nGUID {md.guid}")
        for port in fmu.ports().values():
            bounds = f"[{port.min if port.min is not None else '-inf'}, {port.max if port.max is not None else 'inf'}]"
            start = "" if port.start is None else f"start {port.start:g}"
            print(f"  {port.causality:9s} {port.name:28s} {port.unit or '':10s} {bounds:22s} {start}")
    finally:
        fmu.terminate()


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        if args.command == "simulate":
            inputs = [InputProfile.parse(text) for text in args.input]
            simulate(args.fmu, stop_time=args.stop_time, step_size=args.step_size, inputs=inputs,
                     parameters=dict(args.param), out_dir=args.out, progress=not args.no_progress)
            print(f"results written to {args.out}/ (results.csv, metadata.json, trajectory.png)")
        elif args.command == "describe":
            describe(args.fmu)
    except (CosimError, FileNotFoundError) as e:
        print(f"exo-cosim: error: {str(e).splitlines()[0] if isinstance(e, FileNotFoundError) else e}",
              file=sys.stderr)
        return 2
    return 0
