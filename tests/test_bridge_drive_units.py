"""The bridge's drive (hw_bridge/runtime/drive.py) against the simulated drive
(hw_bridge/sim/drive.py) in one process: two canopen networks on one python-can virtual
channel, the bridge's ``Drive`` on one, the device's ``SimDrive`` on the other, with no
bridge cycle, no physics and no network namespace around them (each test runs in tens of
milliseconds, so mutation testing can afford them).

The references are independent of the code under test: the SDO requests the device
received, in order (``SimDrive.sdo_requests``); the bytes the device's object dictionary
holds, against struct's encoding of the configured values; the device's CiA 402 states
in the order it took them (``SimDrive.history``); canopen's statusword patterns."""
from __future__ import annotations

import struct
import threading
import time

import canopen
import pytest
from canopen.profiles.p402 import State402
from canopen.sdo.exceptions import SdoAbortedError

from drive_support import OBJECT_DOES_NOT_EXIST, OPERATIONAL, PRE_OPERATIONAL, bus, configured, od, pairs
from hw_bridge.protocol import config as bus_config, pdo
from hw_bridge.protocol.scaling import JointScaling
from hw_bridge.runtime import drive as bridge_drive
from hw_bridge.runtime.drive import Drive, state_of
from hw_bridge.runtime.safety import ArmingError
from hw_bridge.sim.drive import SimDrive, statusword as sim_statusword
from orchestrator.cosim import ComponentError


@pytest.fixture
def pair():
    yield from pairs()


def requests_since(sim: SimDrive, start: int) -> list[str]:
    return sim.sdo_requests[start:]


# ---------------------------------------------------------------- the statusword
def test_state_of_names_each_state_by_canopens_patterns_and_unknown_for_none():
    for state in State402.SW_MASK:
        word = sim_statusword(state) if state != "START" else 0
        expected = [s for s, (mask, value) in State402.SW_MASK.items() if word & mask == value][0]
        assert state_of(word) == expected
    for state in ("SWITCH ON DISABLED", "READY TO SWITCH ON", "OPERATION ENABLED", "FAULT", "QUICK STOP ACTIVE"):
        assert state_of(sim_statusword(state)) == state
    # bits 0..3 set and bit 6 set match no pattern (FAULT REACTION ACTIVE has bit 6 clear)
    unmatched = 0x004F
    assert not any(unmatched & mask == value for mask, value in State402.SW_MASK.values())
    assert state_of(unmatched) == "UNKNOWN"


# ---------------------------------------------------------------- configuration
def test_configuration_writes_each_object_in_order_with_its_exact_bytes(pair):
    p = pair()
    joints = JointScaling(p.config)
    for i, (drive, sim) in enumerate(zip(p.drives, p.sims)):
        start = len(sim.sdo_requests)
        cob_ids = drive.configure(joints)
        assert requests_since(sim, start)[:8] == [
            "upload 0x1000:0", "download 0x6060:0", "download 0x6076:0", "download 0x6072:0",
            "download 0x605A:0", "download 0x1019:0", "download 0x1017:0", "download 0x1016:1"]
        # the PDOs are mapped from the bridge's own dictionary: nothing more is read from the drive
        assert [r for r in requests_since(sim, start + 1) if not r.startswith("download")] == []
        assert od(sim, 0x6060) == struct.pack("<b", 10)
        assert od(sim, 0x6076) == struct.pack("<I", round(p.config.rated_torque[i] * 1000))
        assert od(sim, 0x6072) == struct.pack("<H", int(p.config.max_torque[i] / (p.config.rated_torque[i] * 100) * 1000))
        assert od(sim, 0x605A) == struct.pack("<h", 2)
        assert od(sim, 0x1019) == struct.pack("<B", 10)
        assert od(sim, 0x1017) == struct.pack("<H", 20)
        assert od(sim, 0x1016, 1) == struct.pack("<I", 127 << 16 | 100)
        # the PDOs: mapped, each COB-ID the layout's base plus the node id, and enabled
        assert [int.from_bytes(od(sim, 0x1600, s), "little") for s in range(3)] == [2, 0x60400010, 0x60710010]
        assert [int.from_bytes(od(sim, 0x1A00, s), "little") for s in range(3)] == [2, 0x60640020, 0x606C0020]
        assert [int.from_bytes(od(sim, 0x1A01, s), "little") for s in range(3)] == [2, 0x60410010, 0x60770010]
        assert od(sim, 0x1400, 1) == struct.pack("<I", 0x200 + sim.id)
        assert od(sim, 0x1800, 1) == struct.pack("<I", 0x180 + sim.id)
        assert od(sim, 0x1801, 1) == struct.pack("<I", 0x280 + sim.id)
        # every SYNC for the command and the motion, every 10th for the status, drives spread
        assert (od(sim, 0x1400, 2), od(sim, 0x1800, 2), od(sim, 0x1801, 2)) == (b"\x01", b"\x01", b"\x0a")
        assert od(sim, 0x1800, 6) == b"\x00" and od(sim, 0x1801, 6) == bytes([(1, 6)[i]])
        assert {layout.name: cob for layout, cob in cob_ids.items()} == {
            "RPDO1 controlword+torque": 0x200 + sim.id, "TPDO1 position+velocity": 0x180 + sim.id,
            "TPDO2 statusword+torque": 0x280 + sim.id}
        # the bridge collects those frames itself: canopen's network no longer dispatches them
        assert not set(cob_ids.values()) & set(p.bridge_network.subscribers)


def test_configuration_at_the_bounds_of_each_objects_range(pair):
    """The unsigned objects at values that a signed encoding could not hold: the SYNC
    overflow of 240 status cycles, a producer time of 40 s, a rated torque of 2.2e9 mN.m
    (the schema bounds it only below); a status TPDO every SYNC."""
    safety = bus_config.SafetyConfig(heartbeat_ms=40_000, heartbeat_timeout_ms=65_000)
    p = pair(node_ids=(5,), status_every=240, safety=safety, rated_torque=(2_200_000.0,), max_torque=(1e6,))
    p.drives[0].configure(JointScaling(p.config))
    sim = p.sims[0]
    assert od(sim, 0x6076) == struct.pack("<I", 2_200_000_000)
    assert od(sim, 0x1019) == struct.pack("<B", 240)
    assert od(sim, 0x1017) == struct.pack("<H", 40_000)
    assert od(sim, 0x1016, 1) == struct.pack("<I", 127 << 16 | 65_000)
    assert od(sim, 0x1801, 2) == bytes([240]) and od(sim, 0x1801, 6) == b"\x01"
    every = pair(node_ids=(5,), status_every=1)
    every.drives[0].configure(JointScaling(every.config))
    assert od(every.sims[0], 0x1019) == b"\x02"  # the counter runs 1..2 at least (pdo.sync_overflow)
    assert od(every.sims[0], 0x1801, 2) == b"\x01" and od(every.sims[0], 0x1801, 6) == b"\x00"


def test_a_cia402_device_type_with_additional_information_is_accepted_any_other_refused(pair):
    p = pair(node_ids=(3,))
    sim, drive = p.sims[0], p.drives[0]
    sim.store(pdo.DEVICE_TYPE, 0x00020192, 4)  # 402 with a servo drive's additional information
    drive.configure(JointScaling(p.config))
    for device_type in (0x00000191, 0x00010000, 0x00020193):
        sim.store(pdo.DEVICE_TYPE, device_type, 4)
        start = len(sim.sdo_requests)
        with pytest.raises(ComponentError, match=rf"node 3 has device type 0x{device_type:08X}, not a CiA 402 drive"):
            drive.configure(JointScaling(p.config))
        assert requests_since(sim, start) == ["upload 0x1000:0"]  # nothing written to a drive that is not one


def test_a_refused_pdo_mapping_names_the_drive_and_the_pdo(pair):
    p = pair(node_ids=(3,))

    def refuse_status_mapping(index, subindex, od, data):
        if index == 0x1A01 and subindex == 1:
            raise SdoAbortedError(OBJECT_DOES_NOT_EXIST)
    p.sims[0].node.add_write_callback(refuse_status_mapping)
    with pytest.raises(ComponentError, match=r"drive 3: writing TPDO2 statusword\+torque failed: .*0x06020000") as err:
        p.drives[0].configure(JointScaling(p.config))
    assert err.value.instance == "arm"


# ---------------------------------------------------------------- SDO failures
def test_sdo_failures_name_the_drive_the_object_and_the_bus(pair):
    p = pair(node_ids=(3,))
    drive = p.drives[0]
    channel = p.config.channel
    with pytest.raises(ComponentError, match=rf"^.*drive 3: SDO read 0x2001:0 on virtual:{channel} failed: .+"):
        drive.read(0x2001)
    with pytest.raises(ComponentError, match=r"drive 3: SDO write 0x2001:2 failed: .+"):
        drive.write(0x2001, 2, b"\x01")
    with pytest.raises(ArmingError, match=r"^drive 3: SDO read 0x2001:0 failed: .+"):
        drive.read_sdo(0x2001)
    with pytest.raises(ArmingError, match=r"^drive 3: SDO write 0x2001:5 failed: .+"):
        drive.write_sdo(0x2001, 5, b"\x01")
    assert drive.read(pdo.DEVICE_TYPE) == drive.read_sdo(pdo.DEVICE_TYPE) == struct.unpack(
        "<I", od(p.sims[0], pdo.DEVICE_TYPE))[0]
    # a bus that no longer sends: python-can's error, not canopen's, named the same way. Its
    # notifier stops first: closed under it, its thread's next read fails, and canopen raises
    # that at the teardown's disconnect, or not, by how soon the thread runs (a loaded
    # machine's teardown error in a mutation run's baseline)
    p.bridge_network.notifier.stop()
    p.bridge_network.bus.shutdown()
    for call, kind in ((lambda: drive.read_sdo(0x6041), ArmingError), (lambda: drive.write_sdo(0x6071, 0, b"\0\0"),
                                                                        ArmingError),
                       (lambda: drive.read(0x6041), ComponentError), (lambda: drive.write(0x6071, 0, b"\0\0"),
                                                                      ComponentError)):
        with pytest.raises(kind, match=r"drive 3: SDO (read 0x6041|write 0x6071):0 "):
            call()


def test_signed_reads_decode_twos_complement(pair):
    p = pair(node_ids=(3,))
    p.sims[0].store(pdo.TORQUE_ACTUAL, -5, 2, signed=True)
    assert p.drives[0].read(pdo.TORQUE_ACTUAL, signed=True) == -5
    assert p.drives[0].read(pdo.TORQUE_ACTUAL) == 0x10000 - 5
    assert p.drives[0].read_sdo(pdo.TORQUE_ACTUAL, signed=True) == -5
    assert p.drives[0].read_sdo(pdo.TORQUE_ACTUAL) == 0x10000 - 5
    assert p.drives[0].read_sdo(index=pdo.TORQUE_ACTUAL, sub=0, signed=True) == -5
    assert p.drives[0].read(index=pdo.TORQUE_ACTUAL, sub=0, signed=True) == -5
    for read in (p.drives[0].read_sdo, p.drives[0].read):
        with pytest.raises(TypeError):  # signedness is said by name, never a bare True
            read(pdo.TORQUE_ACTUAL, 0, True)


def test_reason_is_one_line_or_the_exceptions_type():
    assert bridge_drive._reason(RuntimeError("no SDO\n   response  received")) == "no SDO response received"
    assert bridge_drive._reason(TimeoutError()) == "TimeoutError"
    assert bridge_drive._reason(ValueError("   ")) == "ValueError"


# ---------------------------------------------------------------- arming
def test_watch_bridge_sets_the_consumer_and_refuses_a_read_back_that_differs(pair):
    p = pair(node_ids=(3,))
    sim, drive = p.sims[0], p.drives[0]
    start = len(sim.sdo_requests)
    drive.watch_bridge()
    assert requests_since(sim, start) == ["download 0x1016:1", "upload 0x1016:1"]
    assert od(sim, 0x1016, 1) == struct.pack("<I", 127 << 16 | 100)
    assert sim.consumer.producer == 127 and sim.consumer.timeout == pytest.approx(0.1)

    def stuck(index, subindex, od):  # a drive that keeps its old consumer setting
        if index == 0x1016 and subindex == 1:
            return struct.pack("<I", 0x00010064)
    sim.node.add_read_callback(stuck)
    with pytest.raises(ArmingError, match=r"^drive 3's heartbeat consumer reads back 0x00010064, not 0x007F0064 "
                                          r"\(node 127, 100 ms\)$"):
        drive.watch_bridge()


def test_check_reads_the_mode_and_state_then_zeroes_the_target_torque(pair):
    p = pair(node_ids=(3,))
    configured(p)
    sim, drive = p.sims[0], p.drives[0]
    assert state_of(drive.statusword) == "NOT READY TO SWITCH ON"  # nothing read yet: no state with voltage
    sim.store(pdo.TARGET_TORQUE, 321, 2, signed=True)  # left from an earlier run
    sim.target = 321
    start = len(sim.sdo_requests)
    before = time.perf_counter()
    assert drive.check() == "SWITCH ON DISABLED"
    assert requests_since(sim, start) == ["upload 0x6061:0", "upload 0x6041:0", "download 0x6071:0"]
    assert od(sim, pdo.TARGET_TORQUE) == b"\x00\x00" and sim.target == 0
    assert drive.statusword == sim_statusword("SWITCH ON DISABLED")
    assert before <= drive.monitored <= time.perf_counter()
    assert not drive.touched and not drive.enabled


@pytest.mark.parametrize("state", ["SWITCH ON DISABLED", "READY TO SWITCH ON", "SWITCHED ON",
                                   "OPERATION ENABLED", "QUICK STOP ACTIVE"])
def test_check_counts_a_drive_found_with_torque_as_touched(pair, state):
    p = pair(node_ids=(3,))
    configured(p)
    p.sims[0]._set_state(state)
    assert p.drives[0].check() == state
    assert p.drives[0].touched == (state in ("OPERATION ENABLED", "QUICK STOP ACTIVE"))


def test_check_refuses_a_drive_in_another_mode_or_in_fault(pair):
    p = pair(node_ids=(3,))
    configured(p)
    sim, drive = p.sims[0], p.drives[0]
    sim.store(pdo.MODES_DISPLAY, -1, 1, signed=True)  # a manufacturer-specific mode
    with pytest.raises(ArmingError, match=r"^drive 3 is in mode -1, not cyclic synchronous torque \(10\); "
                                          r"refusing to enable it$"):
        drive.check()
    sim.store(pdo.MODES_DISPLAY, 9, 1, signed=True)  # cyclic synchronous velocity
    with pytest.raises(ArmingError, match=r"is in mode 9, not cyclic"):
        drive.check()
    sim.store(pdo.MODES_DISPLAY, 10, 1, signed=True)
    sim.fault(0x2310)
    start = len(sim.sdo_requests)
    with pytest.raises(ArmingError, match=r"^drive 3 is in FAULT \(error code 0x2310\); clear the fault before arming$"):
        drive.check()
    assert requests_since(sim, start) == ["upload 0x6061:0", "upload 0x6041:0", "upload 0x603F:0"]
    sim._set_state("FAULT REACTION ACTIVE")
    with pytest.raises(ArmingError, match=r"is in FAULT \(error code 0x2310\)"):
        drive.check()
    assert not drive.touched and drive.monitored is None


def test_check_refuses_a_drive_whose_heartbeat_says_pre_operational(pair):
    p = pair(node_ids=(3,))
    joints = JointScaling(p.config)
    p.drives[0].configure(joints)
    p.heartbeat(p.sims[0], "PRE-OPERATIONAL")
    p.wait_for_heartbeat(p.drives[0], PRE_OPERATIONAL)
    assert not p.drives[0].operational
    start = len(p.sims[0].sdo_requests)
    with pytest.raises(ArmingError, match=r"^drive 3 reports NMT state PRE-OPERATIONAL, not operational$"):
        p.drives[0].check()
    assert requests_since(p.sims[0], start) == []


@pytest.mark.timing_sensitive
def test_check_takes_a_heartbeat_that_comes_late_within_one_consumer_time(pair):
    """The drive's last heartbeat is three consumer times old (this process stalled, say);
    a fresh one comes 20 ms later: the check goes on as soon as it is in, polling every
    millisecond. The bound is 20 ms plus 0.4 s for a loaded machine, well inside the
    consumer time the check waits at most (100 ms) plus that margin."""
    p = pair(node_ids=(3,))
    configured(p)
    sim, drive = p.sims[0], p.drives[0]
    sim.node.nmt.stop_heartbeat()
    time.sleep(0.03)  # a heartbeat already on its way is in
    drive.heartbeat = (time.perf_counter() - 0.3, OPERATIONAL)
    late = threading.Timer(0.02, lambda: p.device_network.send_message(0x703, bytes([OPERATIONAL])))
    start = time.perf_counter()
    late.start()
    assert drive.check() == "SWITCH ON DISABLED"
    assert 0.02 <= time.perf_counter() - start < 0.42
    late.join()


@pytest.mark.timing_sensitive
def test_a_stale_heartbeats_age_is_given_in_whole_milliseconds():
    """A heartbeat 1000 s old (a drive silent since long before the arming): its age when
    the check gives up, one consumer time later, to the millisecond: between 1000 s plus
    the 100 ms waited and that plus the time the check took, a ms either side for rounding."""
    drive = Drive(canopen.Network(), 0, bus(node_ids=(3,)), "arm")
    drive.heartbeat = (time.perf_counter() - 1000.0, OPERATIONAL)
    start = time.perf_counter()
    with pytest.raises(ArmingError, match=r"^drive 3 sends no heartbeat \(last (\d+) ms ago, timeout 100 ms\)$") as err:
        drive.check()
    took = time.perf_counter() - start
    age = int(str(err.value).split("last ")[1].split(" ms")[0])
    assert 1_000_100 - 1 <= age <= (1000.0 + took) * 1e3 + 1


def test_operational_is_the_last_heartbeats_state():
    """And the heartbeat gap: none after the first heartbeat, at most the time since it after more."""
    drive = Drive(canopen.Network(), 0, bus(node_ids=(3,)), "arm")
    assert not drive.operational and drive.heartbeat_gap == 0.0
    heartbeat = lambda state: drive.node.network.notify(0x703, bytes([state]), time.time())  # noqa: E731
    heartbeat(OPERATIONAL)
    assert drive.operational and drive.heartbeat[1] == OPERATIONAL and drive.heartbeat_gap == 0.0
    first = drive.heartbeat[0]
    for state, expected in ((PRE_OPERATIONAL, False), (0x04, False), (OPERATIONAL, True)):
        heartbeat(state)
        assert drive.operational is expected and drive.heartbeat[1] == state
    assert 0.0 < drive.heartbeat_gap <= drive.heartbeat[0] - first


def test_enable_walks_the_device_through_each_state_to_operation_enabled(pair):
    p = pair(node_ids=(3, 4))
    configured(p)
    for drive, sim in zip(p.drives, p.sims):
        drive.check()
        first = len(sim.history)
        drive.enable()
        states = [h["state"] for h in sim.history[first:] if "state" in h]
        assert states == ["READY TO SWITCH ON", "SWITCHED ON", "OPERATION ENABLED"]
        assert drive.enabled and drive.touched
        assert drive.statusword == sim_statusword("OPERATION ENABLED") and sim.state == "OPERATION ENABLED"
        assert requests_since(sim, 0)[-1] == "upload 0x6041:0"  # read back after the walk


def test_enable_refused_by_an_interlock_says_where_the_drive_stayed_and_counts_it_touched(pair):
    p = pair(node_ids=(3,))
    configured(p)
    sim, drive = p.sims[0], p.drives[0]
    drive.check()
    sim.refuse_enable = True
    with pytest.raises(ArmingError, match=r"^drive 3 did not reach OPERATION ENABLED from SWITCH ON DISABLED: "
                                          r".+ \(it is SWITCHED ON\)$"):
        drive.enable()
    assert drive.touched and not drive.enabled


def test_enable_of_a_drive_that_goes_silent_in_its_walk_raises_canopens_error(pair):
    """A timeout in the walk is canopen's SdoCommunicationError, not an ArmingError: the
    arming (``CanArm.arm``) names the step and rolls back; the drive counts as touched."""
    p = pair(node_ids=(3,))
    configured(p)
    sim, drive = p.sims[0], p.drives[0]
    drive.check()
    sim.sdo_silent_from = len(sim.sdo_requests) + 2  # the walk's first statusword read is answered, then none
    with pytest.raises(canopen.SdoCommunicationError, match="No SDO response received"):
        drive.enable()
    assert drive.touched and not drive.enabled


class UnknownStatusword:
    """The device answers each statusword read with one that matches no CiA 402 state
    (canopen's walk then has no transition: a ValueError); once `answered` reads have been
    answered, with an abort. Counts the reads."""

    def __init__(self, sim: SimDrive, answered: int | None = None):
        self.reads, self.answered = 0, answered
        sim.node.add_read_callback(self.answer)

    def answer(self, index, subindex, od):
        if index == pdo.STATUSWORD:
            self.reads += 1
            if self.answered is not None and self.reads > self.answered:
                raise SdoAbortedError(OBJECT_DOES_NOT_EXIST)
            return struct.pack("<H", 0x004F)


def test_enable_from_a_state_canopen_cannot_leave_says_where_the_drive_is_if_it_can_tell(pair):
    """First answered throughout: the message ends with the state read after the walk; then
    (another drive) every read of the walk is answered and the one after it aborted: the
    message ends with canopen's."""
    p = pair(node_ids=(3, 4))
    configured(p)
    for drive in p.drives:
        drive.check()
    walk = r"^drive {} did not reach OPERATION ENABLED from SWITCH ON DISABLED: Illegal state transition from UNKNOWN to None"
    answered = UnknownStatusword(p.sims[0])
    with pytest.raises(ArmingError, match=walk.format(3) + r" \(it is UNKNOWN\)$"):
        p.drives[0].enable()
    assert p.drives[0].touched and not p.drives[0].enabled
    UnknownStatusword(p.sims[1], answered=answered.reads - 1)  # the last read was the one after the walk
    with pytest.raises(ArmingError, match=walk.format(4) + "$"):
        p.drives[1].enable()
    assert p.drives[1].touched and not p.drives[1].enabled


# ---------------------------------------------------------------- disabling
def test_disable_voltage_and_consumer_off_by_sdo(pair):
    p = pair(node_ids=(3,))
    configured(p)
    sim, drive = p.sims[0], p.drives[0]
    drive.check()
    drive.enable()
    start = len(sim.sdo_requests)
    assert drive.disable_voltage() is None
    assert requests_since(sim, start) == ["download 0x6040:0"]
    assert sim.state == "SWITCH ON DISABLED" and od(sim, pdo.CONTROLWORD) == struct.pack("<H", 0x0000)
    assert not drive.enabled and not drive.touched
    assert drive.monitored is not None and sim.consumer.value == 127 << 16 | 100
    assert drive.consumer_off() is None
    assert requests_since(sim, start) == ["download 0x6040:0", "download 0x1016:1"]
    assert od(sim, 0x1016, 1) == b"\0\0\0\0" and sim.consumer.value == 0 and drive.monitored is None


def test_disable_voltage_and_consumer_off_failures_are_returned_on_one_line(pair):
    p = pair(node_ids=(3,))
    configured(p)
    sim, drive = p.sims[0], p.drives[0]
    drive.check()
    drive.enable()
    monitored = drive.monitored
    sim.sdo_silent_from = len(sim.sdo_requests) + 1
    reason = drive.disable_voltage()
    assert reason == "No SDO response received"
    assert not drive.enabled and not drive.touched and sim.state == "OPERATION ENABLED"
    assert drive.consumer_off() == "switching its heartbeat consumer off failed: No SDO response received"
    assert drive.monitored == monitored and sim.consumer.value == 127 << 16 | 100


@pytest.mark.timing_sensitive
def test_an_unanswered_sdo_request_times_out_after_the_sdo_timeout(pair):
    """canopen's client gives up after its response timeout (SDO_TIMEOUT, 0.3 s): the
    bound below is 0.3 s plus 0.5 s for a loaded machine."""
    p = pair(node_ids=(3,))
    p.sims[0].sdo_silent_from = len(p.sims[0].sdo_requests) + 1
    start = time.perf_counter()
    assert p.drives[0].disable_voltage() == "No SDO response received"
    assert 0.3 <= time.perf_counter() - start < 0.3 + 0.5  # the documented 0.3 s, not the constant itself
