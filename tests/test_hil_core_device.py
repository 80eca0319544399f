"""The simulated exoskeleton's run cycle in C (``hw_bridge/core/device.c``, issue 28)
against what it replaces and what it talks to: the force frame against cantools' encode
(through ``ForceScaling``, the Python device's), the transport's sends from several
threads against a python-can peer, and the drive's heartbeat consumer with heartbeats
heard by the C cycle. The whole cycle against the Python device, frame for frame, is in
tests/test_hil_core_run.py (the same device log over a run, and the fault table)."""
from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hil_support import device, hardware, hil_scenario, private_network  # noqa: F401 (a fixture)
from hw_bridge import netns
from hw_bridge.core import available
from hw_bridge.protocol import config as bus_config
from hw_bridge.protocol.scaling import ForceScaling
from hw_bridge.sim.drive import HeartbeatConsumer
from hw_bridge.sim.faults import FaultPlan

pytestmark = pytest.mark.skipif(not available(), reason="the HIL core is not built (make fmus)")
ROOT = Path(__file__).resolve().parent.parent

ODD_DBC = """VERSION ""
BU_: S B
BO_ 401 ODD: 8 S
 SG_ A : 3|11@1- (0.5,-3) [-500|500] "N" B
 SG_ B : 14|13@1+ (0.25,100) [100|2000] "N" B
 SG_ C : 27|36@1- (1e-06,0.125) [-1|1] "N" B
 SG_ K : 63|1@1+ (1,0) [0|1] "" B
BO_ 402 SHORT: 5 S
 SG_ P : 0|16@1- (0.01,0) [-300|300] "N" B
 SG_ Q : 16|16@1- (0.01,0) [-300|300] "N" B
 SG_ N : 32|8@1+ (1,0) [0|255] "" B
"""


def device_spec(sensor: bus_config.SensorConfig):
    from hw_bridge.core import device as cdev
    force = ForceScaling(sensor)
    spec = cdev.HcDeviceSpec()
    cdev.sensor_layout(spec, force)
    return force, spec


@pytest.fixture(scope="module")
def odd_dbc(tmp_path_factory):
    path = tmp_path_factory.mktemp("dbc") / "odd.dbc"
    path.write_text(ODD_DBC)
    return path


def _forces(full_scale: float, n: int):
    """Forces within and beyond full scale, both signs, the ends and the steps' midpoints
    (where rounding to the nearest count decides) among them."""
    edge = st.sampled_from([0.0, -0.0, full_scale, -full_scale, full_scale * 1.5, -full_scale * 1.5,
                            0.5 * 0.01220703125, -0.5 * 0.01220703125, 1.5 * 0.01220703125, 2.5 * 0.01220703125])
    return st.lists(st.one_of(edge, st.floats(-2 * full_scale, 2 * full_scale, allow_nan=False)),
                    min_size=n, max_size=n)


@settings(max_examples=400, deadline=None)
@given(force=_forces(200.0, 3), counter=st.integers(0, 10 ** 7))
def test_the_force_frame_is_cantools_encoding_of_the_sensors_dbc(force, counter):
    """The sensor's own DBC (ft_sensor.dbc): the saturation and its overload bit, the
    rounding to the nearest count (half to even), the counter modulo 256."""
    from hw_bridge.core import device as cdev
    scaling, spec = device_spec(bus_config.SensorConfig(signals=("Fx", "Fy", "Fz")))
    assert cdev.sensor_frame(spec, force, counter) == scaling.encode(force, counter)


@settings(max_examples=300, deadline=None)
@given(a=st.floats(-500, 500), b=st.floats(100, 2000), c=st.floats(-1, 1))
def test_the_force_frame_is_cantools_encoding_on_odd_layouts(odd_dbc, a, b, c):
    """Odd start bits and lengths up to 36 bits, unsigned and signed, scales with offsets,
    a signal the device does not set (K, zero), and a frame shorter than 8 bytes."""
    from hw_bridge.core import device as cdev
    scaling, spec = device_spec(bus_config.SensorConfig(dbc=odd_dbc, frame="ODD", signals=("A", "B", "C"),
                                                        counter="", status="", max_force=1e9))
    assert cdev.sensor_frame(spec, [a, b, c], 0) == scaling.encode([a, b, c], 0)
    scaling, spec = device_spec(bus_config.SensorConfig(dbc=odd_dbc, frame="SHORT", signals=("P", "Q"),
                                                        counter="N", status="", max_force=1e9))
    p, q = a * 0.6, (b - 1000) * 0.3
    frame = cdev.sensor_frame(spec, [p, q], 300)
    assert len(frame) == 5 and frame == scaling.encode([p, q], 300)


def test_a_device_on_another_bus_than_the_cores_says_why_it_stays_in_python():
    """The in-process device on python-can's virtual bus: the Python cycle, with the reason."""
    from hw_bridge.core.device import CoreDevice
    scenario = hil_scenario()
    sim = device(scenario, hardware(scenario))
    try:
        assert CoreDevice(sim).refusal == ("the device's bus is not the core's transport (udp_multicast with the core "
                                           "built)")
    finally:
        sim.stop()


@pytest.mark.parametrize("plan,first", [
    (FaultPlan(), None), (FaultPlan(drop=0.01), 0), (FaultPlan(burst=(200, 50)), 200),
    (FaultPlan(delay=(300, 2, 0.01)), 300), (FaultPlan(drive_fault=(17, 1)), 17), (FaultPlan(emcy=(5, 2)), 5),
    (FaultPlan(sensor_stall=40), 40), (FaultPlan(sensor_silent=41), 41), (FaultPlan(sensor_spike=42), 42),
    (FaultPlan(wrong_length=43), 43), (FaultPlan(heartbeat_loss=44), 44),
    (FaultPlan(sdo_timeout=(1, 3), refuse_enable=2, send_errors=(10, 2), loop_stall=(10, 2, 0.001)), None),
    (FaultPlan(sensor_spike=900, burst=(600, 5), heartbeat_loss=700), 600),
])
def test_the_c_cycle_hands_the_device_back_at_the_first_cycle_a_device_fault_acts_in(plan, first):
    """The faults of the arming act before cycle 0 and the bridge's are not the device's."""
    assert plan.first_run_cycle() == first


SENDERS = r"""
import ctypes, json, socket, struct, sys, threading
from can.interfaces.udp_multicast.utils import unpack_message
from hw_bridge.core import bus as hcbus
cfg = json.loads(sys.argv[1])
lib = hcbus.core()
tr = hcbus.open_udp(cfg["group"], cfg["port"], 1 << 20)
# the peer: a socket in the group with room for every datagram (a Python receiver is slower than
# four sending threads), each decoded by python-can's own udp_multicast codec
peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
peer.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
try:
    peer.setsockopt(socket.SOL_SOCKET, 33, 1 << 26)  # SO_RCVBUFFORCE (Linux): past rmem_max, as root
except PermissionError:
    peer.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 26)
peer.bind(("", cfg["port"]))
peer.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP,
                struct.pack("4s4s", socket.inet_aton(cfg["group"]), socket.inet_aton("0.0.0.0")))
peer.settimeout(2.0)
patterns = {0x181: bytes(range(8)), 0x701: b"\x05", 0x190: bytes([0xA5] * 8), 0x082: bytes(range(10, 17))}
start = threading.Barrier(len(patterns))
failures = []
def send(cob):
    f = hcbus.frame(cob, patterns[cob])
    start.wait()
    for _ in range(cfg["n"]):
        rc = lib.hc_send(tr, ctypes.byref(f))
        if rc:
            failures.append(rc)
threads = [threading.Thread(target=send, args=(cob,)) for cob in patterns]
[t.start() for t in threads]
got, torn = {cob: 0 for cob in patterns}, []
while sum(got.values()) < len(patterns) * cfg["n"]:
    try:
        datagram = peer.recv(4096)
    except socket.timeout:
        break
    try:
        msg = unpack_message(datagram)
    except Exception as e:  # a datagram two sends wrote into at once may be no map at all
        torn.append(["undecodable", datagram.hex(), repr(e)])
        continue
    if patterns.get(msg.arbitration_id) == bytes(msg.data):
        got[msg.arbitration_id] += 1
    else:
        torn.append([msg.arbitration_id, bytes(msg.data).hex()])
[t.join() for t in threads]
print(json.dumps({"got": {hex(k): v for k, v in got.items()}, "torn": torn[:10], "n_torn": len(torn),
                  "failures": failures[:10]}))
"""


def test_sends_from_several_threads_at_once_each_leave_whole(private_network):  # noqa: F811 (the fixture)
    """The simulated exoskeleton's heartbeat producers send beside its C cycle on one
    transport: every datagram the python-can peer receives is one of the frames sent,
    whole, and none is lost (a shared send buffer tore frames: regression)."""
    n = 5000
    proc = subprocess.run(netns.command([sys.executable, "-c", SENDERS, json.dumps(
        {"group": "239.74.163.12", "port": 43140, "n": n})]), cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-3000:]
    out = json.loads(proc.stdout.splitlines()[-1])
    assert out["n_torn"] == 0 and out["failures"] == [], out
    assert set(out["got"].values()) == {n}, out


@pytest.mark.timing_sensitive
def test_heartbeats_the_c_cycle_heard_keep_the_consumer_from_firing_until_they_stop():
    """Heartbeats heard elsewhere (the C cycle's, read when the consumer would fire) hold it
    off for as long as they come, and it fires one consumer time after the last of them,
    once. Bounds: 50 ms consumer time; the firing within 20 ms of its deadline (a timer
    thread's wake-up on a loaded machine, measured below 2 ms idle)."""
    fired, heard = [], [0.0]
    consumer = HeartbeatConsumer("test", lambda now, seen: fired.append((now, seen)))
    consumer.heard_elsewhere = lambda: heard[0]
    consumer.configure((127 << 16) | 50)
    consumer.start()
    try:
        consumer.heartbeat(time.perf_counter())  # the last one Python heard: monitoring starts
        end = time.perf_counter() + 0.4
        while time.perf_counter() < end:  # eight consumer times of heartbeats heard elsewhere only
            heard[0] = time.perf_counter()
            time.sleep(0.01)
        last = heard[0]
        assert fired == []
        time.sleep(0.2)
        assert len(fired) == 1, fired
        now, _ = fired[0]
        assert last + 0.05 <= now <= last + 0.05 + 0.02, now - last
    finally:
        consumer.stop()


def test_the_consumer_without_heartbeats_elsewhere_fires_as_before():
    """The default (no C cycle): nothing heard elsewhere, the consumer fires at its time."""
    fired = []
    consumer = HeartbeatConsumer("test", lambda now, seen: fired.append(now - seen))
    consumer.configure((127 << 16) | 30)
    consumer.start()
    try:
        consumer.heartbeat(time.perf_counter())
        time.sleep(0.15)
        assert len(fired) == 1 and fired[0] >= 0.03
    finally:
        consumer.stop()


def test_the_log_chunk_after_a_full_one_is_the_spare_made_off_the_cycle():
    """A full chunk of the C cycle's log is replaced by a spare the spare thread made while
    the cycle ran, not by an allocation on the cycle's path (0.75-1.2 ms there: both
    devices of a 2-arm run answered the SYNC after every 4096th late): each take after the
    first returns the spare, fresh (zero, writable, of its own memory), and has the next
    one made."""
    from hw_bridge.core.device import SpareChunks
    spares, shape = SpareChunks(), (64, 7)
    taken = [spares.take(shape)]
    for _ in range(3):
        end = time.monotonic() + 5.0
        while spares._spare is None:
            assert time.monotonic() < end, "no spare made within 5 s"
            time.sleep(0.001)
        spare = spares._spare
        taken.append(spares.take(shape))
        assert taken[-1] is spare
        assert taken[-1].shape == shape and not taken[-1].any() and taken[-1].flags.writeable
        taken[-1][:] = len(taken)  # the cycle writes its rows: no other chunk changes
    assert [float(c[0, 0]) for c in taken[1:]] == [2.0, 3.0, 4.0]
    assert not taken[0].any() and len({c.ctypes.data for c in taken}) == len(taken)
    # another layout is never handed a spare of the old one
    assert spares.take((8, 3)).shape == (8, 3)
