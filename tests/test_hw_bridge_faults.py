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
import subprocess
import sys
import threading
import time
from pathlib import Path
from types import SimpleNamespace

import pytest

from conftest import ROOT
from hil_support import hil_scenario
from hw_bridge import hil
from hw_bridge.runtime import safety
from hw_bridge.runtime.observers import Interrupts, SafeStop
from hw_bridge.sim.faults import FaultPlan
from orchestrator.cosim import CosimError

# real-time HIL runs over a virtual bus: deadlines, heartbeat timers and signals:
# under load a test here may fail without a bug (make mutation reruns such a kill)
pytestmark = pytest.mark.timing_sensitive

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


class _RecordedStop:
    """What ``stop_safely`` asks of an armed arm's stop sequence first: how it began."""
    armed = True

    def begin(self, kind, detail, fault):
        self.began = (kind, detail, fault)

    def due(self):
        return False

    def end(self):
        pass

    def consumer_deadline(self):
        return 0.0


@pytest.mark.parametrize("unwound_by", [KeyboardInterrupt("SIGTERM"), RuntimeError("release unlocked lock")])
def test_a_run_a_signal_interrupted_stops_as_interrupted_whatever_exception_the_unwinding_raised(unwound_by):
    # seen once in CI: SIGTERM's exception landed inside a queue's lock and the run unwound
    # with "RuntimeError: release unlocked lock"; the stop was safe, but recorded as an
    # exception of the bridge instead of the interruption it was
    interrupts = Interrupts()
    interrupts.received = "SIGTERM"
    stop = _RecordedStop()
    SafeStop([SimpleNamespace(stop=stop, stopped=False, synchronize=lambda: None)], interrupts).finished(unwound_by)
    assert stop.began == (safety.INTERRUPTED, "SIGTERM", True)
    SafeStop([SimpleNamespace(stop=stop, stopped=False, synchronize=lambda: None)], Interrupts()).finished(RuntimeError("a fault"))
    assert stop.began == (safety.EXCEPTION, "RuntimeError: a fault", True)   # no signal: the exception it is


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
    # the bus came back within the stop's 50 cycles: the stop was confirmed, and the line does not say otherwise
    assert "NOT confirmed" not in hil.format_report(result.metadata["hil"])


@pytest.mark.parametrize("bad_cycles", [1, 2, 3])
def test_send_errors_are_counted_per_cycle_not_per_frame(tmp_path, bad_cycles):
    # issue 18: one bad cycle (its SYNC and both RPDOs failing) was counted as 3 bad cycles
    result, out = run_with(tmp_path, FaultPlan(send_errors=(AT, bad_cycles)))
    bridge = bridge_report(result)
    assert bridge["failed_sends"] == 3 * bad_cycles  # SYNC + 2 RPDOs; no heartbeat in a cycle whose commands failed
    assert [e["cycle"] for e in bridge["events"] if e["kind"] == safety.SEND_ERROR][0] == AT
    if bad_cycles < 3:
        assert bridge["tripped"] is None
    else:
        check(result, out, safety.SEND_ERROR, AT + 2, 0)


CONSUMER_SLACK = 0.015  # s: a timer thread's wake-up on a loaded machine


def test_a_dead_bus_stops_the_drives_by_their_heartbeat_consumers(tmp_path):
    # issue 18: with every send failing from cycle 300 neither the quick stop nor a SYNC reaches
    # the drives; they checked their heartbeat consumer only at SYNC, so they stayed enabled with
    # the last torque latched. Now each drive's consumer runs on its own clock.
    dead = 300
    result, out = run_with(tmp_path, FaultPlan(send_errors=(dead, 10_000)))
    bridge = bridge_report(result)
    assert (bridge["tripped"]["kind"], bridge["tripped"]["cycle"]) == (safety.SEND_ERROR, dead + 2)
    assert any(e["kind"] == "stop_unconfirmed" for e in bridge["events"])
    synced = [row for row in device_log(result) if row["cycle"] is not None]
    last = synced[-1]  # the last SYNC the drives saw: they were enabled, with torque
    assert last["cycle"] == dead - 1 and last["states"] == ["OPERATION ENABLED"] * 2 and any(last["permille"])
    sc = result.scenario.instances["arm_a"].options.safety
    timeout, period = sc.heartbeat_timeout_ms * 1e-3, sc.heartbeat_ms * 1e-3
    events = result.metadata["hil"]["simulated_exoskeletons"]["arm_a"]["drive_events"]
    assert sorted(e["node"] for e in events) == [1, 2]
    for e in events:
        assert (e["event"], e["state_before"], e["state"], e["permille"]) == \
            ("heartbeat_consumer_expired", "OPERATION ENABLED", "FAULT", 0)
        assert timeout <= e["t"] - e["last_heartbeat"] <= timeout + CONSUMER_SLACK
        # from the bus's death: the bridge's last heartbeat was at most one period before it
        assert e["t"] - last["t"] <= timeout + period + CONSUMER_SLACK
    assert {e["kind"] for e in json.loads((out / "events.json").read_text())["events"]} >= {"stop_unconfirmed"}


@pytest.mark.parametrize("dead", range(6))
def test_a_dead_bus_from_the_first_cycles_is_caught_by_the_consumers(tmp_path, dead):
    # issue 24: with every send failing from cycle 0 no consumer ever expired and the drives stayed
    # enabled: the bridge sent its first heartbeat in cycle 0, and a consumer starts watching at the
    # first heartbeat it receives. The heartbeat now goes out from the arming's start, every
    # consumer is confirmed watching before its drive is enabled, and the run's cycle takes it over.
    # The bound is the consumer time plus one heartbeat period (120 ms) from the last heartbeat, as
    # the drive received it (its consumer counts from there). Measured, dead at cycles 0-5, 82 drive
    # stops: 100.1-108.2 ms from the receipt, 100.2-116.5 ms from the bridge's send (the simulated
    # drives share this process's CPUs: under load a heartbeat reached them up to 12 ms late).
    result, out = run_with(tmp_path, FaultPlan(send_errors=(dead, 10_000)), stop_time=0.1)
    bridge = bridge_report(result)
    assert (bridge["tripped"]["kind"], bridge["tripped"]["cycle"]) == (safety.SEND_ERROR, dead + 2)
    sc = result.scenario.instances["arm_a"].options.safety
    timeout, period = sc.heartbeat_timeout_ms * 1e-3, sc.heartbeat_ms * 1e-3
    device = result.metadata["hil"]["simulated_exoskeletons"]["arm_a"]
    expired = device["drive_events"]
    assert sorted(e["node"] for e in expired) == [1, 2]
    for e in expired:  # the drive left OPERATION ENABLED, torque off, within the bound of the last heartbeat
        assert (e["event"], e["state_before"], e["state"], e["permille"]) == \
            ("heartbeat_consumer_expired", "OPERATION ENABLED", "FAULT", 0)
        assert timeout <= e["t"] - e["last_heartbeat"] <= timeout + period, e
        assert e["last_heartbeat"] >= bridge["last_heartbeat"]  # the bridge's last one, received
    assert [d["state"] for d in device["drives"].values()] == ["FAULT"] * 2
    synced = [row for row in device_log(result) if row["cycle"] is not None]
    assert [row["cycle"] for row in synced] == list(range(dead))  # no SYNC from the dead cycle on
    events = json.loads((out / "events.json").read_text())["events"]
    unconfirmed = [e["detail"] for e in events if e["kind"] == "stop_unconfirmed"]
    assert len(unconfirmed) == 1 and "the heartbeat consumers of drives 1, 2, confirmed watching at the arming, " \
        "stop them 100 ms after it" in unconfirmed[0] and "inf ms" not in unconfirmed[0], unconfirmed
    # the console's line of the stop says so too, not only events.json
    stop_line = [line for line in hil.format_report(result.metadata["hil"]).splitlines() if "SAFE STOP" in line]
    assert stop_line == [f"arm_a: SAFE STOP at cycle {dead + 2} (send_error: {bridge['tripped']['detail']}); "
                         f"NOT confirmed: {unconfirmed[0]}"], stop_line


@pytest.mark.parametrize("faults, kind, bound", [
    # drive 1's status TPDO is due in cycle 0 too: its fault bit is read before the EMCY
    (FaultPlan(drive_fault=(0, 1)), safety.DRIVE_FAULT, 0), (FaultPlan(emcy=(0, 2)), safety.EMCY, 1),
    (FaultPlan(heartbeat_loss=0), safety.HEARTBEAT_LOST, 500), (FaultPlan(sensor_spike=0), safety.SENSOR_IMPLAUSIBLE, 0),
    (FaultPlan(burst=(0, 50)), "tpdo_missing", 2), (FaultPlan(send_errors=(0, 10)), safety.SEND_ERROR, 2),
], ids=lambda v: v.given()[0] if isinstance(v, FaultPlan) else None)
def test_a_fault_at_cycle_0_is_injected(tmp_path, faults, kind, bound):
    # issue 18: the state faults (drive fault, EMCY, heartbeat loss) at cycle 0 were silently skipped
    result, out = run_with(tmp_path, faults, stop_time=1.0)
    check(result, out, kind, 0, bound)
    injected = result.metadata["hil"]["simulated_exoskeletons"]["arm_a"]["injected"]
    if faults.drive_fault or faults.emcy or faults.heartbeat_loss is not None or faults.burst:
        assert injected[0]["cycle"] == 0
    if faults.drive_fault or faults.emcy:
        assert any(e["kind"] == safety.EMCY and e["cycle"] == 0 for e in bridge_report(result)["events"])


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
    # deadline, so this test paces at 4 ms (250 Hz): it is about the loop, not the device, whose
    # late answers on a loaded machine are not what it checks (the frame watchdogs are widened).
    wide = {f"instances.arm_a.can.safety.{k}": 1000 for k in ("tpdo_missing_cycles", "sensor_missing_cycles")}
    result, out = run_with(tmp_path, FaultPlan(loop_stall=(100, 50, 0.012)), paced=True, stop_time=1.0,
                           **{"scenario.step_size": 0.004}, **wide)
    trip = check(result, out, safety.DEADLINE_OVERRUN, 100, 6)
    misses = result.metadata["hil"]["timing"]["deadline_miss_cycles"]
    assert set(range(trip["cycle"] - 4, trip["cycle"] + 1)) <= set(misses)  # the 5 in a row, each recorded


def _two_arms(stop_time: float):
    scenario = hil_scenario(stop_time)
    can_b = dict(scenario.instances["arm_a"].raw_options, channel=scenario.instances["arm_a"].options.channel + "-b")
    return scenario.with_overrides({"instances.arm_b.backend": "can", "instances.arm_b.can": can_b})


def test_every_bus_sends_its_sync_before_any_arm_waits_for_its_answers(tmp_path):
    # issue 28: arm_b's SYNC left after arm_a's answers had come and ctrl_a had stepped.
    # Measured here (2 CPUs under other jobs, both devices in this process): arm_b's SYNC
    # after arm_a's p50 0.42-0.45 ms, against 2.7-3.9 ms before; arm_a's SYNC-to-last-frame
    # latency p50 2.1-3.2 ms. Before, the offset was at least that latency, every cycle.
    report = hil.run(_two_arms(0.5), simulate=True, paced=False, progress=False).metadata["hil"]
    a, b = report["bridges"]["arm_a"], report["bridges"]["arm_b"]
    assert not hil.tripped(report)
    assert a["sync_offset_max_ms"] == 0.0  # arm_a's SYNC is each cycle's first
    assert b["sync_offset_p50_ms"] < 1.0, b["sync_offset_p50_ms"]  # 2x margin over what was measured
    assert b["sync_offset_p50_ms"] < a["latency_p50_ms"], (b["sync_offset_p50_ms"], a["latency_p50_ms"])


def test_two_arms_make_their_safe_stop_together(tmp_path):
    # each arm on its own bus: at the end both get quick stop in the same cycles, so that
    # neither holds its last torque while the other stops and is disabled
    scenario = _two_arms(0.3)
    result = hil.run(scenario, out_dir=tmp_path / "hil", simulate=True, paced=False, progress=False)
    report = result.metadata["hil"]
    assert set(report["bridges"]) == {"arm_a", "arm_b"} and not hil.tripped(report)
    logs = result.files["device_log.json"]
    # stop cycles 300-304; the drives apply zero torque from SYNC 301 (the quick stop of 300)
    stop = {arm: [row for row in logs[arm] if row["cycle"] is not None and row["cycle"] >= 300] for arm in logs}
    for rows in stop.values():
        assert len(rows) == 5 and all(row["tau"] == [0.0, 0.0] for row in rows[1:])
        assert rows[1]["states"] == ["QUICK STOP ACTIVE"] * 2 and rows[-1]["states"] == ["SWITCH ON DISABLED"] * 2
    a, b = stop["arm_a"], stop["arm_b"]
    assert a[0]["t"] < b[-1]["t"] and b[0]["t"] < a[-1]["t"]  # the two stops overlap in time


@pytest.mark.parametrize("args, message", [
    # arity and shape
    (["arm_a.burst=[2000]"], "arm_a.burst=[2000]: expected [first cycle, cycles]"),
    (["arm_a.delay=[10, 5]"], "expected [first cycle, cycles, seconds]"),
    (["arm_a.sensor_stall=[1, 2]"], "expected one cycle, not a list"),
    # types: a string, a float or a boolean where an integer goes, a string where a number goes
    (["arm_a.drive_fault=soon"], "expected [cycle, node id]"),
    (["arm_a.heartbeat_loss=soon"], 'cycle "soon" is not an integer'),
    (["arm_a.sensor_spike=1.5"], "cycle 1.5 is not an integer"),
    (["arm_a.wrong_length=true"], "cycle true is not an integer"),
    (["arm_a.drop=lots"], 'probability "lots" is not a finite number'),
    (["arm_a.loop_stall=[10, 5, nan]"], "seconds NaN is not a finite number"),
    # ranges: node ids of the arm, cycles within the run, counts, probabilities, seconds
    (["arm_a.drive_fault=[200, 9]"], "node id 9 is not one of the arm's drives (node_ids [1, 2])"),
    (["arm_a.emcy=[200, 0]"], "node id 0 is not one of the arm's drives"),
    (["arm_a.heartbeat_loss=-1"], "cycle -1 is negative"),
    (["arm_a.send_errors=[-5, 3]"], "first cycle -5 is negative"),
    (["arm_a.sensor_silent=20000"], "cycle 20000 is not in the run (cycles 0 to 19999)"),
    (["arm_a.burst=[10, 0]"], "0 cycles: at least 1"),
    (["arm_a.drop=1.5"], "probability 1.5 is not in [0, 1]"),
    (["arm_a.drop=-0.1"], "probability -0.1 is not in [0, 1]"),
    (["arm_a.delay=[10, 5, 0]"], "0 s is not in (0, 10] s"),
    (["arm_a.seed=-1"], "seed -1 is negative"),
    # the arm and the option itself
    (["arm_b.drop=0.1"], "arm_b is not a CAN arm of EX2_hil (its CAN arms: arm_a)"),
    (["arm_a=0.1"], "expected ARM.FAULT=VALUE"),
    (["arm_a.colour=1"], "unknown fault(s) ['colour']"),
    (["arm_a.drop=0.1", "arm_a.drop=0.2"], "arm_a.drop is given twice"),
])
def test_bad_fault_values_are_refused_at_parse_time(capsys, args, message):
    # issue 18: these crashed the simulated device's thread, printed a traceback or were accepted
    from orchestrator import cli
    faults = [a for arg in args for a in ("--fault", arg)]
    assert cli.main(["hil", "EX2_hil", "--simulate", "--arm", "--no-progress", *faults]) == 2
    captured = capsys.readouterr()
    err = captured.err.strip().splitlines()
    scenario_file = str(ROOT / "scenarios" / "EX2_hil.toml")  # every error of a loaded scenario names its file
    assert len(err) == 1 and err[0].startswith(f"exo-cosim: error: {scenario_file}: --fault ") and message in err[0], \
        captured.err
    assert not captured.out  # refused before anything ran


def test_faults_need_a_run_and_device_faults_need_the_simulated_exoskeleton(capsys):
    from orchestrator import cli
    assert cli.main(["hil", "EX2_hil", "--simulate", "--fault", "arm_a.drop=0.1"]) == 2
    assert "a dry run takes no step" in capsys.readouterr().err
    assert cli.main(["hil", "EX2_hil", "--arm", "--fault", "arm_a.drop=0.1"]) == 2
    assert "the simulated exoskeleton injects drop: it needs --simulate" in capsys.readouterr().err
    with pytest.raises(CosimError, match=r"faults\[arm_a\]: drive_fault=\[5, 9\]: node id 9 is not one"):
        hil.run(hil_scenario(), simulate=True, faults={"arm_a": FaultPlan(drive_fault=(5, 9))}, progress=False)
    with pytest.raises(CosimError, match=r"faults\[arm_b\]: arm_b is not a CAN arm"):
        hil.run(hil_scenario(), simulate=True, faults={"arm_b": FaultPlan()}, progress=False)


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


ROOT = Path(__file__).resolve().parent.parent
# only the signal may stop these runs: the frame and heartbeat watchdogs are widened
WIDE = [f"instances.arm_a.can.safety.{key}={value}" for key, value in (
    ("tpdo_missing_cycles", 100_000), ("sensor_missing_cycles", 100_000), ("stall_cycles", 100_000),
    ("heartbeat_timeout_ms", 2000))]


def _sigint_default():
    signal.signal(signal.SIGINT, signal.SIG_DFL)  # a child of a non-interactive shell's background job ignores it


@pytest.mark.parametrize("signals", [["SIGTERM"], ["SIGINT"], ["SIGTERM", "SIGINT"]], ids="+".join)
def test_a_signal_during_hil_makes_a_safe_stop_and_exits_3(tmp_path, signals):
    # issue 18: SIGTERM ended hil without a safe stop, leaving a real arm to its heartbeat timeout;
    # a second signal must not interrupt the stop either. The device on the virtual bus, as
    # before issue 28: its log's cycles are the bridge's (over udp_multicast they lag by any SYNC
    # the device lost, which once left no row two cycles after the trip; test_hw_bridge_e2e
    # sends the signals with the device in its own process)
    out = tmp_path / "hil"
    cmd = [sys.executable, "-m", "orchestrator", "hil", "EX2_hil", "--simulate", "--in-process", "--arm", "--unpaced",
           "--no-progress", "--out", str(out), "--set", "scenario.stop_time=60", *(a for w in WIDE for a in ("--set", w))]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=_sigint_default)
    try:
        armed = proc.stdout.readline()  # printed once the drives are enabled
        assert armed.startswith("armed: arm_a"), armed + (proc.communicate(timeout=60)[1] if not armed else "")
        time.sleep(1.0)
        for name in signals:
            proc.send_signal(getattr(signal, name))
            time.sleep(0.02)
        stdout, stderr = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 3, stderr
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"exo-cosim: interrupted by {signals[0]}: arm_a: stopped safely "
                                                   "from cycle "), stderr
    assert "Traceback" not in stdout
    events = json.loads((out / "events.json").read_text())["events"]
    trips = [e for e in events if e["trip"]]
    assert len(trips) == 1 and trips[0]["kind"] == safety.INTERRUPTED and signals[0] in trips[0]["detail"], trips
    assert trips[0]["cycle"] > 100  # it ran before the signal came
    log = json.loads((out / "device_log.json").read_text())["arm_a"]
    after = [row for row in log if row["cycle"] is not None and row["cycle"] >= trips[0]["cycle"] + 2]
    assert after and all(row["tau"] == [0.0, 0.0] and row["permille"] == [0, 0] for row in after)
    assert log[-1]["states"] == ["SWITCH ON DISABLED"] * 2


def _hil_command(out, stop_time, *extra):
    return [sys.executable, "-m", "orchestrator", "hil", "EX2_hil", "--simulate", "--arm", "--unpaced",
            "--no-progress", "--out", str(out), "--set", f"scenario.stop_time={stop_time}",
            *(a for w in WIDE for a in ("--set", w)), *extra]


def test_an_interrupted_hil_run_leaves_the_old_results_or_only_its_own(tmp_path):
    # issue 24: after a complete run and a later one interrupted in the same --out, the folder held
    # the old results.csv, metadata.json, metrics.json and figure beside the new events.json and
    # device_log.json. An interrupted run now publishes its own files as a set that replaces the
    # folder whole (the engine's fresh_folder, as a complete run); before the arming, nothing.
    out = tmp_path / "hil"
    done = subprocess.run(_hil_command(out, 1.0), cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    old = {p.name: p.read_bytes() for p in out.iterdir()}
    assert {"results.csv", "metadata.json", "metrics.json", "figure.png", "events.json", "device_log.json"} <= set(old)

    early = subprocess.Popen(_hil_command(out, 10.0), cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                             text=True)
    time.sleep(0.3)  # still loading: the arming comes at about 1 s here
    early.send_signal(signal.SIGTERM)
    stdout, stderr = early.communicate(timeout=120)
    assert early.returncode == 143 and not stdout and stderr.strip().splitlines() == [
        "exo-cosim: interrupted by SIGTERM; nothing partial was published"], stderr
    assert {p.name: p.read_bytes() for p in out.iterdir()} == old  # the old set, whole

    # long enough to be running 1 s after its arming: unpaced, with both cycles in C, 10 s of
    # EX2 took under 1 s, and the signal met a complete run (its results whole, exit 3 still)
    late = subprocess.Popen(_hil_command(out, 300.0), cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    try:
        armed = late.stdout.readline()
        assert armed.startswith("armed: arm_a"), armed + (late.communicate(timeout=60)[1] if not armed else "")
        time.sleep(1.0)
        late.send_signal(signal.SIGTERM)
        _, stderr = late.communicate(timeout=120)
    finally:
        if late.poll() is None:
            late.kill()
            late.wait()
    assert late.returncode == 3 and stderr.startswith("exo-cosim: interrupted by SIGTERM: arm_a: stopped safely"), stderr
    assert sorted(p.name for p in out.iterdir()) == ["device_log.json", "events.json"]  # its own set alone
    trips = [e for e in json.loads((out / "events.json").read_text())["events"] if e["trip"]]
    assert [t["kind"] for t in trips] == [safety.INTERRUPTED]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["hil"]  # no partial or old folder left beside it


@pytest.mark.parametrize("name, delay", [("SIGINT", 0.3), ("SIGINT", 0.45), ("SIGINT", 0.6), ("SIGINT", 0.75),
                                         ("SIGTERM", 0.3), ("SIGTERM", 0.6)])
def test_a_signal_in_the_first_moments_of_hil_is_one_line(tmp_path, name, delay):
    # issue 24: a Ctrl-C in the first 0.7 s printed a KeyboardInterrupt traceback (a SIGTERM killed
    # the process without a word): the CLI imported the engine (numpy, fmpy: about 0.55 s here)
    # before it caught interrupts. Now only the interpreter's start and the CLI's light import come
    # before (0.09-0.15 s here on a loaded machine, most of it the editable install's import hook):
    # the first delay is twice that. Whatever the moment, one line: before the arming nothing was
    # enabled or published (130/143); from the arming on, hil's own line and 3.
    out = tmp_path / "hil"
    proc = subprocess.Popen(_hil_command(out, 10.0), cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, preexec_fn=_sigint_default)
    time.sleep(delay)
    proc.send_signal(getattr(signal, name))
    try:
        stdout, stderr = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert "Traceback" not in stdout + stderr
    lines = stderr.strip().splitlines()
    assert len(lines) == 1, stderr
    if proc.returncode == 3:  # it had got to the arming: nothing is left enabled
        assert lines[0].startswith(f"exo-cosim: interrupted by {name}: arm_a: "), stderr
        device = json.loads((out / "events.json").read_text())["simulated_exoskeletons"]["arm_a"]
        assert all(d["state"] != "OPERATION ENABLED" for d in device["drives"].values())
    else:
        assert (proc.returncode, lines[0]) == (128 + getattr(signal, name),
                                               f"exo-cosim: interrupted by {name}; nothing partial was published")
        assert not out.exists()
