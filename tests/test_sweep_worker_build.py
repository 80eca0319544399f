"""A worker whose platform cannot load the client's native stepper builds it from the
shipped C source with the worker's own compiler command (worker._library), and one
without a C compiler says so instead of failing somewhere later."""
from __future__ import annotations

import ctypes
from pathlib import Path

import pytest

from orchestrator.cosim import native
from orchestrator.cosim.paths import NATIVE_LIBRARY
from orchestrator.sweep.worker import Bundle, _library

SOURCE = Path(native.__file__).with_name("stepper.c")


def foreign_bundle() -> Bundle:
    """What a client on another platform ships: a library this machine cannot load."""
    return Bundle(library=b"\x7fELF not for this machine", library_source=SOURCE.read_bytes(),
                  client_platform="Other-arch")


def test_a_library_that_does_not_load_is_built_from_the_shipped_source(tmp_path):
    built = _library(foreign_bundle(), tmp_path)
    assert built.name == NATIVE_LIBRARY and "built-" in built.parent.name
    lib = ctypes.CDLL(str(built))
    assert lib.stepper_run  # the entry point the engine binds
    assert _library(foreign_bundle(), tmp_path) == built  # cached: built once per source and platform


def test_without_a_c_compiler_the_error_says_what_to_install(tmp_path, monkeypatch):
    monkeypatch.setenv("PATH", str(tmp_path / "empty"))
    monkeypatch.delenv("CC", raising=False)
    with pytest.raises(RuntimeError, match=r"does not load here .* needs a C compiler \(cc, gcc or clang\)"):
        _library(foreign_bundle(), tmp_path)
