"""One bus's cycle (hw_bridge/runtime/cycle.py) in one process, on a python-can virtual
channel: a device there answers each SYNC with the frames a test chooses, and records
every frame it hears. No drives, no physics, no real-time loop: an unpaced ``Pacer``
gives each cycle its deadline.

The references are independent of the code under test: struct's encoding of the SYNC
counter, the RPDO (controlword, per-mille) and the TPDOs (CiA 301 / 402 objects' types),
the order of the frames on the bus, and counts made here."""
from __future__ import annotations

import itertools
import struct
import threading
import time

import can
import pytest

from hw_bridge.protocol import config as bus_config, pdo
from hw_bridge.runtime.cycle import UNARMED_WAIT, BusCycle, Received
from hw_bridge.runtime.rt import Pacer

SENSOR = (0x1A0, 8)
HEARTBEAT = 0x700 + 127
_channels = itertools.count()


class Device(can.Listener):
    """The far side of the bus: records each frame with its perf_counter time, and
    answers each SYNC with ``answer(counter)``'s frames."""

    def __init__(self, channel: str):
        self.bus = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
        self.frames: list[tuple[float, can.Message]] = []
        self.answer = lambda counter: []
        self._cv = threading.Condition()
        self.notifier = can.Notifier(self.bus, [self], timeout=0.01)

    def on_message_received(self, msg):
        if msg.arbitration_id == 0x080:
            for cob, data in self.answer(msg.data[0]):
                self.bus.send(can.Message(arbitration_id=cob, data=data, is_extended_id=False))
        with self._cv:
            self.frames.append((time.perf_counter(), msg))
            self._cv.notify_all()

    def heard(self, count: int, bound: float = 5.0) -> list[tuple[int, bytes]]:
        """The first `count` frames heard, as (COB-ID, data), once they are in (a bound for a loaded machine)."""
        with self._cv:
            assert self._cv.wait_for(lambda: len(self.frames) >= count, bound), self.frames
            return [(m.arbitration_id, bytes(m.data)) for _, m in self.frames[:count]]

    def close(self):
        self.notifier.stop()
        self.bus.shutdown()


class FailingSends(can.BusABC):
    """The bridge's bus, whose sends of the COB-IDs in `failing` raise (the driver's error)."""

    def __init__(self, inner: can.BusABC):
        self.inner, self.failing, self.broken = inner, set(), False  # broken: shutting it down fails
        super().__init__(channel="failing")

    def send(self, msg, timeout=None):
        if msg.arbitration_id in self.failing:
            raise can.CanOperationError(f"no buffer for 0x{msg.arbitration_id:03X}")
        self.inner.send(msg, timeout)

    def _recv_internal(self, timeout):
        return self.inner.recv(timeout), False

    def shutdown(self):
        if self.broken:
            raise can.CanOperationError("the adapter is gone")
        self.inner.shutdown()
        super().shutdown()


def cob_ids(node: int) -> dict:
    return {pdo.COMMAND: 0x200 + node, pdo.MOTION: 0x180 + node, pdo.STATUS: 0x280 + node}


def motion(node: int, position: int, velocity: int) -> tuple[int, bytes]:
    return 0x180 + node, struct.pack("<ii", position, velocity)


def status(node: int, word: int, torque: int) -> tuple[int, bytes]:
    return 0x280 + node, struct.pack("<Hh", word, torque)


class Rig:
    def __init__(self, *, wait: float = 0.5, status_every: int = 10, heartbeat_ms: int = 20):
        channel = f"cycle-units-{next(_channels)}"
        self.config = bus_config.BusConfig("virtual", channel, (3, 4), (100.0, 100.0), (0.5, 0.5), (30.0, 20.0),
                                           status_every=status_every,
                                           safety=bus_config.SafetyConfig(heartbeat_ms=heartbeat_ms,
                                                                          heartbeat_timeout_ms=5 * heartbeat_ms))
        self.device = Device(channel)
        self.bus = FailingSends(can.Bus(interface="virtual", channel=channel, receive_own_messages=False))
        self.pacer = Pacer(period=1e-3, paced=False, unpaced_timeout=wait)
        self.cycle = BusCycle(self.config, self.pacer, SENSOR, self.bus)
        self.cycle.connect()
        for i, node in enumerate(self.config.node_ids):
            self.cycle.watch(i, cob_ids(node))

    def answer_everything(self, sensor: bytes = bytes(range(8))):
        """Each SYNC: both drives' motion, their status when due, and the force frame."""
        starts = [pdo.status_start(i, self.config.status_every) for i in range(2)]

        def answer(counter):
            frames = [motion(3, 1000 * counter, -counter), motion(4, -7, 2 ** 31 - 1)]
            frames += [status(node, 0x0237, -counter) for node, s in zip((3, 4), starts) if s in (0, counter)]
            return frames + [(SENSOR[0], sensor)]
        self.device.answer = answer

    def close(self):
        self.cycle.disconnect()
        self.device.close()


@pytest.fixture
def rig():
    made = []

    def make(**options) -> Rig:
        made.append(Rig(**options))
        return made[-1]
    yield make
    for r in made:
        r.close()


# ---------------------------------------------------------------- what a cycle sends
def test_a_run_cycle_sends_sync_then_each_rpdo_then_the_heartbeat_in_that_order(rig):
    r = rig()
    r.cycle.send(0, (0x000F, [123, -456]))
    assert r.device.heard(4) == [(0x080, b"\x01"), (0x203, struct.pack("<Hh", 0x000F, 123)),
                                 (0x204, struct.pack("<Hh", 0x000F, -456)), (HEARTBEAT, bytes([0x05]))]
    assert r.cycle.syncs_sent == 1 and r.cycle.failed_sends == 0
    assert r.cycle.sync_offsets == [0.0]  # the only bus: its SYNC is the cycle's first


def test_the_sync_counter_runs_from_one_to_the_overflow_and_is_one_before_the_run(rig):
    r = rig(status_every=4)
    for k in (-1, 0, 1, 2, 3, 4, 5, 7, 8):
        r.cycle.send(k, None)  # SYNC alone: nothing else goes out, nor the heartbeat
    counters = [data[0] for cob, data in r.device.heard(9)]
    assert counters == [1, 1, 2, 3, 4, 1, 2, 4, 1]
    assert {cob for cob, _ in r.device.heard(9)} == {0x080}
    assert r.cycle.syncs_sent == 9 and len(r.cycle.sync_offsets) == 8  # one per run cycle (k >= 0)


def test_the_heartbeat_goes_out_once_a_period_has_passed_since_the_last(rig):
    r = rig(heartbeat_ms=20)
    r.cycle.heartbeat_sent = time.perf_counter() + 60.0   # sent "later": no period has passed
    r.cycle.send(0, (0x000F, [0, 0]))
    r.cycle.heartbeat_sent = time.perf_counter() - 0.021  # a period and a millisecond ago
    before = time.perf_counter()
    r.cycle.send(1, (0x000F, [0, 0]))
    assert [cob for cob, _ in r.device.heard(7)] == [0x080, 0x203, 0x204, 0x080, 0x203, 0x204, HEARTBEAT]
    assert before <= r.cycle.heartbeat_sent <= time.perf_counter()


def test_a_failed_send_is_counted_the_first_kept_and_the_heartbeat_held_back(rig):
    r = rig()
    r.answer_everything()
    r.bus.failing = {0x203, 0x204}
    got = r.cycle.run(0, (0x000F, [1, 2]))
    assert got.send_error == "sending RPDO failed: no buffer for 0x203"
    assert r.cycle.failed_sends == 2 and got.sync == 1
    assert r.cycle.heartbeat_sent == -float("inf")
    r.bus.failing = set()
    got = r.cycle.run(1, (0x000F, [1, 2]))
    assert got.send_error is None and got.sync == 2
    # in order on the bus: a heartbeat of the failed cycle would come before the second SYNC
    assert [cob for cob, _ in r.device.heard(5)] == [0x080, 0x080, 0x203, 0x204, HEARTBEAT]


def test_a_run_cycle_whose_sync_failed_collects_at_once_and_says_so(rig):
    r = rig(wait=2.0)
    r.answer_everything()
    r.bus.failing = {0x080, 0x203, 0x204}
    start = time.perf_counter()
    got = r.cycle.run(0, (0x000F, [1, 2]))
    assert time.perf_counter() - start < 1.0  # not the 2 s an answered cycle may wait
    assert got.sync is None and got.send_error == "sending SYNC failed: no buffer for 0x080"
    assert r.cycle.failed_sends == 3 and r.cycle.syncs_sent == 0
    assert got.motion == [None, None] and r.cycle.missed_cycles == 1 and r.cycle.missed_run == 1


# ---------------------------------------------------------------- what a cycle collects
def test_a_cycle_collects_each_drives_motion_its_due_status_and_the_sensor(rig):
    r = rig(status_every=10)
    r.answer_everything(sensor=b"\x10\x20\x30\x40\x50\x60\x70\x80")
    for k in range(12):
        got = r.cycle.run(k, (0x000F, [0, 0]))
        counter = k % 10 + 1
        assert got.motion == [(1000 * counter, -counter), (-7, 2 ** 31 - 1)]
        assert got.status == [(0x0237, -counter) if counter == 1 else None, (0x0237, -counter) if counter == 6 else None]
        assert got.sensor == b"\x10\x20\x30\x40\x50\x60\x70\x80" and got.send_error is None and got.sync == k + 1
    assert r.cycle.missed_cycles == 0 and r.cycle.bad_frames == 0
    assert len(r.cycle.latency) == 12 and all(0 < t < 0.5 for t in r.cycle.latency)


@pytest.mark.timing_sensitive
def test_a_cycle_whose_frames_are_all_in_returns_then_not_at_its_deadline(rig):
    """The last frame wakes the waiting collect: a cycle answered at once takes
    milliseconds, not its 2 s wait (the bound, 1 s, is for a loaded machine)."""
    r = rig(wait=2.0)
    r.answer_everything()
    for k in range(3):
        start = time.perf_counter()
        got = r.cycle.run(k, (0x000F, [0, 0]))
        assert time.perf_counter() - start < 1.0 and got.motion[0] is not None


@pytest.mark.timing_sensitive
def test_a_last_frame_that_comes_late_still_wakes_the_waiting_collect(rig):
    """The frames but the force frame answer the SYNC at once; the force frame comes 0.1 s
    later, while collect waits (its wait 2 s): that last frame ends the wait, not the 2 s."""
    r = rig(wait=2.0)
    r.answer_everything()
    everything = r.device.answer

    def answer(counter):
        frames = everything(counter)
        sensor = [f for f in frames if f[0] == SENSOR[0]]
        threading.Timer(0.1, lambda: [r.device.bus.send(can.Message(arbitration_id=cob, data=data,
                                                                       is_extended_id=False))
                                      for cob, data in sensor]).start()
        return [f for f in frames if f[0] != SENSOR[0]]
    r.device.answer = answer
    start = time.perf_counter()
    got = r.cycle.run(0, (0x000F, [0, 0]))
    took = time.perf_counter() - start
    assert got.sensor is not None and 0.1 <= took < 1.0, took


@pytest.mark.timing_sensitive
def test_while_pumping_a_cycle_answered_at_once_neither_waits_its_deadline_nor_on_an_empty_queue(rig):
    """In the loop's own thread too: the last frame ends the cycle's wait (2 s here), and
    the send's drain of late frames reads only what is queued (a blocking read of the
    empty queue would cost each cycle its timeout)."""
    r = rig(wait=2.0)
    r.answer_everything()
    r.cycle.start_pumping()
    start = time.perf_counter()
    for k in range(3):
        assert r.cycle.run(k, (0x000F, [0, 0])).sensor is not None
    took = time.perf_counter() - start
    assert took < 1.0, took  # a few ms here; one wait of 2 s or a 1 s read would pass it


def test_with_a_status_every_cycle_each_drives_status_is_due_each_cycle(rig):
    r = rig(status_every=1, wait=0.03)
    r.answer_everything()
    for k in range(3):
        got = r.cycle.run(k, (0x000F, [0, 0]))
        assert got.status == [(0x0237, -(k % 2 + 1))] * 2  # the counter runs 1..2 (pdo.sync_overflow)
    assert r.cycle.missed_cycles == 0
    everything = r.device.answer
    r.device.answer = lambda counter: [f for f in everything(counter) if f[0] not in (0x283, 0x284)]
    for k in range(3, 6):
        r.cycle.run(k, (0x000F, [0, 0]))
    assert r.cycle.missed_cycles == 3  # a status due and missing misses the cycle


def test_a_status_is_awaited_only_in_its_drives_cycle_of_the_schedule(rig):
    r = rig(status_every=10, wait=0.03)
    r.answer_everything()
    everything = r.device.answer
    r.device.answer = lambda counter: [f for f in everything(counter) if f[0] not in (0x283, 0x284)]
    missed = []
    for k in range(10):
        before = r.cycle.missed_cycles
        r.cycle.run(k, (0x000F, [0, 0]))
        missed.append(r.cycle.missed_cycles - before)
    assert missed == [1, 0, 0, 0, 0, 1, 0, 0, 0, 0]  # counters 1 (drive 0's start) and 6 (drive 1's)


def test_a_missing_or_misshapen_frame_misses_the_cycle_and_runs_of_misses_are_counted(rig):
    r = rig(wait=0.03)
    silent = r.device.answer
    r.answer_everything()
    everything = r.device.answer
    short_motion = lambda counter: [(cob, data[:7]) if cob == 0x184 else (cob, data)  # noqa: E731
                                    for cob, data in everything(counter)]
    plan = [everything, short_motion, short_motion, everything, short_motion, silent, silent, everything]
    runs = []
    for k, answer in enumerate(plan):
        r.device.answer = answer
        got = r.cycle.run(k, (0x000F, [0, 0]))
        runs.append((r.cycle.missed_run, got.motion[1] is None))
    assert runs == [(0, False), (1, True), (2, True), (0, False), (1, True), (2, True), (3, True), (0, False)]
    assert r.cycle.missed_cycles == 5 and r.cycle.missed_run_max == 3
    assert r.cycle.bad_frames == 3
    assert len(r.cycle.latency) == 6  # a cycle that received nothing has no latency
    # before the run (k < 0): nothing is counted as missed, and it waits UNARMED_WAIT for its answers
    r.device.answer = silent
    got = r.cycle.run(-1, None)
    assert got.motion == [None, None] and r.cycle.missed_cycles == 5 and r.cycle.missed_run == 0


@pytest.mark.timing_sensitive
def test_an_unanswered_cycle_before_the_run_waits_its_50_ms_whatever_the_pacer_says(rig):
    """UNARMED_WAIT (50 ms) for initialization's cycles, not the unpaced pacer's 2 s; the
    bound is 50 ms plus 0.45 s for a loaded machine."""
    r = rig(wait=2.0)
    start = time.perf_counter()
    r.cycle.run(-1, None)
    assert UNARMED_WAIT == 0.05 and 0.05 <= time.perf_counter() - start < 0.5


def test_an_initialization_cycle_whose_sync_failed_still_waits_its_50_ms(rig):
    """Only a run cycle whose SYNC failed collects at once (nothing answers it, and unpaced
    a dead bus would idle each whole wait); initialization's cycles wait their 50 ms."""
    r = rig(wait=2.0)
    r.bus.failing = {0x080}
    start = time.perf_counter()
    got = r.cycle.run(-1, None)
    assert got.sync is None and 0.05 <= time.perf_counter() - start < 0.5
    start = time.perf_counter()
    assert r.cycle.run(0, None).sync is None and time.perf_counter() - start < 0.05


def test_a_cycle_collected_after_its_deadline_takes_nothing_while_pumping(rig):
    """Its answers were queued by then: they are late, as the core's cycle has them (a
    paced run's deadline is fixed by the cycle's start; the unpaced pacer's would be
    counted from the collect, so the pacer here says when it passed)."""
    r = rig(wait=0.01)
    r.cycle.start_pumping()
    r.answer_everything()
    r.cycle.send(0, (0x000F, [0, 0]))
    r.device.heard(4)
    time.sleep(0.05)  # the answers are queued
    passed = time.perf_counter() - 0.04
    r.pacer.cycle_deadline = lambda k, offset=0.0: passed
    got = r.cycle.collect(0)
    assert got.motion == [None, None] and got.sensor is None and r.cycle.missed_cycles == 1


def test_fresh_force_frames_complete_their_cycles_across_the_counters_wrap(rig):
    """A sensor 200 counts ahead of the SYNCs sent: its counter wraps past 255 at the 56th
    SYNC, and every frame after the wrap is still the cycle's own (mod 256, not another
    modulus, nor a division)."""
    r = rig(wait=0.05, status_every=1)
    heard = itertools.count(1)

    def answer(counter):
        n = next(heard)
        return [motion(3, n, 0), motion(4, -n, 0), status(3, 0x0237, 0), status(4, 0x0237, 0),
                (SENSOR[0], bytes([(n + 200) % 256]) + bytes(7))]
    r.device.answer = answer
    r.cycle.start_pumping()
    r.cycle.expect_counter(lambda data: data[0], 200)
    got = [r.cycle.run(k, (0x000F, [0, 0])) for k in range(70)]
    assert [g.motion[0][0] for g in got] == list(range(1, 71))
    assert r.cycle.missed_cycles == 0  # none waited for its deadline on a frame taken as old


@pytest.mark.timing_sensitive
def test_the_runs_first_cycle_waits_for_the_pacers_deadline_not_initializations(rig):
    """Answers 0.1 s after cycle 0's SYNC: past initialization's 50 ms, inside the pacer's
    0.5 s (a margin of 0.4 s for a loaded machine): they are the cycle's."""
    r = rig(wait=0.5)
    r.answer_everything()
    everything = r.device.answer

    def late(counter):
        time.sleep(0.1)
        return everything(counter)
    r.device.answer = late
    got = r.cycle.run(0, (0x000F, [0, 0]))
    assert got.motion[0] == (1000, -1) and r.cycle.missed_cycles == 0


def test_a_second_bus_knows_how_much_later_than_the_first_its_sync_left(rig):
    first, second = rig(), rig()
    second.cycle.pacer = first.cycle.pacer  # one run's clock for both buses
    for k in range(3):
        before = time.perf_counter()
        first.cycle.send(k, None)
        second.cycle.send(k, None)
        assert first.cycle.sync_offsets[k] == 0.0
        assert 0.0 < second.cycle.sync_offsets[k] <= time.perf_counter() - before


def test_the_loops_own_thread_receives_while_pumping_and_the_notifier_after(rig):
    r = rig()
    r.answer_everything()
    notifier = r.cycle.network.notifier
    r.cycle.stop_pumping()  # not pumping yet: canopen's notifier stays the one receiver
    assert r.cycle.network.notifier is notifier
    r.cycle.start_pumping()
    for k in range(5):
        got = r.cycle.run(k, (0x000F, [0, 0]))
        assert got.motion[0] == (1000 * (k + 1), -(k + 1)) and got.sensor is not None
    r.cycle.stop_pumping()
    r.cycle.stop_pumping()  # a second time: nothing to do
    got = r.cycle.run(5, (0x000F, [0, 0]))
    assert got.motion[0] == (6000, -6) and r.cycle.missed_cycles == 0


def test_after_pumping_canopens_notifier_delivers_frames_with_no_cycle_running(rig):
    """SDO and EMCY need canopen's notifier back once the cycle stops pumping: a frame the
    device sends then reaches its subscriber with no cycle collecting."""
    r = rig()
    heard = []
    r.cycle.network.subscribe(0x123, lambda cob, data, ts: heard.append(bytes(data)))
    r.cycle.start_pumping()
    r.cycle.stop_pumping()
    r.device.bus.send(can.Message(arbitration_id=0x123, data=b"\x01", is_extended_id=False))
    end = time.monotonic() + 2.0
    while not heard and time.monotonic() < end:
        time.sleep(0.005)
    assert heard == [b"\x01"]


@pytest.mark.timing_sensitive
def test_pumping_starts_within_the_notifiers_short_receive_cycle(rig):
    """The notifier's thread waits in a receive of its cycle (50 ms) before it sees the stop:
    the run's first cycle starts that soon, not after a whole second of stop's timeout."""
    r = rig()
    before = time.perf_counter()
    r.cycle.start_pumping()
    took = time.perf_counter() - before
    assert took < 0.5, took  # ~0.05 s here; a receive cycle of a second would take 1 s


def test_a_frame_that_came_after_the_deadline_is_dropped_with_its_cycle_while_pumping(rig):
    r = rig(wait=0.03)
    r.cycle.start_pumping()
    r.device.answer = lambda counter: [motion(3, counter, 0)] if counter == 1 else []
    r.cycle.run(0, (0x000F, [0, 0]))
    r.device.bus.send(can.Message(arbitration_id=0x183, data=struct.pack("<ii", 99, 0), is_extended_id=False))
    time.sleep(0.05)  # queued before the next cycle's SYNC
    r.device.answer = lambda counter: [motion(3, counter, 0)]
    got = r.cycle.run(1, (0x000F, [0, 0]))
    assert got.motion[0] == (2, 0)


def test_a_stray_frame_after_a_complete_cycle_is_dropped_too_while_pumping(rig):
    """The cycle before had every frame it awaited; a stray motion frame of drive 3 comes
    after it; the next cycle, drive 3 does not answer: it has no motion, not the stray's."""
    r = rig(wait=0.03)
    r.cycle.start_pumping()
    r.answer_everything()
    everything = r.device.answer
    assert r.cycle.run(0, (0x000F, [0, 0])).motion[0] == (1000, -1)
    r.device.bus.send(can.Message(arbitration_id=0x183, data=struct.pack("<ii", 99, 0), is_extended_id=False))
    time.sleep(0.05)  # queued before the next cycle's SYNC
    r.device.answer = lambda counter: [f for f in everything(counter) if f[0] != 0x183]
    got = r.cycle.run(1, (0x000F, [0, 0]))
    assert got.motion == [None, (-7, 2 ** 31 - 1)]


def _late_answers(r, late: int, alone: int):
    """The device's answers, each whole (motion, due status, force frame whose first byte
    is the number of SYNCs heard): the answer to SYNC `late` comes at the next SYNC, ahead
    of that SYNC's own; the answer to SYNC `alone` comes at the next SYNC, which is not
    answered itself."""
    starts = [pdo.status_start(i, r.config.status_every) for i in range(2)]
    heard, held = itertools.count(1), []

    def whole(n, counter):
        frames = [motion(3, n, 0), motion(4, -n, 0)]
        frames += [status(node, 0x0237, -n) for node, s in zip((3, 4), starts) if s in (0, counter)]
        return frames + [(SENSOR[0], bytes([n]) + bytes(7))]

    def answer(counter):
        n = next(heard)
        frames, held[:] = list(held), []
        if n in (late, alone):
            held.extend(whole(n, counter))
        elif n - 1 != alone:
            frames += whole(n, counter)
        return frames
    r.device.answer = answer


@pytest.mark.parametrize("pumping", [False, True])
def test_a_force_frame_of_an_earlier_cycle_does_not_complete_the_cycle_it_comes_in(rig, pumping):
    """With the force frame's counter expected (its first byte = the SYNCs sent), cycle 5
    gets cycle 4's late answer first and waits on for its own; cycle 8 gets cycle 7's
    alone: the old frame is its force frame, and the cycle has missed. Without it (no
    offset learnt), cycle 4's answer completes cycle 5 (issue 28's cascade)."""
    r = rig(wait=0.2, status_every=1)  # each answer has every status a cycle awaits
    if pumping:
        r.cycle.start_pumping()
    _late_answers(r, late=5, alone=8)
    r.cycle.expect_counter(lambda data: data[0], 0)
    got = [r.cycle.run(k, (0x000F, [0, 0])) for k in range(9)]
    assert [g.sensor[0] if g.sensor else None for g in got] == [1, 2, 3, 4, None, 6, 7, None, 8]
    assert got[5].motion == [(6, 0), (-6, 0)] and got[8].motion == [(8, 0), (-8, 0)]
    assert r.cycle.missed_cycles == 3 and r.cycle.missed_run == 2  # cycles 4 and 7 (nothing), 8 (none of its own)


def test_without_an_expected_counter_an_earlier_cycles_answer_completes_the_cycle(rig):
    r = rig(wait=0.2, status_every=1)  # each answer has every status a cycle awaits
    r.cycle.start_pumping()  # the notifier's thread would go on taking frames after the cycle is complete
    _late_answers(r, late=5, alone=8)
    r.cycle.expect_counter(lambda data: data[0], None)  # no offset learnt yet: any force frame is taken
    got = [r.cycle.run(k, (0x000F, [0, 0])) for k in range(6)]
    assert got[5].sensor[0] == 5 and got[5].motion == [(5, 0), (-5, 0)]
    assert r.cycle.missed_cycles == 1


# ---------------------------------------------------------------- the arming's heartbeat
@pytest.mark.timing_sensitive
def test_the_arming_heartbeat_beats_every_period_until_the_run_takes_it_over(rig):
    r = rig(heartbeat_ms=20)
    assert not r.cycle.beating and not r.cycle.beat()
    r.cycle.start_heartbeat()
    r.cycle.start_heartbeat()  # once running, a second start changes nothing
    assert r.cycle.beating
    # a daemon: a process whose arming was interrupted before the run still exits
    assert [t.daemon for t in threading.enumerate() if t.name == "bridge heartbeat (arming)"] == [True]
    time.sleep(0.2)
    beats = [t for t, m in r.device.frames if m.arbitration_id == HEARTBEAT]
    assert 5 <= len(beats) <= 11  # 10 in 0.2 s; one more or half as many on a loaded machine
    gaps = [b - a for a, b in zip(beats, beats[1:])]
    assert min(gaps) >= 0.015  # the period, less a frame's jitter here
    assert r.cycle.beat() and r.cycle.heartbeat_sent >= beats[-1]
    r.cycle.send(-1, None)  # initialization's SYNC does not take it over
    assert r.cycle.beating
    r.cycle.send(0, (0x000F, [0, 0]))
    assert not r.cycle.beating and not r.cycle.beat()
    time.sleep(0.02)  # the frames sent so far are in
    stopped = len([m for _, m in r.device.frames if m.arbitration_id == HEARTBEAT])
    time.sleep(0.06)
    assert len([m for _, m in r.device.frames if m.arbitration_id == HEARTBEAT]) == stopped


def test_a_beat_from_a_stopped_thread_or_that_fails_to_send_does_not_count(rig):
    r = rig(heartbeat_ms=1000)  # the thread's own beats come a second apart: only the calls here go out
    r.cycle.start_heartbeat()
    old = threading.Event()
    assert not r.cycle.beat(old)  # a thread of an earlier start
    r.bus.failing = {HEARTBEAT}
    sent = r.cycle.heartbeat_sent
    assert not r.cycle.beat()
    assert r.cycle.heartbeat_error == f"sending the heartbeat failed: no buffer for 0x{HEARTBEAT:03X}"
    assert r.cycle.heartbeat_sent == sent
    r.bus.failing = set()
    assert r.cycle.beat()
    # a beat is the bridge's heartbeat as the run's cycle sends it: one byte, NMT operational
    # (CiA 301's 0x05), on 0x700 + the bridge's node ID
    r.device.heard(1)
    time.sleep(0.02)  # the beat's frame is in
    heartbeats = [(m.arbitration_id, bytes(m.data)) for _, m in r.device.frames if m.arbitration_id == HEARTBEAT]
    assert heartbeats and set(heartbeats) == {(HEARTBEAT, b"\x05")}
    r.cycle.stop_heartbeat()
    r.cycle.stop_heartbeat()
    assert not r.cycle.beating and not r.cycle.beat()


# ---------------------------------------------------------------- disabling by PDO, disconnecting
def test_disable_by_pdo_sends_disable_voltage_and_zero_torque_then_a_sync(rig):
    r = rig()
    assert r.cycle.disable_by_pdo(1) is True
    assert r.device.heard(2) == [(0x204, struct.pack("<Hh", 0x0000, 0)), (0x080, b"\x01")]
    assert r.cycle.syncs_sent == 1
    r.bus.failing = {0x080}
    assert r.cycle.disable_by_pdo(0) is False and r.cycle.syncs_sent == 1
    r.bus.failing = {0x203}
    assert r.cycle.disable_by_pdo(0) is False and r.cycle.syncs_sent == 2


def test_disconnect_releases_the_bus_and_says_why_it_could_not(rig):
    r = rig()
    r.cycle.start_heartbeat()
    assert r.cycle.disconnect() is None and not r.cycle.beating
    with pytest.raises(can.CanOperationError):
        r.bus.inner.send(can.Message(arbitration_id=0x1, data=b""))


def test_a_broken_bus_that_cannot_be_shut_down_is_a_reason_not_an_exception(rig):
    r = rig()
    r.bus.broken = True
    assert r.cycle.disconnect() == "the adapter is gone"
    r.bus.broken = False


def test_without_a_bus_given_the_cycle_opens_its_configurations():
    config = bus_config.BusConfig("virtual", f"cycle-units-{next(_channels)}", (3,), (100.0,), (0.5,), (30.0,))
    device = Device(config.channel)
    cycle = BusCycle(config, Pacer(period=1e-3, paced=False), SENSOR)
    try:
        cycle.connect()
        cycle.send(-1, None)
        assert device.heard(1) == [(0x080, b"\x01")]
    finally:
        assert cycle.disconnect() is None
        device.close()


def test_received_defaults_to_no_sync_count():
    assert Received([None], [None], None, None).sync is None
