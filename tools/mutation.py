#!/usr/bin/env python3
"""Mutation testing of the Python modules that decide safety or a paper's number:
`make mutation` (tools/mutation.toml lists the modules, their tests and their budgets).

cosmic-ray makes the mutants (its operators, applied to the module on disk and put back
after each run); this driver decides which tests run against each one and when a mutant
counts as killed, so that the run cannot be fooled:

1. **Baseline.** The module's tests run unmutated, under pytest-cov with one coverage
   context per test. If any fails, the module is reported as *baseline fails* and none of
   its mutants is run: a test that fails anyway would kill every mutant.
2. **Covering tests.** A mutant runs only the tests that executed its statement in the
   baseline (the innermost statement holding the mutated line, as coverage counts lines).
   A statement run in a test's set-up (a fixture, maybe shared by the later tests of its
   file) runs every test of that file in the selection.
   A statement run only while the tests were imported (a ``def`` line, a module constant)
   runs the whole selection. A statement no test executed is a survivor without a run
   (*uncovered*), unless the module is marked ``subprocess = true``: its code also runs in
   processes coverage does not see, and such a mutant runs the whole selection.
3. **Kills.** The tests not marked ``timing_sensitive`` run first, stopping at the first failure: a
   failure, an error or a test module that no longer imports kills the mutant. Then the
   covering tests marked ``timing_sensitive`` (they depend on the machine's load) run; if they fail
   they run again, and only a second failure kills. A run past the timeout (30 s plus four
   times the whole baseline's time) is retried once with twice the time before it counts.
4. **Budget.** Mutants start until the module's budget (seconds) is spent; those left are
   reported as *not run*, never as killed.

Survivors listed in tools/mutation.toml under ``[[equivalent]]`` (module, operator, the
original line and why no test can tell the mutant apart) are reported with their reason and
left out of the score's denominator. The session databases and the summary
(``summary.json``) land in ``build/mutation/``.

    .venv/bin/python tools/mutation.py                     # every module
    .venv/bin/python tools/mutation.py -k metrics          # modules whose path contains "metrics"
    .venv/bin/python tools/mutation.py --list              # modules, targets and mutant counts, no runs
    .venv/bin/python tools/mutation.py --survivors         # the last survivors again (after adding tests),
                                                           # and the mutants a budget left not run
    .venv/bin/python tools/mutation.py --report            # the sessions' table and survivors, no runs

Exit status: 1 if a module's baseline fails or its score is below ``min_score``; 0 otherwise.
"""
from __future__ import annotations

import argparse
import ast
import difflib
import json
import os
import shutil
import signal
import sqlite3
import subprocess
import sys
import tempfile
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from coverage import CoverageData
from cosmic_ray.commands import init as cosmic_ray_init
from cosmic_ray.mutating import use_mutation
from cosmic_ray.plugins import get_operator
from cosmic_ray.work_db import WorkDB, use_db
from cosmic_ray.work_item import TestOutcome, WorkerOutcome, WorkResult

ROOT = Path(__file__).resolve().parent.parent
CONFIG = ROOT / "tools" / "mutation.toml"
OUT = ROOT / "build" / "mutation"
PYTEST = [sys.executable, "-m", "pytest", "-q", "--no-header", "-p", "no:cacheprovider", "-o", "addopts=",
          "--hypothesis-seed=0"]


@dataclass
class Target:
    path: str                       # the module, relative to the repository
    tests: list[str]                # the test files that cover it
    functions: list[str]            # mutate only these definitions (empty: the whole module)
    budget: float                   # seconds
    subprocess: bool = False        # its code also runs outside the test process
    equivalent: list[dict] = field(default_factory=list)

    @property
    def dotted(self) -> str:
        return self.path.removesuffix(".py").replace("/", ".")

    @property
    def stem(self) -> str:
        return self.dotted.replace(".", "_")


@dataclass
class Tally:
    """A module's outcome, read back from its session."""
    killed: int = 0
    survived: list = field(default_factory=list)   # (mutation, diff, why: None | "uncovered" | reason)
    not_run: int = 0
    incompetent: list = field(default_factory=list)
    baseline_failed: bool = False
    seconds: float = 0.0

    @property
    def equivalent(self) -> int:
        return sum(1 for _, _, why in self.survived if why not in (None, "uncovered"))

    @property
    def total(self) -> int:
        return self.killed + len(self.survived)

    @property
    def score(self) -> float:
        counted = self.total - self.equivalent
        return 100.0 * self.killed / counted if counted else 0.0


def load_config(path: Path = CONFIG) -> tuple[dict, list[Target]]:
    cfg = tomllib.loads(path.read_text())
    equivalents = cfg.get("equivalent", [])
    targets = [Target(path=m["path"], tests=m["tests"], functions=m.get("functions", []),
                      budget=float(m.get("budget", cfg["budget"])), subprocess=m.get("subprocess", False),
                      equivalent=[e for e in equivalents if e["module"] == m["path"]])
               for m in cfg["module"]]
    return cfg, targets


def statement_lines(source: str) -> dict[int, int]:
    """line -> the first line of the innermost statement holding it (the line coverage counts)."""
    first: dict[int, int] = {}
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.stmt) and not isinstance(node, ast.Module):
            # a compound statement's own lines are its header: its body's statements are inner ones
            for line in range(node.lineno, (node.end_lineno or node.lineno) + 1):
                if line not in first or first[line] < node.lineno:
                    first[line] = node.lineno
    return first


def definition_ranges(source: str, names: list[str]) -> list[tuple[int, int]]:
    """The line ranges (decorators included) of the functions and classes named."""
    ranges = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)) and node.name in names:
            start = min([node.lineno] + [d.lineno for d in node.decorator_list])
            ranges.append((start, node.end_lineno))
    missing = set(names) - {n.name for n in ast.walk(ast.parse(source)) if hasattr(n, "name")}
    if missing:
        raise SystemExit(f"mutation: no definition named {', '.join(sorted(missing))}: repoint tools/mutation.toml")
    return ranges


def run_pytest(args: list[str], timeout: float, tree: Path, env: dict | None = None
               ) -> tuple[int | None, str, float]:
    """pytest's exit code in `tree` (None past the timeout), its output and its time, in a
    fresh process. The tree's packages come first for the tests' subprocesses too
    (PYTHONPATH); no bytecode is written, so a mutant and the next can never share a stale
    .pyc."""
    env = dict(os.environ, PYTHONDONTWRITEBYTECODE="1", PYTHONPATH=str(tree), TMPDIR=str(own_tmp(tree)),
               **(env or {}))
    start = time.monotonic()
    proc = subprocess.Popen(PYTEST + args, cwd=tree, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, start_new_session=True)
    try:
        out, _ = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        out, _ = proc.communicate()
        return None, out, time.monotonic() - start
    return proc.returncode, out, time.monotonic() - start


def own_tmp(tree: Path) -> Path:
    """The runs' temporary folder, inside the scratch tree: a test that checks what the engine
    left in the temporary folder must not see what another process on the machine is doing
    there (a false failure in the baseline, a false kill after it)."""
    folder = tree / ".tmp"
    folder.mkdir(exist_ok=True)
    return folder


def preload(names: list[str]) -> None:
    """Import the third-party packages the tests use, once, before any fork: each mutant's
    run then pays for the project's modules and the tests, not for numpy and scipy (on two
    shared cores those imports cost more than most test selections). No module of the
    project is imported here, so every run imports the mutated one afresh."""
    import importlib
    for name in names:
        importlib.import_module(name)
        if name.split(".")[0] in ("orchestrator", "hw_bridge"):
            raise SystemExit(f"mutation: preload {name!r} is the project's own code")


def fork_pytest(args: list[str], timeout: float, tree: Path) -> tuple[int | None, str]:
    """pytest.main in a child forked from this process (see ``preload``), in `tree`, in its
    own process group; its exit code (None past the timeout, the group then killed) and output."""
    import hypothesis
    import pytest
    with tempfile.TemporaryFile(mode="w+") as log:
        pid = os.fork()
        if pid == 0:  # the child: never returns
            code = 3
            try:
                os.setpgid(0, 0)
                os.dup2(log.fileno(), 1)
                os.dup2(log.fileno(), 2)
                os.chdir(tree)
                sys.path.insert(0, str(tree))
                sys.dont_write_bytecode = True
                os.environ.update(PYTHONDONTWRITEBYTECODE="1", PYTHONPATH=str(tree), TMPDIR=str(own_tmp(tree)))
                tempfile.tempdir = None  # this process had cached the machine's; the next call reads TMPDIR
                # a mutant needs one failing example, not the smallest: no shrinking (on a kill
                # it costs more than the search); failures found are still saved and replayed first
                hypothesis.settings.register_profile("mutation", phases=[
                    hypothesis.Phase.explicit, hypothesis.Phase.reuse, hypothesis.Phase.generate])
                hypothesis.settings.load_profile("mutation")
                code = int(pytest.main(PYTEST[3:] + args))
            finally:
                sys.stdout.flush()
                sys.stderr.flush()
                os._exit(code)
        end = time.monotonic() + timeout
        while True:
            done, status = os.waitpid(pid, os.WNOHANG)
            if done:
                code = os.waitstatus_to_exitcode(status)
                break
            if time.monotonic() > end:
                try:
                    os.killpg(pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                os.waitpid(pid, 0)
                code = None
                break
            time.sleep(0.02)
        log.seek(0)
        return code, log.read()


def baseline(target: Target, tree: Path) -> tuple[dict[int, set[str]], set[str], float, str | None]:
    """Run the module's tests unmutated under coverage: (line -> covering node ids; lines
    run only at import carry ""), the node ids marked timing, the time, or the failure."""
    data_file = OUT / f"{target.stem}.coverage"
    data_file.unlink(missing_ok=True)
    # a folder, not the dotted name: coverage would import the package for a name before numpy
    # is first imported under the tests, and numpy refuses a second load in one process
    env_cov = [f"--cov={Path(target.path).parent}", "--cov-context=test", "--cov-report="]
    code, out, seconds = run_pytest(env_cov + target.tests, 3600, tree, {"COVERAGE_FILE": str(data_file)})
    if code != 0:
        return {}, set(), seconds, out[-3000:]
    data = CoverageData(basename=str(data_file))
    data.read()
    module = str(tree / target.path)
    code, out, _ = run_pytest(["--collect-only"] + target.tests, 600, tree)
    selected = [line.strip() for line in out.splitlines() if "::" in line] if code == 0 else []
    by_line = {line: covering(ctxs, selected) for line, ctxs in data.contexts_by_lineno(module).items()}
    code, out, _ = run_pytest(["--collect-only", "-m", "timing_sensitive"] + target.tests, 600, tree)
    timing = {line.strip() for line in out.splitlines() if "::" in line} if code == 0 else set()
    return by_line, timing, seconds, None


def covering(contexts, selected: list[str]) -> set[str]:
    """The node ids behind a line's coverage contexts (``node id|phase``; "" at import). A
    line run in a test's set-up may be a module-scoped fixture's, whose work every later
    test of its file reads without coverage seeing it again: such a line stands for every
    selected test of that file."""
    ids = set()
    for context in contexts:
        test, _, phase = context.rpartition("|")
        if phase == "setup":
            file = test.split("::", 1)[0]
            ids |= {t for t in selected if t.split("::", 1)[0] == file} or {test}
        else:
            ids.add(test)
    return ids


def tests_for(lines: range, first_line: dict[int, int], by_line: dict[int, set[str]], target: Target
              ) -> list[str] | None:
    """The node ids to run against a mutant on `lines`; the whole selection for a statement run
    only at import; None if no test executed it."""
    ids: set[str] = set()
    executed = False
    for line in lines:
        contexts = by_line.get(first_line.get(line, line))
        if contexts is None:
            continue
        executed = True
        if contexts == {""}:
            return list(target.tests)
        ids |= contexts - {""}
    if not executed:
        return list(target.tests) if target.subprocess else None
    return sorted(ids)


def judge(ids: list[str], timing: set[str], timeout: float, tree: Path) -> tuple[bool, str]:
    """Whether the tests `ids` kill the applied mutant, and what killed it."""
    steady = [i for i in ids if i not in timing]
    # a whole test file (the selection, for a statement run at import) holds its timing tests too:
    # "-m 'not timing_sensitive'" leaves them out of the steady run, so they run here
    shaky = sorted(t for t in timing if t in ids or t.split("::")[0] in ids)
    for attempt, limit in enumerate((timeout, 2 * timeout)):
        if not steady:
            break
        code, out = fork_pytest(["-x", "-m", "not timing_sensitive"] + steady, limit, tree)
        if code is None:
            if attempt == 1:
                return True, f"timeout ({limit:.0f} s, twice)"
            continue
        if code in (1, 2):
            return True, last_failure(out)
        if code not in (0, 5):
            raise RuntimeError(f"pytest exit {code} on a mutant:\n{out[-2000:]}")
        break
    if shaky:
        for attempt in range(2):
            code, out = fork_pytest(["-m", "timing_sensitive"] + shaky, 2 * timeout, tree)
            if code in (0, 5):
                return False, ""
        return True, "timing tests, failed twice: " + last_failure(out)
    return False, ""


def last_failure(out: str) -> str:
    failed = [line for line in out.splitlines() if line.startswith(("FAILED", "ERROR"))]
    return failed[0] if failed else (out.strip().splitlines() or ["?"])[-1]


def changed_lines(diff: str) -> tuple[str, str]:
    """The original and mutated line of a one-line diff (for the report and the equivalents)."""
    minus = [d[1:].strip() for d in diff.splitlines() if d.startswith("-") and not d.startswith("---")]
    plus = [d[1:].strip() for d in diff.splitlines() if d.startswith("+") and not d.startswith("+++")]
    return " / ".join(minus), " / ".join(plus)


def equivalence(target: Target, operator: str, original: str, mutated: str) -> str | None:
    for e in target.equivalent:
        if e["operator"] == operator and e["line"].strip() == original and e.get("mutated", mutated).strip() == mutated:
            return e["reason"]
    return None


def session(target: Target, cfg: dict, tree: Path, folder: Path | None = None) -> Path:
    """A fresh cosmic-ray session of the module's mutants with the configured operators, the
    mutants outside the targeted definitions marked skipped, in `folder` (the sessions' one,
    where it replaces the module's last session)."""
    db_path = (folder or OUT) / f"{target.stem}.sqlite"
    db_path.unlink(missing_ok=True)
    operators = set(cfg["operators"])
    for name in operators:
        get_operator(name)  # an unknown name fails here, not silently
    source = (tree / target.path).read_text()
    ranges = definition_ranges(source, target.functions) if target.functions else None
    with use_db(str(db_path), WorkDB.Mode.create) as db:
        cosmic_ray_init(module_paths=[tree / target.path], work_db=db, operator_cfgs={})
        skip = [item.job_id for item in db.pending_work_items
                if any(m.operator_name not in operators or
                       (ranges is not None and not any(a <= m.start_pos[0] <= b for a, b in ranges))
                       for m in item.mutations)]
        if skip:
            db.set_multiple_results(skip, WorkResult(worker_outcome=WorkerOutcome.SKIPPED,
                                                     output="not a configured operator or target"))
    return db_path


def scratch_tree() -> Path:
    """A copy of the working tree (the files git tracks or would track) to mutate, with this
    checkout's build/ and .venv linked in: the checkout itself is never written to, so an
    edit or a test run beside `make mutation` never meets a mutant, nor does an interrupted run
    leave one behind."""
    tree = Path(tempfile.mkdtemp(prefix="exo_cosim_mutation_"))
    files = subprocess.run(["git", "ls-files", "-co", "--exclude-standard", "-z"], cwd=ROOT, check=True,
                           capture_output=True).stdout.decode().split("\0")
    for name in filter(None, files):
        if (ROOT / name).is_file():
            (tree / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / name, tree / name)
    for linked in ("build", ".venv"):
        (tree / linked).symlink_to(ROOT / linked)
    return tree


UNCOVERED = "no test of the selection executed this line"


def run_module(target: Target, cfg: dict, tree: Path, survivors_only: bool) -> Tally:
    """Run the module's pending mutants (all of a fresh session; with `survivors_only`, the
    survivors of its last session again and those it did not run, its kills kept: how an
    interrupted or over-budget run goes on) and read the outcome back. The budget is wall
    time: a run paused (SIGSTOP) spends it too."""
    start = time.monotonic()
    db_path = OUT / f"{target.stem}.sqlite"
    if survivors_only and db_path.exists():
        with use_db(str(db_path), WorkDB.Mode.open) as db:
            again = [item.job_id for item, result in db.completed_work_items
                     if result.test_outcome == TestOutcome.SURVIVED]
        with sqlite3.connect(db_path) as raw:
            raw.executemany("DELETE FROM work_results WHERE job_id = ?", [(j,) for j in again])
    else:
        db_path = session(target, cfg, tree)
    by_line, timing, seconds, failure = baseline(target, tree)
    if failure is not None:
        print(f"== {target.path}: baseline fails, no mutant run\n{failure}", flush=True)
        return Tally(baseline_failed=True)
    print(f"== {target.path}: baseline passed in {seconds:.0f} s ({len(timing)} timing tests)", flush=True)
    timeout = 30 + 4 * seconds
    module = tree / target.path
    first_line = statement_lines(module.read_text())
    with use_db(str(db_path), WorkDB.Mode.open) as db:
        for item in db.pending_work_items:
            if time.monotonic() - start > target.budget:
                break
            (m,) = item.mutations
            operator = get_operator(m.operator_name)(**m.operator_args)
            with use_mutation(module, operator, m.occurrence) as (original_code, mutated_code):
                if mutated_code is None:
                    db.set_result(item.job_id, WorkResult(worker_outcome=WorkerOutcome.NO_TEST))
                    continue
                diff = "\n".join(difflib.unified_diff(original_code.splitlines(), mutated_code.splitlines(),
                                                      lineterm="", n=0))
                ids = tests_for(range(m.start_pos[0], m.end_pos[0] + 1), first_line, by_line, target)
                try:
                    killed, by = judge(ids, timing, timeout, tree) if ids else (False, UNCOVERED)
                except RuntimeError as e:
                    db.set_result(item.job_id, WorkResult(worker_outcome=WorkerOutcome.EXCEPTION,
                                                          output=str(e), diff=diff))
                    continue
            db.set_result(item.job_id, WorkResult(
                worker_outcome=WorkerOutcome.NORMAL, diff=diff, output=by,
                test_outcome=TestOutcome.KILLED if killed else TestOutcome.SURVIVED))
            print(f"  {'killed  ' if killed else 'SURVIVED'} line {m.start_pos[0]} {m.operator_name}", flush=True)
    tally = read_tally(target, db_path)
    tally.seconds = time.monotonic() - start
    return tally


def read_tally(target: Target, db_path: Path) -> Tally:
    """The module's outcome as its session holds it."""
    with use_db(str(db_path), WorkDB.Mode.open) as db:
        tally = Tally(not_run=len(db.pending_work_items))
        for item, result in db.completed_work_items:
            (m,) = item.mutations
            if result.worker_outcome == WorkerOutcome.EXCEPTION:
                tally.incompetent.append((m, result.diff, result.output))
            elif result.test_outcome == TestOutcome.KILLED:
                tally.killed += 1
            elif result.test_outcome == TestOutcome.SURVIVED:
                original, mutated = changed_lines(result.diff)
                why = "uncovered" if result.output == UNCOVERED else \
                    equivalence(target, m.operator_name, original, mutated)
                tally.survived.append((m, result.diff, why))
    tally.survived.sort(key=lambda s: s[0].start_pos)
    return tally


def report(target: Target, tally: Tally) -> dict:
    for m, diff, why in tally.survived:
        original, mutated = changed_lines(diff)
        tag = "SURVIVED (uncovered)" if why == "uncovered" else "SURVIVED" if why is None else "equivalent"
        print(f"  {tag}: {target.path}:{m.start_pos[0]} {m.operator_name} [{m.definition_name}]\n"
              f"      - {original}\n      + {mutated}" + (f"\n      why: {why}" if tag == "equivalent" else ""))
    for m, diff, why in tally.incompetent:
        print(f"  INCOMPETENT: {target.path}:{m.start_pos[0]} {m.operator_name}: {why.splitlines()[0]}")
    return {"module": target.path, "killed": tally.killed, "total": tally.total, "equivalent": tally.equivalent,
            "survived": len(tally.survived) - tally.equivalent, "not_run": tally.not_run,
            "incompetent": len(tally.incompetent), "score": round(tally.score, 1),
            "baseline_failed": tally.baseline_failed, "seconds": round(tally.seconds)}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("-k", default="", help="only the modules whose path contains this")
    parser.add_argument("--config", type=Path, default=CONFIG, help="the modules' table (tools/mutation.toml)")
    parser.add_argument("--out", type=Path, help="the sessions' and the summary's folder (build/mutation)")
    parser.add_argument("--list", action="store_true", help="list the modules and their mutant counts")
    parser.add_argument("--report", action="store_true", help="print the sessions' outcome again, no runs")
    parser.add_argument("--survivors", action="store_true",
                        help="run the last session's survivors again and the mutants it did not run, keeping its kills "
                             "(after tests were added, or to go on after a budget ran out)")
    args = parser.parse_args(argv)
    global OUT
    OUT = (args.out or OUT).resolve()
    cfg, targets = load_config(args.config)
    targets = [t for t in targets if args.k in t.path]
    # a `kill` (or make's, on Ctrl-C) ends the run through its cleanup: the scratch tree goes
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    OUT.mkdir(parents=True, exist_ok=True)
    if args.list:   # in a folder of its own: the sessions' folder keeps the last outcomes
        with tempfile.TemporaryDirectory(prefix="exo_cosim_mutation_list_") as folder:
            for t in targets:
                with use_db(str(session(t, cfg, ROOT, Path(folder))), WorkDB.Mode.open) as db:
                    print(f"{t.path}: {len(db.pending_work_items)} mutants, tests {' '.join(t.tests)}")
        return 0
    rows = []
    if args.report:
        for t in targets:
            if (OUT / f"{t.stem}.sqlite").exists():
                rows.append(report(t, read_tally(t, OUT / f"{t.stem}.sqlite")))
        return summarise(rows, cfg)
    preload(cfg["preload"])
    tree = scratch_tree()
    try:
        for t in targets:
            rows.append(report(t, run_module(t, cfg, tree, args.survivors)))
            r = rows[-1]
            print(f"-- {t.path}: killed {r['killed']}/{r['total'] - r['equivalent']} ({r['score']:.1f} %), "
                  f"{r['equivalent']} equivalent, {r['not_run']} not run, {r['seconds']} s", flush=True)
    finally:
        shutil.rmtree(tree)
    return summarise(rows, cfg)


def summarise(rows: list[dict], cfg: dict) -> int:
    print("\nmodule                                        killed/total   score  equiv  not run   time")
    for r in rows:
        counted = r["total"] - r["equivalent"]
        state = "baseline fails" if r["baseline_failed"] else f"{r['score']:5.1f} %"
        print(f"{r['module']:<45} {r['killed']:>6}/{counted:<6} {state:>8} {r['equivalent']:>6} "
              f"{r['not_run']:>8} {r['seconds']:>5} s")
    (OUT / "summary.json").write_text(json.dumps(rows, indent=1) + "\n")
    bad = [r for r in rows if r["baseline_failed"] or r["score"] < cfg["min_score"] or r["not_run"]]
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
