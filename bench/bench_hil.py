"""HIL benchmark (issue 28): EX2 paced at 1 kHz against the simulated exoskeleton in
another process, on udp_multicast in a private network namespace; one arm on one bus,
then two arms on two buses, HIL_BENCH_RUNS runs each. Before each case's runs the bare
absolute-deadline C loop (bench/bare_loop.c, build/bench/bare_loop) runs for the same
seconds, so that every figure is read against the machine's floor measured in the same
bench run. Prints one table (per case and run: rate, period jitter p50/p99/max, late
cycles, each bus's cycles with a frame past its deadline, the cycle core's CPU time per
cycle, and the simulated exoskeleton's answer time: SYNC to its last frame sent), then
the ratios the issue's goal names.

The frame watchdogs are widened there so that the run lasts its seconds: that measures
the cycle. Then the documented command as a user runs it, with the default watchdogs
(HIL_BENCH_DEFAULT_RUNS runs per case, default HIL_BENCH_RUNS): whether each run lasted
its seconds, or where and why it stopped. Run by `make bench` (re-executes itself
inside `unshare -n`). HIL_BENCH_SECONDS (default 60) shortens the runs, HIL_BENCH_RUNS
(default 3) sets their number."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

SECONDS = float(os.environ.get("HIL_BENCH_SECONDS", 60))
RUNS = int(os.environ.get("HIL_BENCH_RUNS", 3))
DEFAULT_RUNS = int(os.environ.get("HIL_BENCH_DEFAULT_RUNS", RUNS))
BARE_LOOP = ROOT / "build" / "bench" / "bare_loop"
# the goal for two arms
LATE_RATIO_GOAL = 2.0      # late cycles within this factor of the bare loop's
JITTER_P99_GOAL_MS = 0.1
CORE_CPU_P99_GOAL_US = 50.0  # per arm-cycle


def bus(arm: str, group: str, *, wide: bool = True) -> dict:
    """Arm `arm` on udp_multicast `group`, its frame watchdogs widened (`wide`) or the defaults."""
    bounds = {f"instances.{arm}.can.safety.{k}": 100_000
              for k in ("tpdo_missing_cycles", "sensor_missing_cycles", "stall_cycles", "overrun_cycles")} if wide else {}
    return {f"instances.{arm}.can.interface": "udp_multicast", f"instances.{arm}.can.channel": group, **bounds}


def bare_loop() -> dict:
    """The bare loop's figures for SECONDS (its --json output)."""
    if not BARE_LOOP.exists():
        sys.exit(f"{BARE_LOOP} is missing: run `make {BARE_LOOP.relative_to(ROOT)}` (or `make bench`)")
    out = subprocess.run([str(BARE_LOOP), f"{SECONDS:g}", "--json"], capture_output=True, text=True, check=True)
    if out.stderr:
        print(out.stderr.strip())
    return json.loads(out.stdout)


def hil_row(report: dict) -> dict:
    """A table row from a HIL report (``metadata["hil"]``): the run's figures, and per bus
    its cycles with a frame past the deadline, the longest run of them (what a frame
    watchdog's bound must exceed to ride it through), and its core's CPU per cycle (p50, p99 us;
    None where the bridge report has none: the cycle runs in Python)."""
    t = report["timing"]
    devices = report.get("simulated_exoskeletons", {})
    buses = {name: {"late": b["missed_cycles"], "cycles": b["cycles"], "run": b["missed_run_max"],
                    "cpu": (b["core_cpu_p50_us"], b["core_cpu_p99_us"]) if "core_cpu_p99_us" in b else None,
                    "answer": (devices[name]["answer_p50_ms"], devices[name]["answer_p99_ms"])
                    if devices.get(name, {}).get("answer_p99_ms") is not None else None}
             for name, b in report["bridges"].items()}
    return {"rate_hz": t["rate_hz"], "jitter_p50_ms": t["jitter_p50_ms"], "jitter_p99_ms": t["jitter_p99_ms"],
            "jitter_max_ms": t["jitter_max_ms"], "late": t["deadline_misses"], "cycles": t["cycles"],
            "buses": buses, "scheduling": report["scheduling"],
            "trips": {n: b["tripped"] for n, b in report["bridges"].items() if b["tripped"]}}


def bare_row(floor: dict) -> dict:
    """A table row from the bare loop's JSON; its CPU per cycle stands in the bus column."""
    return {"rate_hz": floor["rate_hz"], "jitter_p50_ms": floor["jitter_p50_ms"],
            "jitter_p99_ms": floor["jitter_p99_ms"], "jitter_max_ms": floor["jitter_max_ms"],
            "late": floor["late_cycles"], "cycles": floor["cycles"],
            "cpu": (floor["cpu_p50_us"], floor["cpu_p99_us"]), "scheduling": floor["scheduling"], "trips": {}}


def cpu_text(cpu: tuple[float, float] | None) -> str:
    return f"CPU/cycle p50 {cpu[0]:.1f} p99 {cpu[1]:.1f} us" if cpu else "python cycle"


def answer_text(answer: tuple[float, float] | None) -> str:
    return f", device answer p50 {answer[0]:.3f} p99 {answer[1]:.3f} ms" if answer else ""


def table(results: list[tuple[str, dict, list[dict]]]) -> str:
    """The benchmark table: per case its bare loop, then its runs."""
    head = (f"{'case':<16} {'run':<9} {'cycles':>6} {'rate Hz':>8} {'jitter p50/p99/max ms':>23} {'late cycles':>15}  "
            "per bus: cycles with a late frame; the core's CPU per cycle")
    lines = [head, "-" * len(head)]
    for label, floor, runs in results:
        for name, row in [("bare loop", floor)] + [(f"run {i + 1}", r) for i, r in enumerate(runs)]:
            jitter = f"{row['jitter_p50_ms']:.4f}/{row['jitter_p99_ms']:.4f}/{row['jitter_max_ms']:.3f}"
            late = f"{row['late']} ({row['late'] / max(row['cycles'], 1):.2%})"
            if "buses" in row:
                detail = "; ".join(f"{n}: {b['late']} ({b['late'] / max(b['cycles'], 1):.2%}, longest run "
                                   f"{b['run']}), {cpu_text(b['cpu'])}{answer_text(b['answer'])}"
                                   for n, b in row["buses"].items())
            else:
                detail = f"(no bus) {cpu_text(row['cpu'])}"
            lines.append(f"{label:<16} {name:<9} {row['cycles']:>6} {row['rate_hz']:>8.1f} {jitter:>23} {late:>15}  "
                         f"{detail}")
            lines += [f"{'':<26} safe stop of {arm} at cycle {tr['cycle']}: {tr['kind']}: {tr['detail']}"
                      for arm, tr in row["trips"].items()]
    return "\n".join(lines)


def goals(results: list[tuple[str, dict, list[dict]]]) -> str:
    """The issue's goal figures per run (the goal is stated for two arms), from the rows."""
    lines = [f"Goal (two arms): late cycles <= {LATE_RATIO_GOAL:g}x the bare loop's, p99 jitter <= "
             f"{JITTER_P99_GOAL_MS:g} ms, core CPU p99 <= {CORE_CPU_P99_GOAL_US:g} us per arm-cycle"]
    for label, floor, runs in results:
        for i, row in enumerate(runs):
            # as fractions of the cycles run: a run cut short by a safe stop ran fewer than the bare loop
            share, floor_share = row["late"] / max(row["cycles"], 1), floor["late"] / floor["cycles"]
            late = f"late cycles {share:.2%} against the bare loop's {floor_share:.2%}" + (
                f": {share / floor_share:.2f}x" if floor["late"] else " (no ratio)")
            cpus = [b["cpu"][1] for b in row["buses"].values() if b["cpu"]]
            cpu = (f"{max(cpus):.1f} us (worst bus) / {CORE_CPU_P99_GOAL_US:g} us = "
                   f"{max(cpus) / CORE_CPU_P99_GOAL_US:.2f}" if len(cpus) == len(row["buses"])
                   else "python cycle (no core CPU figure)")
            lines.append(f"  {label}, run {i + 1}: {late}; p99 jitter "
                         f"{row['jitter_p99_ms']:.4f} ms / {JITTER_P99_GOAL_MS:g} ms = "
                         f"{row['jitter_p99_ms'] / JITTER_P99_GOAL_MS:.2f}; core CPU p99 {cpu}")
    return "\n".join(lines)


def defaults(results: list[tuple[str, list[dict]]]) -> str:
    """The documented command's runs with the default watchdogs: whole, or where they stopped."""
    lines = [f"The documented command with the default watchdogs ({SECONDS:g} s paced, {DEFAULT_RUNS} run(s) per case):"]
    for label, runs in results:
        for i, row in enumerate(runs):
            stops = "; ".join(f"safe stop of {arm} at cycle {tr['cycle']}: {tr['kind']}" for arm, tr in row["trips"].items())
            whole = f"ran all {row['cycles']} cycles" if not stops else f"{row['cycles']} cycles, {stops}"
            answers = ", ".join(f"{n} device answer p99 {b['answer'][1]:.3f} ms" for n, b in row["buses"].items()
                                if b["answer"])
            lines.append(f"  {label}, run {i + 1}: {whole}; late cycles {row['late']}; {answers}")
    return "\n".join(lines)


def main() -> int:
    from hw_bridge import hil
    from orchestrator.cosim import load
    base = load("EX2_hil")
    can_b = dict(base.instances["arm_a"].raw_options, channel="239.74.163.3:43114")
    dual = base.with_overrides({"instances.arm_b.backend": "can", "instances.arm_b.can": can_b})

    def cases(wide: bool):
        return [("1 arm, 1 bus", base.with_overrides(bus("arm_a", "239.74.163.2", wide=wide))),
                ("2 arms, 2 buses", dual.with_overrides({**bus("arm_a", "239.74.163.2", wide=wide),
                                                         **bus("arm_b", "239.74.163.3:43114", wide=wide)}))]

    def runs(scenario, n: int) -> list[dict]:
        scenario = scenario.with_overrides({"scenario.stop_time": SECONDS})
        return [hil_row(hil.run(scenario, simulate=True, paced=True, progress=False).metadata["hil"])
                for _ in range(n)]

    results = []
    for label, scenario in cases(wide=True):
        floor = bare_row(bare_loop())
        results.append((label, floor, runs(scenario, RUNS)))
    as_documented = [(label, runs(scenario, DEFAULT_RUNS)) for label, scenario in cases(wide=False)]
    schedulings = sorted({row["scheduling"] for _, floor, runs in results for row in [floor, *runs]})
    print(f"HIL at 1 kHz, {SECONDS:g} s paced per run, {RUNS} run(s) per case, bare loop before each case "
          f"({'; '.join(schedulings)}); late cycles start > 0.8 period past their target; late frames are a bus's "
          "cycles with a frame past its deadline")
    print(table(results))
    print(goals(results))
    print(defaults(as_documented))
    return 0


if __name__ == "__main__":
    if os.environ.get("HIL_BENCH_IN_NETNS"):
        sys.exit(main())
    from hw_bridge import netns
    reason = netns.available()
    if reason:
        print(f"HIL bench skipped: {reason}")
        sys.exit(0)
    os.environ["HIL_BENCH_IN_NETNS"] = "1"
    os.execvp("unshare", netns.command([sys.executable, __file__]))
