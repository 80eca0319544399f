"""A simulated exoskeleton in a child process, for buses that span processes
(udp_multicast in a private network namespace): the parent's handle
(``ChildExoskeleton``) and the child's main (``python -m hw_bridge.sim.process
SPEC.json``). The spec holds the can table, the physics scenario, its prepared
parameters and the device-side faults; the child writes its report (with its log)
beside the spec when it is stopped. The child ends with its parent: the parent stops
it by its PID (SIGTERM, ``stop``), and the kernel sends it SIGTERM when the parent
ends in any other way (a crash, SIGKILL: ``PR_SET_PDEATHSIG``). A child that ends
before it is stopped is reported by the parent (``exited``)."""
from __future__ import annotations

import argparse
import ctypes
import gc
import json
import logging
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from orchestrator.cosim import ComponentError, Table, atomic_path, parse, write_json

from ..files import read_json
from ..protocol.config import parse as parse_can
from ..runtime.rt import BRIDGE_PRIORITY, enable_realtime, lock_memory, switch_interval
from .exoskeleton import SimExoskeleton
from .faults import FaultPlan

READY = "ready"
PR_SET_PDEATHSIG = 1  # <sys/prctl.h>
# SCHED_FIFO below the bridge: every frame the bridge sends wakes the device, which at a
# higher priority (60 until issue 28) took the bridge's CPU in the middle of its sends and
# delayed the other bus's SYNC and its own reception. Below it, the device answers while the
# bridge waits for the answers (docs/hardware.md: 2 arms 901 -> 949 Hz, late cycles
# 18.7 -> 0.2 %; 1 arm 0.10 -> 0 %, 5 s runs here)
DEVICE_PRIORITY = BRIDGE_PRIORITY - 10
START_TIMEOUT = 60.0  # s for the child to load its FMUs and open the bus
STOP_TIMEOUT = 20.0


def child_spec(name: str, instance, source, physics, parameters: dict, faults: FaultPlan, *,
               core: bool = True) -> dict:
    """What the child needs: the arm `instance`'s can table (as written, with `source`
    for its relative paths), the `physics` scenario, its `parameters`, the faults, and
    whether its run cycle may be served in the HIL core (`core`)."""
    return {"can": instance.raw_options, "source": str(source), "where": f"instances.{name}.can", "arm": name,
            "physics": physics.raw, "parameters": parameters, "faults": faults.device_side(), "core": core}


class ChildExoskeleton:
    """The parent's side: start the child and wait until it answers on the bus; stop it
    and read its report. Start it from the thread that lives as long as the run (the main
    thread: ``hil`` does): the kernel's SIGTERM follows the end of the thread that started
    the child, not of the whole process.

    Parameters
    ----------
    name : the arm's instance name
    spec : ``child_spec(...)``
    """

    def __init__(self, name: str, spec: dict):
        self.name = name
        self._dir = Path(tempfile.mkdtemp(prefix=f"simexo-{name}-"))
        self._spec = self._dir / "spec.json"
        self._output = self._dir / "spec.log"
        self._final: dict | None = None
        self._gone: str | None = None  # exited()'s line, once the child is found gone
        with atomic_path(self._spec) as tmp:
            # not write_json: that sorts keys, and the order of the instances breaks Gauss-Seidel ties
            tmp.write_text(json.dumps(dict(spec, parent=os.getpid())))
        with open(self._output, "w") as sink:  # a file, not a pipe: a full pipe would block the device mid-run
            # a session of its own: a Ctrl-C or SIGTERM to the terminal's process group reaches
            # the bridge, whose safe stop needs the device still answering; the parent stops it
            self._proc = subprocess.Popen([sys.executable, "-m", __name__, str(self._spec)], stdout=sink,
                                          stderr=subprocess.STDOUT, text=True, start_new_session=True)
        deadline = time.monotonic() + START_TIMEOUT
        while time.monotonic() < deadline and self._proc.poll() is None:
            if READY in self._output.read_text().split():
                return
            time.sleep(0.05)
        self._proc.kill()
        self._proc.wait()
        output = self._output.read_text()[-2000:]
        shutil.rmtree(self._dir, ignore_errors=True)  # what it wrote is in the error
        raise ComponentError(name, "start the simulated exoskeleton", None, output)

    @property
    def pid(self) -> int:
        return self._proc.pid

    def exited(self) -> str | None:
        """None while the child runs (or once it was stopped); else what became of it, in
        one line with the last line it wrote."""
        if self._gone is not None or self._final is not None or (code := self._proc.poll()) is None:
            return self._gone  # asked every cycle until the safe stop ends: the log is read once
        how = f"was killed by {signal.Signals(-code).name}" if code < 0 else f"exited with code {code}"
        last = self._output.read_text().strip().splitlines()[-1:] or ["no output"]
        self._gone = f"the simulated exoskeleton of {self.name} (pid {self.pid}) {how} before it was stopped: {last[0]}"
        return self._gone

    def stop(self) -> dict:
        """Stop the child (SIGTERM); its final report with the log. Idempotent."""
        if self._final is None:
            if (gone := self.exited()):
                self._final = {"error": gone, "log": []}
                return self._final
            self._proc.terminate()
            try:
                self._proc.wait(timeout=STOP_TIMEOUT)
            except subprocess.TimeoutExpired:
                self._proc.kill()
                self._proc.wait()  # reaped, not left a zombie
                self._final = {"error": f"did not stop within {STOP_TIMEOUT:g} s (its output: {self._output})",
                               "log": []}
                return self._final
            report = self._spec.with_suffix(".report.json")
            if report.exists():
                self._final = read_json(report)
                shutil.rmtree(self._dir, ignore_errors=True)
            else:  # its folder kept for a look: the error says where
                self._final = {"error": f"no report ({self._output}): " + self._output.read_text()[-2000:],
                               "log": []}
        return self._final


def main(argv=None) -> int:
    """``python -m hw_bridge.sim.process SPEC.json``: run a simulated exoskeleton until
    killed (SIGTERM/SIGINT) or its parent is gone, then write its report beside the spec."""
    ap = argparse.ArgumentParser(prog="python -m hw_bridge.sim.process", description=main.__doc__)
    ap.add_argument("spec", type=Path)
    args = ap.parse_args(argv)
    spec = read_json(args.spec)
    logging.basicConfig(level=logging.WARNING, format="sim: %(message)s")
    config = parse_can(Table(spec["can"], spec["source"], spec["where"]))
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    _end_with_parent(spec["parent"], stop)
    with switch_interval():
        print(f"simulated exoskeleton on {config.interface}:{config.channel}: {enable_realtime(DEVICE_PRIORITY)}", flush=True)
        sim = SimExoskeleton(config, spec["arm"], parse(spec["physics"], spec["source"]), spec["parameters"],
                             FaultPlan.from_dict(spec["faults"]))
        try:
            sim.start(notifier=False)
            gc.collect()
            gc.freeze()
            gc.disable()  # a device answers within a cycle: no collection pause (its log only grows)
            # its FMUs' code and data resident before the run: the first physics step of the run
            # was 0.85 ms on the SYNC's path, against 0.14 ms after, mostly page faults (issue 28)
            print(f"simulated exoskeleton: {lock_memory()}", flush=True)
            print(READY, flush=True)
            sim.serve(stop, core=spec["core"])
        finally:
            report = sim.stop()
    write_json(args.spec.with_suffix(".report.json"), dict(report, pid=os.getpid()))
    return 0


def _end_with_parent(parent: int, stop: threading.Event) -> None:
    """SIGTERM (which sets `stop`) once the parent is gone, from the kernel: the child has
    a session of its own, so no terminal's signal would reach it. A parent gone before
    this ran has left the child to another: stop at once."""
    if ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0):
        raise OSError(f"prctl(PR_SET_PDEATHSIG): {os.strerror(ctypes.get_errno())}")
    if os.getppid() != parent:
        stop.set()


if __name__ == "__main__":
    sys.exit(main())
