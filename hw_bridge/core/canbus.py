"""python-can's udp_multicast bus on the core's transport (``transport.c``): the same
datagrams on the wire, decoded in C, and the bus's own frames, which udp_multicast echoes
back, dropped before any Python object is made. The simulated exoskeleton's process uses
it (``sim/exoskeleton.py``): its canopen stack stays on python-can's interface, and its
per-cycle receive costs a ctypes call instead of python-can's msgpack decoding of every
datagram, its own echoes included (half of what it receives)."""
from __future__ import annotations

import ctypes
import errno
import os

import can

from .bus import HcFrame, core, frame, open_udp

FOREVER = 3600.0  # s: the longest single wait of a recv without a timeout (it then waits again)


class CoreUdpBus(can.BusABC):
    """Parameters: the multicast `group` and `port`, and the receive buffer (bytes)."""

    def __init__(self, group: str, port: int, rcvbuf: int = 0, **kwargs):
        self._lib, self._transport = core(), open_udp(group, port, rcvbuf)
        self._frame, self._own = HcFrame(), set()  # the ids this bus sent: their echoes are dropped
        self.channel_info = f"udp_multicast {group}:{port} (the HIL core's transport)"
        super().__init__(channel=f"{group}:{port}", **kwargs)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self._own.add(msg.arbitration_id)
        out = frame(msg.arbitration_id, bytes(msg.data), extended=msg.is_extended_id, error_frame=msg.is_error_frame)
        status = self._lib.hc_send(self._transport, ctypes.byref(out))
        if status:
            raise can.CanOperationError(f"sending on {self.channel_info} failed: {os.strerror(-status)}", -status)

    def _recv_internal(self, timeout: float | None):
        deadline = self._lib.hc_now() + (FOREVER if timeout is None else timeout)
        f = self._frame
        while True:
            status = self._lib.hc_recv(self._transport, ctypes.byref(f), deadline)
            if status == 1:
                if f.id in self._own:
                    continue
                return message(f), False
            if status == 0:
                return None, False
            if status != -errno.EBADMSG:  # a datagram that is no frame is dropped
                raise can.CanOperationError(f"receiving on {self.channel_info} failed: {os.strerror(-status)}",
                                            -status)

    def shutdown(self) -> None:
        if self._transport:
            self._lib.hc_close(self._transport)
            self._transport = None
        super().shutdown()


def message(f: HcFrame) -> can.Message:
    """python-can's message of a frame the core received."""
    return can.Message(timestamp=f.t, arbitration_id=f.id, is_extended_id=bool(f.extended),
                       is_error_frame=bool(f.error_frame), dlc=f.len, data=bytes(f.data[:f.len]), check=False)
