"""The FMU backend of the component interface, on fmpy's FMI 2.0 co-simulation API."""
from __future__ import annotations

import os
import stat
from collections.abc import Mapping
from ctypes import POINTER, c_double, c_uint, cast
from functools import lru_cache
from pathlib import Path
from types import MappingProxyType

import numpy as np
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)
from fmpy import calloc, free

from .archive import EXTRACTIONS, model_description, require_binary
from .component import Binding, Component, PortInfo
from .errors import ComponentError, UnknownPortError
from .portnames import expand
from .userpaths import input_file

_STATUS = ["OK", "Warning", "Discard", "Error", "Fatal", "Pending"]


class FmuComponent(Component):
    """One instance of a co-simulation FMU.

    Parameters
    ----------
    fmu_path : path of the ``.fmu`` archive
    name : instance name, used in every error message
    logging : also collect the FMU's debug messages (errors and warnings are always kept)
    """

    def __init__(self, fmu_path: str | Path, name: str, *, logging: bool = False):
        fmu_path = input_file(Path(fmu_path), f"{name}: FMU", _FMU_HINT)
        self.name = name
        self.path = fmu_path
        self._fmu = None
        self._extraction = None
        self.model_description = model_description(fmu_path)
        if self.model_description.coSimulation is None:
            raise ComponentError(name, "load", None, f"{fmu_path} has no co-simulation interface")
        require_binary(fmu_path, self.model_description.coSimulation.modelIdentifier)
        self.guid = self.model_description.guid
        self._vars = {v.name: v for v in self.model_description.modelVariables}
        self.messages: list[str] = []
        self._time: float | None = None
        # this instance's own logger: fmpy's native logger proxy keeps one global target, which
        # sent every FMU's messages to the last instance created. Our glue formats its messages
        # itself and escapes '%' (the logger treats the message as a format string).
        self._callbacks = fmi2CallbackFunctions()
        self._callbacks.logger = fmi2CallbackLoggerTYPE(self._log)
        self._callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self._callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        self._extraction, unzipdir = EXTRACTIONS.acquire(fmu_path)
        try:
            self._fmu = FMU2Slave(guid=self.guid, unzipDirectory=unzipdir,
                                  modelIdentifier=self.model_description.coSimulation.modelIdentifier,
                                  instanceName=name)
            self._call("fmi2Instantiate",
                       lambda: self._fmu.instantiate(callbacks=self._callbacks, loggingOn=logging))
        except BaseException:
            if self._fmu is not None:
                self._fmu.freeLibrary()
                self._fmu = None
            self._release()
            raise
        self._ports_view = None
        self._ports = _port_table(self.model_description)

    # -------------------------------------------------------------- internals
    def _log(self, env, instance_name, status, category, message):
        text = message.decode("utf-8", "replace") if isinstance(message, bytes) else str(message)
        text = text.replace("%%", "%")
        self.messages.append(f"[{_STATUS[status] if 0 <= status < 6 else status}] {text}")

    def _call(self, call: str, fn):
        before = len(self.messages)
        try:
            return fn()
        except FMICallException as e:
            raise ComponentError(self.name, call, self._time, _STATUS[e.status] if 0 <= e.status < 6 else "",
                                 self.messages[before:]) from None
        except Exception as e:
            raise ComponentError(self.name, call, self._time, str(e), self.messages[before:]) from None

    def _vr(self, name: str, kind: str | None = None):
        var = self._vars.get(name)
        if var is None:
            raise UnknownPortError(f"{self.name}: no variable {name!r} in {self.path.name}")
        if kind and var.causality != kind:
            raise UnknownPortError(f"{self.name}: {name} is a {var.causality}, not an {kind}")
        return var

    # -------------------------------------------------------------- interface
    def ports(self) -> Mapping[str, PortInfo]:
        """The ports, read-only and the same table every call: the graph indexes it once
        per instance, and a pooled instance keeps it across runs."""
        if self._ports_view is None:
            self._ports_view = MappingProxyType(self._ports)
        return self._ports_view

    def describe(self) -> str:
        return self.path.name

    def resolve(self, names: list[str]) -> list[int]:
        vrs = []
        for n in names:
            var = self._vr(n)
            if var.type != "Real":
                raise UnknownPortError(f"{self.name}: {n} is {var.type}; ports are Real")
            vrs.append(var.valueReference)
        return vrs

    def set_parameters(self, values: dict[str, float]) -> None:
        for name, value in values.items():
            var = self._vr(name)
            setter = {"Real": self._fmu.setReal, "Integer": self._fmu.setInteger,
                      "Boolean": self._fmu.setBoolean, "String": self._fmu.setString}[var.type]
            cast = {"Real": float, "Integer": int, "Boolean": bool, "String": str}[var.type]
            self._call(f"set {name}", lambda: setter([var.valueReference], [cast(value)]))

    def initialize(self, start_time: float = 0.0, stop_time: float | None = None) -> None:
        self.enter_initialization(start_time, stop_time)
        self.exit_initialization()

    def enter_initialization(self, start_time: float = 0.0, stop_time: float | None = None) -> None:
        self._time = start_time
        self._call("fmi2SetupExperiment", lambda: self._fmu.setupExperiment(startTime=start_time, stopTime=stop_time))
        self._call("fmi2EnterInitializationMode", self._fmu.enterInitializationMode)

    def exit_initialization(self) -> None:
        self._call("fmi2ExitInitializationMode", self._fmu.exitInitializationMode)

    def set_inputs(self, handle: list[int], values) -> None:
        self._call("fmi2SetReal", lambda: self._fmu.setReal(handle, list(map(float, values))))

    def get_outputs(self, handle: list[int]) -> np.ndarray:
        return np.array(self._call("fmi2GetReal", lambda: self._fmu.getReal(handle)))

    def bind(self, inputs, in_index, outputs, signals, out_offset) -> "FmuBinding":
        return FmuBinding(self, inputs, in_index, outputs, signals, out_offset)

    def fail(self, call: str, status: int, time: float | None) -> None:
        """Raise the ComponentError for a raw FMI call that returned `status`."""
        self._time = time
        raise ComponentError(self.name, call, time, _STATUS[status] if 0 <= status < 6 else str(status),
                             self.messages[-20:])

    def get(self, names: list[str]) -> np.ndarray:
        return self.get_outputs(self.resolve(names))

    def step(self, time: float, step_size: float) -> None:
        self._time = time
        self._call("fmi2DoStep", lambda: self._fmu.doStep(time, step_size))

    def get_state(self):
        return self._call("fmi2GetFMUstate", self._fmu.getFMUstate)

    def set_state(self, state) -> None:
        self._call("fmi2SetFMUstate", lambda: self._fmu.setFMUstate(state))

    def free_state(self, state) -> None:
        self._call("fmi2FreeFMUstate", lambda: self._fmu.freeFMUstate(state))

    def serialize_state(self, state) -> bytes:
        return self._call("fmi2SerializeFMUstate", lambda: self._fmu.serializeFMUstate(state))

    def deserialize_state(self, data: bytes):
        return self._call("fmi2DeSerializeFMUstate", lambda: self._fmu.deSerializeFMUstate(data))

    def reset(self) -> None:
        self._call("fmi2Reset", self._fmu.reset)

    def terminate(self) -> None:
        if self._fmu is None or self._fmu.component is None:
            self._release()
            return
        try:
            self._fmu.terminate()
        except FMICallException:
            pass  # terminating from an error state: still free the instance
        self._fmu.freeInstance()
        self._fmu = None
        self._release()

    def _release(self) -> None:
        """Give back the shared extraction folder (removed with its last user)."""
        if self._extraction is not None:
            EXTRACTIONS.release(self._extraction)
            self._extraction = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.terminate()


class FmuBinding(Binding):
    """The FMU's hot loop straight on the FMU's C entry points: value-reference arrays
    and buffers are built once, and outputs land in the master's signal vector with no
    copy. Any status above Warning raises, naming the instance, the call and the time."""

    def __init__(self, fmu: FmuComponent, inputs, in_index, outputs, signals, out_offset):
        super().__init__(fmu, inputs, in_index, outputs, signals, out_offset)
        dll = fmu._fmu.dll
        self.fmu = fmu
        self.instance = fmu._fmu.component
        self.set_real, self.get_real, self.do_step = dll.fmi2SetReal, dll.fmi2GetReal, dll.fmi2DoStep
        self.n_in, self.n_out = len(inputs), len(outputs)
        self.in_vrs = (c_uint * max(self.n_in, 1))(*self._in_handle)
        self.out_vrs = (c_uint * max(self.n_out, 1))(*self._out_handle)
        self.in_ptr = self.in_buffer.ctypes.data_as(POINTER(c_double))
        self.out_ptr = cast(signals.ctypes.data + 8 * out_offset, POINTER(c_double))

    def push(self) -> None:
        if self.n_in:
            np.take(self._signals, self.in_index, out=self.in_buffer)
            status = self.set_real(self.instance, self.in_vrs, self.n_in, self.in_ptr)
            if status > 1:
                self.fmu.fail("fmi2SetReal", status, self.fmu._time)

    def pull(self) -> None:
        if self.n_out:
            status = self.get_real(self.instance, self.out_vrs, self.n_out, self.out_ptr)
            if status > 1:
                self.fmu.fail("fmi2GetReal", status, self.fmu._time)

    def step(self, time: float, step_size: float) -> None:
        status = self.do_step(self.instance, time, step_size, 1)
        if status > 1:
            self.fmu.fail("fmi2DoStep", status, time)
        self.fmu._time = time + step_size  # what a failing set or get afterwards reports


def _float_or_none(x):
    try:
        return None if x is None else float(x)
    except (TypeError, ValueError):
        return None


def _port_table(md) -> dict[str, PortInfo]:
    """Every variable of a model description as a port (name -> PortInfo): what an
    instance declares and what ``declared_ports`` reads without one."""
    depends = {o.variable.name: tuple(d.name for d in (o.dependencies or [])) for o in md.outputs}
    return {v.name: PortInfo(v.name, v.causality, getattr(v, "unit", None) or None, _float_or_none(v.min),
                             _float_or_none(v.max), _float_or_none(v.start), v.type, depends.get(v.name, ()))
            for v in md.modelVariables}


_FMU_HINT = " (build the FMUs with `make fmus`)"


@lru_cache(maxsize=64)
def _declaration(path: str, mtime_ns: int, size: int) -> tuple[str, Mapping[str, PortInfo]]:
    md = model_description(input_file(Path(path), "FMU", _FMU_HINT))
    return md.guid, MappingProxyType(_port_table(md))


def _declared(fmu_path: str | Path) -> tuple[str, Mapping[str, PortInfo]]:
    """One stat a call once the file is read (a sweep asks per instance and run); the
    user-path checks run on a new file version, or name why the file cannot be read."""
    try:
        st = os.stat(fmu_path)
    except (OSError, ValueError):
        input_file(Path(fmu_path), "FMU", _FMU_HINT)  # raises the PathError naming why
        raise
    if not stat.S_ISREG(st.st_mode):
        input_file(Path(fmu_path), "FMU", _FMU_HINT)
    return _declaration(str(fmu_path), st.st_mtime_ns, st.st_size)


def declared_ports(fmu_path: str | Path) -> Mapping[str, PortInfo]:
    """The ports an FMU declares (name -> PortInfo, read-only), the same table an
    instance's ``ports()`` gives, from the checked archive's model description alone:
    nothing is extracted or instantiated. Read once per file version (path, mtime, size).

    Raises
    ------
    PathError
        The file is missing or not a readable regular file.
    ArchiveError
        The archive or its model description is malformed.
    """
    return _declared(fmu_path)[1]


def fmu_guid(fmu_path: str | Path) -> str:
    """The GUID of an FMU's model description (``declared_ports``: nothing instantiated)."""
    return _declared(fmu_path)[0]


def start_values(fmu_path: str | Path, name: str):
    """The start value of a port of an FMU, from its declared ports (``declared_ports``):
    a scalar for a scalar name (``x``, ``tau[1]``, ``joint[2].q0``), a list in index order
    for a vector's base name (``tau``, ``joint.q0``, as ``portnames.expand`` spreads it).

    Raises
    ------
    UnknownPortError
        The FMU has no port of that name.
    """
    ports = declared_ports(fmu_path)
    if name in ports:
        return ports[name].start
    names = expand(ports, name)
    if not names:
        raise UnknownPortError(f"{Path(fmu_path).name} has no variable {name!r}")
    return [ports[n].start for n in names]
