"""The FMU backend of the component interface, on fmpy's FMI 2.0 co-simulation API."""
from __future__ import annotations

import shutil
from ctypes import byref
from pathlib import Path

import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)
from fmpy import calloc, free

from .component import Component, PortInfo
from .errors import ComponentError, UnknownPortError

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
        fmu_path = Path(fmu_path)
        if not fmu_path.is_file():
            raise FileNotFoundError(f"{name}: FMU {fmu_path} does not exist (build the FMUs with `make fmus`)")
        self.name = name
        self.path = fmu_path
        self.model_description = read_model_description(str(fmu_path))
        if self.model_description.coSimulation is None:
            raise ComponentError(name, "load", None, f"{fmu_path} has no co-simulation interface")
        self.guid = self.model_description.guid
        self._vars = {v.name: v for v in self.model_description.modelVariables}
        self.messages: list[str] = []
        self._unzipdir = extract(str(fmu_path))
        self._time: float | None = None
        self._callbacks = fmi2CallbackFunctions()
        self._callbacks.logger = fmi2CallbackLoggerTYPE(self._log)
        self._callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self._callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        try:
            from fmpy.logging import addLoggerProxy  # formats the FMU's printf-style messages
            addLoggerProxy(byref(self._callbacks))
        except Exception:  # pragma: no cover - fmpy without the proxy still works, unformatted
            pass
        self._fmu = FMU2Slave(guid=self.guid, unzipDirectory=self._unzipdir,
                              modelIdentifier=self.model_description.coSimulation.modelIdentifier,
                              instanceName=name)
        self._call("fmi2Instantiate", lambda: self._fmu.instantiate(callbacks=self._callbacks, loggingOn=logging))
        self._ports = {
            v.name: PortInfo(v.name, v.causality, getattr(v, "unit", None) or None,
                             _float_or_none(v.min), _float_or_none(v.max), _float_or_none(v.start))
            for v in self.model_description.modelVariables
        }

    # -------------------------------------------------------------- internals
    def _log(self, env, instance_name, status, category, message):
        text = message.decode("utf-8", "replace") if isinstance(message, bytes) else str(message)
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
    def ports(self) -> dict[str, PortInfo]:
        return dict(self._ports)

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
        self._time = start_time
        self._call("fmi2SetupExperiment", lambda: self._fmu.setupExperiment(startTime=start_time, stopTime=stop_time))
        self._call("fmi2EnterInitializationMode", self._fmu.enterInitializationMode)
        self._call("fmi2ExitInitializationMode", self._fmu.exitInitializationMode)

    def set_inputs(self, handle: list[int], values) -> None:
        self._call("fmi2SetReal", lambda: self._fmu.setReal(handle, list(map(float, values))))

    def get_outputs(self, handle: list[int]) -> np.ndarray:
        return np.array(self._call("fmi2GetReal", lambda: self._fmu.getReal(handle)))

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
        if self._fmu is None:
            return
        try:
            self._fmu.terminate()
        except FMICallException:
            pass  # terminating from an error state: still free the instance
        self._fmu.freeInstance()
        self._fmu = None
        shutil.rmtree(self._unzipdir, ignore_errors=True)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.terminate()


def _float_or_none(x):
    try:
        return None if x is None else float(x)
    except (TypeError, ValueError):
        return None
