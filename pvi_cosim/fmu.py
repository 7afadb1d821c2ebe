"""One FMI 2.0 co-simulation FMU instance, loaded with fmpy, with checked calls and a fast value path.

`FmuInfo` reads a model description without loading any binary (for validating scenarios);
`FmuInstance` extracts, instantiates and drives the FMU. Every FMI status is checked: anything worse
than fmi2Warning raises `SimulationError` naming the instance, the simulation time and the messages
the FMU logged. The hot path (set inputs, doStep, get outputs) calls the C functions directly with
preallocated ctypes buffers: fmpy's Python wrappers allocate on every call.
"""

from __future__ import annotations

import ctypes
import math
import shutil
import tempfile
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import fmpy
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
)
from fmpy.model_description import ModelDescription, read_model_description

from .errors import BadInput, SimulationError

_STATUS = ["ok", "warning", "discard", "error", "fatal", "pending"]
_OK, _WARNING = 0, 1


@dataclass(frozen=True)
class Variable:
    """What the master needs to know of one scalar variable."""

    name: str
    vr: int
    type: str  # "Real", "Integer", "Boolean" or "String"
    causality: str
    variability: str
    unit: str | None
    start: Any
    description: str | None


class FmuInfo:
    """The model description of an FMU file: its variables, by name. Loads no binary."""

    def __init__(self, path: Path | str) -> None:
        self.path = Path(path)
        if not self.path.is_file():
            raise BadInput(f"{self.path}: FMU file not found")
        try:
            md: ModelDescription = read_model_description(str(self.path), validate=False)
        except Exception as exc:  # fmpy raises bare Exceptions for malformed archives
            raise BadInput(f"{self.path}: not a readable FMU ({exc})") from None
        if md.fmiVersion != "2.0":
            raise BadInput(f"{self.path}: FMI {md.fmiVersion} FMU; pvi-cosim runs FMI 2.0 co-simulation FMUs")
        if md.coSimulation is None:
            raise BadInput(f"{self.path}: FMU has no co-simulation interface (model exchange only)")
        self.model_description = md
        self.model_name = md.modelName
        self.variables: dict[str, Variable] = {}
        for sv in md.modelVariables:
            unit = sv.unit if sv.unit is not None else (sv.declaredType.unit if sv.declaredType else None)
            self.variables[sv.name] = Variable(
                name=sv.name, vr=sv.valueReference, type=sv.type, causality=sv.causality,
                variability=sv.variability, unit=unit or None, start=sv.start, description=sv.description,
            )

    def variable(self, name: str) -> Variable:
        """The variable called `name`; BadInput listing close names when there is none."""
        try:
            return self.variables[name]
        except KeyError:
            import difflib

            close = difflib.get_close_matches(name, list(self.variables), n=3)
            hint = f" (did you mean {', '.join(close)}?)" if close else ""
            raise BadInput(f"{self.path.name} has no variable {name!r}{hint}") from None

    def names(self, causality: str) -> list[str]:
        """Names of the variables with the given causality, in model-description order."""
        return [v.name for v in self.variables.values() if v.causality == causality]


class RealPort:
    """A preallocated batch of Real value references for fast repeated get/set."""

    def __init__(self, instance: FmuInstance, names: Sequence[str]) -> None:
        self.names = list(names)
        n = len(self.names)
        self.size = n
        self._vrs = (ctypes.c_uint * max(n, 1))(*[instance.info.variable(x).vr for x in self.names])
        self.values = (ctypes.c_double * max(n, 1))()
        #: the arguments of fmi2Set/GetReal as ready ctypes objects (see FmuInstance: raw calls)
        self.call_args = (instance._c_obj, self._vrs, ctypes.c_size_t(n), self.values)


class FmuInstance:
    """An instantiated FMU. Use as a context manager so it is freed and its files removed on every path."""

    def __init__(self, info: FmuInfo, instance_name: str, *, logging_on: bool = True,
                 log_size: int = 200) -> None:
        self.info = info
        self.name = instance_name
        self.log: deque[str] = deque(maxlen=log_size)
        self.time = 0.0
        self._unzipdir: str | None = tempfile.mkdtemp(prefix=f"pvi-{instance_name}-")
        self._fmu: FMU2Slave | None = None
        self._instantiated = False
        self._initialized = False
        try:
            fmpy.extract(str(info.path), self._unzipdir)
            md = info.model_description
            self._fmu = FMU2Slave(guid=md.guid, unzipDirectory=self._unzipdir,
                                  modelIdentifier=md.coSimulation.modelIdentifier,
                                  instanceName=instance_name)
            self._callbacks = self._make_callbacks()
            self._fmu.instantiate(callbacks=self._callbacks, loggingOn=logging_on)
            self._instantiated = True
        except SimulationError:
            self.close()
            raise
        except Exception as exc:
            self.close()
            raise SimulationError(f"{instance_name}: cannot instantiate {info.path.name}: {exc}",
                                  component=instance_name, time=None, log=list(self.log)) from None
        fn = self._fmu._functions
        self._c = self._fmu.component
        # Hot path: the same C functions called through prototypes without argtypes, with arguments
        # prepared once as ctypes objects (RealPort.call_args), and keeping the GIL. fmpy's
        # prototypes convert every argument on every call and release the GIL, which a pythonfmu
        # FMU takes straight back: together 3 of the 14 us of the six calls of a plant-controller step.
        self._c_obj = ctypes.c_void_p(self._c)
        self._set_real = _raw(fn["fmi2SetReal"])
        self._get_real = _raw(fn["fmi2GetReal"])
        self._do_step = _raw(fn["fmi2DoStep"])

    # -- logging -------------------------------------------------------------------------------

    def _make_callbacks(self) -> fmi2CallbackFunctions:
        def logger(_env: Any, instance: bytes, status: int, category: bytes, message: bytes) -> None:
            label = _STATUS[status] if 0 <= status < len(_STATUS) else str(status)
            text = message.decode("utf-8", "replace") if message else ""
            self.log.append(f"[{label}] {text}")

        callbacks = fmi2CallbackFunctions()
        self._logger_ref = fmi2CallbackLoggerTYPE(logger)  # keep alive: C holds only the pointer
        callbacks.logger = self._logger_ref
        callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(fmpy.calloc)
        callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(fmpy.free)
        try:
            from fmpy.logging import addLoggerProxy

            addLoggerProxy(ctypes.byref(callbacks))  # formats printf-style varargs for us
        except Exception:  # noqa: BLE001 - without the proxy, messages arrive unformatted
            pass
        return callbacks

    def _fail(self, what: str, status: int | None = None, detail: str | None = None) -> SimulationError:
        label = f" returned {_STATUS[status] if status is not None and 0 <= status < 6 else status}"
        msg = f"{self.name}: {what}{label if status is not None else ''} at t = {self.time:.6g} s"
        if detail:
            msg += f": {detail}"
        if self.log:
            msg += f"; FMU log: {self.log[-1]}"
        return SimulationError(msg, component=self.name, time=self.time, log=list(self.log))

    def _check(self, what: str, status: int) -> None:
        if status > _WARNING:
            raise self._fail(what, status)

    def _call(self, what: str, fn: Any, *args: Any) -> Any:
        """Call an fmpy wrapper, turning its exceptions into SimulationError."""
        try:
            return fn(*args)
        except SimulationError:
            raise
        except Exception as exc:
            raise self._fail(what, detail=str(exc)) from None

    # -- set-up ----------------------------------------------------------------------------------

    def set_values(self, values: dict[str, Any]) -> None:
        """Set variables by name with their declared types (parameters, start values)."""
        assert self._fmu is not None
        for name, value in values.items():
            var = self.info.variable(name)
            setter = {"Real": self._fmu.setReal, "Integer": self._fmu.setInteger,
                      "Boolean": self._fmu.setBoolean, "String": self._fmu.setString}[var.type]
            self._call(f"setting {name}", setter, [var.vr], [coerce(var, value)])

    def initialize(self, start: float, stop: float | None, parameters: dict[str, Any]) -> None:
        """setupExperiment, parameters, enter/exit initialization mode."""
        assert self._fmu is not None
        self.time = start
        self._call("fmi2SetupExperiment", self._fmu.setupExperiment, None, start, stop)
        self.set_values(parameters)
        self._call("fmi2EnterInitializationMode", self._fmu.enterInitializationMode)
        self._call("fmi2ExitInitializationMode", self._fmu.exitInitializationMode)
        self._initialized = True

    # -- hot path ------------------------------------------------------------------------------

    def port(self, names: Sequence[str]) -> RealPort:
        """A reusable batch of Real variables."""
        for n in names:
            if self.info.variable(n).type != "Real":
                raise BadInput(f"{self.name}.{n}: only Real variables can be connected or recorded")
        return RealPort(self, names)

    def set_real(self, port: RealPort) -> None:
        if port.size:
            self._check("fmi2SetReal", self._set_real(*port.call_args))

    def get_real(self, port: RealPort) -> None:
        if port.size:
            self._check("fmi2GetReal", self._get_real(*port.call_args))

    def do_step(self, t: float, h: float) -> None:
        self.time = t
        status = self._do_step(self._c_obj, ctypes.c_double(t), ctypes.c_double(h), _TRUE)
        if status > _WARNING:
            raise self._fail(f"fmi2DoStep({t:.6g}, {h:.6g})", status)
        self.time = t + h

    def get_reals(self, names: Sequence[str]) -> list[float]:
        """Convenience read by name (not for the hot path)."""
        port = self.port(names)
        self.get_real(port)
        return [port.values[i] for i in range(port.size)]

    # -- state ---------------------------------------------------------------------------------

    def get_state(self) -> Any:
        assert self._fmu is not None
        return self._call("fmi2GetFMUstate", self._fmu.getFMUState)

    def set_state(self, state: Any) -> None:
        assert self._fmu is not None
        self._call("fmi2SetFMUstate", self._fmu.setFMUState, state)

    # -- tear-down -----------------------------------------------------------------------------

    def close(self) -> None:
        """Terminate, free the instance and remove the extracted files; safe to call twice."""
        fmu, self._fmu = self._fmu, None
        if fmu is not None:
            if self._initialized:
                try:
                    fmu.terminate()
                except Exception:  # noqa: BLE001 - a failing FMU must still be freed
                    pass
            if self._instantiated:
                try:
                    fmu.freeInstance()
                except Exception:  # noqa: BLE001
                    pass
            else:
                try:
                    fmu.freeLibrary()
                except Exception:  # noqa: BLE001
                    pass
        if self._unzipdir is not None:
            shutil.rmtree(self._unzipdir, ignore_errors=True)
            self._unzipdir = None

    def __enter__(self) -> FmuInstance:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


_TRUE = ctypes.c_int(1)


def _raw(fn: Any) -> Any:
    """`fn` (an fmpy ctypes function returning fmi2Status) as a GIL-keeping prototype without argtypes.

    Keeping the GIL is safe for FMI co-simulation calls, which return before the master goes on; a
    pythonfmu FMU re-enters the interpreter with PyGILState_Ensure, which nests."""
    return ctypes.PYFUNCTYPE(ctypes.c_int)(ctypes.cast(fn, ctypes.c_void_p).value)


def coerce(var: Variable, value: Any) -> Any:
    """Convert a scenario value to the variable's FMI type; BadInput if it does not fit."""
    try:
        if var.type == "Real":
            if isinstance(value, bool):
                raise TypeError
            out = float(value)
            if not math.isfinite(out):
                raise ValueError
            return out
        if var.type == "Integer":
            if isinstance(value, bool) or float(value) != int(value):
                raise TypeError
            return int(value)
        if var.type == "Boolean":
            if not isinstance(value, bool):
                raise TypeError
            return value
        return str(value)
    except (TypeError, ValueError, OverflowError):
        raise BadInput(f"{var.name}: {value!r} is not a valid finite {var.type} value") from None
