"""EX4 real-time factor (8 FMU instances at 1 ms), with where the time goes.

Medians of repeated 10 s runs. The breakdown per macro step:
- FMU compute: the FMUs' fmi2DoStep alone (the same C loop with the inputs and outputs
  switched off);
- FMI call overhead: fmi2SetReal / fmi2GetReal and the signal copies of the C loop;
- Python master: everything outside the C loop (chunking, progress, recording setup),
  with FMU loading and initialization excluded.
Then each instance's own calls: the wall time of its fmi2SetReal, fmi2DoStep and
fmi2GetReal per macro step, from the C loop's profile (native.NativeLoop.profile). Its two
clock reads per call are in these figures; the profiled loop's total against the plain
one says how much they add.
"""
import statistics
import time

import numpy as np

from orchestrator import experiments
from orchestrator.cosim import graph, load, master, native

SECONDS, REPEATS = 10.0, 5


def one_run(io: bool, profile: bool = False):
    """Seconds of the whole stepping, seconds inside the C loop, and (with profile) the
    instances' names and their seconds per call (set, step, get)."""
    sc = load("EX4").with_overrides({"scenario.stop_time": SECONDS, "subjects.roles": "fixed"})
    system = graph.build(sc, {})
    inside, calls = [0.0], {}
    original = native.NativeLoop.run

    def timed(self, k0, n, h, rows):
        if not io:
            for slot in self.slots:
                slot.n_in = slot.n_out = 0
        if profile and self.busy is None:
            calls["names"] = [b.fmu.name for b in self.bindings]
            calls["busy"] = self.profile()
        t0 = time.perf_counter()
        original(self, k0, n, h, rows)
        inside[0] += time.perf_counter() - t0

    native.NativeLoop.run = timed
    start = [0.0]
    original_init = master._initialize

    def init(*a):
        out = original_init(*a)
        start[0] = time.perf_counter()
        return out

    master._initialize = init
    try:
        master.run(system, experiments.record_list(sc), progress=False, engine="native")
        total = time.perf_counter() - start[0]
    finally:
        native.NativeLoop.run = original
        master._initialize = original_init
        system.terminate()
    return total, inside[0], calls


def main():
    steps = SECONDS * 1000
    full = [one_run(True) for _ in range(REPEATS)]
    compute = [one_run(False)[1] for _ in range(REPEATS)]
    total = statistics.median(t for t, _, _ in full)
    loop = statistics.median(i for _, i, _ in full)
    fmu = statistics.median(compute)
    print(f"EX4 real-time factor: {SECONDS / total:.0f}")
    print(f"  per macro step (8 FMUs): {total / steps * 1e6:.2f} us")
    print(f"    FMU compute (fmi2DoStep):        {fmu / steps * 1e6:6.2f} us")
    print(f"    FMI call overhead (set/get/copy): {(loop - fmu) / steps * 1e6:6.2f} us")
    print(f"    Python master:                    {(total - loop) / steps * 1e6:6.2f} us")
    print(f"  per FMU-step: {total / steps / 8 * 1e6:.2f} us")
    profiles = [one_run(True, profile=True)[2] for _ in range(REPEATS)]
    busy = np.median([p["busy"] for p in profiles], axis=0) / steps * 1e6
    print(f"  per instance and macro step, us (median of the C loop's profile; its calls total {busy.sum():.2f} us "
          f"against {loop / steps * 1e6:.2f} us for the whole C loop unprofiled):")
    print(f"    {'instance':<12} {'fmi2SetReal':>11} {'fmi2DoStep':>11} {'fmi2GetReal':>11}")
    for name, (s, d, g) in zip(profiles[0]["names"], busy):
        print(f"    {name:<12} {s:11.3f} {d:11.3f} {g:11.3f}")


if __name__ == "__main__":
    main()
