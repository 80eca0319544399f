"""The core's side of one bus (``bus.CoreBus`` on a socket of its own on the bus's
channel) while it has the bus: the native loop's arm sends and collects through it in
C; the safe stop's cycles after the run (``stop.stop_safely``) through ``send`` and
``collect`` here, which answer as ``runtime.cycle.BusCycle``'s do."""
from __future__ import annotations

from ..protocol.transport import UDP_RECEIVE_BUFFER, udp_address
from ..runtime.cycle import Received
from .bus import CoreBus, HcBusStats, layout, open_socketcan, open_udp, send_error_text


def open_transport(config) -> int:
    """The core's transport for `config`'s bus: udp_multicast or SocketCAN."""
    if config.interface == "udp_multicast":
        group, port = udp_address(config.channel)
        return open_udp(group, port, UDP_RECEIVE_BUFFER)
    if config.interface == "socketcan":
        return open_socketcan(config.channel)
    raise ValueError(f"the core speaks udp_multicast and socketcan, not {config.interface}")


class CoreCycle:
    """Parameters: the bus's ``BusConfig``, the force frame's
    (COB-ID, length), and per drive its configured COB-IDs (layout -> COB-ID)."""

    def __init__(self, config, sensor: tuple[int, int], cob_ids: list[dict]):
        self.n, self.sensor_length = config.joints, sensor[1]
        self.bus = CoreBus(layout(config, sensor, cob_ids), open_transport(config))
        self.latency: list[float] = []  # the stop's cycles' (the run's are the arm's)
        self.released = None  # called with the last counts when the bus goes back (``close``)

    def heartbeat_sent(self) -> float:
        return self.bus.stats().heartbeat_sent

    def send(self, k: int, command: tuple[int, list[int]] | None) -> None:
        self.bus.send(k, command)

    def collect(self, deadline: float) -> Received:
        rx = self.bus.collect(deadline)
        if rx.latency >= 0:
            self.latency.append(rx.latency)
        n = self.n
        return Received([(rx.position[i], rx.velocity[i]) if rx.motion_ok[i] else None for i in range(n)],
                        [(rx.statusword[i], rx.torque_actual[i]) if rx.status_ok[i] else None for i in range(n)],
                        bytes(rx.sensor)[:self.sensor_length] if rx.sensor_ok else None,
                        send_error_text(rx.send_error, rx.send_error_what) if rx.send_error else None,
                        None if rx.sync < 0 else rx.sync)

    def close(self) -> HcBusStats:
        """Release the bus (its socket); returns its last counts."""
        stats = HcBusStats.from_buffer_copy(self.bus.stats())
        self.bus.close()
        if self.released is not None:
            self.released(stats)
        return stats
