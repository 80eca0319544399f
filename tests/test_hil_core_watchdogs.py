"""The core's watchdogs in C (hw_bridge/core/watchdogs.c) against safety.py's in Python,
the independent reference: the same random cycle sequences drive both, and the torque
commands, the published forces (bit for bit) and the events (cycle, kind, detail, trip)
must be the same. Then the force decode against cantools on signals of every layout,
the spec's refusals, the event ring (order, parts, a full ring's drops, a consumer in
another thread), and the CPU time per cycle, measured from C.

The drives are small plain holders of what safety.Watchdogs reads of a Drive (id,
statusword, heartbeat, EMCY as canopen's own EmcyError objects): the core gets the
same state as its structs."""
import math
import os
import subprocess
import threading
from dataclasses import dataclass, field

import numpy as np
import pytest
from canopen.emcy import EmcyError
from hypothesis import given, settings, strategies as st

from hw_bridge import core
from orchestrator.cosim import native_library
from hw_bridge.core import bus as hcbus
from hw_bridge.core import watchdogs as cwd
from hw_bridge.protocol import config as bus_config
from hw_bridge.protocol.scaling import ForceScaling
from hw_bridge.runtime import safety
from hw_bridge.runtime.cycle import Received

pytestmark = pytest.mark.skipif(not core.available(), reason="libhilcore.so is not built (make fmus)")

H = 1e-3
NOW0 = 1000.0  # the perf_counter time of cycle 0 (any: both sides get the same)
SETTINGS = settings(max_examples=150, deadline=None)
LIMITS = (30.5, 20.0)
FULL_SCALE = 200.0  # hw_bridge/data/ft_sensor.dbc's
SENT_ERRNOS = (1, 5, 11, 19, 22, 100, 105)  # EPERM, EIO, EAGAIN, ENODEV, EINVAL, ENETDOWN, ENOBUFS


@dataclass
class DriveState:
    """What safety.Watchdogs reads of a drive."""
    id: int
    statusword: int = 0x0027
    heartbeat: tuple[float, int] | None = None
    emcy: list = field(default_factory=list)


def bus(bounds, signals=("Fx", "Fy"), counter="Counter", status="Status") -> bus_config.BusConfig:
    sensor = bus_config.SensorConfig(signals=signals, counter=counter, status=status)
    return bus_config.BusConfig(interface="virtual", channel="core", node_ids=(3, 4), gear_ratio=(100.0, 100.0),
                                rated_torque=(0.5, 0.5), max_torque=LIMITS, sensor=sensor,
                                safety=bus_config.SafetyConfig(**bounds))


# ---------------------------------------------------------------- random cycles
def torque(limit):
    up = math.nextafter(limit, math.inf)
    down = math.nextafter(limit, 0.0)
    edges = [limit, -limit, up, -up, down, -down, math.nan, math.inf, -math.inf, 0.0]
    return st.one_of(st.floats(-limit, limit), st.sampled_from(edges), st.floats(-2 * limit, 2 * limit))


VIOLATION = st.sampled_from([0.0, 0.5, math.nextafter(0.5, 1.0), math.nextafter(0.5, 0.0), 1.0, math.nan, -1.0])
STATUSWORD = st.sampled_from([0x0027] * 12 + [0x0008, 0x000F, 0x0237, 0x0040, 0x021F])
NMT_STATE = st.sampled_from([5, 5, 5, 0x7F, 0x04, 0x00, 0x50])
EMCY_CODE = st.sampled_from([0x0000, 0x2310, 0x3210, 0xFF01, 0x1000, 0x8611, 0x0001])
FORCE = st.one_of(st.floats(-150.0, 150.0), st.sampled_from([150.0, -150.0, math.nextafter(150.0, 200.0), 199.0,
                                                              -250.0, 0.0]))


def heartbeat_age(timeout_s):
    edges = [timeout_s, math.nextafter(timeout_s, 1.0), math.nextafter(timeout_s, 0.0), timeout_s + 1e-3,
             timeout_s - 1e-3, 0.0]
    return st.one_of(st.sampled_from(edges), st.floats(0.0, 3 * timeout_s))


@st.composite
def cycle(draw, nf, timeout_s):
    fresh = st.sampled_from([True] * 7 + [False])  # mostly: runs last, bad runs still reach the bounds
    return dict(
        on_time=draw(fresh),
        tau=[draw(torque(m)) for m in LIMITS],
        violation=draw(VIOLATION),
        motion=[draw(fresh) for _ in LIMITS],
        send_error=draw(st.none() | st.none() | st.tuples(st.integers(0, 2), st.sampled_from(SENT_ERRNOS))),
        statusword=[draw(STATUSWORD) for _ in LIMITS],
        heartbeat=[draw(st.one_of([st.tuples(st.floats(0.0, timeout_s / 2), st.just(5))] * 8 + [
            st.none(), st.tuples(heartbeat_age(timeout_s), NMT_STATE)])) for _ in LIMITS],
        emcy=draw(st.one_of([st.just([])] * 6 + [st.lists(st.tuples(st.integers(0, 1), EMCY_CODE,
                                                                     st.integers(0, 255)), max_size=3)])),
        sensor=draw(st.none() | st.tuples(st.lists(FORCE, min_size=nf, max_size=nf),
                                           st.sampled_from(["advance"] * 4 + ["stall", "stall", "jump", "count_on"]),
                                           st.integers(0, 255), st.sampled_from([0, 0, 0, 1, 2]))),
        sync_failed=not draw(fresh),
    )


BOUNDS = st.fixed_dictionaries({name: st.integers(1, 4) for name in (
    "tpdo_missing_cycles", "sensor_missing_cycles", "stall_cycles", "overrun_cycles")} | {
    "heartbeat_timeout_ms": st.sampled_from([50, 100, 250])})
SENSORS = st.sampled_from([dict(), dict(signals=("Fx", "Fy", "Fz")), dict(counter=""), dict(status=""),
                           dict(signals=("Fz",), counter="", status="")])


class Both:
    """safety.py's watchdogs and the core's, fed the same cycles."""

    def __init__(self, config):
        self.config, self.force = config, ForceScaling(config.sensor)
        self.sup = safety.Supervisor("arm", config.max_torque, config.safety.stop_cycles, H)
        self.py = safety.Watchdogs(self.sup, config, self.force)
        self.c = cwd.Watchdogs(config, self.force, H)
        self.drives = [DriveState(nid) for nid in config.node_ids]
        self.syncs, self.last_counter, self.offset = 0, 0, 17

    def step(self, k, c):
        tau_py = self.py.command(k, c["on_time"], c["tau"], c["violation"])
        tau_c = self.c.command(k, c["on_time"], c["tau"], c["violation"])
        assert tau_c == tau_py, f"cycle {k}: command"

        rx, stats = cwd.HcCycleRx(), cwd.HcBusStats()
        now = NOW0 + k * H
        sync = None
        if not c["sync_failed"]:
            self.syncs += 1
            sync = self.syncs
        rx.sync = -1 if sync is None else sync
        send_error = None
        if c["send_error"] is not None:
            what, errno = c["send_error"]
            rx.send_error, rx.send_error_what = -errno, what
            send_error = safety.send_failed(hcbus.SENT[what], os.strerror(errno))
        for i, d in enumerate(self.drives):
            rx.motion_ok[i] = c["motion"][i]
            d.statusword = c["statusword"][i]
            hb = c["heartbeat"][i]
            d.heartbeat = None if hb is None else (now - hb[0], hb[1])
            stats.drive_heartbeat_t[i] = -math.inf if hb is None else d.heartbeat[0]
            stats.drive_heartbeat_state[i] = 0 if hb is None else hb[1]
        for e, (i, code, register) in enumerate(c["emcy"]):
            self.drives[i].emcy.append(EmcyError(code, register, b"", now))
            rx.emcy_drive[e], rx.emcy_code[e], rx.emcy_register[e] = i, code, register
        rx.n_emcy = len(c["emcy"])
        frame = None
        if c["sensor"] is not None:
            force, how, jump, status = c["sensor"]
            counter = {"advance": (self.syncs + self.offset) % 256, "stall": self.last_counter, "jump": jump,
                       "count_on": (self.last_counter + 1) % 256}[how]
            self.last_counter = counter
            frame = self.force.encode(force, counter, status)
            rx.sensor_ok = 1
            rx.sensor[:len(frame)] = frame
        motion = [(0, 0) if m else None for m in c["motion"]]
        received = Received(motion, [None] * len(motion), frame, send_error, sync)
        f_py = self.py.received(k, received, self.drives, now)
        f_c = self.c.received(k, rx, [d.statusword for d in self.drives], stats, now)
        assert (f_c is None) == (f_py is None), f"cycle {k}: published {f_c} against {f_py}"
        if f_py is not None:
            assert np.array(f_c, dtype=float).tobytes() == np.asarray(f_py, dtype=float).tobytes(), f"cycle {k}"
        assert self.c.tripped == self.sup.stopping


def as_rows(events):
    return [(e.cycle, e.time, e.kind, e.detail, e.trip) for e in events]


@SETTINGS
@given(bounds=BOUNDS, sensor=SENSORS, data=st.data())
def test_the_core_watchdogs_do_what_safety_py_does_cycle_by_cycle(bounds, sensor, data):
    config = bus(bounds, **sensor)
    both = Both(config)
    cycles = data.draw(st.lists(cycle(len(config.sensor.signals), bounds["heartbeat_timeout_ms"] * 1e-3),
                                min_size=1, max_size=40))
    for k, c in enumerate(cycles):
        both.step(k, c)
    assert as_rows(both.c.drain()) == as_rows(both.sup.events)
    assert both.c.dropped == 0


@SETTINGS
@given(data=st.data(), bounds=BOUNDS)
def test_a_healthy_bus_with_a_stalling_and_jumping_sensor_matches_over_long_runs(data, bounds):
    """Every fault but the sensor's off, so the run lasts: the counter's stall, late and
    resume logic over many cycles (and over the 256 wrap)."""
    config = bus(bounds)
    both = Both(config)
    both.offset = data.draw(st.integers(0, 255))
    hows = data.draw(st.lists(st.sampled_from(["advance"] * 6 + ["stall", "jump", "count_on", "missing"]),
                              min_size=200, max_size=300))
    for k, how in enumerate(hows):
        c = dict(on_time=True, tau=[1.0, -1.0], violation=0.0, motion=[True, True], send_error=None,
                 statusword=[0x0027, 0x0027], heartbeat=[(0.0, 5), (0.0, 5)], emcy=[],
                 sensor=None if how == "missing" else ([1.0, -2.0], how, data.draw(st.integers(0, 255)), 0),
                 sync_failed=data.draw(st.sampled_from([False] * 9 + [True])))
        both.step(k, c)
    assert as_rows(both.c.drain()) == as_rows(both.sup.events)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_a_non_finite_torque_is_rejected_as_safety_py_rejects_it(bad):
    """A healthy first cycle but for one joint's torque (the random cycles reach a NaN
    only now and then before something else has tripped): the same trip, for that joint."""
    for joint in range(2):
        both = Both(bus({}))
        tau = [1.0, -1.0]
        tau[joint] = bad
        both.step(0, dict(on_time=True, tau=tau, violation=0.0, motion=[True, True], send_error=None,
                          statusword=[0x0027, 0x0027], heartbeat=[(0.0, 5), (0.0, 5)], emcy=[],
                          sensor=([1.0, -2.0], "advance", 0, 0), sync_failed=False))
        rows = as_rows(both.c.drain())
        assert rows == as_rows(both.sup.events)
        assert [r for r in rows if r[4]] == [(0, 0.0, safety.TORQUE_REJECTED,
                                              safety.torque_rejected(joint, bad, LIMITS[joint]), True)]


def test_a_cycle_with_more_emcy_than_the_core_keeps_trips():
    """Its codes beyond HC_MAX_EMCY are not kept, so any of them may be a fault."""
    wd = cwd.Watchdogs(bus({}), ForceScaling(bus({}).sensor), H)
    rx, stats = cwd.HcCycleRx(), cwd.HcBusStats()
    rx.motion_ok[0] = rx.motion_ok[1] = 1
    stats.drive_heartbeat_state[0] = stats.drive_heartbeat_state[1] = 5
    rx.n_emcy = cwd.MAX_EMCY + 1  # the kept ones: code 0, no error
    wd.received(0, rx, [0x27, 0x27], stats, 0.0)
    events = [e for e in wd.drain() if e.kind == safety.EMCY]
    assert wd.tripped and len(events) == 1 and events[0].trip
    assert events[0].detail == safety.emcy_overflow(cwd.MAX_EMCY + 1, cwd.MAX_EMCY)


def test_a_cycle_with_exactly_the_emcy_the_core_keeps_trips_on_their_codes_alone():
    """HC_MAX_EMCY frames are all kept: error resets (code 0) among them trip nothing, as
    in safety.py; one error code among them trips once, for its drive."""
    config = bus({})
    for codes, trips in ([0] * cwd.MAX_EMCY, []), ([0] * (cwd.MAX_EMCY - 1) + [0x2310], [safety.emcy(4, EmcyError(
            0x2310, 0x05, b"", 0.0))]):
        wd = cwd.Watchdogs(config, ForceScaling(config.sensor), H)
        rx, stats = cwd.HcCycleRx(), cwd.HcBusStats()
        rx.motion_ok[0] = rx.motion_ok[1] = 1
        stats.drive_heartbeat_state[0] = stats.drive_heartbeat_state[1] = 5
        for e, code in enumerate(codes):
            rx.emcy_drive[e], rx.emcy_code[e], rx.emcy_register[e] = 1, code, 0x05
        rx.n_emcy = len(codes)
        wd.received(0, rx, [0x27, 0x27], stats, 0.0)
        assert [e.detail for e in wd.drain() if e.kind == safety.EMCY] == trips
        assert wd.tripped == bool(trips)


# ---------------------------------------------------------------- the force decode
ODD_DBC = """VERSION ""
BU_: S B
BO_ 401 ODD: 8 S
 SG_ A : 3|11@1- (0.5,-3) [-1000|1000] "N" B
 SG_ B : 14|13@1+ (0.25,100) [0|3000] "N" B
 SG_ C : 27|36@1- (1e-06,0.125) [-1|1] "N" B
 SG_ F : 63|1@1+ (1,0) [0|1] "" B
BO_ 402 WIDE: 8 S
 SG_ D : 0|64@1+ (1,0) [0|1] "" B
BO_ 403 WIDES: 8 S
 SG_ E : 0|64@1- (3.5,0) [0|1] "" B
BO_ 404 BIG: 8 S
 SG_ H : 0|8@1+ (1,0) [0|1] "" B
 SG_ G : 15|8@0- (1,0) [0|1] "" B
"""


@pytest.fixture(scope="module")
def odd_dbc(tmp_path_factory):
    path = tmp_path_factory.mktemp("dbc") / "odd.dbc"
    path.write_text(ODD_DBC)
    return path


def decoder(dbc, frame, signals):
    """Core watchdogs whose every frame is plausible and published: the decode alone."""
    sensor = bus_config.SensorConfig(dbc=dbc, frame=frame, signals=signals, counter="", status="", max_force=math.inf)
    config = bus_config.BusConfig(interface="virtual", channel="core", node_ids=(3,), gear_ratio=(1.0,),
                                  rated_torque=(1.0,), max_torque=(1.0,), sensor=sensor)
    force = ForceScaling(sensor)
    return force, cwd.Watchdogs(config, force, H)


@pytest.mark.parametrize("frame,signals", [("ODD", ("A", "B", "C")), ("ODD", ("F",)), ("WIDE", ("D",)),
                                           ("WIDES", ("E",)), ("FT_FORCE", ("Fx", "Fy", "Fz"))])
def test_the_core_decodes_each_signal_as_cantools_does_bit_for_bit(odd_dbc, frame, signals):
    """Signed and unsigned, odd start bits and lengths, 1 to 64 bits, scale and offset,
    and the sensor's own DBC."""
    force, wd = decoder(odd_dbc if frame != "FT_FORCE" else bus_config.SensorConfig().dbc, frame, signals)
    rng = np.random.default_rng(28)
    rx, stats = cwd.HcCycleRx(), cwd.HcBusStats()
    rx.motion_ok[0], rx.sensor_ok, stats.drive_heartbeat_state[0] = 1, 1, 5
    frames = [bytes(8), bytes([0xFF] * 8), bytes([0x80] + [0] * 7), bytes([0] * 7 + [0x80])]
    frames += [rng.integers(0, 256, 8, dtype=np.uint8).tobytes() for _ in range(2000)]
    for k, data in enumerate(frames):
        rx.sensor[:] = data
        got = wd.received(k, rx, [0x27], stats, 0.0)
        want = force.decode(data)[0]
        assert np.array(got).tobytes() == want.tobytes(), f"frame {data.hex()}"


def test_a_big_endian_signal_is_refused_by_name(odd_dbc):
    with pytest.raises(cwd.WatchdogSpecError, match="signal G of frame BIG is big-endian"):
        decoder(odd_dbc, "BIG", ("H", "G"))


@pytest.mark.parametrize("start,length", [(0, 0), (-1, 8), (57, 8), (0, 65)])
def test_the_core_refuses_a_spec_whose_signal_leaves_the_frame(start, length):
    """The core reads 8 bytes: a spec built past watchdogs.py's checks gets no watchdogs."""
    config = bus({})
    good = cwd.spec(config, ForceScaling(config.sensor))
    lib = cwd._prototypes(core.library())
    handle = lib.hc_wd_new(good)
    assert handle
    lib.hc_wd_free(handle)
    for field_ in ("force", "counter", "status"):
        bad = cwd.spec(config, ForceScaling(config.sensor))
        signal = bad.force[1] if field_ == "force" else getattr(bad, field_)
        signal.start_bit, signal.length = start, length
        assert not lib.hc_wd_new(bad), field_


# ---------------------------------------------------------------- the ring
def never_heard():
    """Core watchdogs on a bus whose two drives were never heard: each cycle two trips,
    (cycle, drive 3) then (cycle, drive 4), and nothing else."""
    config = bus({}, counter="")
    wd = cwd.Watchdogs(config, ForceScaling(config.sensor), H)
    rx, stats = cwd.HcCycleRx(), cwd.HcBusStats()
    rx.motion_ok[0] = rx.motion_ok[1] = rx.sensor_ok = 1
    rx.sensor[:] = ForceScaling(config.sensor).encode([1.0, 2.0], 0)
    stats.drive_heartbeat_t[0] = stats.drive_heartbeat_t[1] = -math.inf

    def cycle(k):
        assert wd.received(k, rx, [0x27, 0x27], stats, 0.0) is not None
    return wd, cycle


def expected(k):
    return [(k, safety.heartbeat_lost(nid, None, 100)) for nid in (3, 4)]


def test_the_ring_keeps_the_order_across_its_wrap_when_drained_in_parts():
    wd, cycle = never_heard()
    rng = np.random.default_rng(4)
    want, got, k = [], [], 0
    while k < 3 * cwd.RING_EVENTS:  # wraps the ring three times
        for _ in range(rng.integers(1, 700)):
            cycle(k)
            want += expected(k)
            k += 1
        while len(got) < len(want):
            got += [(e.cycle, e.detail) for e in wd.drain(int(rng.integers(1, 900)))]
    assert got == want and wd.dropped == 0
    assert wd.drain() == []


def test_a_full_ring_counts_what_it_drops_and_never_overwrites():
    wd, cycle = never_heard()
    cycles = cwd.RING_EVENTS  # twice the ring's events
    for k in range(cycles):
        cycle(k)
    assert wd.dropped == 2 * cycles - cwd.RING_EVENTS
    first = wd.drain(1000)
    rest = wd.drain()
    kept = [(e.cycle, e.detail) for e in first + rest]
    assert kept == [row for k in range(cwd.RING_EVENTS // 2) for row in expected(k)]  # the oldest, intact
    cycle(cycles)  # room again
    assert [(e.cycle, e.detail) for e in wd.drain()] == expected(cycles)
    assert wd.dropped == 2 * cycles - cwd.RING_EVENTS


def test_a_consumer_in_another_thread_gets_every_event_in_order_or_its_drop_counted():
    """ctypes lets go of the interpreter lock in each call, so producer and consumer run
    at once: what is drained is in the producer's order, and drained + dropped = made."""
    wd, cycle = never_heard()
    cycles, got, done = 20_000, [], threading.Event()

    def consume():
        while not done.is_set():
            got.extend((e.cycle, e.detail) for e in wd.drain(257))
        got.extend((e.cycle, e.detail) for e in wd.drain())

    consumer = threading.Thread(target=consume)
    consumer.start()
    for k in range(cycles):
        cycle(k)
    done.set()
    consumer.join()
    assert len(got) + wd.dropped == 2 * cycles
    order = [(k, detail) for k, detail in got]
    assert order == sorted(order, key=lambda row: (row[0], row[1]))
    assert len(set(order)) == len(order)


# ---------------------------------------------------------------- CPU time per cycle
BENCH = os.path.join(os.path.dirname(__file__), "c", "hilcore_wd_bench.c")


def test_the_core_watchdogs_cost_microseconds_per_two_drive_cycle(tmp_path):
    """hc_wd_command + hc_wd_received for 2 drives on the thread's CPU clock, from C.
    Measured here (2 busy shared cores, 20,000 cycles, 3 runs): each cycle timed alone
    p50 1.2-1.6 us and p99 1.6-1.8 us, of which the clock's two reads take 1.3-1.4 us
    (a system call on this machine); timed as a whole, 0.19-0.23 us a cycle. Bounds with
    a margin of 5: p99 10 us, the mean 1 us; both far inside the issue's 50 us per
    arm-cycle for the whole core."""
    lib = native_library(core.LIBRARY)
    exe = tmp_path / "bench"
    subprocess.run(["cc", "-std=c11", "-D_GNU_SOURCE", "-O2", "-Wall", "-Wextra", "-Werror",
                    f"-I{os.path.dirname(cwd.__file__)}", "-o", str(exe), BENCH, str(lib), "-lm",
                    f"-Wl,-rpath,{lib.parent}"], check=True)
    out = subprocess.run([str(exe), "20000"], check=True, capture_output=True, text=True).stdout
    print(out)
    figures = {key: float(value) for key, value in (item.split("=") for item in out.split())}
    assert figures["cycles"] == 20000 and figures["tripped"] == 0
    assert 0 < figures["p50_us"] <= figures["p99_us"] < 10.0
    assert 0 < figures["mean_us"] < 1.0
