"""A bridge's drive and a simulated drive on one python-can virtual channel, in one
process: two canopen networks, the bridge's ``Drive`` (hw_bridge/runtime/drive.py) on one,
the device's ``SimDrive`` (hw_bridge/sim/drive.py) on the other, with no bridge cycle, no
physics and no network namespace around them."""
from __future__ import annotations

import itertools
import time

import canopen

from hw_bridge.protocol import config as bus_config
from hw_bridge.protocol.scaling import JointScaling
from hw_bridge.runtime.drive import Drive
from hw_bridge.sim.drive import SimDrive

OPERATIONAL, PRE_OPERATIONAL = 0x05, 0x7F  # NMT states in a heartbeat (CiA 301)
OBJECT_DOES_NOT_EXIST = 0x06020000         # SDO abort code (CiA 301)
_channels = itertools.count()


class Pair:
    """A bridge's ``Drive`` and its device's ``SimDrive`` for each joint of `config`, on a
    virtual channel of their own. The device's requests are recorded from the start (as if
    the bridge's first heartbeat had been heard)."""

    def __init__(self, config: bus_config.BusConfig):
        self.config = config
        self.device_network, self.bridge_network = canopen.Network(), canopen.Network()
        for network in (self.device_network, self.bridge_network):
            network.NOTIFIER_CYCLE = 0.01  # its receive timeout: how long disconnecting waits (1 s by default)
        self.device_network.connect(interface="virtual", channel=config.channel, receive_own_messages=False)
        self.bridge_network.connect(interface="virtual", channel=config.channel, receive_own_messages=False)
        self.sims = [SimDrive(self.device_network, nid, i, config) for i, nid in enumerate(config.node_ids)]
        self.drives = [Drive(self.bridge_network, i, config, "arm") for i in range(len(config.node_ids))]
        for sim in self.sims:
            sim.hear_bridge(time.perf_counter())

    def heartbeat(self, sim: SimDrive, state: str = "OPERATIONAL", period_ms: int = 10) -> None:
        """The device's NMT state, and its heartbeat producer at `period_ms` (canopen's own)."""
        sim.node.nmt.state = state
        sim.node.nmt.start_heartbeat(period_ms)

    def wait_for_heartbeat(self, drive: Drive, state: int, bound: float = 5.0) -> None:
        """Until the bridge's drive has received a heartbeat saying `state` (at most `bound` s,
        for a loaded machine; it comes within one producer time)."""
        end = time.perf_counter() + bound
        while drive.heartbeat is None or drive.heartbeat[1] != state:
            assert time.perf_counter() < end, f"no heartbeat {state} from drive {drive.id} in {bound} s"
            time.sleep(1e-3)

    def close(self) -> None:
        for sim in self.sims:
            sim.node.nmt.stop_heartbeat()
        self.bridge_network.disconnect()
        self.device_network.disconnect()


def bus(*, node_ids=(3, 4), **changes) -> bus_config.BusConfig:
    return bus_config.BusConfig(**{"interface": "virtual", "channel": f"drive-units-{next(_channels)}",
                                   "node_ids": node_ids, "gear_ratio": (100.0,) * len(node_ids),
                                   "rated_torque": (0.5, 0.25)[:len(node_ids)],
                                   "max_torque": (30.5, 20.0)[:len(node_ids)], **changes})


def pairs():
    """A test's ``Pair`` maker, closing each at the end (a fixture's body: ``yield from pairs()``)."""
    made = []

    def make(**changes) -> Pair:
        made.append(Pair(bus(**changes)))
        return made[-1]
    yield make
    for p in made:
        p.close()


def od(sim: SimDrive, index: int, sub: int = 0) -> bytes:
    return bytes(sim.node.get_data(index, sub))


def configured(p: Pair) -> None:
    """Each drive configured by the bridge, then operational with its heartbeat received."""
    joints = JointScaling(p.config)
    for drive, sim in zip(p.drives, p.sims):
        drive.configure(joints)
        p.heartbeat(sim)
    for drive in p.drives:
        p.wait_for_heartbeat(drive, OPERATIONAL)
