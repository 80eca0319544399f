"""One test per fault: each is injected on the simulated bus (or, for send errors and
loop overruns, at the bridge's side of it) during a short EX2_hil run, and each test
checks three things:

1. the reaction: the supervisor trips with the right kind within the stated number of
   cycles, and the drives apply zero torque from the second cycle after the trip on (the
   device's log: the trip is seen after that cycle's RPDO has left);
2. no torque command that reached a drive was ever non-finite or over its limit;
3. the results files (events.json, metadata.json) record the event.

Runs are unpaced (each cycle waits for its answers up to 20 ms): the simulated device
runs in this process, and the timing faults are expressed in cycles, not in wall time.
"""
from __future__ import annotations

import json
import math
import os
import signal
import threading

import pytest

from hil_support import hil_scenario
from hw_bridge import hil
from hw_bridge.runtime import safety
from hw_bridge.sim.faults import FaultPlan

AT = 200  # injection cycle


def run_with(tmp_path, faults: FaultPlan | None = None, *, stop_time=0.5, paced=False, keyed=None, **overrides):
    """`overrides` by dotted path; `keyed` by tuple path (for names with dots)."""
    scenario = hil_scenario(stop_time, **overrides)
    scenario = scenario.with_overrides(keyed) if keyed else scenario
    out = tmp_path / "hil"
    result = hil.run(scenario, out_dir=out, simulate=True, faults={"arm_a": faults or FaultPlan()}, paced=paced,
                     progress=False)
    return result, out


def bridge_report(result) -> dict:
    return result.metadata["hil"]["bridges"]["arm_a"]


def device_log(result) -> list[dict]:
    return result.files["device_log.json"]["arm_a"]


def check(result, out, kind: str, first: int, bound: int):
    """The three checks of the module docstring; returns the trip event."""
    bridge = bridge_report(result)
    trip = bridge["tripped"]
    assert trip is not None, f"no safe stop; events: {bridge['events'][:5]}"
    assert trip["kind"].split(":")[0] == kind, trip
    assert 0 <= trip["cycle"] - first <= bound, trip
    log = [row for row in device_log(result) if row["cycle"] is not None]
    # detected when cycle T's answers are in, after T's RPDO left: quick stop goes out in
    # T + 1, and the drives apply zero torque over the interval that starts at SYNC T + 2
    after = [row for row in log if row["cycle"] >= trip["cycle"] + 2]
    assert after, "the device saw no cycle after the trip"
    assert all(row["tau"] == [0.0, 0.0] for row in after), "torque after the quick stop"
    assert all(s in ("QUICK STOP ACTIVE", "SWITCH ON DISABLED", "FAULT") for s in after[0]["states"])
    cfg = result.scenario.instances["arm_a"].options
    limits = [math.floor(m / (r * g) * 1000) for m, r, g in zip(cfg.max_torque, cfg.rated_torque, cfg.gear_ratio)]
    for row in device_log(result):
        assert all(isinstance(t, int) and abs(t) <= lim for t, lim in zip(row["target"], limits)), row
    events = json.loads((out / "events.json").read_text())["events"]
    meta = json.loads((out / "metadata.json").read_text())
    for recorded in (events, meta["hil"]["events"]):
        assert any(e["kind"] == trip["kind"] and e["trip"] and e["cycle"] == trip["cycle"] for e in recorded)
    # the same metadata as any run of the pipeline, and the paper's metrics through the extension
    assert {"git_revision", "fmus", "seeds", "step_size", "order", "subjects"} <= set(meta)
    assert meta["fmus"]["arm_a"]["backend"] == "can" and meta["fmus"]["arm_b"]["guid"]
    assert set(json.loads((out / "metrics.json").read_text())["arms"]) == {"a", "b"}
    return trip


def test_no_fault_runs_to_the_end_and_stops_safely(tmp_path):
    result, out = run_with(tmp_path)
    bridge = bridge_report(result)
    assert bridge["tripped"] is None and result.trace.data.shape[0] == 501
    assert [e["kind"] for e in bridge["events"]] == [safety.END]
    log = device_log(result)
    stop = [row for row in log if row["cycle"] is not None and row["cycle"] > 500]
    assert stop and all(row["tau"] == [0.0, 0.0] for row in stop)
    assert stop[0]["states"] == ["QUICK STOP ACTIVE"] * 2  # then, with quick stop option 2, switch on disabled
    assert log[-1]["states"] == ["SWITCH ON DISABLED"] * 2


STREAMS = {0x181: "tpdo_missing:1", 0x182: "tpdo_missing:2", 0x190: "sensor_missing"}  # counted every SYNC


def _dropped(result) -> dict[int, set[int]]:
    injected = result.metadata["hil"]["simulated_exoskeletons"]["arm_a"]["injected"]
    return {cob: {i["cycle"] for i in injected if i["fault"] == "drop" and i["cob_id"] == cob} for cob in STREAMS}


def test_one_percent_frame_drop_is_ridden_through(tmp_path):
    result, out = run_with(tmp_path, FaultPlan(drop=0.01, seed=4))
    bridge = bridge_report(result)
    dropped = _dropped(result)
    assert 5 <= sum(map(len, dropped.values())) <= 40  # ~1 % of 1,500 frames
    assert bridge["tripped"] is None  # no stream lost 3 frames in a row with this seed
    for cob, kind in STREAMS.items():  # every lost frame was seen as missing
        episodes = {c for c in dropped[cob] if c - 1 not in dropped[cob]}
        noted = {e["cycle"] for e in bridge["events"] if e["kind"] == kind}
        assert episodes <= noted, kind


def test_ten_percent_frame_drop_trips_on_three_missing_in_a_row(tmp_path):
    result, out = run_with(tmp_path, FaultPlan(drop=0.10, seed=2), stop_time=2.0)
    firsts = []
    for cob, kind in STREAMS.items():
        cycles = _dropped(result)[cob]
        third = [c for c in sorted(cycles) if c - 1 in cycles and c - 2 in cycles]
        if third:
            firsts.append((third[0], kind.split(":")[0]))
    assert firsts, "this seed drops three in a row within 2 s"
    cycle, kind = min(firsts)
    check(result, out, kind, cycle, 0)


def test_burst_loss(tmp_path):
    result, out = run_with(tmp_path, FaultPlan(burst=(AT, 50)))
    check(result, out, "tpdo_missing", AT, 2)  # 3 missing cycles: AT, AT+1, AT+2


def test_delayed_frames(tmp_path):
    # 50 ms late, past the cycle's 20 ms wait: the late force frames carry an old counter,
    # so they are not taken for the cycle they arrive in (a late TPDO carries no counter)
    result, out = run_with(tmp_path, FaultPlan(delay=(AT, 20, 0.05)))
    trip = check(result, out, safety.SENSOR_MISSING, AT, 2)
    assert trip["cycle"] == AT + 2


def test_drive_fault_with_emcy(tmp_path):
    result, out = run_with(tmp_path, FaultPlan(drive_fault=(AT, 2)))
    trip = check(result, out, safety.EMCY, AT, 1)
    assert "0x2310" in trip["detail"] and "drive 2" in trip["detail"]


def test_emcy_alone(tmp_path):
    result, out = run_with(tmp_path, FaultPlan(emcy=(AT, 1)))
    trip = check(result, out, safety.EMCY, AT, 1)
    assert "0x4210" in trip["detail"]


def test_stalled_sensor(tmp_path):
    result, out = run_with(tmp_path, FaultPlan(sensor_stall=AT))
    check(result, out, safety.SENSOR_STALLED, AT, 5)  # stall_cycles = 5 repeated frames


def test_silent_sensor(tmp_path):
    result, out = run_with(tmp_path, FaultPlan(sensor_silent=AT))
    check(result, out, safety.SENSOR_MISSING, AT, 2)


def test_implausible_sensor(tmp_path):
    result, out = run_with(tmp_path, FaultPlan(sensor_spike=AT))
    trip = check(result, out, safety.SENSOR_IMPLAUSIBLE, AT, 0)
    assert "status 0x01" in trip["detail"]  # the sensor's own overload bit


def test_frames_of_wrong_length(tmp_path):
    result, out = run_with(tmp_path, FaultPlan(wrong_length=AT))
    check(result, out, "tpdo_missing", AT, 2)
    assert bridge_report(result)["bad_length_frames"] >= 3


def test_heartbeat_loss(tmp_path):
    result, out = run_with(tmp_path, FaultPlan(heartbeat_loss=AT), stop_time=1.0)
    # 100 ms consumer time after the last heartbeat (<= 20 ms before the loss); an unpaced
    # cycle lasts at least ~0.3 ms here, so at most ~400 cycles
    trip = check(result, out, safety.HEARTBEAT_LOST, AT, 500)
    assert "timeout 100 ms" in trip["detail"]


def test_send_errors(tmp_path):
    result, out = run_with(tmp_path, FaultPlan(send_errors=(AT, 10)))
    check(result, out, safety.SEND_ERROR, AT, 2)


def test_barrier_violation_reported_by_the_controller(tmp_path):
    # the arm starts 1 cm off the target, outside a 5 mm safe region: the controller flags it
    result, out = run_with(tmp_path, keyed={("instances", "arm_a", "parameters", "joint.q0"): [0.53, 1.56130958]},
                           **{"instances.ctrl_a.parameters.r": 0.002, "instances.ctrl_a.parameters.r_safe": 0.005})
    violation = result.trace["ctrl_a.violation"]
    first = int(next(k for k, v in enumerate(violation) if v > 0.5))
    check(result, out, safety.BARRIER_VIOLATION, first, 1)  # the bridge reads it at its next step


def test_deadline_overruns(tmp_path):
    # paced, with 12 ms of extra work per cycle from cycle 100: 5 late cycles in a row trip.
    # The simulated device in this process cannot answer every SYNC within a 0.8 ms
    # deadline, so this test paces at 4 ms (250 Hz): it is about the loop, not the device.
    result, out = run_with(tmp_path, FaultPlan(loop_stall=(100, 50, 0.012)), paced=True, stop_time=1.0,
                           **{"scenario.step_size": 0.004})
    trip = check(result, out, safety.DEADLINE_OVERRUN, 100, 6)
    misses = result.metadata["hil"]["timing"]["deadline_miss_cycles"]
    assert set(range(trip["cycle"] - 4, trip["cycle"] + 1)) <= set(misses)  # the 5 in a row, each recorded


def test_ctrl_c_ends_in_a_safe_stop(tmp_path):
    timer = threading.Timer(1.5, lambda: os.kill(os.getpid(), signal.SIGINT))
    timer.start()
    try:
        with pytest.raises(KeyboardInterrupt):
            run_with(tmp_path, stop_time=30.0)
    finally:
        timer.cancel()
    events = json.loads((tmp_path / "hil" / "events.json").read_text())["events"]
    trips = [e for e in events if e["trip"]]
    assert trips and trips[0]["kind"] == safety.INTERRUPTED
    log = json.loads((tmp_path / "hil" / "device_log.json").read_text())["arm_a"]
    stop_cycle = trips[0]["cycle"]
    assert all(row["tau"] == [0.0, 0.0] for row in log if row["cycle"] is not None and row["cycle"] >= stop_cycle + 2)
