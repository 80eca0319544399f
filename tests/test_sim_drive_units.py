"""The simulated CiA 402 drive (hw_bridge/sim/drive.py) as a device: its state machine on
random controlword sequences against a model of CiA 402's device control commands written
out here bit by bit, its statuswords against the standard's values, its torque latch
against the per-mille definition on both signs, its PDO engine against struct's encoding,
its SDO bookkeeping and faults, seen from the bridge's own ``Drive`` on the same virtual
channel (tests/drive_support.py) where the bridge is the one that acts."""
from __future__ import annotations

import math
import struct
import time

import can
import canopen
import pytest
from hypothesis import given, settings, strategies as st

from drive_support import bus, od, pairs
from hw_bridge.protocol import pdo
from hw_bridge.protocol.scaling import JointScaling
from hw_bridge.runtime.safety import ArmingError
from hw_bridge.sim.drive import EMCY_HEARTBEAT, HeartbeatConsumer, SimDrive
from orchestrator.cosim import ComponentError

SOD, RTSO, SO, OE = "SWITCH ON DISABLED", "READY TO SWITCH ON", "SWITCHED ON", "OPERATION ENABLED"
QSA, FAULT, FRA, NRTSO = "QUICK STOP ACTIVE", "FAULT", "FAULT REACTION ACTIVE", "NOT READY TO SWITCH ON"

# CiA 402's statuswords (bits 0-3, 5, 6 the state; 4 voltage enabled; 9 remote), written out
STATUSWORD = {NRTSO: 0x0200, SOD: 0x0240, RTSO: 0x0231, SO: 0x0233, OE: 0x0237, QSA: 0x0217, FRA: 0x021F,
              FAULT: 0x0218}

# A device's transitions by command (CiA 402's numbers), with quick-stop option 2: quick stop
# active leaves for SWITCH ON DISABLED by itself, and on a quick stop command.
NEXT = {(SOD, "shutdown"): RTSO,                                                    # 2
        (RTSO, "switch on"): SO, (RTSO, "switch on and enable"): SO,                # 3
        (RTSO, "disable voltage"): SOD, (RTSO, "quick stop"): SOD,                  # 7
        (SO, "switch on and enable"): OE,                                           # 4
        (SO, "shutdown"): RTSO,                                                     # 6
        (SO, "disable voltage"): SOD, (SO, "quick stop"): SOD,                      # 10
        (OE, "switch on"): SO,                                                      # 5 (disable operation)
        (OE, "shutdown"): RTSO,                                                     # 8
        (OE, "disable voltage"): SOD,                                               # 9
        (OE, "quick stop"): QSA,                                                    # 11
        (QSA, "disable voltage"): SOD, (QSA, "quick stop"): SOD,                    # 12
        (QSA, "switch on and enable"): OE}                                          # 16


def command(cw: int) -> str | None:
    """The device control command of a controlword, by its bits: 0 switch on, 1 enable
    voltage, 2 quick stop (active low), 3 enable operation, 7 fault reset."""
    switch_on, voltage, no_quick_stop, operation, reset = (cw >> b & 1 for b in (0, 1, 2, 3, 7))
    if not voltage:
        return "disable voltage"
    if not no_quick_stop:
        return "quick stop"
    if reset:
        return None  # a fault reset outside FAULT: no command
    if not switch_on:
        return "shutdown"
    return "switch on and enable" if operation else "switch on"


@pytest.fixture
def pair():
    yield from pairs()


@pytest.fixture(scope="module")
def lone_bus():
    """A virtual channel no one else listens on: a drive's EMCY goes out and nowhere."""
    bus_ = can.Bus(interface="virtual", channel="sim-drive-alone", receive_own_messages=False)
    yield bus_
    bus_.shutdown()


def lone_drive(lone_bus, node_id: int = 3, **changes) -> SimDrive:
    return SimDrive(canopen.Network(lone_bus), node_id, 0, bus(node_ids=(node_id,), **changes))


def word(sim: SimDrive, index: int, sub: int = 0, fmt: str = "<H") -> int:
    return struct.unpack(fmt, od(sim, index, sub))[0]


# ---------------------------------------------------------------- the state machine
def test_each_states_statusword_is_cia402s(lone_bus):
    sim = lone_drive(lone_bus)
    assert sim.state == SOD and word(sim, pdo.STATUSWORD) == STATUSWORD[SOD]
    assert [h["state"] for h in sim.history] == [SOD]
    for state, expected in STATUSWORD.items():
        sim._set_state(state)
        assert word(sim, pdo.STATUSWORD) == expected, state


CONTROLWORDS = st.one_of(st.sampled_from([0x00, 0x02, 0x06, 0x07, 0x0F, 0x80, 0x82, 0x86, 0x87, 0x8F, 0x04, 0x0B,
                                          0x0D, 0x1F, 0x7F, 0xFF]), st.integers(0, 0xFFFF))
EVENTS = st.lists(st.one_of(CONTROLWORDS, st.sampled_from(["fault"])), min_size=1, max_size=25)


@settings(max_examples=80, deadline=None)
@given(start=st.sampled_from([SOD, RTSO, SO, OE, QSA]), events=EVENTS, refuse=st.booleans())
def test_the_state_machine_follows_cia402s_commands_on_any_sequence(lone_bus, start, events, refuse):
    """Controlwords and faults in any order, from any state, with and without an interlock
    that refuses OPERATION ENABLED: the state after each event is the model's; the
    statusword says it; the history has one entry per change; a fault reset acts only on the
    rising edge of bit 7 and clears the error code; an interlock's refusal is told once per
    refused command and holds the drive where it was."""
    sim = lone_drive(lone_bus)
    refused = []
    sim.on_fault = refused.append
    sim.refuse_enable = refuse
    sim._set_state(start)
    state, last_cw, code, refusals = start, 0, 0, []
    for event in events:
        before, held = len(sim.history), state
        if event == "fault":
            if state != FAULT:
                code = 0x2310 + len(sim.history)
                sim.fault(code)
                assert [h["state"] for h in sim.history[before:]] == [FRA, FAULT]
                state = FAULT
            else:
                sim.fault(0x5530)  # already in FAULT: nothing changes, the first code stays
                assert len(sim.history) == before
        else:
            sim.controlword(event)
            if state == FAULT:
                if event & 0x80 and not last_cw & 0x80:
                    state, code = SOD, 0
            else:
                target = NEXT.get((state, command(event)), state)
                if target == OE != state and refuse:
                    refusals.append({"fault": "refuse_enable", "node": 3, "state": state})
                    target = state
                state = target
            last_cw = event
            assert len(sim.history) - before == (state != held)  # an entry per change, none for a kept state
        assert sim.state == state, (event, state)
        assert word(sim, pdo.STATUSWORD) == STATUSWORD[state]
        assert word(sim, pdo.ERROR_CODE) == code
        assert word(sim, pdo.ERROR_REGISTER, fmt="<B") == (1 if state == FAULT else 0)
    assert refused == refusals


def test_a_fault_drops_the_torque_at_once_and_sends_one_emcy(pair):
    p = pair(node_ids=(3,))
    sim, drive = p.sims[0], p.drives[0]
    sim._set_state(OE)
    sim.node.set_data(pdo.MODES_OF_OPERATION, 0, struct.pack("<b", 10))
    sim.node.set_data(pdo.RATED_TORQUE, 0, struct.pack("<I", 500))
    sim.node.set_data(pdo.TARGET_TORQUE, 0, struct.pack("<h", 200))
    sim.latch_torque()
    assert sim.applied == 200 and word(sim, pdo.TORQUE_ACTUAL, fmt="<h") == 200
    sim.fault(0x2310)
    assert sim.applied == 0 and od(sim, pdo.TORQUE_ACTUAL) == b"\0\0"
    sim.fault(0x5530)                  # already in FAULT: no second EMCY, the first code stays
    sim.controlword(0x80)              # reset
    sim.fault(EMCY_HEARTBEAT)
    end = time.perf_counter() + 5.0    # received in the bridge's notifier thread: a bound for a loaded machine
    while len(drive.emcy) < 2:
        assert time.perf_counter() < end, drive.emcy
        time.sleep(1e-3)
    # in order on the bus: an EMCY for the ignored fault would be the second
    assert [(e.code, e.register) for e in drive.emcy[:2]] == [(0x2310, 0x01), (EMCY_HEARTBEAT, 0x01)]


# ---------------------------------------------------------------- torque
@settings(max_examples=60, deadline=None)
@given(target=st.integers(-(1 << 15), (1 << 15) - 1), limit=st.integers(0, (1 << 15) - 1),
       rated=st.integers(1, 1 << 20), gear=st.sampled_from([1.0, 50.0, 100.0, 160.0]),
       state=st.sampled_from([OE, SO, QSA]), mode=st.sampled_from([10, 0]))
def test_the_latched_torque_is_the_clamped_per_mille_of_the_rated_torque_on_both_signs(lone_bus, target, limit,
                                                                                       rated, gear, state, mode):
    """0x6071 per-mille of 0x6076 (mN.m at the motor), clamped to +-0x6072, times the gear;
    written through the object dictionary (as the bridge's SDO and RPDO do); only in
    OPERATION ENABLED and cyclic synchronous torque, zero otherwise; -target gives -torque."""
    sim = SimDrive(canopen.Network(lone_bus), 3, 0, bus(node_ids=(3,), gear_ratio=(gear,)))
    sim._set_state(state)
    for index, fmt, value in ((pdo.MODES_OF_OPERATION, "<b", mode), (pdo.MAX_TORQUE, "<H", limit),
                              (pdo.RATED_TORQUE, "<I", rated)):
        sim.node.set_data(index, 0, struct.pack(fmt, value))
    acting = state == OE and mode == 10
    for signed_target in {target, -target} - {1 << 15}:
        sim.node.set_data(pdo.TARGET_TORQUE, 0, struct.pack("<h", signed_target))
        assert sim.target == signed_target
        clamped = min(limit, abs(signed_target)) * (1 if signed_target >= 0 else -1) if acting else 0
        assert sim.latch_torque() == pytest.approx(clamped / 1000 * (rated / 1000) * gear, rel=1e-12, abs=1e-300)
        assert sim.applied == clamped and word(sim, pdo.TORQUE_ACTUAL, fmt="<h") == clamped


def test_a_drive_whose_rated_torque_was_never_written_applies_none(lone_bus):
    """0x6076 at its power-up value, never written (Elmo's 0 mN.m): commanded in OPERATION
    ENABLED and cyclic synchronous torque, the per-mille acts, and it is 0 N.m."""
    sim = lone_drive(lone_bus)
    sim._set_state(OE)
    sim.node.set_data(pdo.MODES_OF_OPERATION, 0, struct.pack("<b", 10))
    sim.node.set_data(pdo.TARGET_TORQUE, 0, struct.pack("<h", 100))
    assert word(sim, pdo.RATED_TORQUE, fmt="<I") == 0
    assert sim.latch_torque() == 0.0 and sim.applied == 100


def test_nothing_acts_before_the_bridge_writes_the_rated_torque(lone_bus):
    sim = lone_drive(lone_bus)
    sim._set_state(OE)
    sim.node.set_data(pdo.MODES_OF_OPERATION, 0, struct.pack("<b", 10))
    sim.node.set_data(pdo.RATED_TORQUE, 0, struct.pack("<I", 500))
    assert sim.latch_torque() == 0.0 and sim.applied == 0   # no target received yet: none acts
    sim.node.set_data(pdo.RATED_TORQUE, 0, struct.pack("<I", 0))
    sim.node.set_data(pdo.TARGET_TORQUE, 0, struct.pack("<h", 100))
    assert sim.latch_torque() == 0.0 and sim.applied == 100  # 0x6076 left at 0 mN.m: no torque however commanded
    max_torque = word(sim, pdo.MAX_TORQUE)                   # the dictionary's own limit acts from the start
    sim.node.set_data(pdo.TARGET_TORQUE, 0, struct.pack("<h", -(1 << 15)))
    sim.latch_torque()
    assert sim.applied == -max_torque


def test_only_cyclic_synchronous_torque_or_none_is_accepted_and_shown(pair):
    p = pair(node_ids=(3,))
    sim, drive = p.sims[0], p.drives[0]
    for mode in (9, -1, 1, 127):
        with pytest.raises(ComponentError, match=r"SDO write 0x6060:0 failed: Code 0x06090030, Value range of parameter "
                                                 r"exceeded"):  # CiA 301's abort code, as canopen names it
            drive.write(pdo.MODES_OF_OPERATION, 0, struct.pack("<b", mode))
        assert word(sim, pdo.MODES_DISPLAY, fmt="<b") == 0
    for mode in (10, 0, 10):
        drive.write(pdo.MODES_OF_OPERATION, 0, struct.pack("<b", mode))
        assert word(sim, pdo.MODES_DISPLAY, fmt="<b") == mode and drive.read(pdo.MODES_DISPLAY, signed=True) == mode
    drive.write(pdo.TARGET_TORQUE, 0, struct.pack("<h", -5))
    assert sim.target == -5


# ---------------------------------------------------------------- heartbeat consumer and SDO bookkeeping
def test_only_0x1016_sub_1_sets_the_heartbeat_consumer(pair):
    p = pair(node_ids=(3,))
    sim = p.sims[0]
    p.drives[0].configure(JointScaling(p.config))  # writes 0x1016:1, then sub 1 of 0x1400, 0x1800, 0x1801 ...
    assert sim.consumer.value == 127 << 16 | 100 and sim.consumer.producer == 127
    assert sim.consumer.timeout == pytest.approx(0.1)
    assert [h["event"] for h in sim.history if "event" in h] == []  # set, not yet watching (no heartbeat seen)
    sim.consumer.heartbeat(time.perf_counter())
    p.drives[0].watch_bridge()  # the same setting again (each arming): still on, watching from the next heartbeat
    p.drives[0].consumer_off()
    p.drives[0].consumer_off()  # off already: nothing changes
    assert [h["event"] for h in sim.history if "event" in h] == ["heartbeat consumer watching", "heartbeat consumer off"]


def test_a_consumer_watches_only_once_set_and_only_its_producer(lone_bus):
    """A new drive's consumer is off (0x1016:1 = 0): a heartbeat then starts nothing. The
    producer is bits 16-22 of 0x1016:1 (bit 23 is reserved), the time its low 16 bits."""
    sim = lone_drive(lone_bus)
    assert (sim.consumer.value, sim.consumer.timeout, sim.consumer.producer) == (0, 0.0, 0)
    assert not sim.fresh  # no command since the last SYNC: none has come
    sim.consumer.heartbeat(time.perf_counter())
    assert [h for h in sim.history if "event" in h] == []
    sim.consumer.configure(0x00850064)  # node 5 with the reserved bit 23 set, 100 ms
    assert sim.consumer.producer == 5 and sim.consumer.timeout == pytest.approx(0.1)
    sim.consumer.configure(0x0003FFFF)
    assert sim.consumer.producer == 3 and sim.consumer.timeout == pytest.approx(65.535)


def test_sdo_requests_are_recorded_from_the_bridges_first_heartbeat_by_kind(lone_bus):
    sim = lone_drive(lone_bus, 6)
    network = sim.node.network
    request = lambda data: network.notify(0x606, bytes(data), time.time())  # noqa: E731 (the bus's dispatch)
    request([0x40, 0x41, 0x60, 0, 0, 0, 0, 0])
    assert sim.sdo_requests == [] and sim.heard_bridge is None
    sim.hear_bridge(12.5)
    sim.hear_bridge(13.0)
    assert sim.heard_bridge == 12.5
    for data in ([0x40, 0x41, 0x60, 0], [0x2B, 0x40, 0x60, 0, 6, 0], [0x23, 0x16, 0x10, 1, 0, 0, 0, 0],
                 [0x21, 0x08, 0x10, 0, 4, 0, 0, 0], [0x80, 0x00, 0x10, 0, 0, 0, 0, 0], [0x60, 0x00, 0x10, 0],
                 [0xA0, 0x18, 0x10, 2], [0xC0, 0x18, 0x10, 2]):
        request(data + [0] * (8 - len(data)))
    assert sim.sdo_requests == ["upload 0x6041:0", "download 0x6040:0", "download 0x1016:1", "download 0x1008:0",
                                "abort 0x1000:0", "command 0x60 0x1000:0", "command 0xA0 0x1018:2",
                                "command 0xC0 0x1018:2"]
    assert word(sim, pdo.CONTROLWORD) == 6  # the expedited download acted


def test_a_silent_sdo_server_answers_up_to_the_request_before_and_tells_once(pair):
    p = pair(node_ids=(3,))
    sim, drive = p.sims[0], p.drives[0]
    faults = []
    sim.on_fault = faults.append
    sim.sdo_silent_from = len(sim.sdo_requests) + 2
    assert drive.read_sdo(pdo.STATUSWORD) == STATUSWORD[SOD]
    for _ in range(2):
        with pytest.raises(ArmingError, match=r"drive 3: SDO write 0x6040:0 failed: No SDO response received"):
            drive.write_sdo(pdo.CONTROLWORD, 0, struct.pack("<H", 0x06))
    assert sim.state == SOD  # neither acted on
    assert faults == [{"fault": "sdo_timeout", "node": 3, "request": 2, "sdo": "download 0x6040:0"}]
    # each timed-out request is followed by canopen's abort (index 0), unanswered too
    assert sim.sdo_requests[:4] == ["upload 0x6041:0", "download 0x6040:0", "abort 0x0000:0", "download 0x6040:0"]


# ---------------------------------------------------------------- measurement
def test_position_counts_round_to_the_drives_encoder_and_refuse_beyond_int32(lone_bus):
    sim = lone_drive(lone_bus)                               # gear 100, 2048 lines
    per_rad = 4 * 2048 * 100 / (2 * math.pi)
    for rad in (0.0, 1.0, -1.0, 0.49 / per_rad, 0.51 / per_rad, -0.51 / per_rad, 1e-3, -2.5):
        assert sim.position_counts(rad) == round(rad * per_rad)
    top = (2 ** 31 - 1) / per_rad
    assert sim.position_counts(top) == 2 ** 31 - 1 and sim.position_counts(-(2 ** 31) / per_rad) == -(2 ** 31)
    for rad, counts in ((2 ** 31 / per_rad, 2 ** 31), (-(2 ** 31 + 1) / per_rad, -(2 ** 31) - 1)):
        with pytest.raises(OverflowError, match=rf"^drive 3: {rad} rad is {counts} counts, beyond int32$"):
            sim.position_counts(rad)


# ---------------------------------------------------------------- the PDO engine
def test_the_pdo_engine_runs_the_mapping_the_bridge_wrote(pair):
    p = pair(node_ids=(3, 4))
    joints = JointScaling(p.config)
    for drive in p.drives:
        drive.configure(joints)
    for i, sim in enumerate(p.sims):
        sim.load_pdos()
        start = (1, 6)[i]
        assert sim.tpdos == [(0x180 + sim.id, 1, 0, [0x60640020, 0x606C0020]),
                             (0x280 + sim.id, 10, start, [0x60410010, 0x60770010])]
        # RPDO2 as the dictionary leaves it: valid, nothing mapped (the bridge maps one RPDO)
        assert sim.rpdo == [(0x200 + sim.id, [0x60400010, 0x60710010]), (0x300 + sim.id, [])]
        sim.store(pdo.POSITION_ACTUAL, -123456, 4, signed=True)
        sim.store(pdo.VELOCITY_ACTUAL, 789, 4, signed=True)
        sim.store(pdo.TORQUE_ACTUAL, -42, 2, signed=True)
        motion = struct.pack("<ii", -123456, 789)
        status = struct.pack("<Hh", STATUSWORD[SOD], -42)
        for counter in range(1, 21):
            due = [(0x180 + sim.id, motion, True)]
            if (counter - start) % 10 == 0:
                due.append((0x280 + sim.id, status, False))
            assert sim.tpdo_frames(counter) == due, counter
        # the command RPDO: controlword and signed target, as the mapping says
        sim._set_state(SO)
        sim.on_rpdo(sim.rpdo[0][1], struct.pack("<Hh", 0x000F, -300))
        assert (sim.state, sim.target, word(sim, pdo.TARGET_TORQUE, fmt="<h")) == (OE, -300, -300)
        for wrong in (struct.pack("<Hh", 0x0006, 7)[:3], struct.pack("<Hh", 0x0006, 7) + b"\0"):
            sim.on_rpdo(sim.rpdo[0][1], wrong)  # a frame of the wrong length is ignored
            assert (sim.state, sim.target) == (OE, -300)


def test_disabled_pdos_are_left_out_and_the_cob_id_keeps_its_11_bits(lone_bus):
    sim = lone_drive(lone_bus)
    sim.store(0x1800, 0x80000183, 4, sub=1)      # bit 31: not valid
    sim.store(0x1801, 0x40000283, 4, sub=1)      # bit 30 (no RTR) is no part of the COB-ID
    sim.store(0x1801, 1, 1, sub=2)
    sim.store(0x1A01, 1, 1, sub=0)
    sim.store(0x1A01, 0x60410010, 4, sub=1)
    sim.store(0x1400, 0x80000203, 4, sub=1)
    sim.store(0x1401, 0x40000303, 4, sub=1)
    sim.store(0x1601, 1, 1, sub=0)
    sim.store(0x1601, 0x60710010, 4, sub=1)
    sim.load_pdos()
    assert [t[0] for t in sim.tpdos] == [0x283] and sim.tpdos[0][3] == [0x60410010]
    assert sim.rpdo == [(0x303, [0x60710010])]


def test_only_synchronous_cyclic_tpdos_are_sent_each_at_its_own_sync(lone_bus):
    sim = lone_drive(lone_bus)
    sim.store(pdo.STATUSWORD, 0x1234, 2)
    entries = [0x60410010]
    sim.tpdos = [(0x181, 0, 0, entries), (0x182, 241, 0, entries), (0x183, 254, 0, entries),
                 (0x184, 240, 7, entries), (0x185, 1, 0, entries), (0x186, 2, 1, entries),
                 (0x187, 1, 0, [0x10160120])]  # an entry with a subindex: 0x1016 sub 1, 32 bits
    sim.consumer.configure(127 << 16 | 100)
    sim.store(pdo.CONSUMER_HEARTBEAT, 127 << 16 | 100, 4, sub=1)
    frames = {k: [cob for cob, _, _ in sim.tpdo_frames(k)] for k in range(1, 248)}
    assert {cob for k in frames for cob in frames[k]} == {0x184, 0x185, 0x186, 0x187}
    assert sim.tpdo_frames(1)[-1] == (0x187, struct.pack("<I", 127 << 16 | 100), False)
    assert [k for k in frames if 0x184 in frames[k]] == [7, 247]
    assert [k for k in frames if 0x186 in frames[k]] == list(range(1, 248, 2))
    assert all(0x185 in frames[k] for k in frames)
    assert sim.tpdo_frames(1)[0] == (0x185, b"\x34\x12", False)


def test_a_dummy_entry_in_an_rpdo_skips_its_bytes_and_each_entry_has_its_subindex(lone_bus):
    sim = lone_drive(lone_bus)
    sim.on_rpdo([0x00050008, 0x60710010], b"\x7f" + struct.pack("<h", -9))  # 0x0005: the dummy UNSIGNED8
    assert sim.target == -9
    sim.on_rpdo([0x10160120], struct.pack("<I", 127 << 16 | 250))  # 0x1016 sub 1, 32 bits
    assert sim.consumer.value == 127 << 16 | 250 and od(sim, 0x1016, 1) == struct.pack("<I", 127 << 16 | 250)



@pytest.mark.timing_sensitive
def test_a_lost_heartbeat_faults_the_drive_once_on_its_own_clock(lone_bus):
    """The consumer set through the dictionary (0x1016:1, 40 ms from node 127) watches from
    the first heartbeat; with none after it, the default reaction is the fault with EMCY
    0x8130, once, after at least the consumer time (``settle`` waits for it)."""
    sim = lone_drive(lone_bus)
    sim._set_state(OE)
    sim.node.set_data(pdo.CONSUMER_HEARTBEAT, 1, struct.pack("<I", 127 << 16 | 40))
    sim.consumer.start()
    assert sim.consumer._thread.daemon  # a process that never stopped its drives still exits
    try:
        sim.consumer.settle()                  # not watching yet: nothing to wait for
        assert sim.state == OE
        seen = time.perf_counter()
        sim.consumer.heartbeat(seen)
        sim.consumer.settle()
        assert sim.state == FAULT and word(sim, pdo.ERROR_CODE) == 0x8130  # CiA 301: heartbeat error
        faulted = [h for h in sim.history if h.get("state") == FAULT]
        assert len(faulted) == 1 and faulted[0]["t"] - seen >= 0.04
        sim.controlword(0x80)
        sim.consumer.settle()                  # fired and handled: no second fault without a heartbeat
        assert sim.state == SOD
    finally:
        sim.consumer.stop()
    assert not sim.consumer._thread.is_alive()  # stop returns once its thread has ended


def test_a_consumer_never_started_stops_all_the_same(lone_bus):
    sim = lone_drive(lone_bus)
    sim.consumer.stop()
    assert sim.consumer._thread is None


@pytest.mark.timing_sensitive
def test_a_drives_own_reaction_to_a_lost_heartbeat_is_called_with_the_times(lone_bus):
    calls = []
    sim = SimDrive(canopen.Network(lone_bus), 3, 0, bus(node_ids=(3,)),
                   on_heartbeat_lost=lambda drive, now, seen: calls.append((drive, now, seen)))
    sim.consumer.configure(127 << 16 | 30)
    sim.consumer.start()
    try:
        seen = time.perf_counter()
        sim.consumer.heartbeat(seen)
        sim.consumer.settle()
    finally:
        sim.consumer.stop()
    assert [(d, s) for d, _, s in calls] == [(sim, seen)] and calls[0][1] - seen >= 0.03
    assert sim.state == SOD  # the reaction given replaces the fault


@pytest.mark.timing_sensitive
def test_settle_waits_at_most_its_margin_past_the_deadline_for_a_slow_reaction():
    """A reaction that takes 0.5 s (the expiry is handled only when it returns): settle
    gives up 50 ms (its margin) after the consumer's 20 ms deadline, not when the reaction
    ends; the upper bound leaves 0.35 s for a loaded machine."""
    consumer = HeartbeatConsumer("drive 3 consumer", lambda now, seen: time.sleep(0.5))
    consumer.configure(127 << 16 | 20)
    consumer.start()
    try:
        seen = time.perf_counter()
        consumer.heartbeat(seen)
        consumer.settle()
        assert 0.02 + 0.05 <= time.perf_counter() - seen < 0.42
    finally:
        consumer.stop()


@pytest.mark.timing_sensitive
def test_settle_on_a_stopped_consumer_returns_at_once():
    """A consumer stopped while it watched (the drive's process ends) has no expiry to wait
    for: settle returns at once, not at its deadline and margin (here 1 s and 1 s)."""
    consumer = HeartbeatConsumer("drive 3 consumer", lambda now, seen: None)
    consumer.configure(127 << 16 | 1000)
    consumer.start()
    consumer.heartbeat(time.perf_counter())
    consumer.stop()
    before = time.perf_counter()
    consumer.settle(margin=1.0)
    assert time.perf_counter() - before < 0.5


@pytest.mark.timing_sensitive
def test_settle_returns_once_the_expiry_is_handled_not_at_its_margin():
    """A reaction that returns at once: settle, with a margin of 1 s, returns soon after the
    consumer's 20 ms deadline (the bound, 0.5 s, is for a loaded machine), and at once on a
    second call (handled already)."""
    fired = []
    consumer = HeartbeatConsumer("drive 3 consumer", lambda now, seen: fired.append(now - seen))
    consumer.configure(127 << 16 | 20)
    consumer.start()
    try:
        seen = time.perf_counter()
        consumer.heartbeat(seen)
        consumer.settle(margin=1.0)
        assert fired and fired[0] >= 0.02 and time.perf_counter() - seen < 0.5
        again = time.perf_counter()
        consumer.settle(margin=1.0)
        assert time.perf_counter() - again < 0.5 and len(fired) == 1
    finally:
        consumer.stop()
