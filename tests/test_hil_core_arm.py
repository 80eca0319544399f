"""The core's pacer (hw_bridge/core/pacer.c) and arm slot (armslot.c) on their own, fast,
against independent references: rt.Pacer's rules replayed over the starts the core's
pacer recorded; and, for the arm, a python-can peer on udp_multicast (in a private network
namespace, one process: the peer answers between the slot's do_step and get_real, so the
run is deterministic) whose received RPDOs are checked against scaling.JointScaling's
per-mille (Python's round, half to even) and whose answers give the outputs by
JointScaling, ForceScaling and kinematics.planar_fk, bit for bit; the stop cycles against
safety.Supervisor and stop.StopSequence's rule. The whole HIL run is
tests/test_hil_core_run.py's (slow); these are the ones a mutant of either file meets."""
from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import pytest

from hil_support import private_network  # noqa: F401 (a fixture)
from hw_bridge import netns
from hw_bridge.core import available

pytestmark = pytest.mark.skipif(not available(), reason="libhilcore.so is not built (make fmus)")

ROOT = Path(__file__).resolve().parent.parent


# ---------------------------------------------------------------- the pacer
def replay(starts, first_k, period, deadline):
    """rt.Pacer.wait's rules over the recorded starts of cycles first_k, first_k + 1, ...:
    per cycle (its target, whether it missed); t0 from the first start (the pacer takes
    its own clock read just before it, so the first target is a few us early at most)."""
    t0, rows = starts[0] - first_k * period, []
    for j, now in enumerate(starts):
        k = first_k + j
        target = t0 + k * period
        late = now - target
        rows.append((target, late > deadline * period))
        if late > period:
            t0 = now - k * period
    return rows


def test_the_core_pacer_keeps_rt_pacers_miss_and_skip_rules():
    """Cycles started on time, late by less than the deadline's fraction, late past it
    but within the period (a miss, the slots kept), and late by more than a period (a
    miss that moves t0: the next cycle is a period after it, not at once)."""
    from hw_bridge.core.arm import CorePacer
    period, deadline, first = 0.04, 0.5, 7
    for _ in range(5):  # a loaded machine can oversleep a lateness out of its band: try again
        pacer = CorePacer(period, deadline=deadline, spin=1e-4, capacity=64)
        on_time = []
        late_by = {first + 2: 0.25, first + 4: 0.75, first + 7: 2.5}  # periods late, slept before the cycle's wait
        t_begin = time.perf_counter()
        for k in range(first, first + 10):
            if k in late_by:  # no t0 moved before the last of them: targets a whole number of periods apart
                time.sleep(max(0.0, pacer.starts[0] + (k - first + late_by[k]) * period - time.perf_counter()))
            on_time.append(pacer.wait(k))
            assert pacer.wait(k) == on_time[-1] and pacer.cycle == k  # a later caller in the cycle: at once, the same
        starts = list(pacer.starts)
        rows = replay(starts, first, period, deadline)
        lateness = [(s - t) / period for s, (t, _) in zip(starts, rows)]
        # each lateness a tenth of a period from the rule it tests (the replay's t0 is late by the first
        # start's two clock reads, a preemption between them included)
        if lateness[2] < 0.4 and 0.6 < lateness[4] < 0.9 and lateness[7] > 1.1:
            break
    else:
        pytest.fail(f"no attempt got its lateness into the bands: {lateness}")
    assert len(starts) == 10 and starts[0] - t_begin < 0.1  # the first cycle starts at once, whatever its number
    # never before its target, within that tenth: a burst through the lost slots starts a whole period early
    assert all(s >= t - 0.1 * period for s, (t, _) in zip(starts, rows)), lateness
    assert on_time == [not missed for _, missed in rows]
    assert pacer.misses == [first + j for j, (_, missed) in enumerate(rows) if missed]
    assert pacer.misses == [first + 4, first + 7]
    pacer.close()


def test_the_core_pacers_deadline_and_sync_offsets_are_rt_pacers():
    from hw_bridge.core.arm import CorePacer
    from hw_bridge.runtime.rt import Pacer
    period, deadline = 0.1, 0.8
    pacer = CorePacer(period, deadline=deadline, capacity=8)
    pacer.wait(3)
    start = pacer.starts[0]
    # the first cycle's target is its own clock read, just before its start (5 ms of margin for a
    # preemption between them; a deadline at the cycle's end would be 20 ms off)
    assert 0 <= start + deadline * period - pacer.cycle_deadline(3) < 5e-3
    assert pacer.cycle_deadline(5, 2.5e-4) - pacer.cycle_deadline(3) == pytest.approx(2 * period + 2.5e-4, abs=1e-9)
    python = Pacer(period)
    for k, t in [(3, 10.0), (3, 10.000125), (3, 10.0005), (4, 11.0), (4, 10.9995), (6, 12.0)]:
        assert pacer.synced(k, t) == python.synced(k, t)
    pacer.close()
    unpaced = CorePacer(period, paced=False, unpaced_timeout=0.05, capacity=8)
    for k in range(4):
        assert unpaced.wait(k)
    assert len(unpaced.starts) == 4
    before = time.perf_counter()
    assert 0.05 <= unpaced.cycle_deadline(2) - before < 0.05 + 5e-3  # now + the timeout (5 ms: a preemption)
    unpaced.close()


def test_the_core_clock_is_perf_counters():
    from hw_bridge.core import library
    lib = library()
    for _ in range(100):
        before = time.perf_counter()
        now = lib.hc_now()
        assert before <= now <= time.perf_counter()


# ---------------------------------------------------------------- the arm slot
ARM = r"""
import ctypes, json, struct, sys
import can
from hw_bridge.core import bus as hcbus
from hw_bridge.core.arm import CoreArm, CorePacer
from hw_bridge.core.cycle import CoreCycle
from hw_bridge.core.watchdogs import Watchdogs
from hw_bridge.protocol import pdo
from hw_bridge.protocol.config import BusConfig, SafetyConfig
from hw_bridge.protocol.scaling import ForceScaling, JointScaling
cfg = json.loads(sys.argv[1])
H = cfg["h"]
config = BusConfig(interface="udp_multicast", channel=f"{cfg['group']}:{cfg['port']}", node_ids=tuple(cfg["nodes"]),
                   gear_ratio=tuple(cfg["gear"]), rated_torque=tuple(cfg["rated"]), max_torque=tuple(cfg["max_torque"]),
                   status_every=cfg["status_every"],
                   safety=SafetyConfig(tpdo_missing_cycles=50, sensor_missing_cycles=50, heartbeat_timeout_ms=5000,
                                       stop_cycles=cfg["stop_cycles"]))
joints, force = JointScaling(config), ForceScaling(config.sensor)
cob_ids = [{layout: layout.cob_base + n for layout in pdo.COMPACT} for n in config.node_ids]
pacer = CorePacer(H, paced=False, unpaced_timeout=cfg["wait"], capacity=256)
arm = CoreArm(config, joints, 2, tuple(cfg["links"]), pacer, Watchdogs(config, force, H), cw_enabled=cfg["cw"][0],
              cw_quick_stop=cfg["cw"][1], max_stop_attempts=cfg["attempts"], capacity=256)
cycle = CoreCycle(config, (force.frame_id, force.length), cob_ids)
lib = hcbus.core()
for i in range(len(cfg["nodes"])):
    cycle.bus.seed_heartbeat(i, (lib.hc_now(), 5))
if cfg["send_errors"]:
    cycle.bus.inject_send_errors(*cfg["send_errors"])
arm.set_statusword([0x27, 0x27])
arm.set_measurement(cfg["q0"], cfg["qd0"], cfg["f0"], cfg["tau0"])
arm.attach(cycle.bus)
peer = can.Bus(interface="udp_multicast", channel=cfg["group"], port=cfg["port"], receive_own_messages=False)
n, nf = len(cfg["nodes"]), 2
n_out = 3 * n + nf + 4
rpdo_ids = [0x200 + nid for nid in cfg["nodes"]]
d = ctypes.c_double
def get_all():
    vrs, out = (ctypes.c_uint * (n_out + 1))(*range(n_out + 1)), (d * (n_out + 1))()
    rc = lib_arm.hc_arm_get_real(arm.handle, vrs, n_out, out)
    over = lib_arm.hc_arm_get_real(arm.handle, ctypes.byref(ctypes.c_uint(n_out)), 1, (d * 1)())
    return rc, over, list(out[:n_out])
lib_arm = arm._lib
log = {"initial": get_all(), "cycles": []}
n_sync, held = 0, []  # held: a late cycle's answer, sent after the next cycle's SYNC and before its answer
for j, (tau, violation) in enumerate(zip(cfg["tau"], cfg["violation"])):
    k, row = cfg["first"] + j, {}
    vrs = (ctypes.c_uint * (n + 1))(*range(n + 1))
    row["set"] = lib_arm.hc_arm_set_real(arm.handle, vrs, n + 1, (d * (n + 1))(*tau, violation))
    row["set_past"] = lib_arm.hc_arm_set_real(arm.handle, ctypes.byref(ctypes.c_uint(n + 1)), 1, (d * 1)(0.0))
    row["step"] = lib_arm.hc_arm_do_step(arm.handle, k * H, H, 1)
    row["rpdo"], counter = {}, None
    while True:  # everything the step sent is queued by now: a short wait ends the drain
        msg = peer.recv(0.02)
        if msg is None:
            break
        if msg.arbitration_id == 0x080:
            counter = msg.data[0]
        elif msg.arbitration_id in rpdo_ids:
            row["rpdo"][rpdo_ids.index(msg.arbitration_id)] = list(struct.unpack("<Hh", msg.data))
    row["counter"] = counter
    for msg in held:
        peer.send(msg)
    held = []
    def answer(arbitration_id, data):
        msg = can.Message(arbitration_id=arbitration_id, data=data, is_extended_id=False)
        held.append(msg) if j in cfg["late"] else peer.send(msg)
    n_sync += counter is not None  # the force counter advances with every SYNC sent (safety.py)
    if counter is not None and j not in cfg["mute"]:
        row["motion"], row["status"] = [], []
        for i, nid in enumerate(cfg["nodes"]):
            pos, vel = cfg["position"][j][i], cfg["velocity"][j][i]
            answer(0x180 + nid, struct.pack("<ii", pos, vel))
            row["motion"].append([pos, vel])
            if pdo.status_start(i, config.status_every) in (0, counter):
                word, actual = 0x27, cfg["actual"][j][i]
                answer(0x280 + nid, struct.pack("<Hh", word, actual))
                row["status"].append(actual)
            else:
                row["status"].append(None)
            answer(0x700 + nid, b"\x05")
        frame = force.encode(cfg["force"][j], (n_sync + 40) % 256)
        answer(force.frame_id, frame)
        row["frame"] = frame.hex()
    row["outputs"] = get_all()
    s = arm.state()
    row["state"] = {f: getattr(s, f) for f in ("last_cycle", "stop_from", "stop_left", "stopping", "stopped",
                                               "stop_request", "missed_run_max")}
    log["cycles"].append(row)
    if s.stopped:
        break
log["after_stop"] = lib_arm.hc_arm_do_step(arm.handle, (cfg["first"] + len(log["cycles"])) * H, H, 1)
log["stop_request"] = ctypes.cast(arm.stop_request, ctypes.POINTER(ctypes.c_int))[0]
log["events"] = [[e.cycle, e.kind, e.trip] for e in arm.watchdogs.drain()]
cycle.close()
print(json.dumps(log))
"""

NODES, GEAR, RATED, MAX_TORQUE = (3, 5), (100.0, 50.0), (0.5, 0.25), (40.0, 12.0)
LINKS = (0.31, 0.27)
CW = (0x000F, 0x0002)  # State402's operation enabled and quick stop
H = 1e-3
# the slot's first cycle: from 2001 on, t = k h divided by h truncates below k for some k (k = 2001: 2000.99...)
FIRST = 2000


def _halves(rated_joint: float) -> list[float]:
    """Torques whose per-mille is exactly halfway between two steps, odd and even, both
    signs: Python's round (half to even) and C's lround (half away from zero) differ."""
    out = []
    for p in range(-9, 10):
        tau = (p + 0.5) * rated_joint / 1000.0
        if tau / rated_joint * 1000.0 == p + 0.5:
            out.append(tau)
    return out


def _arm_run(*, cycles, trip_at, mute=(), late=(), send_errors=None, status_every=2, stop_cycles=4,
             attempts=50, port=43191):
    """One arm slot's run from cycle FIRST; trip_at, mute, late (cycles whose answer comes
    after the next SYNC) and send_errors count from it."""
    rated_joint = [r * g for r, g in zip(RATED, GEAR)]
    halves = [_halves(rj) for rj in rated_joint]
    assert all(len(h) >= 8 for h in halves)
    tau = [[halves[i][k % len(halves[i])] if k % 3 else (-1) ** k * 0.37 * MAX_TORQUE[i] * (k % 5) / 4
            for i in range(2)] for k in range(cycles)]
    violation = [1.0 if k == trip_at else 0.0 for k in range(cycles)]
    if send_errors is not None:
        send_errors = (FIRST + send_errors[0], send_errors[1])
    arg = dict(first=FIRST, group="239.74.163.50", port=port, nodes=NODES, gear=GEAR, rated=RATED, max_torque=MAX_TORQUE,
               links=LINKS, h=H, wait=0.05, status_every=status_every, stop_cycles=stop_cycles, attempts=attempts,
               cw=CW, send_errors=send_errors, mute=list(mute), late=list(late), tau=tau, violation=violation,
               q0=[0.1, -0.2], qd0=[0.01, 0.02], f0=[1.5, -2.5], tau0=[0.3, -0.4],
               position=[[40_000 + 997 * k, -12_345 - 613 * k * k] for k in range(cycles)],
               velocity=[[-311 * k + 5, 1_000 + 77 * k] for k in range(cycles)],
               actual=[[(k * 37) % 2001 - 1000, 999 - (k * 53) % 1999] for k in range(cycles)],
               force=[[0.75 * k - 10.0, 3.5 - 0.5 * k] for k in range(cycles)])
    proc = subprocess.run(netns.command([sys.executable, "-c", ARM, json.dumps(arg)]), cwd=ROOT, capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-3000:]
    return arg, json.loads(proc.stdout.splitlines()[-1])


def _scaling(status_every=2):
    from hw_bridge.protocol.config import BusConfig
    from hw_bridge.protocol.scaling import ForceScaling, JointScaling
    config = BusConfig(interface="udp_multicast", channel="239.74.163.50:43191", node_ids=NODES, gear_ratio=GEAR,
                       rated_torque=RATED, max_torque=MAX_TORQUE, status_every=status_every)
    return config, JointScaling(config), ForceScaling(config.sensor)


def _expected_outputs(arg, log, status_every=2, late=()):
    """What the slot must publish after each cycle, from what the peer sent: JointScaling's
    rad and torque, ForceScaling's decode, kinematics.planar_fk, in bridge.py's order
    (q, qd, x, xd, f_sensor, tau_applied); kept from before where a frame is missing. A
    cycle in `late` has its answer come in the next cycle: one that answers too takes its
    own; one that does not takes the late motion and force frame (the only ones it has),
    but no status, since the late one's was due in the cycle before, not in this one."""
    from hw_bridge.runtime import kinematics
    _, joints, force = _scaling(status_every)
    q, qd, f, tau = list(arg["q0"]), list(arg["qd0"]), list(arg["f0"]), list(arg["tau0"])

    def outputs():
        return [*q, *qd, *kinematics.planar_fk(q, qd, LINKS), *f, *tau]

    def take(row, status):
        nonlocal f
        for i, (pos, vel) in enumerate(row["motion"]):
            q[i], qd[i] = joints.rad(i, pos), joints.rad(i, vel)
        for i, actual in enumerate(row["status"] if status else ()):
            if actual is not None:
                tau[i] = joints.torque(i, actual)
        f = [float(v) for v in force.decode(bytes.fromhex(row["frame"]))[0]]
    rows, carried = [outputs()], None
    for k, row in enumerate(log["cycles"]):
        if "motion" in row and k not in late:
            take(row, status=True)
        elif carried is not None and "motion" not in row:
            take(carried, status=False)
        carried = row if k in late else None
        rows.append(outputs())
    return rows


def _stop_reference(log, trip_at, stop_cycles, attempts, failed):
    """safety.Supervisor's stop count and stop.StopSequence's due rule (its attempts
    bound as given), cycle by cycle from the trip: after which cycle the stop is over."""
    from hw_bridge.runtime import safety
    sup = safety.Supervisor("arm", MAX_TORQUE, stop_cycles, H)
    sup.trip(trip_at, safety.BARRIER_VIOLATION, safety.BARRIER_DETAIL)
    for k in range(trip_at, len(log["cycles"]) + attempts + stop_cycles):
        sup.stop_cycle(sent=k not in failed)
        if not (sup.stop_left > 0 and k - sup.stop_from < attempts):
            return k, sup.stop_left


@pytest.fixture(scope="module")
def arm_run(private_network):  # noqa: F811 (the fixture)
    # cycle 12 and 13 unanswered (a run of two), 17 alone; the trip at 20; two of its stop cycles' sends fail
    return _arm_run(cycles=40, trip_at=20, mute=(12, 13, 17), send_errors=(22, 2))


def test_the_slot_sends_jointscalings_per_mille_rounded_half_to_even_until_the_trip(arm_run):
    from hw_bridge.protocol import pdo
    arg, log = arm_run
    _, joints, _ = _scaling()
    halves_sent = 0
    for k, row in enumerate(log["cycles"]):
        assert row["set"] == 0 and row["set_past"] != 0 and row["step"] == 0, k
        assert row["state"]["last_cycle"] == FIRST + k  # the cycle by round(t / h), not its truncation
        if k in (22, 23):  # the injected send errors: nothing reached the bus
            assert row["counter"] is None and row["rpdo"] == {}
            continue
        assert row["counter"] == (FIRST + k) % pdo.sync_overflow(2) + 1
        for i in range(2):
            cw, permille = row["rpdo"][str(i)]
            if k < 20:
                assert (cw, permille) == (CW[0], joints.permille(i, arg["tau"][k][i])), (k, i)
                halves_sent += abs(arg["tau"][k][i] / joints.rated_joint[i] * 1000.0) % 1 == 0.5
            else:  # from the trip's own cycle: quick stop and zero torque
                assert (cw, permille) == (CW[1], 0), (k, i)
    assert halves_sent >= 20


def test_the_slot_publishes_the_measurement_by_jointscaling_and_planar_fk_bit_for_bit(arm_run):
    arg, log = arm_run
    want = _expected_outputs(arg, log)
    rc, over, initial = log["initial"]
    assert (rc, initial) == (0, want[0]) and over != 0
    for k, row in enumerate(log["cycles"]):
        rc, over, got = row["outputs"]
        assert rc == 0 and over != 0, k  # value reference n_out is past the outputs
        assert got == want[k + 1], k
    kept = [k for k, row in enumerate(log["cycles"]) if "status" in row and None in row["status"]]
    assert kept  # some cycles' status was not due: tau_applied held from before


def test_the_slot_counts_its_longest_run_of_missed_cycles(arm_run):
    _, log = arm_run
    assert [row["state"]["missed_run_max"] for row in log["cycles"]][11:19] == [0, 1, 2, 2, 2, 2, 2, 2]


def test_a_late_answer_does_not_complete_the_next_cycle_which_waits_for_its_own(private_network):  # noqa: F811
    """Cycle 8's answer comes after cycle 9's SYNC, ahead of cycle 9's own. Its force
    frame's counter is one cycle old: it must not complete cycle 9's window, or the slot
    publishes cycle 8's measurement as 9's (and, on a machine whose answers lag, the
    next windows the same way, until sensor_missing trips: issue 28's cascade). Cycle
    11's comes in cycle 12, which is not answered: its old frames are all cycle 12 has."""
    arg, log = _arm_run(cycles=16, trip_at=-1, late=(8, 11), mute=(12,), port=43193)
    want, stale = _expected_outputs(arg, log, late=(8, 11)), _expected_outputs(arg, log)
    assert want[10] != stale[9]  # cycle 8's measurement is told apart from cycle 9's
    for k, row in enumerate(log["cycles"]):
        assert row["outputs"][2] == want[k + 1], k
    # cycle 12 had nothing but cycle 11's late answer: it took its motion and force (not its status, not due)
    assert want[13][:10] == stale[12][:10] and want[13] != want[12]


def test_a_trip_sends_the_stop_cycles_that_reach_the_bus_then_ends_the_loop(arm_run):
    from hw_bridge.runtime import safety
    _, log = arm_run
    last, left = _stop_reference(log, 20, 4, 50, failed={22, 23})
    states = [row["state"] for row in log["cycles"]]
    assert len(log["cycles"]) == last + 1 and left == 0  # stopped after the reference's last stop cycle
    assert all(not s["stopping"] for s in states[:20])
    assert all(s["stopping"] and s["stop_from"] == FIRST + 20 for s in states[20:])
    assert [s["stopped"] for s in states[20:]] == [0] * (last - 20) + [1]
    assert states[-1]["stop_request"] == 1 and log["stop_request"] == 1
    assert log["after_stop"] != 0  # the stop is over: the slot refuses another step
    assert [e for e in log["events"] if e[2]] == [[FIRST + 20, safety.BARRIER_VIOLATION, True]]


def test_a_stop_on_a_failing_bus_ends_after_the_attempts_and_status_every_sync_is_taken(private_network):  # noqa: F811
    """Every send fails from the cycle after the trip: the stop ends by its attempts
    bound (here 5), not its stop cycles. With status every SYNC (status_start 0), every
    cycle's tau_applied is the drives' own."""
    arg, log = _arm_run(cycles=20, trip_at=4, send_errors=(5, 100), status_every=1, attempts=5,
                        port=43192)
    last, left = _stop_reference(log, 4, 4, 5, failed=set(range(5, 105)))
    assert left == 3 and len(log["cycles"]) == last + 1
    assert log["cycles"][-1]["state"]["stopped"] == 1 and log["stop_request"] == 1
    assert all(None not in row["status"] for row in log["cycles"][:5])
    assert [row["outputs"][2] for row in log["cycles"]] == _expected_outputs(arg, log, status_every=1)[1:]
