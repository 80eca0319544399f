"""What the engine finds by entry point (pyproject.toml): the ``can`` backend
(``exo_cosim.backends``) and the ``hil`` command (``exo_cosim.commands``). The engine
never imports hw_bridge; the heavy imports (canopen, cantools, the bridge) wait until a
scenario uses the backend or the command runs."""
from __future__ import annotations

import logging
import sys
from pathlib import Path

from orchestrator.cosim import RESULT_FILES, Backend, CosimError, ScenarioError, summary
from orchestrator.cosim.commands import Command, add_scenario_arguments, load_scenario, parse_override, results_folder

SAFE_STOP_EXIT = 3


class CanBackend(Backend):
    """``backend = "can"``: the arm FMU's place taken by the CAN bridge to the real arm."""

    hardware = True
    command = "hil"

    def parse_options(self, table, present: bool):
        if not present:
            raise ScenarioError(table.source, table.where, "backend = \"can\" needs a can table (bus, drives, force "
                                "sensor; the schema is in hw_bridge/protocol/config.py)")
        from .protocol.config import parse
        return parse(table)

    def create(self, instance, scenario):
        from .runtime.bridge import CanArm
        return CanArm.for_instance(instance, scenario)


class Hil(Command):
    """``exo-cosim hil``: a dry run by default; ``--arm`` runs (``hw_bridge.hil``)."""

    name, order = "hil", 15
    help = "run a scenario whose arms have backend = \"can\" against the hardware"
    description = ("Hardware in the loop at the scenario's step (1 kHz). Without --arm the drives are configured and "
                   "checked, then left disabled. Exit code 3 after a safe stop.")

    def add_arguments(self, parser):
        add_scenario_arguments(parser)
        parser.add_argument("--arm", action="store_true", help="enable the drives and run (the explicit arm step)")
        parser.add_argument("--simulate", action="store_true",
                            help="answer each bus with the simulated exoskeleton (the arm and human FMUs), each in a "
                            "process of its own over udp_multicast in a private network namespace")
        parser.add_argument("--in-process", action="store_true",
                            help="with --simulate: the simulated exoskeleton on the virtual bus in this process (its "
                            "threads share the interpreter lock with the 1 kHz thread; the unit tests' set-up)")
        parser.add_argument("--fault", action="append", default=[], metavar="ARM.FAULT=VALUE",
                            help="inject a fault: e.g. arm_a.drop=0.01, arm_a.burst=[2000,50]; the list is "
                            "hw_bridge.sim.faults.FaultPlan")
        pace = parser.add_mutually_exclusive_group()
        pace.add_argument("--paced", dest="paced", action="store_true", default=None,
                          help="pace at the scenario's step in real time (the default, except with --simulate)")
        pace.add_argument("--unpaced", dest="paced", action="store_false",
                          help="run as fast as the bus answers (the default with --simulate: the simulated devices "
                          "are too slow for a 0.8 ms deadline)")
        parser.add_argument("--cycle", choices=("auto", "core", "python"), default="auto",
                            help="where the 1 kHz cycle runs, the bridge's and the simulated exoskeleton's: core "
                            "(in C, outside the interpreter; udp_multicast and socketcan buses), python, or auto "
                            "(the core where it can; the default)")
        parser.add_argument("--out", type=Path, help="results folder (default results/<scenario name>)")
        parser.add_argument("--no-progress", action="store_true", help="no progress bar")

    def run(self, args) -> int:
        from . import hil
        # the report is one line (and events.json): canopen logs an SDO transfer it aborts at
        # error level, which would reach stderr through logging's last resort
        for library in ("canopen", "can"):
            logging.getLogger(library).addHandler(logging.NullHandler())
        scenario = load_scenario(args)
        if args.in_process and not args.simulate:
            raise CosimError("--in-process places the simulated exoskeleton: it needs --simulate")
        faults = _faults(args.fault, scenario, simulate=args.simulate)
        if not args.arm:
            if faults:
                raise CosimError("--fault: a dry run takes no step, so nothing is injected; add --arm")
            scenario = _placed(scenario, args)
            report = hil.dry_run(scenario, simulate=args.simulate, progress=not args.no_progress)
            for name, load in report["bus_load"].items():
                print(f"{name}: configured; bus load {load}")
            print("dry run: the drives are configured and disabled; pass --arm to enable them and run")
            return 0
        out = results_folder(args.out, scenario)  # probed before the drives are armed
        scenario = _placed(scenario, args)
        try:
            result = hil.run(scenario, out_dir=out, simulate=args.simulate, faults=faults,
                             paced=(not args.simulate) if args.paced is None else args.paced,
                             progress=not args.no_progress, on_armed=_announce, cycle=args.cycle)
        except hil.Interrupted as e:  # after the safe stop: one line, no traceback
            print(f"exo-cosim: {e}", file=sys.stderr)
            return SAFE_STOP_EXIT
        print(hil.format_report(result.metadata["hil"]))
        for line in summary(result):
            print(line)
        print(f"results written to {out}/ ({RESULT_FILES[scenario.record_format]}, metadata.json with the HIL report, "
              f"metrics.json, {', '.join(result.files)} and the extensions' files)")
        return SAFE_STOP_EXIT if hil.tripped(result.metadata["hil"]) else 0


def _placed(scenario, args):
    """With ``--simulate`` (unless ``--in-process``): `scenario`'s virtual buses on
    udp_multicast (``hil.out_of_process``), with this process in a private network
    namespace of its own (``netns.enter``, before any bus or thread is opened) when any
    bus is udp_multicast, so that nothing leaves lo. Else `scenario` as it is.

    Raises
    ------
    CosimError
        No private network namespace can be made here (the message names --in-process).
    """
    if not args.simulate or args.in_process:
        return scenario
    from . import netns
    from .hil import can_arms, out_of_process
    scenario = out_of_process(scenario)
    if any(c.interface == "udp_multicast" for c in can_arms(scenario).values()):
        try:
            netns.enter()
        except OSError as e:
            raise CosimError(f"--simulate: {e}; the simulated exoskeleton runs in its own process over udp_multicast "
                             "in a private network namespace (as root); --in-process runs it in this one") from None
    return scenario


def _announce(arms: list[str]) -> None:
    print(f"armed: {', '.join(arms)}; running (Ctrl-C or SIGTERM stops safely)", flush=True)


def _faults(texts: list[str], scenario, *, simulate: bool) -> dict:
    """``--fault ARM.FAULT=VALUE`` options -> arm -> FaultPlan, each value checked at once
    against the arm's can table and the run (``sim.faults.parse``; ``hil.run`` checks the
    plans again, ``hil.check_faults``).

    Raises
    ------
    CosimError
        ``--fault TEXT: the reason``: not ARM.FAULT=VALUE, not a CAN arm, an unknown
        fault, one given twice, a device fault without --simulate, a bad value.
    """
    from .hil import can_arms, run_cycles
    from .sim.faults import BRIDGE_SIDE, SHAPES, FaultPlan, parse
    arms, cycles = can_arms(scenario), run_cycles(scenario)
    tables: dict[str, dict] = {}
    for text in texts:
        key, value = parse_override(text, "--fault")
        arm, _, field = key.partition(".")
        if not field:
            raise CosimError(f"--fault {text!r}: expected ARM.FAULT=VALUE")
        if arm not in arms:
            raise CosimError(f"--fault {text}: {arm} is not a CAN arm of {scenario.name} (its CAN arms: "
                             f"{', '.join(arms) or 'none'})")
        if field not in SHAPES:
            raise CosimError(f"--fault {text}: unknown fault(s) [{field!r}] (known: {', '.join(SHAPES)})")
        if field in tables.setdefault(arm, {}):
            raise CosimError(f"--fault {text}: {arm}.{field} is given twice")
        if field not in BRIDGE_SIDE and not simulate:
            raise CosimError(f"--fault {text}: the simulated exoskeleton injects {field}: it needs --simulate")
        try:
            tables[arm][field] = parse(field, value, node_ids=arms[arm].node_ids, cycles=cycles)
        except ValueError as e:
            raise CosimError(f"--fault {text}: {e}") from None
    return {arm: FaultPlan(**table) for arm, table in tables.items()}
