"""The simulated exoskeleton's bus on the HIL core's transport (``core.canbus.CoreUdpBus``)
against python-can's own udp_multicast bus on the same group, in a private network
namespace (a subprocess, as the e2e tests): frames both ways the same, field by field;
the bus's own echoes dropped, a peer's frame with the same id kept only when the bus
never sent that id; a datagram that is no frame skipped, not fatal."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from hil_support import private_network  # noqa: F401 (a fixture)
from hw_bridge import netns
from hw_bridge.core import available

pytestmark = pytest.mark.skipif(not available(), reason="libhilcore.so is not built (make fmus)")

ROOT = Path(__file__).resolve().parent.parent
GROUP, PORT = "239.74.163.40", 43170
# (id, extended, data): standard and extended ids, every length; the core sends SENT, the peer
# HEARD (other ids: the core takes a frame with an id it sent itself for its echo)
SENT = [(0x080, False, b""), (0x181, False, b"\x01\x02\x03\x04\x05\x06\x07\x08"), (0x7FF, False, b"\xff"),
        (0x1ABCDE12, True, b"\x00\x10\x20"), (0x000, False, b"\x81\x00"), (0x190, False, bytes(range(7)))]
HEARD = [(0x201, False, b"\x0f\x00\x10\x00"), (0x1FFFFFFF, True, bytes(8)), (0x701, False, b"\x05"),
         (0x5A1, False, b""), (0x081, False, bytes(range(1, 9))), (0x18000001, True, b"\xaa\xbb")]

SCRIPT = r"""
import json, socket, sys, time
import can
from hw_bridge.core.canbus import CoreUdpBus
group, port = sys.argv[1], int(sys.argv[2])
sent, heard = ([can.Message(arbitration_id=i, is_extended_id=e, data=bytes.fromhex(d)) for i, e, d in json.loads(a)]
               for a in sys.argv[3:5])
peer = can.Bus(interface="udp_multicast", channel=group, port=port, receive_own_messages=False)
core = CoreUdpBus(group, port, 1 << 20)
def show(m):
    return None if m is None else [m.arbitration_id, m.is_extended_id, m.dlc, bytes(m.data).hex()]
def drain(bus, n):
    got = []
    for _ in range(n):
        m = bus.recv(0.5)
        got.append(show(m))
    return got
out = {}
for m in sent:
    core.send(m)
out["peer_got"] = [g for g in drain(peer, len(sent) + 1) if g is not None]
out["core_own_echo"] = show(core.recv(0.2))             # the core's own frames: none comes back
for m in heard:
    peer.send(m)
out["core_got"] = [show(core.recv(0.5)) for _ in heard]
with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as raw:  # a datagram that is no frame, then a frame
    raw.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 1)
    raw.sendto(b"\x93\x01\x02\x03 not msgpack for a frame", (group, port))
time.sleep(0.05)
peer.send(can.Message(arbitration_id=0x2A0, is_extended_id=False, data=b"\x2a"))
out["after_garbage"] = show(core.recv(0.5))
peer.send(can.Message(arbitration_id=0x181, is_extended_id=False, data=b"\x09"))  # an id the core sent itself
out["peer_with_own_id"] = show(core.recv(0.2))
core.shutdown()
peer.shutdown()
print(json.dumps(out))
"""


def test_the_core_bus_and_python_cans_udp_multicast_exchange_the_same_frames(private_network):
    sent, heard = (json.dumps([[i, e, d.hex()] for i, e, d in frames]) for frames in (SENT, HEARD))
    cmd = netns.command([sys.executable, "-c", SCRIPT, GROUP, str(PORT), sent, heard])
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    def fields(frames):
        return [[i, e, len(d), d.hex()] for i, e, d in frames]
    assert out["peer_got"] == fields(SENT)          # python-can read every frame the core sent, as it was sent
    assert out["core_own_echo"] is None             # and the core dropped its own echoes
    assert out["core_got"] == fields(HEARD)         # the core read every frame python-can sent
    assert out["after_garbage"] == [0x2A0, False, 1, "2a"]           # past a datagram that is no frame
    # a frame with an id the core itself sent is taken for its echo: no CANopen node shares a COB-ID
    assert out["peer_with_own_id"] is None
