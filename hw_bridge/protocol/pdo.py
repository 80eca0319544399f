"""The PDO layout the bridge configures on each drive (CiA 402, cyclic synchronous torque).

Compact mapping, so that two joints and a force sensor fit on one 1 Mbit/s bus at 1 kHz
(``busload``): position and velocity every SYNC in one 8-byte TPDO; statusword and
torque actual in a 4-byte TPDO every ``status_every``-th SYNC, staggered between drives
through the SYNC start value (0x1800+n sub 6); controlword and target torque in one
4-byte RPDO. Faults also arrive at once by EMCY, so the slower statusword bounds only
the backup path. The full mapping (statusword every SYNC) is ``FULL``.

The CiA 301 / 402 object indices below are the ones the bridge configures and the
simulated drive implements (canopen names the state machine's values, not these).
"""
from __future__ import annotations

import struct
from dataclasses import dataclass

DEVICE_TYPE, ERROR_REGISTER, ERROR_CODE = 0x1000, 0x1001, 0x603F
CONTROLWORD, STATUSWORD = 0x6040, 0x6041
QUICK_STOP_OPTION = 0x605A
MODES_OF_OPERATION, MODES_DISPLAY = 0x6060, 0x6061
POSITION_ACTUAL, VELOCITY_ACTUAL = 0x6064, 0x606C
TARGET_TORQUE, MAX_TORQUE, RATED_TORQUE, TORQUE_ACTUAL = 0x6071, 0x6072, 0x6076, 0x6077
CONSUMER_HEARTBEAT, PRODUCER_HEARTBEAT, SYNC_OVERFLOW = 0x1016, 0x1017, 0x1019
CYCLIC_SYNCHRONOUS_TORQUE = 10


@dataclass(frozen=True)
class PdoLayout:
    """One PDO: its number, COB-ID base, mapped objects and schedule."""
    name: str
    kind: str                     # "rpdo" | "tpdo"
    number: int                   # 1-based PDO number
    cob_base: int                 # COB-ID = cob_base + node id
    objects: tuple[tuple[int, int], ...]  # (index, bits)
    every_status: bool = False    # sent every status_every-th SYNC instead of every SYNC

    @property
    def bytes(self) -> int:
        return sum(bits for _, bits in self.objects) // 8

    def codec(self, object_dictionary) -> struct.Struct:
        """The frame's layout as a struct (little endian, CiA 301), from the objects'
        data types in the EDS. The hot loop packs with it; canopen's PdoMap, which the
        tests check it against, builds the same bytes one variable at a time."""
        codes = {1: "?", 2: "b", 3: "h", 4: "i", 5: "B", 6: "H", 7: "I"}
        fmt = "".join(codes[object_dictionary[index].data_type] for index, _ in self.objects)
        return struct.Struct("<" + fmt)


COMMAND = PdoLayout("RPDO1 controlword+torque", "rpdo", 1, 0x200, ((CONTROLWORD, 16), (TARGET_TORQUE, 16)))
MOTION = PdoLayout("TPDO1 position+velocity", "tpdo", 1, 0x180, ((POSITION_ACTUAL, 32), (VELOCITY_ACTUAL, 32)))
STATUS = PdoLayout("TPDO2 statusword+torque", "tpdo", 2, 0x280, ((STATUSWORD, 16), (TORQUE_ACTUAL, 16)),
                   every_status=True)
COMPACT = (COMMAND, MOTION, STATUS)
FULL = (COMMAND, MOTION, PdoLayout(STATUS.name, "tpdo", 2, 0x280, STATUS.objects))


def status_start(drive_index: int, status_every: int) -> int:
    """SYNC start value of drive `drive_index`'s status TPDO: spread over the schedule."""
    if status_every == 1:
        return 0
    return 1 + (drive_index * status_every) // 2 % status_every


def sync_overflow(status_every: int) -> int:
    """SYNC counter overflow (0x1019): the counter runs 1..overflow, one schedule."""
    return max(status_every, 2)
