"""The HIL core's transports and bus cycle (hw_bridge/core: transport.c, buscycle.c,
bus.py) against real parts: python-can's udp_multicast in a private network namespace
(a subprocess, as the e2e tests), a python-can peer in its own process that answers
each SYNC as the simulated drives and force sensor do, and pdo.COMMAND's codec for the
RPDO bytes. SocketCAN has no bus here (neither vcan nor AF_CAN): its frame conversion is
checked against struct can_frame as linux/can.h lays it out, and its open error."""
from __future__ import annotations

import ctypes
import dataclasses
import errno
import json
import math
import struct
import subprocess
import sys
from pathlib import Path

import pytest

from hil_support import private_network  # noqa: F401 (a fixture)
from hw_bridge import netns
from hw_bridge.core import available
from hw_bridge.files import drive_dictionary
from hw_bridge.protocol import pdo

pytestmark = pytest.mark.skipif(not available(), reason="libhilcore.so is not built (make fmus)")

ROOT = Path(__file__).resolve().parent.parent
NODES, SENSOR, STATUS_EVERY = (3, 5), (0x1F0, 6), 4
CYCLES, WAIT = 40, 0.05        # run cycles; each cycle's deadline after its SYNC, s (nothing missed but on purpose)
WRONG_AT, LATE_AT, EMCY_AT, FOREIGN_AT = 7, 12, 15, 18  # the peer's SYNC number of each deviation
MUTE = (1, *range(25, 31))     # SYNCs the peer does not answer: those cycles wait for their deadline
PAST_AT = 33                   # the cycle collected only after its deadline
MUTE_WAIT = 0.01
LATE_DELAY = 0.08              # s the late force frame comes after its SYNC, past WAIT
HEARTBEAT_EVERY, HEARTBEAT_SKIP = 3, 21  # the peer's drive heartbeats: every 3rd SYNC, none at the 21st

PEER = r"""
import json, struct, sys, time
import can
cfg = json.loads(sys.argv[1])
bus = can.Bus(interface="udp_multicast", channel=cfg["group"], port=cfg["port"], receive_own_messages=False)
nodes = cfg["nodes"]
bridge_ids = {0x080, 0x700 + cfg["master"]} | {0x200 + n for n in nodes}
seen, beats, n_sync, foreign_echo = [], [], 0, False
print("ready", flush=True)
def send(cob, data):
    bus.send(can.Message(arbitration_id=cob, data=data, is_extended_id=False))
while True:
    msg = bus.recv(cfg["idle"])
    if msg is None:
        break
    if msg.arbitration_id not in bridge_ids:
        continue  # the peer's own frames, echoed
    if foreign_echo and (msg.arbitration_id, bytes(msg.data)) == (0x200 + nodes[0], bytes(4)):
        foreign_echo = False  # the echo of the one frame the peer sent with a bridge's id
        continue
    seen.append([time.perf_counter(), msg.arbitration_id, msg.data.hex()])
    if msg.arbitration_id != 0x080:
        continue
    n_sync += 1
    if n_sync in cfg["mute"]:  # the drives and the sensor do not answer this SYNC
        continue
    for i, n in enumerate(nodes):
        motion = struct.pack("<ii", n_sync * 1000 + i, -n_sync - 7 * i)
        send(0x180 + n, motion[:7] if (n_sync, i) == (cfg["wrong_at"], 1) else motion)
        if cfg["status_every_sync"] or cfg["status_start"][i] in (0, msg.data[0]):  # as a drive: only when due
            send(0x280 + n, struct.pack("<Hh", (n_sync * 16 + i) & 0xFFFF, -n_sync - i))
    if n_sync == cfg["emcy_at"]:
        send(0x080 + nodes[1], struct.pack("<HB5s", 0x2310, 0x02, bytes(5)))
    if n_sync == cfg["foreign_at"]:
        send(0x200 + nodes[0], bytes(4))  # a frame with the bridge's own id: its echo to it
        foreign_echo = True
    if n_sync % cfg["beat_every"] == 0 and n_sync != cfg["beat_skip"]:
        for i, (n, state) in enumerate(zip(nodes, (0x05, 0xFF))):  # 0xFF: toggle bit + pre-operational
            beats.append([i, time.perf_counter()])  # before: loopback delivers within the send
            send(0x700 + n, bytes([state]))
    if n_sync == cfg["late_at"]:
        time.sleep(cfg["late_delay"])
        send(cfg["sensor"][0], b"\xee" * cfg["sensor"][1])
    else:
        send(cfg["sensor"][0], n_sync.to_bytes(4, "little") + bytes(cfg["sensor"][1] - 4))
print(json.dumps({"seen": seen, "beats": beats}))
"""

# the driver's start, in the namespace: the peer started and ready, the bus's configuration and COB-IDs
SETUP = r"""
import ctypes, errno, json, socket, subprocess, sys, time
from hw_bridge.core import bus as hcbus
from hw_bridge.protocol import pdo
from hw_bridge.protocol.config import BusConfig
from hw_bridge.protocol.transport import UDP_RECEIVE_BUFFER
cfg = json.loads(sys.argv[1])
peer = subprocess.Popen([sys.executable, "-c", cfg["peer"], json.dumps(cfg)], stdout=subprocess.PIPE, text=True)
assert peer.stdout.readline() == "ready\n"
config = BusConfig(interface="udp_multicast", channel=f"{cfg['group']}:{cfg['port']}", node_ids=tuple(cfg["nodes"]),
                   gear_ratio=(1.0, 1.0), rated_torque=(1.0, 1.0), max_torque=(1.0, 1.0), status_every=cfg["status_every"])
cob_ids = [{layout: layout.cob_base + n for layout in pdo.COMPACT} for n in config.node_ids]
"""

CYCLE = SETUP + r"""
bus = hcbus.CoreBus(hcbus.layout(config, tuple(cfg["sensor"]), cob_ids), hcbus.open_udp(cfg["group"], cfg["port"], UDP_RECEIVE_BUFFER))
lib = hcbus.core()
def as_dict(s):
    return {f: (list(v) if hasattr(v, "__len__") else v) for f in [g for g, _ in s._fields_] for v in [getattr(s, f)]}
def cycle(k, wait, pause=0.0):
    bus.send(k, (cfg["controlword"][k], cfg["permille"][k]) if k >= 0 else None)
    deadline = lib.hc_now() + wait
    time.sleep(pause)
    got = bus.collect(deadline)
    returned = lib.hc_now()
    rx = as_dict(got)
    rx["returned"], rx["deadline"] = returned, deadline
    return rx
rxs = []
for k in range(cfg["cycles"]):
    if k + 1 == cfg["past_at"]:  # collected after its deadline: the answers queued by then are late
        rxs.append(cycle(k, 0.001, pause=0.03))
    else:
        rxs.append(cycle(k, cfg["mute_wait"] if k + 1 in cfg["mute"] else cfg["wait"]))
    if k + 1 == cfg["late_at"]:
        time.sleep(2 * cfg["late_delay"])  # the late frame is queued before the next SYNC
run_stats = as_dict(bus.stats())
peer_log = json.loads(peer.communicate(timeout=60)[0].splitlines()[-1])
# a dead route: every send fails; the reference errno is a plain socket's for the same send
subprocess.run(["ip", "route", "del", "224.0.0.0/4", "dev", "lo"], check=True)
with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as plain:
    try:
        plain.sendto(b"x", (cfg["group"], cfg["port"]))
        reference = 0
    except OSError as e:
        reference = e.errno
t0 = lib.hc_now()
dead = [cycle(cfg["cycles"] + j, 0.5) for j in range(3)]
dead_stats = as_dict(bus.stats())
initializing = cycle(-1, 0.05)  # before the run (SYNC alone): it waits its deadline even with its SYNC failed
initializing_stats = as_dict(bus.stats())
bus.close()
print(json.dumps({"rx": rxs, "stats": run_stats, "peer": peer_log, "dead": dead, "dead_stats": dead_stats,
                  "reference_errno": reference, "t_dead": t0, "initializing": initializing,
                  "initializing_stats": initializing_stats}))
"""


def _in_namespace(script: str, arg: dict, timeout: float = 300) -> dict:
    proc = subprocess.run(netns.command([sys.executable, "-c", script, json.dumps(arg)]), cwd=ROOT,
                          capture_output=True, text=True, timeout=timeout)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-3000:]
    return json.loads(proc.stdout.splitlines()[-1])


def _commands(n: int) -> tuple[list[int], list[list[int]]]:
    """Controlwords over the whole u16 range and per-mille torques of both signs, both ends included."""
    return ([(k * 4099) & 0xFFFF for k in range(n)],
            [[(k * 137) % 2001 - 1000, 1000 - (k * 311) % 2001] for k in range(n)])


@pytest.fixture(scope="module")
def run(private_network):  # noqa: F811 (the fixture)
    controlword, permille = _commands(CYCLES + 3)
    arg = dict(group="239.74.163.9", port=43131, nodes=list(NODES), master=127, sensor=list(SENSOR),
               status_every=STATUS_EVERY, cycles=CYCLES, wait=WAIT, mute=list(MUTE), mute_wait=MUTE_WAIT, past_at=PAST_AT,
               wrong_at=WRONG_AT, late_at=LATE_AT, late_delay=LATE_DELAY, emcy_at=EMCY_AT, foreign_at=FOREIGN_AT,
               beat_every=HEARTBEAT_EVERY, beat_skip=HEARTBEAT_SKIP, idle=1.0, peer=PEER, status_every_sync=True,
               controlword=controlword, permille=permille)
    return _in_namespace(CYCLE, arg)


def _bridge_frames(run, cob_id):
    return [(t, bytes.fromhex(d)) for t, i, d in run["peer"]["seen"] if i == cob_id]


def test_sync_counter_runs_1_to_the_overflow_over_more_than_one_overflow(run):
    overflow = pdo.sync_overflow(STATUS_EVERY)
    assert CYCLES > 2 * overflow
    assert [d for _, d in _bridge_frames(run, 0x080)] == [bytes([k % overflow + 1]) for k in range(CYCLES)]
    assert [rx["sync"] for rx in run["rx"]] == list(range(1, CYCLES + 1))
    assert run["stats"]["syncs_sent"] == CYCLES


def test_rpdos_carry_pdo_command_codec_bytes(run):
    codec = pdo.COMMAND.codec(drive_dictionary())
    controlword, permille = _commands(CYCLES)
    for i, node in enumerate(NODES):
        sent = [d for _, d in _bridge_frames(run, 0x200 + node)]
        assert sent == [codec.pack(controlword[k], permille[k][i]) for k in range(CYCLES)]
    assert {-1000, 1000} <= {p for pair in permille for p in pair}


def test_motion_and_due_status_are_the_current_cycles_and_status_only_when_due(run):
    for k, rx in enumerate(run["rx"]):
        n_sync, counter = k + 1, k % pdo.sync_overflow(STATUS_EVERY) + 1
        if n_sync in (*MUTE, PAST_AT):
            continue
        for i in range(len(NODES)):
            due = pdo.status_start(i, STATUS_EVERY) in (0, counter)
            assert rx["status_ok"][i] == due, (k, i)
            if due:
                assert (rx["statusword"][i], rx["torque_actual"][i]) == ((n_sync * 16 + i) & 0xFFFF, -n_sync - i)
            if (n_sync, i) != (WRONG_AT, 1):
                assert rx["motion_ok"][i] and (rx["position"][i], rx["velocity"][i]) == (n_sync * 1000 + i,
                                                                                          -n_sync - 7 * i), (k, i)
        if n_sync != LATE_AT:
            assert rx["sensor_ok"] and bytes(rx["sensor"][:4]) == n_sync.to_bytes(4, "little"), k
    due_cycles = sum(pdo.status_start(i, STATUS_EVERY) in (0, k % pdo.sync_overflow(STATUS_EVERY) + 1)
                     for k in range(CYCLES) for i in range(len(NODES)))
    assert 0 < due_cycles < CYCLES * len(NODES)  # the peer sends every status: the core picks the due ones


def test_wrong_length_is_counted_and_not_taken(run):
    rx = run["rx"][WRONG_AT - 1]
    assert rx["motion_ok"] == [1, 0] + [0] * 6 and rx["missed"]
    assert run["stats"]["bad_frames"] == 1


def test_a_late_frame_misses_its_cycle_and_is_dropped_at_the_next_send(run):
    late, after = run["rx"][LATE_AT - 1], run["rx"][LATE_AT]
    assert not late["sensor_ok"] and late["missed"]
    assert after["sensor_ok"] and bytes(after["sensor"][:4]) == (LATE_AT + 1).to_bytes(4, "little")
    missed = [k + 1 for k, rx in enumerate(run["rx"]) if rx["missed"]]
    assert missed == sorted({WRONG_AT, LATE_AT, PAST_AT, *MUTE})
    assert run["stats"]["missed_cycles"] == len(missed)


def test_a_cycle_collected_after_its_deadline_takes_nothing_and_its_answers_are_dropped(run):
    past, after = run["rx"][PAST_AT - 1], run["rx"][PAST_AT]
    assert past["missed"] and not any(past["motion_ok"]) and not past["sensor_ok"] and past["latency"] == -1
    assert past["returned"] - past["t_sync"] >= 0.03  # its answers were queued by then (the peer's ~1 ms)
    assert after["position"][:2] == [(PAST_AT + 1) * 1000, (PAST_AT + 1) * 1000 + 1]


def test_emcy_is_parsed_in_its_cycle(run):
    emcys = [(k + 1, rx["n_emcy"], rx["emcy_drive"][0], rx["emcy_code"][0], rx["emcy_register"][0])
             for k, rx in enumerate(run["rx"]) if rx["n_emcy"]]
    assert emcys == [(EMCY_AT, 1, 1, 0x2310, 0x02)]


def test_own_ids_are_dropped_as_echoes(run):
    own_sent = sum(len(_bridge_frames(run, cob)) for cob in (0x080, 0x77F, *(0x200 + n for n in NODES)))
    foreign = 1  # the peer's frame with an own id
    # every own frame comes back (udp_multicast loops it); the last cycle's may still be queued
    assert own_sent + foreign - 4 <= run["stats"]["echoes_dropped"] <= own_sent + foreign
    rx = run["rx"][FOREIGN_AT - 1]
    assert rx["motion_ok"][:2] == [1, 1] and not rx["missed"]


def test_drive_heartbeats_time_state_and_longest_gap(run):
    stats = run["stats"]
    assert stats["drive_heartbeat_state"][:2] == [0x05, 0x7F]  # toggle bit masked
    for i in range(len(NODES)):
        sent = [t for j, t in run["peer"]["beats"] if j == i]
        gap = max(b - a for a, b in zip(sent, sent[1:]))
        # received once the core reads: within one collect's wait of the send (margin: WAIT)
        assert sent[-1] <= stats["drive_heartbeat_t"][i] <= sent[-1] + WAIT
        assert gap - WAIT <= stats["drive_heartbeat_gap"][i] <= gap + WAIT
        longest_pair = max(zip(sent, sent[1:]), key=lambda p: p[1] - p[0])
        assert longest_pair[1] - longest_pair[0] > 1.5 * min(b - a for a, b in zip(sent, sent[1:]))  # the skip


def test_bridge_heartbeat_by_its_period_after_sync_and_rpdos(run):
    period = 20e-3  # SafetyConfig.heartbeat_ms
    expected, last = [], -math.inf  # cycle.py's rule over the cycles' own SYNC times
    for k, rx in enumerate(run["rx"]):
        if rx["t_sync"] - last >= period:
            expected.append(k)
            last = rx["t_sync"]
    assert 2 <= len(expected) < CYCLES  # some cycles beat, others not
    seen, cycle, beat_cycles = [(i, d) for _, i, d in run["peer"]["seen"]], -1, []
    for at, (cob, data) in enumerate(seen):
        cycle += cob == 0x080
        if cob == 0x77F:
            assert data == "05"  # NMT operational
            assert [i for i, _ in seen[at - 3:at]] == [0x080, *(0x200 + n for n in NODES)]  # after SYNC and RPDOs
            beat_cycles.append(cycle)
    assert beat_cycles == expected
    assert run["stats"]["heartbeat_sent"] == run["rx"][expected[-1]]["t_sync"]


@pytest.mark.timing_sensitive  # 2 ms past the deadline: a loaded machine oversleeps it at times
def test_collect_waits_for_its_deadline_and_not_past_it(run):
    over = [rx["returned"] - rx["deadline"] for k, rx in enumerate(run["rx"]) if k + 1 in MUTE]
    assert len(over) == len(MUTE)
    # measured here: 0.08-0.19 ms past (5 runs, load 1.5-2; 50 us of it a normal thread's timer slack); bound 2 ms
    assert all(0 <= o < 2e-3 for o in over), over
    done = [rx["returned"] - rx["t_sync"] for rx in run["rx"] if not rx["missed"]]
    assert max(done) < WAIT  # a complete cycle returns when all is in, not at its deadline
    for k, rx in enumerate(run["rx"]):
        assert rx["latency"] == -1 if k + 1 in (*MUTE, PAST_AT) else 0 < rx["latency"] <= rx["returned"] - rx["t_sync"], k


def test_a_failed_send_is_reported_with_its_errno_and_the_cycle_returns_at_once(run):
    assert run["reference_errno"] in (errno.ENETUNREACH, errno.ENETDOWN, errno.EHOSTUNREACH)
    for rx in run["dead"]:
        assert rx["send_error"] == -run["reference_errno"] and rx["send_error_what"] == 0  # HC_SENT_SYNC
        assert rx["sync"] == -1 and rx["missed"]
        assert rx["returned"] - rx["t_sync"] < 0.01 < 0.5  # its deadline was 0.5 s away
    before, after = run["stats"], run["dead_stats"]
    assert after["failed_sends"] - before["failed_sends"] == 3 * (1 + len(NODES))  # SYNC and RPDOs, no heartbeat
    assert after["syncs_sent"] == before["syncs_sent"]
    assert after["heartbeat_sent"] < run["t_dead"]


def test_an_initializing_cycle_waits_its_deadline_and_is_not_counted_missed(run):
    rx, before, after = run["initializing"], run["dead_stats"], run["initializing_stats"]
    assert rx["sync"] == -1 and rx["missed"] and rx["returned"] - rx["t_sync"] >= 0.05
    assert after["missed_cycles"] == before["missed_cycles"]
    assert after["failed_sends"] - before["failed_sends"] == 1  # SYNC alone


TRANSPORT = r"""
import ctypes, errno, json, re, socket, subprocess, sys, time
import can
from hw_bridge.core import bus as hcbus
cfg = json.loads(sys.argv[1])
lib = hcbus.core()
tr = hcbus.open_udp(cfg["group"], cfg["port"], 1 << 20)
py = can.Bus(interface="udp_multicast", channel=cfg["group"], port=cfg["port"], receive_own_messages=False)
out = {"to_python": [], "to_core": []}
# the core's datagrams as sent, for their bytes: a plain member of the group on the same port
raw_rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
raw_rx.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
raw_rx.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEPORT, 1)
raw_rx.bind(("", cfg["port"]))
raw_rx.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP, socket.inet_aton(cfg["group"]) + bytes(4))
def core_recv(wait):
    f = hcbus.HcFrame()
    rc = lib.hc_recv(tr, ctypes.byref(f), lib.hc_now() + wait)
    return rc, f
def as_list(f):
    return [f.id, f.extended, f.error_frame, bytes(f.data[:f.len]).hex()]
for cob, data, ext, err in cfg["frames"]:
    assert lib.hc_send(tr, ctypes.byref(hcbus.frame(cob, bytes.fromhex(data), extended=ext, error_frame=err))) == 0
    try:
        msg = py.recv(5.0)
        out["to_python"].append([msg.arbitration_id, msg.is_extended_id, msg.is_error_frame, msg.dlc,
                                 msg.data.hex(), msg.is_remote_frame, msg.is_fd])
    except Exception as e:  # a datagram python-can cannot take (or none): the test shows which
        out["to_python"].append([cob, f"python-can: {type(e).__name__}: {e}"])
    out.setdefault("datagrams", []).append(raw_rx.recv(4096).hex())
    rc, echo = core_recv(1.0)  # the core's own frame, looped back
    out.setdefault("echo", []).append([rc, *as_list(echo)])
raw_rx.close()
for cob, data, ext, err in cfg["frames"]:
    py.send(can.Message(arbitration_id=cob, data=bytes.fromhex(data), is_extended_id=ext, is_error_frame=err))
    rc, f = core_recv(5.0)
    t_recv = time.perf_counter()
    out["to_core"].append([rc, *as_list(f), t_recv - f.t])
    py.recv(1.0)  # python-can's own, looped back
with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as raw:
    for junk in cfg["junk"]:
        raw.sendto(bytes.fromhex(junk), (cfg["group"], cfg["port"]))
        out.setdefault("junk", []).append(core_recv(1.0)[0])
py.send(can.Message(arbitration_id=0x123, data=b"\x01", is_extended_id=False))
out["after_junk"] = core_recv(1.0)[0]
# a deadline already past: what is queued, at once; nothing queued: 0 at once
t0 = time.perf_counter()
out["past_empty"] = core_recv(-1.0)[0]
out["past_empty_s"] = time.perf_counter() - t0
py.send(can.Message(arbitration_id=0x124, data=b"", is_extended_id=False))
time.sleep(0.05)
rc, f = core_recv(-1.0)
out["past_queued"] = [rc, f.id]
# SO_RCVBUF as the kernel reports it (ss), against a plain socket given the same value; python-can's is the default
listing = subprocess.run(["ss", "-uamnH", "sport", "=", f":{cfg['port']}"], capture_output=True, text=True).stdout
out["rb"] = sorted(int(rb) for rb in re.findall(r"rb(\d+)", listing))
with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as plain:
    out["rb_default"] = plain.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
    plain.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
    out["rb_reference"] = plain.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
lib.hc_close(tr)
py.shutdown()
print(json.dumps(out))
"""

FRAMES = [(0x000, "", False, False), (0x080, "01", False, False), (0x7FF, "0102030405060708", False, False),
          (0x1ABCDEF0, "deadbeef", True, False), (0x1FFFFFFF, "00ff", True, False), (0x004, "0000000000000000", False, True)]
JUNK = ["", "c0", "92 01 02", "81 a3 61 62 63 01", "8b",  # nil, an array, a map without arbitration_id, a cut map
        "82 ae 61 72 62 69 74 72 61 74 69 6f 6e 5f 69 64 cd 09 00 a4 64 61 74 61 c4 00",  # id 0x900: past 11 bits
        # msgpack.packb of {arbitration_id: 0x123, ...}: a remote frame; dlc 2 with one data byte; a byte past the map
        "83 ae 61 72 62 69 74 72 61 74 69 6f 6e 5f 69 64 cd 01 23 af 69 73 5f 72 65 6d 6f 74 65 5f 66 72 61 6d 65 c3"
        " a4 64 61 74 61 c4 00",
        "83 ae 61 72 62 69 74 72 61 74 69 6f 6e 5f 69 64 cd 01 23 a3 64 6c 63 02 a4 64 61 74 61 c4 01 01",
        "82 ae 61 72 62 69 74 72 61 74 69 6f 6e 5f 69 64 cd 01 23 a4 64 61 74 61 c4 01 01 c0"]


@pytest.fixture(scope="module")
def transport(private_network):  # noqa: F811 (the fixture)
    arg = dict(group="239.74.163.10", port=43132, frames=FRAMES, junk=[j.replace(" ", "") for j in JUNK])
    return _in_namespace(TRANSPORT, arg)


def test_core_frames_reach_python_can_field_by_field(transport):
    expected = [[cob, ext, err, len(bytes.fromhex(d)), d, False, False] for cob, d, ext, err in FRAMES]
    assert transport["to_python"] == expected
    assert transport["echo"] == [[1, cob, ext, err, d] for cob, d, ext, err in FRAMES]


def test_core_datagrams_are_python_cans_pack_message_byte_for_byte(transport):
    """The reference: python-can's own packer (utils.pack_message, msgpack) of the same
    frame with the timestamp the core put in it."""
    import can
    import msgpack
    from can.interfaces.udp_multicast.utils import pack_message
    assert len(transport["datagrams"]) == len(FRAMES)
    for sent, (cob, d, ext, err) in zip(transport["datagrams"], FRAMES):
        sent = bytes.fromhex(sent)
        stamp = msgpack.unpackb(sent)["timestamp"]
        reference = pack_message(can.Message(timestamp=stamp, arbitration_id=cob, data=bytes.fromhex(d),
                                             is_extended_id=ext, is_error_frame=err))
        assert sent == reference, (hex(cob), sent.hex(), reference.hex())


def test_python_can_frames_reach_the_core_field_by_field(transport):
    got = [row[:5] for row in transport["to_core"]]
    assert got == [[1, cob, ext, err, d] for cob, d, ext, err in FRAMES]
    assert all(0 <= row[5] < 0.05 for row in transport["to_core"])  # t: CLOCK_MONOTONIC at receipt


def test_a_datagram_that_is_no_frame_is_an_error_not_a_crash(transport):
    assert transport["junk"] == [-errno.EBADMSG] * len(JUNK)
    assert transport["after_junk"] == 1


def test_recv_with_a_past_deadline_takes_only_what_is_queued(transport):
    assert transport["past_empty"] == 0 and transport["past_empty_s"] < 0.01
    assert transport["past_queued"] == [1, 0x124]


def test_the_receive_buffer_is_set(transport):
    assert transport["rb_reference"] != transport["rb_default"]
    assert transport["rb"] == sorted([transport["rb_default"], transport["rb_reference"]])  # python-can's, the core's


# struct can_frame (linux/can.h): can_id u32 with EFF/RTR/ERR flags in bits 31/30/29, len u8, 3 pad, data[8]
CAN_FRAME = struct.Struct("=IB3x8s")
EFF, RTR, ERR = 1 << 31, 1 << 30, 1 << 29


@pytest.mark.parametrize("cob, data, extended, error_frame, can_id", [
    (0x181, b"\x01\x02\x03\x04\x05\x06\x07\x08", False, False, 0x181),
    (0x7FF, b"", False, False, 0x7FF),
    (0x1ABCDEF0, b"\xaa", True, False, 0x1ABCDEF0 | EFF),
    (0x00000004, b"\x00\x00\x00\x00\x00\x00\x00\x00", False, True, 0x004 | ERR),  # CAN_ERR_CRTL
])
def test_socketcan_frames_pack_and_unpack_as_struct_can_frame(cob, data, extended, error_frame, can_id):
    from hw_bridge.core import bus as hcbus
    lib = hcbus.core()
    raw = ctypes.create_string_buffer(CAN_FRAME.size)
    assert lib.hc_socketcan_pack(ctypes.byref(hcbus.frame(cob, data, extended=extended, error_frame=error_frame)),
                                 raw, CAN_FRAME.size) == CAN_FRAME.size
    assert raw.raw == CAN_FRAME.pack(can_id, len(data), data)
    back = hcbus.HcFrame()
    assert lib.hc_socketcan_unpack(CAN_FRAME.pack(can_id, len(data), data), CAN_FRAME.size, ctypes.byref(back)) == 0
    assert (back.id, back.extended, back.error_frame, bytes(back.data[:back.len])) == (cob, extended, error_frame, data)


def test_socketcan_refuses_remote_frames_and_short_buffers():
    from hw_bridge.core import bus as hcbus
    lib = hcbus.core()
    back = hcbus.HcFrame()
    assert lib.hc_socketcan_unpack(CAN_FRAME.pack(0x181 | RTR, 0, bytes(8)), CAN_FRAME.size, ctypes.byref(back)) \
        == -errno.EBADMSG
    assert lib.hc_socketcan_unpack(CAN_FRAME.pack(0x181, 9, bytes(8)), CAN_FRAME.size, ctypes.byref(back)) \
        == -errno.EBADMSG
    raw = ctypes.create_string_buffer(CAN_FRAME.size)
    assert lib.hc_socketcan_pack(ctypes.byref(hcbus.frame(0x181, b"\x01")), raw, CAN_FRAME.size - 1) == -errno.EINVAL


def test_socketcan_open_names_the_interface_and_the_reason():
    from hw_bridge.core import bus as hcbus
    from orchestrator.cosim import ComponentError
    with pytest.raises(ComponentError) as failed:
        hcbus.open_socketcan("can7")
    text = str(failed.value)
    assert "socketcan:can7" in text and "SocketCAN can7" in text
    # no AF_CAN here: the kernel's own words for it; with AF_CAN and no such interface, those
    assert ("Address family not supported by protocol" in text) or ("no such interface" in text), text


CPU = SETUP + r"""
from hw_bridge.runtime.cycle import BusCycle
from hw_bridge.runtime.rt import Pacer
# the reference: the same cycle in Python (runtime/cycle.py's BusCycle), its loop's own thread receiving
python = BusCycle(config, Pacer(period=1e-3, paced=False, unpaced_timeout=cfg["wait"]), tuple(cfg["sensor"]))
python.connect()
for i, cobs in enumerate(cob_ids):
    python.watch(i, cobs)
python.start_pumping()
python_cpu = []
for k in range(cfg["python_cycles"]):
    t0 = time.thread_time_ns()
    python.run(k, (0x000F, [100, -100]))
    python_cpu.append(time.thread_time_ns() - t0)
python_missed = python.missed_cycles
python.disconnect()
bus = hcbus.CoreBus(hcbus.layout(config, tuple(cfg["sensor"]), cob_ids), hcbus.open_udp(cfg["group"], cfg["port"], UDP_RECEIVE_BUFFER))
lib, handle, rx = hcbus.core(), bus.handle, hcbus.HcCycleRx()
permille, rx_ref, cpu = (ctypes.c_int16 * 8)(100, -100), ctypes.byref(rx), []
calls = []  # the measurement's own floor: two ctypes calls and the clock reads
for k in range(cfg["python_cycles"], cfg["python_cycles"] + cfg["cycles"]):  # the SYNC counter goes on
    t0 = time.thread_time_ns()
    lib.hc_bus_send(handle, k, 0x000F, permille)
    lib.hc_bus_collect(handle, lib.hc_now() + cfg["wait"], rx_ref)
    t1 = time.thread_time_ns()
    lib.hc_now()
    lib.hc_now()
    t2 = time.thread_time_ns()
    cpu.append(t1 - t0)
    calls.append(t2 - t1)
stats = hcbus.HcBusStats.from_buffer_copy(bus.stats())
bus.close()
peer.communicate(timeout=60)
print(json.dumps({"cpu_ns": cpu, "floor_ns": calls, "missed": stats.missed_cycles, "syncs": stats.syncs_sent,
                  "python_cpu_ns": python_cpu, "python_missed": python_missed}))
"""
CPU_CYCLES, PYTHON_CYCLES = 10_000, 3000


@pytest.mark.timing_sensitive
def test_cpu_time_of_one_send_and_collect_two_drives_and_a_sensor(private_network):  # noqa: F811
    arg = dict(group="239.74.163.11", port=43133, nodes=list(NODES), master=127, sensor=list(SENSOR),
               status_every=10, cycles=CPU_CYCLES, python_cycles=PYTHON_CYCLES, wait=0.02, mute=[], wrong_at=-1, late_at=-1, late_delay=0,
               emcy_at=-1, foreign_at=-1, beat_every=20, beat_skip=-1, idle=1.0, peer=PEER, status_every_sync=False,
               status_start=[pdo.status_start(i, 10) for i in range(len(NODES))])
    out = _in_namespace(CPU, arg, timeout=900)
    def p(values, q):
        return sorted(values)[int(len(values) * q)] * 1e-3
    cpu, floor, python = out["cpu_ns"], out["floor_ns"], out["python_cpu_ns"]
    print(f"\nCPU per cycle (send + collect, 2 drives + sensor), us: core p50 {p(cpu, 0.5):.1f} p99 {p(cpu, 0.99):.1f} "
          f"max {max(cpu) * 1e-3:.1f} over {len(cpu)} cycles (missed {out['missed']}; the measurement's own floor "
          f"p50 {p(floor, 0.5):.1f}); BusCycle in Python p50 {p(python, 0.5):.1f} p99 {p(python, 0.99):.1f} "
          f"over {len(python)} (missed {out['python_missed']})")
    assert out["syncs"] == CPU_CYCLES
    # measured here (2 shared cores, load 2): core p50 69 us, p99 130 us, 70 % of it in the kernel's UDP and
    # poll paths (perf); BusCycle p50 238 us, p99 451 us. The core's worst percent beats Python's median.
    assert p(cpu, 0.99) < p(python, 0.5)


def test_layout_refuses_more_drives_than_the_core_holds_and_takes_the_own_ids_of_the_config():
    from hw_bridge.core import bus as hcbus
    from hw_bridge.protocol.config import BusConfig
    nodes = tuple(range(1, hcbus.MAX_DRIVES + 2))
    config = BusConfig(interface="udp_multicast", channel="239.74.163.12:43134", node_ids=nodes,
                       gear_ratio=(1.0,) * len(nodes), rated_torque=(1.0,) * len(nodes), max_torque=(1.0,) * len(nodes))
    cob_ids = [{layout: layout.cob_base + n for layout in pdo.COMPACT} for n in nodes]
    with pytest.raises(ValueError, match="up to 8 drives"):
        hcbus.layout(config, SENSOR, cob_ids)
    two = dataclasses.replace(config, node_ids=nodes[:2], gear_ratio=(1.0, 1.0), rated_torque=(1.0, 1.0),
                              max_torque=(1.0, 1.0))
    fits = hcbus.layout(two, SENSOR, cob_ids[:2])
    assert sorted(fits.own_cob[:fits.n_own]) == sorted({0x000, 0x080, 0x77F, 0x201, 0x202, 0x601, 0x602})
