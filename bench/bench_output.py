"""A long run through the command line: 600 s of EX4 by `exo-cosim run`, at
`--output-interval 0.01` and at full rate (every 1 ms step), each with results.csv and
with results.parquet (`--format`), against the stepping alone.

For each: the wall time of the whole command (imports, the calibration run, stepping,
metrics, the results file; no figure: 600 000 steps is more than execution.FIGURE_STEPS) and
its maximum resident set size (the child's rusage), beside the wall time of the stepping
alone (master.run recording nothing, in this process). The CPU seconds of each (user +
system) are printed too: on a loaded machine they vary less than the wall time. The
targets (issue 26): at 0.01 s, max RSS <= 150 MB and wall <= 2x the stepping."""
import itertools
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from orchestrator.cosim import graph, load, master
from orchestrator.cosim.execution import prepare

SECONDS = float(os.environ.get("BENCH_OUTPUT_SECONDS", 600))


def stepping_alone() -> tuple[float, float]:
    """Wall and CPU seconds of master.run."""
    scenario = load("EX4").with_overrides({"scenario.stop_time": SECONDS})
    system = graph.build(scenario, prepare(scenario).parameters)
    try:
        start, cpu = time.perf_counter(), time.process_time()
        master.run(system, [], progress=False)
        return time.perf_counter() - start, time.process_time() - cpu
    finally:
        system.terminate()


def command(interval: str | None, file_format: str, out: Path) -> tuple[float, float, float]:
    """Wall seconds, CPU seconds and max RSS (MB) of `exo-cosim run`."""
    args = [sys.executable, "-m", "orchestrator", "run", "EX4", "--set", f"scenario.stop_time={SECONDS}",
            "--format", file_format, "--no-progress", "--out", str(out)]
    if interval:
        args += ["--output-interval", interval]
    start = time.perf_counter()
    proc = subprocess.Popen(args, stdout=subprocess.DEVNULL)
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - start
    if os.waitstatus_to_exitcode(status) != 0:
        raise SystemExit(f"bench_output: {' '.join(args)} failed")
    return wall, usage.ru_utime + usage.ru_stime, usage.ru_maxrss / 1024


def main() -> None:
    stepping, stepping_cpu = stepping_alone()
    print(f"EX4 {SECONDS:g} s, stepping alone (master.run, nothing recorded): {stepping:.1f} s "
          f"(CPU {stepping_cpu:.1f} s)")
    with tempfile.TemporaryDirectory() as folder:
        for (interval, label), file_format in itertools.product(
                (("0.01", "--output-interval 0.01"), (None, "full rate (1 ms)")), ("csv", "parquet")):
            wall, cpu, rss = command(interval, file_format, Path(folder) / "out")
            print(f"EX4 {SECONDS:g} s through exo-cosim run, {label}, {file_format}: wall {wall:.1f} s "
                  f"({wall / stepping:.1f}x the stepping; CPU {cpu:.1f} s, {cpu / stepping_cpu:.1f}x), "
                  f"max RSS {rss:.0f} MB")


if __name__ == "__main__":
    main()
