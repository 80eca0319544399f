"""The HIL cycle in C (``hw_bridge/core``, issue 28) against the Python cycle it replaces
(``runtime/cycle.py`` and ``runtime/safety.py``), end to end: ``exo-cosim hil EX2_hil
--simulate --arm`` with the simulated exoskeleton in its own process on udp_multicast,
in a private network namespace, once with ``--cycle core`` and once with ``--cycle
python``, everything else the same.

Unpaced, every cycle waits for all its answers (up to 20 ms), so a run is a function of
its inputs: the two cycles must give the same results file to the bit, the same device
log (every torque the drives applied), and, with a fault injected, the same trip in the
same cycle, with zero torque at the drives from the second cycle after it (the fault
table of tests/test_hw_bridge_faults.py, which runs the Python cycle on the virtual
bus, here for both cycles over udp_multicast)."""
from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from hil_support import private_network  # noqa: F401 (a fixture)
from hw_bridge import netns
from hw_bridge.core import available
from hw_bridge.core.device import LOG_ROWS
from hw_bridge.runtime import safety
from orchestrator.cosim import load

# whole HIL runs against a simulated exoskeleton in another process: a loaded machine can
# delay a frame past its 20 ms wait (make mutation reruns such a kill)
pytestmark = [pytest.mark.timing_sensitive,
              pytest.mark.skipif(not available(), reason="the HIL core is not built (make fmus)")]

ROOT = Path(__file__).resolve().parent.parent
AT = 200  # the injection cycle, as in test_hw_bridge_faults.py
_CAN = load("EX2_hil").instances["arm_a"].options
LIMITS = [math.floor(m / (r * g) * 1000) for m, r, g in zip(_CAN.max_torque, _CAN.rated_torque, _CAN.gear_ratio)]


def hil(out: Path, cycle: str, stop_time: float, *extra: str) -> subprocess.CompletedProcess:
    """The documented command with the given cycle, in a private namespace (unpaced unless
    `extra` says --paced)."""
    pace = [] if "--paced" in extra else ["--unpaced"]
    cmd = [sys.executable, "-m", "orchestrator", "hil", "EX2_hil", "--simulate", "--arm", "--no-progress",
           *pace, "--cycle", cycle, "--out", str(out), "--set", f"scenario.stop_time={stop_time}", *extra]
    return subprocess.run(netns.command(cmd), cwd=ROOT, capture_output=True, text=True, timeout=600)


def both(tmp_path, stop_time: float, *extra: str) -> dict:
    """The same run on both cycles: cycle -> (process, metadata, device log)."""
    runs = {}
    for cycle in ("core", "python"):
        out = tmp_path / cycle
        proc = hil(out, cycle, stop_time, *extra)
        assert proc.returncode in (0, 3), f"{cycle}: {proc.stdout[-2000:]}{proc.stderr[-3000:]}"
        meta = json.loads((out / "metadata.json").read_text())
        runs[cycle] = (proc, meta, json.loads((out / "device_log.json").read_text())["arm_a"], out)
        assert meta["hil"]["bridges"]["arm_a"]["cycle"] == cycle
    return runs


def served(log: list[dict]) -> list[dict]:
    """The device's log without its clock readings: every SYNC's counter and cycle, the
    torques, commands and states of the drives, and what they measured."""
    return [{k: v for k, v in row.items() if k not in ("t", "t_sent")} for row in log]


def applied(log: list[dict]) -> list[tuple]:
    """What the drives did at each SYNC: the cycle, the torque applied and their states."""
    return [(row["cycle"], row["tau"], row["permille"], row["states"]) for row in log if row["cycle"] is not None]


# long enough for the C device's log to fill two chunks (core.device.LOG_ROWS): the hand-over
# of a full chunk to the log and the spare that replaces it are compared row for row too
BIT_RUN_CYCLES = 2 * LOG_ROWS + 808


def test_the_core_and_the_python_cycle_give_the_same_run_to_the_bit(tmp_path, private_network):
    runs = both(tmp_path, BIT_RUN_CYCLES / 1000)
    (_, core, core_log, core_out), (_, python, python_log, python_out) = runs["core"], runs["python"]
    assert (core_out / "results.csv").read_bytes() == (python_out / "results.csv").read_bytes()
    assert applied(core_log) == applied(python_log) and len(applied(core_log)) >= BIT_RUN_CYCLES
    # the simulated exoskeleton too: its run cycle in C (core.device) and in Python
    assert served(core_log) == served(python_log)
    devices = {cycle: meta["hil"]["simulated_exoskeletons"]["arm_a"] for cycle, meta in (("core", core),
                                                                                        ("python", python))}
    assert devices["python"]["syncs_in_core"] == 0
    # the core serves every run cycle's SYNC up to the quick stop, Python the safe stop's after
    # it (60 s paced: 60001 of 60005 run cycles in C; 10 cycles of margin here)
    assert devices["core"]["syncs_in_core"] >= BIT_RUN_CYCLES - 10, devices["core"]["syncs_in_core"]
    for meta in (core, python):
        bridge = meta["hil"]["bridges"]["arm_a"]
        assert bridge["tripped"] is None and bridge["cycles"] == BIT_RUN_CYCLES and bridge["missed_cycles"] == 0
    bridge = core["hil"]["bridges"]["arm_a"]
    # the core measures its own CPU per cycle (not the controllers' FMUs); a cycle costs at
    # least its frames' system calls, which no run here took less than 10 us for
    assert 10 < bridge["core_cpu_p50_us"] <= bridge["core_cpu_p99_us"] <= bridge["core_cpu_max_us"]
    assert bridge["core_events_dropped"] == 0


# fault -> (--fault value, trip kind, bound from the injection cycle) as in test_hw_bridge_faults.py
FAULTS = {
    "burst": (f"[{AT},50]", safety.TPDO_MISSING, 2),
    "drive_fault": (f"[{AT},2]", safety.EMCY, 1),
    "emcy": (f"[{AT},1]", safety.EMCY, 1),
    "sensor_stall": (f"{AT}", safety.SENSOR_STALLED, 5),
    "sensor_silent": (f"{AT}", safety.SENSOR_MISSING, 2),
    "sensor_spike": (f"{AT}", safety.SENSOR_IMPLAUSIBLE, 0),
    "wrong_length": (f"{AT}", safety.TPDO_MISSING, 2),
    "send_errors": (f"[{AT},10]", safety.SEND_ERROR, 2),
    "dead bus": (f"[{AT},10000]", safety.SEND_ERROR, 2),  # every send fails from AT on: the stop is the consumers'
    "heartbeat_loss": (f"{AT}", safety.HEARTBEAT_LOST, 500),
    "loop_stall": (f"[{AT},5,0.002]", safety.DEADLINE_OVERRUN, 5),
}


@pytest.mark.parametrize("fault", FAULTS)
def test_each_fault_trips_the_core_as_it_trips_the_python_cycle(tmp_path, private_network, fault):
    value, kind, bound = FAULTS[fault]
    extra = ["--fault", f"arm_a.{fault.replace('dead bus', 'send_errors')}={value}"]
    if fault == "loop_stall":  # paced, so that a stalled loop starts its next cycles late
        extra = [*extra, "--paced", "--set", "instances.arm_a.can.safety.tpdo_missing_cycles=100000",
                 "--set", "instances.arm_a.can.safety.sensor_missing_cycles=100000"]
    runs = both(tmp_path, 0.5, *extra)
    trips = {}
    for cycle, (proc, meta, log, out) in runs.items():
        bridge = meta["hil"]["bridges"]["arm_a"]
        trip = bridge["tripped"]
        assert proc.returncode == 3 and trip is not None, f"{cycle}: no safe stop: {bridge['events'][:5]}"
        assert trip["kind"].split(":")[0] == kind and 0 <= trip["cycle"] - AT <= bound, (cycle, trip)
        if fault == "dead bus":  # no quick stop reaches the drives: their heartbeat consumers stop them
            synced = [row for row in log if row["cycle"] is not None]
            assert synced[-1]["cycle"] == AT - 1 and synced[-1]["states"] == ["OPERATION ENABLED"] * 2
            events = meta["hil"]["simulated_exoskeletons"]["arm_a"]["drive_events"]
            assert sorted(e["node"] for e in events) == [1, 2], (cycle, events)
        else:
            after = [row for row in log if row["cycle"] is not None and row["cycle"] >= trip["cycle"] + 2]
            assert after and all(row["tau"] == [0.0, 0.0] for row in after), f"{cycle}: torque after the quick stop"
        # no torque command that reached a drive was ever over its limit
        assert all(isinstance(t, int) and abs(t) <= lim for row in log for t, lim in zip(row["target"], LIMITS)), cycle
        events = json.loads((out / "events.json").read_text())["events"]
        assert any(e["kind"] == trip["kind"] and e["trip"] and e["cycle"] == trip["cycle"] for e in events)
        trips[cycle] = trip
    if fault == "heartbeat_loss":  # a wall-clock timeout: the cycle it trips in is the machine's
        assert trips["core"]["kind"] == trips["python"]["kind"]
    elif fault in ("send_errors", "dead bus"):  # the reason is the core's errno, python-can's exception text
        assert trips["core"]["detail"] == "sending SYNC failed: Input/output error (3 consecutive cycles)"
        assert {**trips["core"], "detail": ""} == {**trips["python"], "detail": ""}
    elif fault != "loop_stall":  # unpaced: the same cycles, the same frames, the same trip, word for word
        assert trips["core"] == trips["python"]
    else:  # paced: the stall's overruns are the same five cycles; the time of each start is the machine's
        assert trips["core"]["cycle"] == trips["python"]["cycle"] == AT + 5


def test_the_core_cannot_be_asked_for_a_bus_it_does_not_speak(tmp_path):
    cmd = [sys.executable, "-m", "orchestrator", "hil", "EX2_hil", "--simulate", "--in-process", "--arm",
           "--no-progress", "--cycle", "core", "--out", str(tmp_path / "x"), "--set", "scenario.stop_time=0.01"]
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert proc.returncode != 0
    assert "--cycle core: arm_a's bus is virtual; the core speaks udp_multicast and socketcan" in proc.stderr
