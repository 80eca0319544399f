"""The safety supervisor (hw_bridge/runtime/safety.py) cycle by cycle, and the simulated
drive's heartbeat consumer (hw_bridge/sim/drive.py), on random event sequences against a
model written out here: a watchdog counts *consecutive* bad cycles (a good one resets it,
so loss, recovery and loss again trips only when one run reaches the bound), the first
trip wins and later ones are kept, and a limit on |tau| holds on both signs.

The drives are the bridge's real ``Drive`` objects on a canopen network that is not
connected; their heartbeat and EMCY arrive through the network's own dispatch
(``Network.notify``), as the bus's frames do. Only the heartbeat's age is set directly
(its time is the perf_counter time of reception: an old one is one received long ago)."""
import dataclasses
import math
import re
import threading
import time

import canopen
import numpy as np
import pytest
from canopen.profiles.p402 import State402
from hypothesis import example, given, settings, strategies as st

from hw_bridge.protocol import config as bus_config
from hw_bridge.protocol.scaling import ForceScaling
from hw_bridge.runtime import safety
from hw_bridge.runtime.cycle import Received
from hw_bridge.runtime.drive import Drive
from hw_bridge.sim.drive import HeartbeatConsumer, statusword as sim_statusword

SETTINGS = settings(max_examples=80, deadline=None)
OPERATIONAL, PRE_OPERATIONAL = 0x05, 0x7F  # NMT states in a heartbeat (CiA 301)
H = 1e-3


def bus(**safety_bounds) -> bus_config.BusConfig:
    return bus_config.BusConfig(interface="virtual", channel="supervision", node_ids=(3, 4), gear_ratio=(100.0, 100.0),
                                rated_torque=(0.5, 0.5), max_torque=(30.5, 20.0),
                                safety=bus_config.SafetyConfig(**safety_bounds))


# ---------------------------------------------------------------- symmetric limits
@SETTINGS
@given(limits=st.lists(st.floats(0.1, 100), min_size=1, max_size=4), data=st.data())
def test_the_torque_gate_is_symmetric_in_the_sign_of_each_joint(limits, data):
    """|tau_i| <= m_i passes for +tau and -tau alike; beyond it on either side, on any joint,
    trips with that joint named; the command passes unchanged otherwise."""
    inside = [data.draw(st.floats(-m, m)) for m in limits]
    sup = safety.Supervisor("arm", limits, 5, H)
    assert sup.gate(0, inside) == inside and sup.gate(1, [-t for t in inside]) == [-t for t in inside]
    assert sup.gate(2, limits) == limits and sup.gate(3, [-m for m in limits]) == [-m for m in limits]
    assert not sup.stopping
    joint = data.draw(st.integers(0, len(limits) - 1))
    sign = data.draw(st.sampled_from([1.0, -1.0]))
    over = list(inside)
    over[joint] = sign * math.nextafter(limits[joint], math.inf) * data.draw(st.sampled_from([1.0, 1.5, 10.0]))
    assert sup.gate(4, over) is None
    assert sup.tripped.kind == safety.TORQUE_REJECTED and sup.tripped.cycle == 4
    assert f"joint {joint + 1}:" in sup.tripped.detail


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize("joint", [0, 1])
def test_a_torque_that_is_not_finite_is_refused_on_any_joint(bad, joint):
    sup = safety.Supervisor("arm", [30.5, 20.0], 5, H)
    tau = [1.0, -1.0]
    tau[joint] = bad
    assert sup.gate(7, tau) is None
    assert sup.tripped.kind == safety.TORQUE_REJECTED and f"joint {joint + 1}: " in sup.tripped.detail
    assert "not finite" in sup.tripped.detail


def test_each_joint_has_its_own_limit():
    """30.5 N.m passes joint 1 (limit 30.5) and trips joint 2 (limit 20), with either sign."""
    for sign in (1, -1):
        sup = safety.Supervisor("arm", [30.5, 20.0], 5, H)
        assert sup.gate(0, [sign * 30.5, sign * 20.0]) == [sign * 30.5, sign * 20.0]
        assert sup.gate(1, [0.0, sign * 30.5]) is None and "joint 2" in sup.tripped.detail


# ---------------------------------------------------------------- stateful watchdogs
def model_count(bad: list[bool], bound: int):
    """The events a consecutive-cycle watchdog makes, in order, as (cycle, reached): a note
    at the start of each bad run (when the bound is above one), and a trip each time a run
    reaches the bound; and the first such cycle (the trip that stops the arm), or None."""
    events, run = [], 0
    for k, b in enumerate(bad):
        run = run + 1 if b else 0
        if run == 1 and bound > 1:
            events.append((k, False))
        if run == bound:
            events.append((k, True))
    reached = [k for k, r in events if r]
    return events, (reached[0] if reached else None)


@SETTINGS
@given(bad=st.lists(st.booleans(), min_size=1, max_size=40), bound=st.integers(1, 5),
       other=st.lists(st.booleans(), min_size=40, max_size=40))
def test_a_watchdog_trips_on_consecutive_bad_cycles_and_a_good_one_resets_it(bad, bound, other):
    """Random loss / recovery / loss sequences, with a second watchdog interleaved whose
    count must not mix with the first's."""
    sup = safety.Supervisor("arm", [1.0], 5, H)
    for k, b in enumerate(bad):
        sup.count(k, "first", b, bound, "first bad")
        sup.count(k, "second", other[k], 10**6, "second bad")  # never trips, keeps its own count
    events, trip = model_count(bad, bound)
    first = [e for e in sup.events if e.kind == "first"]
    assert [(e.cycle, "consecutive" in e.detail) for e in first] == events
    assert [e.trip for e in first] == [k == trip and reached for k, reached in events]
    if trip is None:
        assert sup.tripped is None and not sup.stopping
    else:
        assert (sup.tripped.kind, sup.tripped.cycle, sup.tripped.trip) == ("first", trip, True)
        assert sup.tripped.time == pytest.approx(trip * H) and f"({bound} consecutive cycles)" in sup.tripped.detail
        assert sup.stop_from == trip and sup.stop_left == 5


def test_the_first_trip_wins_and_later_ones_are_kept():
    sup = safety.Supervisor("arm", [1.0], 4, H)
    assert (sup.stopping, sup.stop_left, sup.stop_from) == (False, 0, None)  # nothing to stop yet
    sup.trip(3, safety.EMCY, "first")
    sup.trip(5, safety.DRIVE_FAULT, "second")
    assert (sup.tripped.kind, sup.stop_from, sup.stop_left) == (safety.EMCY, 3, 4)
    assert [(e.kind, e.trip) for e in sup.events] == [(safety.EMCY, True), (safety.DRIVE_FAULT, False)]
    for sent in (True, False, True):           # a stop cycle whose frames did not go out does not count
        sup.stop_cycle(sent)
    assert sup.stop_left == 2
    end = safety.Supervisor("arm", [1.0], 4, H)
    end.stop_without_fault(9, safety.END, "done")
    assert (end.tripped, end.stopping, end.stop_from, end.stop_left) == (None, False, 9, 4)
    assert end.events[0].as_dict() == {"cycle": 9, "time": pytest.approx(9 * H), "kind": safety.END,
                                       "detail": "done", "trip": False}


def drives_on_a_network(config):
    network = canopen.Network()
    return network, [Drive(network, i, config, "arm") for i in range(len(config.node_ids))]


class Cycles:
    """Real drives, a real force scaling and the watchdogs of one bus, fed cycle by cycle."""

    def __init__(self, config):
        self.config = config
        self.force = ForceScaling(config.sensor)
        self.sup = safety.Supervisor("arm", config.max_torque, config.safety.stop_cycles, H)
        self.dogs = safety.Watchdogs(self.sup, config, self.force)
        self.network, self.drives = drives_on_a_network(config)
        self.sync = 0

    def heartbeat(self, drive, state=OPERATIONAL, age=0.0):
        self.network.notify(0x700 + drive.id, bytes([state]), time.time())
        drive.heartbeat = (drive.heartbeat[0] - age, drive.heartbeat[1])

    def cycle(self, k, *, motion=(True, True), sensor=True, send_error=None, force=(1.0, -2.0)):
        self.sync += 1
        frame = self.force.encode(force, self.sync) if sensor else None
        rx = Received([(0, 0) if m else None for m in motion], [None] * len(motion), frame, send_error, self.sync)
        return self.dogs.received(k, rx, self.drives)


@SETTINGS
@given(events=st.lists(st.sampled_from(["fresh", "stale", "preop"]), min_size=1, max_size=30),
       which=st.lists(st.integers(0, 1), min_size=30, max_size=30))
def test_heartbeat_loss_recovery_and_loss_again(events, which):
    """Each cycle one drive's last heartbeat is fresh, older than the consumer time, or says
    pre-operational: the first bad cycle trips, every later bad one is kept, a fresh one
    never adds an event."""
    c = Cycles(bus(heartbeat_timeout_ms=100))
    bad_cycles = []
    for k, ev in enumerate(events):
        for d in c.drives:  # every drive heard just now, but the one of this cycle's event
            if d is c.drives[which[k]]:
                c.heartbeat(d, PRE_OPERATIONAL if ev == "preop" else OPERATIONAL, 0.25 if ev == "stale" else 0.0)
            else:
                c.heartbeat(d)
        c.cycle(k)
        if ev != "fresh":
            bad_cycles.append(k)
    lost = [e for e in c.sup.events if e.kind == safety.HEARTBEAT_LOST]
    assert [e.cycle for e in lost] == bad_cycles
    assert [e.trip for e in lost] == [True] + [False] * (len(bad_cycles) - 1) if bad_cycles else lost == []
    for e, k in zip(lost, bad_cycles):
        ev, d = events[k], c.drives[which[k]]
        assert f"drive {d.id}" in e.detail
        assert ("not operational" in e.detail) == (ev == "preop")
        if ev == "preop":
            assert f"drive {d.id} reports NMT state PRE-OPERATIONAL (0x7F), not operational" in e.detail
        if ev == "stale":  # heard 250 ms ago (plus this cycle's own few ms)
            assert 250 <= int(re.search(r"last heartbeat (\d+) ms ago", e.detail)[1]) < 400, e.detail
    assert (c.sup.tripped is None) == (not bad_cycles)
    assert not [e for e in c.sup.events if e.kind != safety.HEARTBEAT_LOST]


def test_a_lost_heartbeat_says_how_long_ago_in_milliseconds():
    """Heard 1000 s ago: the trip says 1000000 ms, plus what the cycle itself took (well
    under half a second), not a scale near it."""
    c = Cycles(bus(heartbeat_timeout_ms=100))
    c.heartbeat(c.drives[0], age=1000.0)
    c.heartbeat(c.drives[1])
    c.cycle(0)
    age = int(re.search(r"drive 3: last heartbeat (\d+) ms ago \(timeout 100 ms\)", c.sup.tripped.detail)[1])
    assert 1_000_000 <= age < 1_000_500


def test_a_drive_never_heard_is_lost_and_one_just_inside_the_consumer_time_is_not():
    c = Cycles(bus(heartbeat_timeout_ms=100))
    c.heartbeat(c.drives[0], age=0.09)      # 90 ms old against 100: still alive
    c.cycle(0)
    assert [(e.kind, e.detail) for e in c.sup.events] == [
        (safety.HEARTBEAT_LOST, "drive 4: last heartbeat never (timeout 100 ms)")]


@SETTINGS
@given(missing=st.lists(st.tuples(st.booleans(), st.booleans()), min_size=1, max_size=25), bound=st.integers(1, 4))
def test_each_drive_has_its_own_tpdo_count(missing, bound):
    """Drive 3 and drive 4 lose position TPDOs at random: each drive's run of missing
    cycles is counted apart, and a drive that recovers starts from zero."""
    c = Cycles(bus(tpdo_missing_cycles=bound))
    for k, (a, b) in enumerate(missing):
        for d in c.drives:
            c.heartbeat(d)
        c.cycle(k, motion=(not a, not b))
    trips = {f"{safety.TPDO_MISSING}:{nid}": model_count([m[i] for m in missing], bound)[1]
             for i, nid in enumerate((3, 4))}
    firsts = [(k, kind) for kind, k in trips.items() if k is not None]
    if firsts:
        k, kind = min(firsts)
        assert (c.sup.tripped.kind, c.sup.tripped.cycle) == (kind, k)
    else:
        assert c.sup.tripped is None
    tripped_kinds = {e.kind for e in c.sup.events if "consecutive" in e.detail}
    assert tripped_kinds == {kind for kind, k in trips.items() if k is not None}


def test_the_fault_bit_and_an_emcy_with_a_code_trip_an_emcy_without_one_does_not():
    c = Cycles(bus())
    for d in c.drives:
        c.heartbeat(d)
    c.network.notify(0x80 + 3, bytes(8), time.time())               # error reset: code 0
    c.cycle(0)
    assert c.sup.tripped is None and c.drives[0].emcy == []          # seen and consumed
    c.drives[1].statusword = safety.FAULT_BIT | 0x0200
    c.cycle(1)
    assert (c.sup.tripped.kind, c.sup.tripped.cycle) == (safety.DRIVE_FAULT, 1) and "drive 4" in c.sup.tripped.detail
    c.drives[1].statusword = 0x0237                                   # OPERATION ENABLED: no fault bit
    c.network.notify(0x80 + 3, bytes([0x30, 0x81, 0x11, 0, 0, 0, 0, 0]), time.time())
    c.cycle(2)
    emcy = [e for e in c.sup.events if e.kind == safety.EMCY]
    assert [(e.cycle, e.trip) for e in emcy] == [(2, False)]
    # CiA 301's error code classes: 0x8xxx is monitoring; 0xAxxx has no class, so no text
    assert "drive 3: EMCY 0x8130 (Monitoring), error register 0x11" in emcy[0].detail
    c.network.notify(0x80 + 4, bytes([0x23, 0xA1, 0x01, 0, 0, 0, 0, 0]), time.time())
    c.cycle(3)
    assert "drive 4: EMCY 0xA123 (no text), error register 0x01" in c.sup.events[-1].detail


@pytest.mark.parametrize("state", list(State402.SW_MASK))
def test_only_the_two_fault_states_trip_as_a_drive_fault(state):
    """CiA 402: FAULT and FAULT REACTION ACTIVE have statusword bit 3; no other state does,
    with the remote and voltage bits a real drive sets (the simulated drive's statusword)."""
    c = Cycles(bus())
    for d in c.drives:
        c.heartbeat(d)
    c.drives[0].statusword = sim_statusword(state)
    c.cycle(0)
    faulted = [e for e in c.sup.events if e.kind == safety.DRIVE_FAULT]
    assert bool(faulted) == (state in ("FAULT", "FAULT REACTION ACTIVE"))
    assert c.sup.events == faulted


def test_emcy_frames_of_one_cycle_are_seen_in_the_order_they_came():
    c = Cycles(bus())
    for d in c.drives:
        c.heartbeat(d)
    for code in (0x8130, 0x5000):
        c.network.notify(0x80 + 3, code.to_bytes(2, "little") + bytes(6), time.time())
    c.cycle(0)
    assert ["EMCY 0x8130" in e.detail for e in c.sup.events] == [True, False]
    assert "EMCY 0x5000" in c.sup.events[1].detail and c.sup.tripped is c.sup.events[0]


def test_a_short_stall_then_a_count_from_where_it_stopped_is_followed():
    """A sensor whose count sticks for two frames (under stall_cycles) and then counts on
    from the stuck value: its first fresh frame is on the last stuck frame's offset from the
    SYNCs, which the bridge then takes, so the frames after it are on time, and nothing trips."""
    c = SensorCycles(bus(sensor_missing_cycles=3, stall_cycles=5), offset=40)
    for k in range(5):
        c.step(k, "ok")
    for k in range(5, 7):
        c.step(k, "stalled")
    c.offset -= 2                      # from now on the count is two behind the SYNCs it missed
    for k in range(7, 15):
        c.step(k, "ok")
    assert c.sup.tripped is None
    stalled = [e for e in c.sup.events if e.kind == safety.SENSOR_STALLED]
    assert [e.cycle for e in stalled] == [5] and not [e for e in c.sup.events if e.kind == safety.SENSOR_MISSING]


@pytest.mark.parametrize("stuck", [1, 2, 4])
def test_a_short_stall_then_a_count_of_every_sync_it_missed_is_followed(stuck):
    """The other recovery: a sensor whose count sticks for fewer frames than stall_cycles
    and then comes back counting every SYNC it received, the stuck ones included (its
    counter never stopped, only its frames froze). Its frames after the stall are on
    time, so nothing trips and no frame is missing; a re-learnt offset would take every
    one of them for late and trip sensor_missing after sensor_missing_cycles."""
    c = SensorCycles(bus(sensor_missing_cycles=3, stall_cycles=5), offset=40)
    for k in range(5):
        c.step(k, "ok")
    for k in range(5, 5 + stuck):
        c.step(k, "stalled")
    for k in range(5 + stuck, 20):     # the offset from the SYNCs is the one it had before the stall
        assert c.step(k, "ok").tolist() == pytest.approx([1.0, 2.0], abs=0.013)
    assert c.sup.tripped is None
    assert [(e.kind, e.cycle) for e in c.sup.events] == [(safety.SENSOR_STALLED, 5)]


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_a_force_beyond_the_sensor_limit_on_either_sign_or_axis_trips(sign):
    for axis in (0, 1):
        c = Cycles(bus())
        for d in c.drives:
            c.heartbeat(d)
        within = [sign * c.config.sensor.max_force, -sign * c.config.sensor.max_force]
        assert c.cycle(0, force=within).tolist() == pytest.approx(within, abs=0.013)  # one count
        beyond = [0.0, 0.0]
        beyond[axis] = sign * (c.config.sensor.max_force + 1.0)
        assert c.cycle(1, force=beyond) is None
        assert (c.sup.tripped.kind, c.sup.tripped.cycle) == (safety.SENSOR_IMPLAUSIBLE, 1)


@SETTINGS
@given(overrun=st.lists(st.booleans(), min_size=1, max_size=25), bound=st.integers(1, 4),
       violation=st.floats(0, 1))
def test_the_command_watchdogs_overruns_and_the_barrier_flag(overrun, bound, violation):
    c = Cycles(bus(overrun_cycles=bound))
    trip = model_count(overrun, bound)[1]
    for k, late in enumerate(overrun):
        out = c.dogs.command(k, not late, [1.0, -1.0], 0.0)
        assert (out is None) == (trip is not None and k >= trip)
    for flag in (violation, 0.5, math.nextafter(0.5, 1.0)):  # the flag's threshold, exactly and just past it
        fresh = Cycles(bus())
        out = fresh.dogs.command(0, True, [1.0, -1.0], flag)
        assert (out is None) == (flag > 0.5)
        assert (fresh.sup.tripped is not None and fresh.sup.tripped.kind == safety.BARRIER_VIOLATION) == (flag > 0.5)


class SensorCycles(Cycles):
    """Cycles whose force frames carry a counter offset from the SYNCs (a sensor counts from
    wherever it was when the bridge started), with a SYNC that may fail, a frame that may be
    missing, stalled (its count again) or late (an earlier cycle's count, none seen lately:
    100-148 SYNCs old, never a whole wrap of 256, which would be this cycle's own count)."""

    def __init__(self, config, offset):
        super().__init__(config)
        self.offset, self.count = offset, None

    def step(self, k, what):
        for d in self.drives:
            self.heartbeat(d)
        sync = None if what == "sync_failed" else self.sync + 1
        if sync is not None:
            self.sync = sync
        if what in ("missing", "sync_failed"):
            frame = None
        else:
            fresh = (self.sync + self.offset) % 256
            counter = {"ok": fresh, "stalled": self.count if self.count is not None else fresh,
                       "late": (fresh - 100 - 2 * k % 50) % 256}[what]
            if what == "ok":
                self.count = fresh
            frame = self.force.encode((1.0, 2.0), counter)
        rx = Received([(0, 0)] * len(self.drives), [None] * len(self.drives), frame, None, sync)
        return self.dogs.received(k, rx, self.drives)


@settings(max_examples=30, deadline=None)
@given(offset=st.integers(0, 255), head=st.integers(2, 260),
       events=st.lists(st.sampled_from(["ok", "missing", "sync_failed", "late"]), max_size=20))
def test_the_force_frame_counter_follows_the_syncs_sent_across_its_wrap(offset, head, events):
    """After `head` good frames (the 8-bit counter wraps past 255 for most offsets; two
    agreeing frames teach the offset), frames that are missing, late or belong to a failed
    SYNC each count as a missing frame; a good one resets the count; a trip comes only at
    3 in a row."""
    c = SensorCycles(bus(sensor_missing_cycles=3, stall_cycles=5), offset)
    for k in range(head):
        assert c.step(k, "ok").tolist() == pytest.approx([1.0, 2.0], abs=0.013)
    assert c.sup.events == []
    bad = [e != "ok" for e in events]
    for j, e in enumerate(events):
        c.step(head + j, e)
    expected, trip = model_count(bad, 3)
    missing = [ev for ev in c.sup.events if ev.kind == safety.SENSOR_MISSING]
    assert [(ev.cycle - head, "consecutive" in ev.detail) for ev in missing] == expected
    assert (c.sup.tripped is None) == (trip is None)
    assert not [ev for ev in c.sup.events if ev.kind not in (safety.SENSOR_MISSING, safety.SENSOR_STALLED)]


@settings(max_examples=40, deadline=None)
@given(offset=st.integers(0, 255), early=st.integers(1, 3),
       events=st.lists(st.sampled_from(["ok", "missing"]), max_size=10))
def test_a_late_first_frame_does_not_teach_the_counter_offset(offset, early, events):
    """The run's first force frame answers an earlier SYNC (taken in the next cycle's
    window: a slow first answer), `early` SYNCs old: it is not taken for the offset, the
    frames on time after it are valid (only the missing ones count), and a late frame
    after them is caught. Before, the first frame set the offset, every frame on time
    after it read as late, and the third such cycle tripped sensor_missing (the start-up
    stops of issue 28's documented command)."""
    c = SensorCycles(bus(sensor_missing_cycles=3, stall_cycles=5), offset)
    c.sync = 1
    for d in c.drives:
        c.heartbeat(d)
    first = c.force.encode((1.0, 2.0), (c.sync - early + offset) % 256)
    c.dogs.received(0, Received([(0, 0)] * len(c.drives), [None] * len(c.drives), first, None, c.sync), c.drives)
    run = ["ok", "ok", *events, "ok", "late"]
    for k, what in enumerate(run, start=1):
        c.step(k, what)
    expected, trip = model_count([False] + [what != "ok" for what in run], 3)
    missing = [ev for ev in c.sup.events if ev.kind == safety.SENSOR_MISSING]
    assert [(ev.cycle, "consecutive" in ev.detail) for ev in missing] == expected
    assert expected[-1] == (len(run), False)  # the late frame, caught
    assert (c.sup.tripped is None) == (trip is None)
    assert not [ev for ev in c.sup.events if ev.kind != safety.SENSOR_MISSING]


class Expectation:
    """What the bus's cycle is told by ``Watchdogs.expect_counter`` (``BusCycle``'s method)."""

    def expect_counter(self, counter_of, offset):
        self.counter_of, self.offset = counter_of, offset


@settings(max_examples=60, deadline=None)
@given(offset=st.integers(0, 255), head=st.integers(0, 4), candidate=st.integers(0, 255))
@example(offset=0, head=2, candidate=2)  # the last count again: a stall, not a missing frame (a CI failure)
def test_the_cycle_is_told_the_counter_the_watchdogs_take_for_the_next_cycles_own(offset, head, candidate):
    """After `head` good frames, the cycle's test of the next force frame (off the expected
    count: not the cycle's own) is the watchdogs' own verdict on it: stale exactly when they
    count it bad, as missing (another count) or as stalled (the last count again). Before
    two agreeing frames have taught the offset, it has none (every frame completes its
    cycle, as the watchdogs then take every frame)."""
    c = SensorCycles(bus(sensor_missing_cycles=3, stall_cycles=5), offset)
    for k in range(head):
        c.step(k, "ok")
    told = Expectation()
    c.dogs.expect_counter(told)
    frame = c.force.encode((1.0, 2.0), candidate)
    if head < 2:
        assert told.offset is None
        return
    c.sync += 1
    stale = (told.counter_of(frame) - c.sync) % 256 != told.offset
    c.dogs.received(head, Received([(0, 0)] * len(c.drives), [None] * len(c.drives), frame, None, c.sync), c.drives)
    counted = {ev.kind for ev in c.sup.events}
    assert stale == bool(counted & {safety.SENSOR_MISSING, safety.SENSOR_STALLED}), counted
    assert stale == (candidate != (c.sync + offset) % 256)
    assert (safety.SENSOR_STALLED in counted) == (candidate == (c.sync - 1 + offset) % 256)  # the last count again


def test_a_sensor_without_a_counter_tells_the_cycle_none():
    config = bus()
    config = dataclasses.replace(config, sensor=dataclasses.replace(config.sensor, counter=""))
    c = Cycles(config)
    for k in range(3):
        c.cycle(k)
    told = Expectation()
    c.dogs.expect_counter(told)
    assert told.counter_of is None


def test_a_stalled_sensor_trips_after_its_bound_of_repeated_counts():
    c = SensorCycles(bus(sensor_missing_cycles=3, stall_cycles=5), offset=250)
    for k in range(10):
        c.step(k, "ok")
    for k in range(10, 14):
        c.step(k, "stalled")
    assert c.sup.tripped is None
    c.step(14, "stalled")
    assert (c.sup.tripped.kind, c.sup.tripped.cycle) == (safety.SENSOR_STALLED, 14)
    assert f"stuck at {(10 + 250) % 256}" in c.sup.tripped.detail


# ---------------------------------------------------------------- the drive's consumer
@pytest.mark.timing_sensitive
@settings(max_examples=6, deadline=None)
@given(pattern=st.lists(st.sampled_from(["alive", "lost"]), min_size=2, max_size=6))
def test_the_drive_heartbeat_consumer_fires_once_per_loss(pattern):
    """CiA 301: the consumer watches from the first heartbeat, fires once when one is
    missing for its consumer time, and watches again from the next heartbeat. "alive" is a
    heartbeat, then 0.3 x the consumer time of silence (no loss); "lost" is 3 x of silence:
    one loss however many follow each other, none before the first heartbeat."""
    timeout = 0.06
    fired = []
    lock = threading.Lock()

    def expired(now, seen):
        with lock:
            fired.append(now - seen)

    consumer = HeartbeatConsumer("drive 3 consumer", expired)
    consumer.configure((127 << 16) | int(timeout * 1e3))
    consumer.start()
    try:
        expected, watching, lost = 0, False, False
        for step in pattern:
            if step == "alive":
                consumer.heartbeat(time.perf_counter())
                watching, lost = True, False
                time.sleep(0.3 * timeout)
            else:
                time.sleep(3.0 * timeout)
                consumer.settle()
                if watching and not lost:
                    expected, lost = expected + 1, True
        with lock:
            assert len(fired) == expected, (pattern, fired)
            assert all(gap >= timeout for gap in fired)
    finally:
        consumer.stop()


def test_an_implausible_force_is_named_to_the_millinewton():
    """The trip's detail gives the force as the sensor's DBC resolves it (0.0122 N a count),
    to 1 mN, with the status byte and the bound: neither coarser (a spike's size lost) nor
    finer (digits the sensor does not have)."""
    assert safety.sensor_implausible(np.array([1.23456, -250.0004]), 1, 200.0) == \
        "force [1.235, -250.0] N, status 0x01 (limit 200 N)"
