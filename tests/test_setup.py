"""The set-up of issue 23 (docs/setup.md): one lock with hashes for every package, a run
set that holds none of the test group, and `make sysdeps` as a user other than root
naming what is missing and the command to run instead of failing on apt's lock."""
from __future__ import annotations

import os
import shutil
import subprocess
import tomllib

import pytest

from conftest import ROOT

LOCK = tomllib.loads((ROOT / "uv.lock").read_text())
PACKAGES = {p["name"]: p for p in LOCK["package"]}
PROJECT = "exo-cosim"


def closure(requirements: list[dict]) -> set[str]:
    """Every package `requirements` pull in, as the lock resolves them (each one's own
    dependencies and the extras asked for; markers kept, so this is the most any Python
    installs)."""
    extras_seen: dict[str, set[str]] = {}
    todo = list(requirements)
    while todo:
        req = todo.pop()
        name, package = req["name"], PACKAGES[req["name"]]
        new = set(req.get("extra", [])) - extras_seen.get(name, set())
        if name in extras_seen and not new:
            continue
        if name not in extras_seen:
            todo += package.get("dependencies", [])
        extras_seen.setdefault(name, set()).update(new)
        for extra in new:
            todo += package.get("optional-dependencies", {}).get(extra, [])
    return set(extras_seen)


def test_every_locked_package_is_pinned_with_its_hashes():
    for name, package in PACKAGES.items():
        if name == PROJECT:
            assert package["source"] == {"editable": "."}
            continue
        files = package.get("wheels", []) + ([package["sdist"]] if "sdist" in package else [])
        assert "version" in package and files, name
        assert all(f["hash"].startswith("sha256:") for f in files), name


def test_the_run_set_holds_no_package_of_the_test_group():
    """`make run` syncs the project's dependencies alone: none of the test group's own
    packages (pinocchio, libcosim, ecos, pytest, hypothesis, selenium, pythonfmu) is among
    what they pull in. cmake is, through fmpy (its `compile`)."""
    project = PACKAGES[PROJECT]
    run = closure(project["dependencies"])
    test_only = {r["name"] for r in project["dev-dependencies"]["test"]} - run
    assert test_only == {"ecospy", "hypothesis", "libcosimpy", "pin", "pytest", "pythonfmu", "selenium"}
    assert "cmake" in run and "cmake" in closure(PACKAGES["fmpy"].get("dependencies", []) + [{"name": "fmpy"}])
    assert not test_only & run
    assert closure(project["dev-dependencies"]["test"]) - run  # the test group adds packages of its own


def test_the_makefile_installs_the_run_set_from_the_lock_without_the_test_group(tmp_path):
    venv = tmp_path / "venv"
    plan = subprocess.run(["make", "-n", "-B", f"VENV={venv}", f"{venv}/.installed-run"], cwd=ROOT,
                          capture_output=True, text=True)
    assert plan.returncode == 0, plan.stderr
    syncs = [line for line in plan.stdout.splitlines() if " sync " in line]
    assert syncs and all("--locked" in line and "--group" not in line for line in syncs), syncs
    plan = subprocess.run(["make", "-n", "-B", f"VENV={venv}", f"{venv}/.installed-test"], cwd=ROOT,
                          capture_output=True, text=True)
    syncs = [line for line in plan.stdout.splitlines() if " sync " in line]
    assert syncs and all("--locked" in line and "--group test" in line for line in syncs), syncs


def _as_another_user() -> list[str]:
    if os.geteuid() != 0:
        return []
    if shutil.which("setpriv") is None:
        pytest.skip("running as root without setpriv to become another user")
    return ["setpriv", "--reuid", "65534", "--regid", "65534", "--clear-groups"]


def test_sysdeps_as_another_user_names_the_missing_packages_and_the_root_command():
    # a Python without venv (here: none at all) is the one missing dependency
    done = subprocess.run([*_as_another_user(), "make", "-s", "sysdeps", "PYTHON=/bin/false"], cwd=ROOT,
                          capture_output=True, text=True, timeout=60)
    assert done.returncode != 0
    assert done.stdout.splitlines() == [
        "make: these system packages are missing: python3-venv",
        "make: install them as root, then run make again:  sudo apt-get install -y python3-venv"], done.stdout
    assert "installing system packages" not in done.stdout and "apt" not in done.stderr.replace("apt-get", ""), done
