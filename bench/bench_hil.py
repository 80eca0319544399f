"""HIL benchmark: 60 s of EX2 paced at 1 kHz against the simulated exoskeleton in another
process, on udp_multicast in a private network namespace; one arm on one bus, then two
arms on two buses. Prints the SYNC rate, SYNC-to-TPDO latency p50/p99/max and the
deadline misses.

The frame watchdogs are widened here so that the run lasts its 60 s: this measures the
cycle, and the watchdogs have their own tests. Run by `make bench` (re-executes itself
inside `unshare -n`). HIL_BENCH_SECONDS shortens the runs."""
from __future__ import annotations

import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

SECONDS = float(os.environ.get("HIL_BENCH_SECONDS", 60))


def bus(arm: str, group: str) -> dict:
    wide = {f"instances.{arm}.can.safety.{k}": 100_000
            for k in ("tpdo_missing_cycles", "sensor_missing_cycles", "stall_cycles", "overrun_cycles")}
    return {f"instances.{arm}.can.interface": "udp_multicast", f"instances.{arm}.can.channel": group, **wide}


def main() -> int:
    from hw_bridge import hil
    from orchestrator.cosim import load
    base = load("EX2_hil")
    can_b = dict(base.instances["arm_a"].raw_options, channel="239.74.163.3:43114")
    cases = [("1 arm, 1 bus", base.with_overrides(bus("arm_a", "239.74.163.2"))),
             ("2 arms, 2 buses", base.with_overrides({"instances.arm_b.backend": "can", "instances.arm_b.can": can_b})
              .with_overrides({**bus("arm_a", "239.74.163.2"), **bus("arm_b", "239.74.163.3:43114")}))]
    for label, scenario in cases:
        scenario = scenario.with_overrides({"scenario.stop_time": SECONDS})
        report = hil.run(scenario, simulate=True, paced=True, progress=False).metadata["hil"]
        t = report["timing"]
        print(f"HIL {label}, {SECONDS:g} s paced at 1 kHz ({report['scheduling']}):")
        print(f"  SYNC rate {t['rate_hz']:.1f} Hz over {t['cycles']} cycles; period jitter p50 {t['jitter_p50_ms']:.3f} "
              f"ms, p99 {t['jitter_p99_ms']:.3f} ms, max {t['jitter_max_ms']:.3f} ms; deadline misses "
              f"{t['deadline_misses']} ({t['deadline_misses'] / max(t['cycles'], 1):.1%})")
        for name, b in report["bridges"].items():
            if b["tripped"]:
                print(f"  {name}: safe stop at cycle {b['tripped']['cycle']}: {b['tripped']['kind']}: "
                      f"{b['tripped']['detail']}")
            missing = sum(1 for e in b["events"] if e["kind"].startswith("tpdo_missing"))
            print(f"  {name}: SYNC->TPDO latency p50 {b['latency_p50_ms']:.3f} ms, p99 {b['latency_p99_ms']:.3f} ms, "
                  f"max {b['latency_max_ms']:.3f} ms; cycles with a frame missing the deadline {b['missed_cycles']} "
                  f"({b['missed_cycles'] / max(b['cycles'], 1):.1%}), TPDO episodes {missing}; "
                  f"bus load {b['bus_load']:.1%}")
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
