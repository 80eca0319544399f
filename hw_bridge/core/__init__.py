"""ctypes front of the HIL cycle core (``hilcore.h``): the bus cycle and the watchdogs
that act within it, in C, outside the interpreter. ``make fmus`` builds it into
``build/lib/libhilcore.so``; without it the bridge runs its cycle in Python."""
from __future__ import annotations

import ctypes
from functools import lru_cache

import numpy as np

from orchestrator.cosim import native_library

LIBRARY = "libhilcore.so"


def available() -> bool:
    return native_library(LIBRARY) is not None


@lru_cache(maxsize=1)
def library() -> ctypes.CDLL:
    """The loaded core; each module of this package declares the prototypes it uses."""
    path = native_library(LIBRARY)
    if path is None:
        raise FileNotFoundError(f"{LIBRARY} is not built (make fmus)")
    lib = ctypes.CDLL(str(path))
    lib.hc_now.restype = ctypes.c_double
    lib.hc_now.argtypes = []
    return lib


class Owned:
    """A C object of the core's that this Python object owns: ``handle`` until ``close``
    (or garbage collection) frees it with the class's ``FREE`` function."""

    FREE = ""
    handle = None

    def close(self) -> None:
        if self.handle:
            getattr(library(), self.FREE)(self.handle)
            self.handle = None

    def __del__(self):
        self.close()

    def _doubles(self, fn) -> np.ndarray:
        """A series the C object keeps (``fn(handle, &pointer)`` returns its length), copied."""
        ptr = ctypes.POINTER(ctypes.c_double)()
        n = fn(self.handle, ctypes.byref(ptr))
        return np.ctypeslib.as_array(ptr, (n,)).copy() if n else np.zeros(0)
