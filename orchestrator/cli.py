"""Command line of the dual-arm exoskeleton co-simulation:

  exo-cosim run SCENARIO            run one scenario file and write its results
  exo-cosim reproduce               paper A's EX1-EX4 x 3 groups, tables, figures, report
  exo-cosim export-ssp SCENARIO OUT write the scenario as an SSP 1.0 archive
  exo-cosim describe FMU            an FMU's ports, units, bounds and start values
  exo-cosim list                    the scenario files and the built FMUs
  exo-cosim simulate FMU            one FMU on input profiles

Errors are one line naming what is wrong, with exit code 2."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from . import scenario as scenarios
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
    parser = argparse.ArgumentParser(prog="exo-cosim", description=__doc__.splitlines()[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter,
                                     epilog="\n".join(__doc__.splitlines()[1:]))
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="run one scenario file")
    run.add_argument("scenario", help="a scenario file, or a name in scenarios/ (e.g. EX4)")
    run.add_argument("--out", type=Path, help="results folder (default results/<scenario name>)")
    run.add_argument("--group", type=int, choices=(1, 2, 3), help="the subject group (overrides the file)")
    run.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE", dest="overrides",
                     help="override a scenario field, e.g. instances.ctrl_m.parameters.r=0.01")
    run.add_argument("--no-progress", action="store_true")
    rep = sub.add_parser("reproduce", help="paper A's EX1-EX4 for the three groups, with the sensitivity variants")
    rep.add_argument("--out", type=Path, default=Path("results/reproduce"), help="report folder")
    rep.add_argument("--baseline-only", action="store_true", help="skip the sensitivity variants")
    rep.add_argument("--no-progress", action="store_true")
    ssp = sub.add_parser("export-ssp", help="write a scenario as an SSP 1.0 archive (SystemStructure.ssd + FMUs)")
    ssp.add_argument("scenario")
    ssp.add_argument("out", type=Path)
    ssp.add_argument("--group", type=int, choices=(1, 2, 3))
    hil = sub.add_parser("hil", help="run a scenario whose arms have backend = \"can\" against the hardware",
                         description="Hardware in the loop at the scenario's step (1 kHz). Without --arm the drives "
                         "are configured and checked, then left disabled.")
    hil.add_argument("scenario")
    hil.add_argument("--arm", action="store_true", help="enable the drives and run (the explicit arm step)")
    hil.add_argument("--simulate", action="store_true",
                     help="answer each bus with the simulated exoskeleton (exo_arm + human_hand FMUs)")
    hil.add_argument("--fault", action="append", default=[], metavar="ARM.FAULT=VALUE",
                     help="inject a fault (simulated exoskeleton): e.g. arm_a.drop=0.01, arm_a.burst=[2000,50]; "
                     "the list is hw_bridge.sim.FaultPlan")
    pace = hil.add_mutually_exclusive_group()
    pace.add_argument("--paced", dest="paced", action="store_true", default=None,
                      help="pace at the scenario's step in real time (the default, except with --simulate)")
    pace.add_argument("--unpaced", dest="paced", action="store_false",
                      help="run as fast as the bus answers (the default with --simulate: the simulated devices, "
                      "Python on this machine, answer a SYNC in 0.5-1.5 ms, too slow for a 1 ms deadline)")
    hil.add_argument("--out", type=Path, help="results folder (default results/<scenario name>)")
    hil.add_argument("--group", type=int, choices=(1, 2, 3))
    hil.add_argument("--set", dest="overrides", action="append", default=[], metavar="FIELD=VALUE")
    hil.add_argument("--no-progress", action="store_true")
    sub.add_parser("list", help="the scenario files and the built FMUs")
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


def _override(text: str) -> tuple[str, object]:
    import tomllib
    key, sep, value = text.partition("=")
    if not sep or not key.strip():
        raise CosimError(f"--set {text!r}: expected FIELD=VALUE")
    try:
        parsed = tomllib.loads(f"v = {value}")["v"]
    except tomllib.TOMLDecodeError:
        parsed = value  # a bare word is a string
    return key.strip(), parsed


def _load(args) -> "scenarios.Scenario":
    scenario = scenarios.load(args.scenario)
    overrides = dict(_override(t) for t in getattr(args, "overrides", []))
    if args.group is not None:
        if scenario.subjects is None:
            raise CosimError(f"{scenario.source}: --group needs a [subjects] table in the scenario")
        overrides["subjects.group"] = args.group
    return scenario.with_overrides(overrides) if overrides else scenario


def list_all() -> None:
    print("scenarios (scenarios/):")
    for path in scenarios.list_scenarios():
        try:
            sc = scenarios.load(path)
            print(f"  {path.stem:10s} {sc.description}")
        except CosimError as e:
            print(f"  {path.stem:10s} INVALID: {e}")
    print(f"FMUs ({scenarios.FMU_DIR}):")
    built = sorted(scenarios.FMU_DIR.glob("*.fmu"))
    for path in built:
        print(f"  {path.stem}")
    if not built:
        print("  none built yet: run `make fmus`")


def _hil(args) -> int:
    from hw_bridge import hil
    from hw_bridge.sim import FaultPlan
    scenario = _load(args)
    faults: dict[str, dict] = {}
    for text in args.fault:
        key, value = _override(text)
        arm, _, field = key.partition(".")
        if not field:
            raise CosimError(f"--fault {text!r}: expected ARM.FAULT=VALUE")
        faults.setdefault(arm, {})[field] = value
    try:
        plans = {arm: FaultPlan.from_dict(table) for arm, table in faults.items()}
    except (TypeError, ValueError) as e:
        raise CosimError(f"--fault: {e}") from None
    out = args.out or Path("results") / scenario.name
    result = hil.run(scenario, out_dir=out if args.arm else None, simulate=args.simulate, arm=args.arm,
                     faults=plans, paced=(not args.simulate) if args.paced is None else args.paced,
                     progress=not args.no_progress)
    if not args.arm:
        for name, load in result.report["bus_load"].items():
            print(f"{name}: configured; bus load {load}")
        print("dry run: the drives are configured and disabled; pass --arm to enable them and run")
        return 0
    print(hil.format_report(result.report))
    for role, m in result.metrics["arms"].items():
        print(f"{role:10s} L2[e] {m['L2_e'] * 1e3:8.3f} mm  L2[tau] {m['L2_tau']:.4f} N.m")
    print(f"results written to {out}/ (results.csv, metadata.json with the HIL events and timing, events.json)")
    tripped = [b for b in result.report["bridges"].values() if b["tripped"]]
    return 3 if tripped else 0


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        if args.command == "run":
            from .experiments import run as run_experiment
            scenario = _load(args)
            out = args.out or Path("results") / scenario.name
            result = run_experiment(scenario, out_dir=out, progress=not args.no_progress)
            for role, m in result.metrics["arms"].items():
                print(f"{role:10s} L2[e] {m['L2_e'] * 1e3:8.3f} mm (vs own reference {m['L2_e_ref'] * 1e3:.3f} mm)  "
                      f"L2[tau] {m['L2_tau']:.4f} N.m  in human region {m['fraction_in_human_region']:.0%}  "
                      f"barrier violations {m['barrier_violations']}")
            print(f"results written to {out}/ (results.csv, metadata.json, metrics.json, figure.png)")
        elif args.command == "reproduce":
            from .reproduce import VARIANTS, format_console, reproduce
            tables = reproduce(args.out, progress=not args.no_progress,
                               variants=VARIANTS[:1] if args.baseline_only else None)
            print(format_console(tables["baseline"]))
            print(f"report: {args.out / 'report.md'} (metrics.json, figures and per-run results beside it)")
        elif args.command == "export-ssp":
            from .ssp import export
            export(_load(args), args.out)
            print(f"SSP written to {args.out}")
        elif args.command == "hil":
            return _hil(args)
        elif args.command == "list":
            list_all()
        elif args.command == "simulate":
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
