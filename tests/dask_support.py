"""Dask processes started by the ``dask`` command line on 127.0.0.1 for the tests of
remote sweeps: a scheduler and workers whose environment points the FMU, scenario and
native-library folders at nothing and whose working folder is empty, so that they can
only run what the client ships them. Each is ended by its own PID."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from orchestrator.cosim.paths import FMU_DIR_ENV, LIB_DIR_ENV, SCENARIO_DIR_ENV

DASK = Path(sys.executable).with_name("dask")


class Processes:
    """The scheduler and workers a test module starts; each ended by its own PID."""

    def __init__(self, root: Path):
        self.root = root
        self.scheduler_file = root / "scheduler.json"
        self.env = {**os.environ, FMU_DIR_ENV: str(root / "no-fmus"), SCENARIO_DIR_ENV: str(root / "no-scenarios"),
                    LIB_DIR_ENV: str(root / "no-lib"), "DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED": "False"}
        self.procs: list[subprocess.Popen] = []
        self.workers: dict[str, subprocess.Popen] = {}

    def start(self, *args, log: str, prefix=()) -> subprocess.Popen:
        """``dask ARGS``, run by `prefix` (a command that ends by exec'ing its arguments,
        so that the PID is the Dask process's)."""
        out = open(self.root / f"{log}.log", "w")
        proc = subprocess.Popen([*prefix, str(DASK), *args], cwd=self.root, env=self.env, stdout=out,
                                stderr=subprocess.STDOUT)
        self.procs.append(proc)
        return proc

    def scheduler(self) -> str:
        self.start("scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard", "--scheduler-file",
                   str(self.scheduler_file), log="scheduler")
        deadline = time.monotonic() + 60
        while not self.scheduler_file.is_file():
            assert time.monotonic() < deadline, (self.root / "scheduler.log").read_text()
            time.sleep(0.1)
        time.sleep(0.2)
        return json.loads(self.scheduler_file.read_text())["address"]

    def worker(self, name: str, prefix=()) -> subprocess.Popen:
        env_cache = self.root / f"cache-{name}"
        self.env["EXO_COSIM_WORKER_CACHE"] = str(env_cache)
        proc = self.start("worker", "--scheduler-file", str(self.scheduler_file), "--nthreads", "1", "--no-nanny",
                          "--no-dashboard", "--host", "127.0.0.1", "--name", name, "--local-directory",
                          str(self.root / f"scratch-{name}"), log=f"worker-{name}", prefix=prefix)
        self.workers[name] = proc
        return proc

    def wait_for_workers(self, n: int) -> dict:
        from distributed import Client
        with Client(scheduler_file=str(self.scheduler_file), timeout=30) as client:
            client.wait_for_workers(n, timeout=60)
            return {w["name"]: address for address, w in client.scheduler_info(n_workers=-1)["workers"].items()}

    def end(self) -> None:
        for proc in reversed(self.procs):
            if proc.poll() is None:
                os.kill(proc.pid, signal.SIGTERM)
        for proc in self.procs:
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                os.kill(proc.pid, signal.SIGKILL)
                proc.wait(timeout=10)
