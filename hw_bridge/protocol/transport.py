"""python-can buses for a ``can`` table: SocketCAN (or any python-can interface) for the
real arm, ``virtual`` within one process, ``udp_multicast`` across processes (only in a
private network namespace, ``hw_bridge.netns``). udp_multicast delivers a bus's own
frames back to it, so the bridge listens through ``EchoFilter``."""
from __future__ import annotations

import os
import socket

import can

from orchestrator.cosim import ComponentError

from .config import BusConfig

# bytes: udp_multicast's receive buffer. The default (212992 here) holds about 200 frames
# (the kernel counts each datagram's whole buffer, ~1 kB); a process that a loaded machine
# stalls for 20-50 ms overflowed it, lost SYNCs and TPDOs (RcvbufErrors), and its force
# counter then lagged the SYNCs for good. Capped by net.core.rmem_max (4 MiB here).
UDP_RECEIVE_BUFFER = 4 << 20
UDP_DEFAULT_PORT = 43113  # python-can's udp_multicast's


def open_bus(config: BusConfig) -> can.BusABC:
    """A python-can bus for `config`; the bitrate only matters to real interfaces.

    Raises
    ------
    ComponentError
        The interface cannot open the channel (the message names both).
    """
    kwargs = {"interface": config.interface, "channel": config.channel, "receive_own_messages": False}
    if config.interface == "udp_multicast":
        group, port = udp_address(config.channel)
        kwargs.update(channel=group, port=port)
    elif config.interface != "virtual":
        kwargs["bitrate"] = config.bitrate
    try:
        bus = can.Bus(**kwargs)
    except Exception as e:
        raise ComponentError("bus", "open", None, f"cannot open {config.interface}:{config.channel}: {e}") from None
    if config.interface == "udp_multicast":
        set_receive_buffer(bus, UDP_RECEIVE_BUFFER)
    return bus


def set_receive_buffer(bus: can.BusABC, nbytes: int) -> None:
    """SO_RCVBUF of the bus's socket (the kernel's minimum for 0)."""
    with socket.socket(fileno=os.dup(bus.fileno())) as same:  # the bus's socket, through a copy of its fd
        same.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, nbytes)


def discard_pending(bus: can.BusABC) -> int:
    """Drop what the bus's socket has queued, unread by python-can (no frame is decoded);
    returns how many datagrams or frames that was."""
    dropped = 0
    with socket.socket(fileno=os.dup(bus.fileno())) as same:
        same.setblocking(False)
        while True:
            try:
                same.recv(1 << 16)
            except BlockingIOError:
                return dropped
            dropped += 1


def udp_address(channel: str) -> tuple[str, int]:
    """A udp_multicast channel's (group, port): "group:port", or a group alone on
    python-can's default port. Give each bus its own port: every group on one port would
    hear the others' frames."""
    group, _, port = channel.rpartition(":")
    if port.isdigit() and group:
        return group, int(port)
    return channel, UDP_DEFAULT_PORT


class EchoFilter(can.Listener):
    """Drops frames with a COB-ID this bridge itself transmits: udp_multicast delivers a
    bus's own frames back to it even with receive_own_messages=False."""

    def __init__(self, own_ids: set[int], inner: can.Listener):
        self.own_ids, self.inner, self.dropped = own_ids, inner, 0

    def on_message_received(self, msg: can.Message) -> None:
        if msg.arbitration_id in self.own_ids and not msg.is_error_frame:
            self.dropped += 1
            return
        self.inner.on_message_received(msg)
