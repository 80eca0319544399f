"""One CiA 402 drive on the bridge's bus: its SDO configuration (cyclic synchronous
torque, torque scaling and limits, quick-stop option, SYNC counter, heartbeat producer
and consumer, the PDO mapping), its steps of the arming (``watch_bridge``, ``check``,
``enable``: ``CanArm.arm`` runs them as one transaction), disabling, and what it
reports on its own (heartbeat, EMCY).

canopen's rough edges, and how this avoids them: ``setup_pdos`` asserts on a substring
of the NMT state, so each PDO map is configured here and saved by SDO; the ``op_mode``
setter swallows its timeout, so 0x6060 is written by SDO and 0x6061 read back; the
402 walk reads the statusword from canopen's TPDO cache, which this bridge never fills
(it collects its TPDOs itself), so ``Node402`` reads it by SDO without canopen's
warning on every read.
"""
from __future__ import annotations

import time

import can
from canopen.nmt import NMT_STATES
from canopen.profiles.p402 import BaseNode402, State402
from canopen.sdo.exceptions import SdoError

from orchestrator.cosim import ComponentError

from ..files import drive_dictionary
from ..protocol import pdo
from .safety import ArmingError

SDO_TIMEOUT = 0.3  # s per SDO request during configuration
QUICK_STOP_THEN_DISABLE = 2  # 0x605A option code: quick stop, then SWITCH ON DISABLED
DISABLED = ("SWITCH ON DISABLED", "READY TO SWITCH ON", "SWITCHED ON")  # no torque: no need to disable


def state_of(statusword: int) -> str:
    """The CiA 402 state a statusword says (canopen's patterns)."""
    return next((s for s, (mask, value) in State402.SW_MASK.items() if statusword & mask == value), "UNKNOWN")


class Node402(BaseNode402):
    """canopen's CiA 402 node with the statusword read by SDO (see the module doc)."""

    @property
    def statusword(self) -> int:
        return self.sdo[pdo.STATUSWORD].raw


class Drive:
    """One drive: configuration, arming and disabling by SDO, heartbeat and EMCY.

    Parameters
    ----------
    network : the bus's canopen network (connected or not yet)
    index : the drive's joint (0-based) in `config`
    config : the bus's configuration (``protocol.config.BusConfig``)
    owner : the bridge's instance name, for errors
    """

    def __init__(self, network, index: int, config, owner: str):
        self.id, self.index, self.config, self.owner = config.node_ids[index], index, config, owner
        self.node = Node402(self.id, drive_dictionary(self.id))
        self.node.sdo.RESPONSE_TIMEOUT = SDO_TIMEOUT
        network.add_node(self.node)
        self.statusword = 0           # the latest, from the status TPDO or by SDO
        self.enabled = False          # walked to OPERATION ENABLED and not disabled since
        self.touched = False          # the arming sent it a command (or found it enabled): it may be enabled
        self.monitored: float | None = None  # perf_counter time its heartbeat consumer was confirmed watching
        self.emcy: list = []          # EMCY received and not yet seen by the watchdogs
        self.heartbeat: tuple[float, int] | None = None  # (perf_counter time, NMT state) of the last one
        self.heartbeat_gap = 0.0      # longest interval between two heartbeats, s
        self.node.emcy.add_callback(self.emcy.append)
        self.node.nmt.add_heartbeat_callback(self._on_heartbeat)

    # ---------------------------------------------------------------- configuration
    def configure(self, joints, layouts=pdo.COMPACT) -> dict:
        """The SDO configuration (the drive in NMT pre-operational): check the device
        type; write CST mode, rated and max torque (`joints`: ``JointScaling``), the
        quick-stop option, the SYNC counter overflow and the heartbeat producer and
        consumer; then map and save the PDOs of `layouts`.

        Returns
        -------
        Each layout's COB-ID. canopen's own handling of those frames is unsubscribed:
        the bridge collects the cycle itself.
        """
        cfg, sc, i = self.config, self.config.safety, self.index
        device_type = self.read(pdo.DEVICE_TYPE)
        if device_type & 0xFFFF != 402:
            raise self._error(f"node {self.id} has device type 0x{device_type:08X}, not a CiA 402 drive")
        writes = [(pdo.MODES_OF_OPERATION, 0, pdo.CYCLIC_SYNCHRONOUS_TORQUE, 1, True),
                  (pdo.RATED_TORQUE, 0, joints.rated_mNm[i], 4, False),
                  (pdo.MAX_TORQUE, 0, joints.max_permille[i], 2, False),
                  (pdo.QUICK_STOP_OPTION, 0, QUICK_STOP_THEN_DISABLE, 2, True),
                  (pdo.SYNC_OVERFLOW, 0, pdo.sync_overflow(cfg.status_every), 1, False),
                  (pdo.PRODUCER_HEARTBEAT, 0, sc.heartbeat_ms, 2, False),
                  (pdo.CONSUMER_HEARTBEAT, 1, (cfg.master_id << 16) | sc.heartbeat_timeout_ms, 4, False)]
        for index, sub, value, size, signed in writes:
            self.write(index, sub, value.to_bytes(size, "little", signed=signed))
        self.node.tpdo.read(from_od=True)
        self.node.rpdo.read(from_od=True)
        cob_ids = {}
        for layout in layouts:
            m = (self.node.rpdo if layout.kind == "rpdo" else self.node.tpdo)[layout.number]
            m.clear()
            for index, _ in layout.objects:
                m.add_variable(index)
            m.cob_id = layout.cob_base + self.id
            m.trans_type = cfg.status_every if layout.every_status else 1
            if layout.kind == "tpdo":
                m.sync_start_value = pdo.status_start(i, cfg.status_every) if layout.every_status else 0
            m.enabled = True
            try:
                m.save()
            except SdoError as e:
                raise self._error(f"drive {self.id}: writing {layout.name} failed: {e}") from None
            self.node.network.unsubscribe(m.cob_id)
            cob_ids[layout] = m.cob_id
        return cob_ids

    # ---------------------------------------------------------------- arming
    def watch_bridge(self) -> None:
        """Set the drive's heartbeat consumer to the bridge (0x1016:1: the bridge's node
        and the consumer time) and read it back: it starts watching at the bridge's next
        heartbeat. Set again at each arming, since a roll-back or a disable switches it
        off."""
        sc = self.config.safety
        expected = (self.config.master_id << 16) | sc.heartbeat_timeout_ms
        self.write_sdo(pdo.CONSUMER_HEARTBEAT, 1, expected.to_bytes(4, "little"))
        value = self.read_sdo(pdo.CONSUMER_HEARTBEAT, 1)
        if value != expected:
            raise ArmingError(f"drive {self.id}'s heartbeat consumer reads back 0x{value:08X}, not 0x{expected:08X} "
                              f"(node {self.config.master_id}, {sc.heartbeat_timeout_ms} ms)")

    def check(self) -> str:
        """Before any drive is enabled, and after a heartbeat of the bridge that followed
        ``watch_bridge``: the drive's own heartbeat is recent (or comes within one
        consumer time: this process may have been stalled) and says NMT operational,
        it is in cyclic synchronous torque and not in FAULT; then its target torque is
        set to zero (0x6071), which a drive in cyclic synchronous torque applies as soon
        as it is enabled, until the run's first RPDO (a value left from an earlier run
        would act). Its answers by SDO came after that heartbeat, so its consumer is
        watching (``monitored``). A drive found with torque (not in a disabled state)
        counts as touched: a roll-back disables it. Returns its state."""
        timeout = self.config.safety.heartbeat_timeout_ms
        give_up = time.perf_counter() + timeout * 1e-3  # one consumer time for a late one (a stalled receiver)
        while (seen := self.heartbeat) is None or time.perf_counter() - seen[0] > timeout * 1e-3:
            if time.perf_counter() > give_up:
                age = "never" if seen is None else f"{(time.perf_counter() - seen[0]) * 1e3:.0f} ms ago"
                raise ArmingError(f"drive {self.id} sends no heartbeat (last {age}, timeout {timeout} ms)")
            time.sleep(1e-3)
        if NMT_STATES.get(seen[1]) != "OPERATIONAL":
            raise ArmingError(f"drive {self.id} reports NMT state {NMT_STATES.get(seen[1], 'unknown')}, not operational")
        mode = self.read_sdo(pdo.MODES_DISPLAY, signed=True)
        if mode != pdo.CYCLIC_SYNCHRONOUS_TORQUE:
            raise ArmingError(f"drive {self.id} is in mode {mode}, not cyclic synchronous torque "
                              f"({pdo.CYCLIC_SYNCHRONOUS_TORQUE}); refusing to enable it")
        self.statusword = self.read_sdo(pdo.STATUSWORD)
        state = state_of(self.statusword)
        if state in ("FAULT", "FAULT REACTION ACTIVE"):
            raise ArmingError(f"drive {self.id} is in FAULT (error code 0x{self.read_sdo(pdo.ERROR_CODE):04X}); "
                              "clear the fault before arming")
        if state not in DISABLED:
            self.touched = True
        self.write_sdo(pdo.TARGET_TORQUE, 0, (0).to_bytes(2, "little", signed=True))
        self.monitored = time.perf_counter()
        return state

    def enable(self) -> None:
        """Walk the CiA 402 state machine to OPERATION ENABLED (canopen's walk, each
        step by SDO), then read the statusword back. The drive counts as touched from
        the first command on, whatever the walk then says."""
        start = state_of(self.statusword)
        self.touched = True
        try:
            self.node.state = "OPERATION ENABLED"
        except (RuntimeError, ValueError) as e:  # canopen's walk: a timeout, or a transition it has no path for
            try:
                where = f" (it is {state_of(self.read_sdo(pdo.STATUSWORD))})"
            except ArmingError:
                where = ""
            raise ArmingError(f"drive {self.id} did not reach OPERATION ENABLED from {start}: {e}{where}") from None
        self.statusword = self.read_sdo(pdo.STATUSWORD)
        if state_of(self.statusword) != "OPERATION ENABLED":
            raise ArmingError(f"drive {self.id} reports {state_of(self.statusword)} after its walk to OPERATION "
                              "ENABLED")
        self.enabled = True

    def disable_voltage(self) -> str | None:
        """Disable voltage by SDO: the end of every safe stop, and of a roll-back (then
        ``consumer_off``: a disabled drive has no torque to drop, and it must not fault
        when the bridge leaves the bus, or the next arming would refuse it; if disabling
        fails the consumer stays on: it is what stops the drive then). Returns why it
        failed, if it did: the bus may be the reason the arm stopped."""
        self.enabled = self.touched = False
        try:
            self.node.sdo.download(pdo.CONTROLWORD, 0, State402.CW_DISABLE_VOLTAGE.to_bytes(2, "little"))
        except Exception as e:
            return _reason(e)
        return None

    def consumer_off(self) -> str | None:
        """0x1016:1 = 0: the drive no longer watches the bridge's heartbeat. Returns
        why that failed, if it did."""
        try:
            self.node.sdo.download(pdo.CONSUMER_HEARTBEAT, 1, (0).to_bytes(4, "little"))
        except Exception as e:
            return f"switching its heartbeat consumer off failed: {_reason(e)}"
        self.monitored = None
        return None

    # ---------------------------------------------------------------- heartbeat
    def _on_heartbeat(self, state: int) -> None:
        now = time.perf_counter()
        if self.heartbeat is not None:
            self.heartbeat_gap = max(self.heartbeat_gap, now - self.heartbeat[0])
        self.heartbeat = (now, state)

    @property
    def operational(self) -> bool:
        """The drive's last heartbeat says NMT operational."""
        return self.heartbeat is not None and NMT_STATES.get(self.heartbeat[1]) == "OPERATIONAL"

    # ---------------------------------------------------------------- SDO
    def read_sdo(self, index: int, sub: int = 0, *, signed: bool = False) -> int:
        """An object by SDO, as an integer, during the arming; a failure is an
        ``ArmingError`` naming the drive and the object."""
        try:
            return int.from_bytes(self.node.sdo.upload(index, sub), "little", signed=signed)
        except (SdoError, can.CanError) as e:
            raise ArmingError(f"drive {self.id}: SDO read 0x{index:04X}:{sub} failed: {_reason(e)}") from None

    def write_sdo(self, index: int, sub: int, data: bytes) -> None:
        """An object by SDO, during the arming; as ``read_sdo``."""
        try:
            self.node.sdo.download(index, sub, data)
        except (SdoError, can.CanError) as e:
            raise ArmingError(f"drive {self.id}: SDO write 0x{index:04X}:{sub} failed: {_reason(e)}") from None

    def read(self, index: int, sub: int = 0, *, signed: bool = False) -> int:
        """An object by SDO, as an integer; a failure is a ``ComponentError`` naming it."""
        try:
            return int.from_bytes(self.node.sdo.upload(index, sub), "little", signed=signed)
        except (SdoError, can.CanError) as e:
            raise self._error(f"drive {self.id}: SDO read 0x{index:04X}:{sub} on {self.config.interface}:"
                              f"{self.config.channel} failed: {e}") from None

    def write(self, index: int, sub: int, data: bytes) -> None:
        """An object by SDO; a failure is a ``ComponentError`` naming it."""
        try:
            self.node.sdo.download(index, sub, data)
        except (SdoError, can.CanError) as e:
            raise self._error(f"drive {self.id}: SDO write 0x{index:04X}:{sub} failed: {e}") from None

    def _error(self, detail: str) -> ComponentError:
        return ComponentError(self.owner, "initialize", None, detail)


def _reason(error: BaseException) -> str:
    """An exception on one line: its message, or its type when it has none."""
    text = " ".join(str(error).split())
    return text or type(error).__name__
