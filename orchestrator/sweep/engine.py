"""Runs as Dask tasks: a ``LocalCluster`` on this machine (one single-threaded worker
process per core, on 127.0.0.1), or an existing cluster by its scheduler's address.
Dask does the scheduling, the retries when a worker dies, and the dashboard; this
module only starts or joins the cluster, sets its workers up (``worker.WorkerSetup``:
the shipped files and the FMU pool) and hands out tasks as they finish.

Knows only the engine (``orchestrator.cosim``). It is the one driver of a matrix of
runs: a sweep (``run``), paper A's tables (``experiments.reproduce``) and paper B's runs
(``experiments.paper_b.runs``) all use a caller's cluster or start their own
(``cluster or Cluster(...)``) and run their tasks with ``Cluster.runs`` (a progress bar over ``Cluster.map``), and none has
cluster, progress or mapping code of its own.
"""
from __future__ import annotations

import hashlib
import logging
import os
import time
from pathlib import Path

from tqdm import tqdm

from ..cosim import CosimError, fmu_dir, native_library, native_source, scenario_dir, search_environment
from .worker import PLUGIN_NAME, Bundle, WorkerSetup

WINDOW_PER_WORKER = 64   # tasks in flight per worker: enough to keep it busy, few enough for 10^5 runs
# Local workers' housekeeping, less often: the statistical profiler (every 10 ms), the event
# loop's tick (20 ms), the system and memory monitors (0.5 s, 0.1 s). Each takes the GIL from
# the run in progress; with them a 5 s EX2 run took 30 ms on its worker instead of 23 ms.
LOCAL_WORKER_CONFIG = {"distributed.worker.profile.enabled": False, "distributed.admin.tick.interval": "1s",
                       "distributed.admin.system-monitor.interval": "5s",
                       "distributed.worker.memory.monitor-interval": "1s"}


class Cluster:
    """A Dask client on a local or remote cluster, with the workers set up.

    Parameters
    ----------
    workers : worker processes of a local cluster (default: one per core)
    scheduler : the address of an existing cluster's scheduler (``tcp://host:8786``);
        its workers get the FMUs, scenario files and native library shipped
    ship : ship the files to a local cluster too (a test of the remote path)
    folders : scenario folders to ship besides the scenario folder
    fmus : FMU files to ship besides the FMU folder's (those a sweep's scenarios name by path)
    quiet : keep Dask's log below errors
    """

    def __init__(self, *, workers: int | None = None, scheduler: str | None = None, ship: bool | None = None,
                 folders=(), fmus=(), quiet: bool = True):
        if workers is not None and scheduler is not None:
            raise CosimError("--workers starts a local cluster; an existing cluster (--scheduler) has its own workers")
        if workers is not None and workers < 1:
            raise CosimError(f"--workers must be at least 1, got {workers}")
        self.workers_wanted = workers or os.cpu_count() or 1
        self.scheduler = scheduler
        self.ship = scheduler is not None if ship is None else ship
        self.folders = [Path(f) for f in folders]
        self.fmus = [Path(f) for f in fmus]
        self.quiet = quiet
        self.client = self.cluster = None
        self.bundle_bytes = 0
        self._depth = 0   # nested ``with`` blocks (``__enter__``)

    # ------------------------------------------------------------------ lifetime
    def __enter__(self) -> "Cluster":
        """Start or join the cluster; a cluster entered already is entered once more and
        stays up until its first ``with`` ends. So a driver given a caller's cluster
        (``cluster or Cluster(...)``) uses it as it is and leaves it to the caller."""
        if self._depth:
            self._depth += 1
            return self
        from distributed import Client, LocalCluster
        level = logging.ERROR if self.quiet else logging.WARNING
        for name in ("distributed", "bokeh", "tornado"):
            logging.getLogger(name).setLevel(level)
        try:
            if self.scheduler is None:
                import dask
                with dask.config.set(LOCAL_WORKER_CONFIG):
                    self.cluster = LocalCluster(n_workers=self.workers_wanted, threads_per_worker=1, processes=True,
                                                host="127.0.0.1", dashboard_address="127.0.0.1:0", silence_logs=level)
                self.client = Client(self.cluster)
            else:
                try:
                    self.client = Client(self.scheduler, timeout="20s")
                except OSError as e:
                    raise CosimError(f"--scheduler {self.scheduler}: cannot connect: {e}") from None
            setup = WorkerSetup(self._bundle()) if self.ship else WorkerSetup(env=_local_env())
            self.client.register_plugin(setup, name=PLUGIN_NAME)
        except BaseException:
            self._close()
            raise
        self._depth = 1
        return self

    def __exit__(self, *exc) -> None:
        self._depth = max(0, self._depth - 1)
        if not self._depth:
            self._close()

    def _close(self) -> None:
        if self.client is not None:
            self.client.close()
            self.client = None
        if self.cluster is not None:
            self.cluster.close()
            self.cluster = None

    def _bundle(self) -> Bundle:
        try:
            folder = fmu_dir()
        except CosimError:  # no FMU folder: the scenarios name their FMUs by path, and those are shipped
            folder = None
        bundle = Bundle.collect(folder, self.folders, scenario_dir(), native_library(), native_source(), self.fmus)
        self.bundle_bytes = bundle.size()
        return bundle

    def ship_fmus(self, paths) -> None:
        """Ship these FMU files too, to a cluster entered before they were known (a
        sweep on a caller's cluster): the workers' setup runs again with them."""
        new = [Path(p) for p in paths if Path(p) not in self.fmus]
        if not new:
            return
        self.fmus += new
        if self.ship and self.client is not None:
            self.client.register_plugin(WorkerSetup(self._bundle()), name=PLUGIN_NAME)

    # ------------------------------------------------------------------ what it is
    @property
    def address(self) -> str:
        return self.client.scheduler.address

    @property
    def dashboard(self) -> str | None:
        try:
            return self.client.dashboard_link
        except Exception:  # a scheduler without the dashboard
            return None

    def worker_count(self) -> int:
        return len(self.client.scheduler_info(n_workers=-1)["workers"]) if self.client else 0

    def wait_for_workers(self, n: int = 1, timeout: float = 60.0) -> None:
        try:
            self.client.wait_for_workers(n, timeout=timeout)
        except TimeoutError:
            raise CosimError(f"{self.address}: no worker joined within {timeout:g} s") from None

    def describe(self) -> dict:
        return {"scheduler": self.address, "local": self.scheduler is None, "workers": self.worker_count(),
                "dashboard": self.dashboard, "shipped_bytes": self.bundle_bytes if self.ship else 0}

    # ------------------------------------------------------------------ tasks
    def map(self, fn, items: list, *, keys: list[str] | None = None, timeout: float | None = None,
            window: int | None = None, batch: int = 1):
        """Run ``fn(item)`` for every item; yield ``(index, result)`` as each finishes, or
        ``(index, exception)`` for an item whose task Dask gave up on (its workers died
        too often). A task runs `batch` consecutive items, one after another on its
        worker: a task costs the scheduler and the transfer ~1.5 ms, a batch pays that
        once. At most `window` tasks are in flight (default ``WINDOW_PER_WORKER`` per
        worker), so a matrix of any size fits the scheduler."""
        from distributed import as_completed
        if not items:
            return
        if batch < 1:
            raise ValueError(f"batch must be at least 1, got {batch}")
        self.wait_for_workers(1)
        window = window or WINDOW_PER_WORKER * max(1, self.worker_count())
        deadline = None if timeout is None else time.monotonic() + timeout
        chunks = iter([list(range(i, min(i + batch, len(items)))) for i in range(0, len(items), batch)])
        members = {}
        done = as_completed()

        def submit_next() -> None:
            chunk = next(chunks, None)
            if chunk is None:
                return
            if batch == 1:
                future = self.client.submit(fn, items[chunk[0]], key=keys[chunk[0]] if keys else None, pure=False)
            else:
                future = self.client.submit(_run_batch, fn, [items[i] for i in chunk], pure=False,
                                            key=_batch_key([keys[i] for i in chunk]) if keys else None)
            members[future.key] = chunk
            done.add(future)

        for _ in range(window):
            submit_next()
        while members:
            left = None if deadline is None else max(0.0, deadline - time.monotonic())
            future = _next(done, left)
            chunk = members.pop(future.key)
            try:
                results = future.result()
                results = [results] if batch == 1 else results
            except Exception as e:  # KilledWorker and the like: the task did not run to its end
                results = [e] * len(chunk)
            future.release()
            submit_next()
            yield from zip(chunk, results)


    def runs(self, fn, items: list, *, desc: str, progress: bool = True, keys: list[str] | None = None,
             timeout: float | None = None, batch: int = 1, errors: str = "yield", status=None, leave: bool = False):
        """``map`` with a progress bar of one tick per item: yield ``(index, result)`` as
        each item finishes. An item whose task was lost (``map``) yields its exception
        with ``errors="yield"`` (the caller records it, e.g. a sweep's row) and raises it
        with ``errors="raise"`` (a table that needs every run). A run's own failure is
        what `fn` makes of it: a result that says so, or an exception. `status`, if
        given, is called after each item and returns the bar's postfix (a dict)."""
        if errors not in ("yield", "raise"):
            raise ValueError(f"errors must be 'yield' or 'raise', got {errors!r}")
        bar = tqdm(total=len(items), desc=desc, unit="run", disable=not progress, leave=leave, dynamic_ncols=True)
        try:
            for i, result in self.map(fn, items, keys=keys, timeout=timeout, batch=batch):
                if errors == "raise" and isinstance(result, BaseException):
                    raise result
                yield i, result
                bar.update(1)
                if status is not None:
                    bar.set_postfix(status())
        finally:
            bar.close()


def _batch_key(keys: list[str]) -> str:
    """A task's key from all its items' keys: two batches that share a first item (two
    sweeps on one scheduler, or a resumed one beside its first run) never share a key,
    so Dask cannot hand one batch's results to the other."""
    digest = hashlib.sha256("\n".join(keys).encode()).hexdigest()[:16]
    return f"{keys[0]}+{len(keys) - 1}-{digest}"


def _run_batch(fn, items: list) -> list:
    """A task of several items: fn of each, in order (fn handles its own failures)."""
    return [fn(item) for item in items]


def batch_size(runs: int, workers: int, tasks_per_worker: int = 4, largest: int = 16) -> int:
    """Runs per task: about `tasks_per_worker` tasks per worker, so that the last tasks
    of a worker are a small share of its work and a slow worker is caught up by the
    others, and at most `largest` runs, so that progress is reported often and a lost
    task costs little to redo."""
    return max(1, min(largest, -(-runs // (max(1, workers) * tasks_per_worker))))


def _local_env() -> dict[str, str]:
    """The client's folders as it resolved them, for workers that share its filesystem
    (the same files; a lookup costs no path resolution)."""
    env = {}
    for place, find in (("fmus", fmu_dir), ("scenarios", scenario_dir)):
        try:
            env.update(search_environment(**{place: find()}))
        except CosimError:  # not there: the workers look (and fail) as the client would
            pass
    env.update(search_environment(library=native_library()))
    return env


def _next(done, timeout: float | None):
    if timeout is None:
        return next(done)
    start = time.monotonic()
    while True:
        batch = done.next_batch(block=False)
        if batch:
            for extra in batch[1:]:
                done.add(extra)  # put back; taken one at a time
            return batch[0]
        if time.monotonic() - start > timeout:
            raise TimeoutError(f"no task finished within {timeout:g} s")
        time.sleep(0.01)
