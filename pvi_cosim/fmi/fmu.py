"""One FMI 2.0 co-simulation FMU instance, loaded with fmpy, with checked calls and a fast value path.

`FmuInfo` reads a model description without loading any binary (for validating scenarios);
`FmuInstance` extracts, instantiates and drives the FMU. Every FMI status is checked: anything worse
than fmi2Warning raises `SimulationError` naming the instance, the simulation time and the messages
the FMU logged. The hot path (set inputs, doStep, get outputs) calls the C functions directly with
preallocated ctypes buffers: fmpy's Python wrappers allocate on every call.
"""

from __future__ import annotations

import contextlib
import ctypes
import io
import math
import shutil
import tempfile
import zipfile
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

from pvi_cosim.core import archive
from pvi_cosim.core.errors import BadInput, SimulationError

_STATUS = ["ok", "warning", "discard", "error", "fatal", "pending"]
_OK, _WARNING, _FATAL = 0, 1, 4
#: FMUs that reported fmi2Fatal: never freed (the standard forbids any further call, and
#: pythonfmu's fmi2FreeInstance after a fatal doStep crashed the process in about one run in
#: ten); kept referenced so their library is not unloaded under them.
_ABANDONED: list[Any] = []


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
        with archive.open_archive(self.path, "FMU") as zf:
            xml = archive.read_member(zf, "modelDescription.xml", str(self.path))
            archive.verify(zf, str(self.path))  # CRCs and real sizes: refused now, not at instantiation
        staged = io.BytesIO()  # fmpy reads the XML from a zip: hand it one holding only the checked bytes
        with zipfile.ZipFile(staged, "w") as one:
            one.writestr("modelDescription.xml", xml)
        try:
            md: ModelDescription = read_model_description(staged, validate=False)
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


_LOG_ROUTES: dict[int, deque[str]] = {}
_ROUTE_COUNTER = 0


def _route_log(env: Any, _instance: bytes, status: int, _category: bytes, message: bytes) -> None:
    log = _LOG_ROUTES.get(env or 0)
    if log is None:
        return
    label = _STATUS[status] if 0 <= status < len(_STATUS) else str(status)
    text = message.decode("utf-8", "replace") if message else ""
    log.append(f"[{label}] {text}")


_SHARED_LOGGER = fmi2CallbackLoggerTYPE(_route_log)  # module-level: C holds only the pointer
_ALLOCATE = fmi2CallbackAllocateMemoryTYPE(fmpy.calloc)
_FREE = fmi2CallbackFreeMemoryTYPE(fmpy.free)


def doubles(buf: ctypes.Array) -> memoryview:
    """A 1-D memoryview of doubles on a ctypes double array (same memory)."""
    return memoryview(buf).cast("B").cast("d")


@dataclass
class FastPath:
    """One instance's raw C entry points for the master's hot loops (its Python loop and C kernel).

    The callables are fmpy's resolved symbols re-typed without argtypes and keeping the GIL
    (`_raw`); the `*_addr` fields are the FMU library's own symbol addresses, which the C kernel
    calls directly. A test or profiler may replace a callable with Python: the kernel then sees the
    address differ (`is_native`) and the master takes its Python loop, which calls the replacement.
    """

    c_obj: ctypes.c_void_p  # the fmi2Component, as a ready ctypes argument
    set_real: Any
    get_real: Any
    do_step: Any
    set_real_addr: int
    get_real_addr: int
    do_step_addr: int

    @property
    def component(self) -> int:
        return self.c_obj.value or 0

    def is_native(self) -> bool:
        """True while every callable is still the library's own C function."""
        for fn, addr in ((self.set_real, self.set_real_addr), (self.get_real, self.get_real_addr),
                         (self.do_step, self.do_step_addr)):
            if not isinstance(fn, ctypes._CFuncPtr) or ctypes.cast(fn, ctypes.c_void_p).value != addr:
                return False
        return True


class RealPort:
    """A preallocated batch of Real value references for fast repeated get/set."""

    def __init__(self, instance: FmuInstance, names: Sequence[str]) -> None:
        self.names = list(names)
        n = len(self.names)
        self.size = n
        self._vrs = (ctypes.c_uint * max(n, 1))(*[instance.info.variable(x).vr for x in self.names])
        self.values = (ctypes.c_double * max(n, 1))()
        #: the arguments of fmi2Set/GetReal as ready ctypes objects (see FmuInstance: raw calls)
        self.call_args = (instance.fast.c_obj, self._vrs, ctypes.c_size_t(n), self.values)


class FmuInstance:
    """An instantiated FMU. Use as a context manager so it is freed and its files removed on every path."""

    def __init__(self, info: FmuInfo, instance_name: str, *, logging_on: bool = True,
                 log_size: int = 200) -> None:
        self.info = info
        self.name = instance_name
        self.log: deque[str] = deque(maxlen=log_size)
        self.time = 0.0
        self._unzipdir: str | None = tempfile.mkdtemp(prefix="pvi-fmu-")
        self._fmu: FMU2Slave | None = None
        self._instantiated = False
        self._initialized = False
        self._failed = False  # after fmi2Error the FMU may only be freed or reset (FMI 2.0, 2.1.3)
        self._fatal = False  # after fmi2Fatal no function may be called at all, not even fmi2FreeInstance
        self._route: int | None = None
        #: True while a doStep call is in progress (read by the master's step watchdog).
        self.in_step = False
        try:
            archive.extract(info.path, Path(self._unzipdir), "FMU")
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

        def addr(name: str) -> int:
            return ctypes.cast(fn[name], ctypes.c_void_p).value or 0

        # Hot path: the same C functions called through prototypes without argtypes, with arguments
        # prepared once as ctypes objects (RealPort.call_args), and keeping the GIL. fmpy's
        # prototypes convert every argument on every call and release the GIL, which a pythonfmu
        # FMU takes straight back: together 3 of the 14 us of the six calls of a plant-controller step.
        self.fast = FastPath(ctypes.c_void_p(self._fmu.component), _raw(fn["fmi2SetReal"]),
                             _raw(fn["fmi2GetReal"]), _raw(fn["fmi2DoStep"]), addr("fmi2SetReal"),
                             addr("fmi2GetReal"), addr("fmi2DoStep"))

    # -- logging -------------------------------------------------------------------------------

    def _make_callbacks(self) -> fmi2CallbackFunctions:
        # fmpy's native logger proxy keeps ONE target logger for the whole process (the last one
        # registered), so a per-instance Python logger would receive every instance's messages.
        # One shared logger routes each message by the componentEnvironment we give each instance.
        global _ROUTE_COUNTER
        _ROUTE_COUNTER += 1
        self._route = _ROUTE_COUNTER
        _LOG_ROUTES[self._route] = self.log
        callbacks = fmi2CallbackFunctions()
        callbacks.logger = _SHARED_LOGGER
        callbacks.allocateMemory = _ALLOCATE
        callbacks.freeMemory = _FREE
        callbacks.componentEnvironment = ctypes.c_void_p(self._route)
        try:
            from fmpy.logging import addLoggerProxy

            addLoggerProxy(ctypes.byref(callbacks))  # formats printf-style varargs for us
        except Exception:  # noqa: BLE001 - without the proxy, messages arrive unformatted
            pass
        return callbacks

    def fail(self, what: str, status: int | None = None, detail: str | None = None) -> SimulationError:
        """Mark the instance failed (no further calls but free) and make the error to raise: the
        instance, the call, its status, the time and the FMU's last log lines."""
        self._failed = True
        self._fatal = self._fatal or status == _FATAL
        label = f" returned {_STATUS[status] if status is not None and 0 <= status < 6 else status}"
        msg = f"{self.name}: {what}{label if status is not None else ''} at t = {self.time:.6g} s"
        if detail:
            msg += f": {' '.join(detail.split()).rstrip('.')}"
        if self.log:
            msg += f"; FMU log: {self.log_tail()}"
        return SimulationError(msg, component=self.name, time=self.time, log=list(self.log))

    def log_tail(self, n: int = 3) -> str:
        """The last `n` logged messages on one line (messages may hold newlines, e.g. tracebacks)."""
        return " | ".join(" ".join(m.split()) for m in list(self.log)[-n:])

    def _check(self, what: str, status: int) -> None:
        if status > _WARNING:
            raise self.fail(what, status)

    def _call(self, what: str, fn: Any, *args: Any) -> Any:
        """Call an fmpy wrapper, turning its exceptions into SimulationError."""
        try:
            return fn(*args)
        except SimulationError:
            raise
        except Exception as exc:
            status = getattr(exc, "status", None)  # fmpy's FMICallException carries the FMI status
            if isinstance(status, int) and status >= _FATAL:
                self._fatal = True
            raise self.fail(what, detail=str(exc)) from None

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
            self._check("fmi2SetReal", self.fast.set_real(*port.call_args))

    def get_real(self, port: RealPort) -> None:
        if port.size:
            self._check("fmi2GetReal", self.fast.get_real(*port.call_args))

    def do_step(self, t: float, h: float) -> None:
        self.time = t
        self.in_step = True
        status = self.fast.do_step(self.fast.c_obj, ctypes.c_double(t), ctypes.c_double(h), _TRUE)
        self.in_step = False
        if status > _WARNING:
            raise self.fail(f"fmi2DoStep({t:.6g}, {h:.6g})", status)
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
        """Terminate, free the instance and remove the extracted files; safe to call twice.

        The folder and the log route are released in `finally`, so even a Ctrl-C arriving inside
        fmi2FreeInstance leaves nothing behind."""
        fmu, self._fmu = self._fmu, None
        try:
            if fmu is not None and self._fatal:
                _ABANDONED.append(fmu)
            elif fmu is not None:
                if self._initialized and not self._failed:
                    with contextlib.suppress(Exception):  # a failing FMU must still be freed
                        fmu.terminate()
                if self._instantiated:
                    with contextlib.suppress(Exception):
                        fmu.freeInstance()
                else:
                    with contextlib.suppress(Exception):
                        fmu.freeLibrary()
        finally:
            if self._route is not None:
                _LOG_ROUTES.pop(self._route, None)
                self._route = None
            if self._unzipdir is not None:
                shutil.rmtree(self._unzipdir, ignore_errors=True)
                self._unzipdir = None

    def remove_files(self) -> None:
        """Remove the extracted folder only (for a process about to exit with this FMU stuck in a call:
        the loaded library stays mapped, Linux lets its files go)."""
        if self._unzipdir is not None:
            shutil.rmtree(self._unzipdir, ignore_errors=True)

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
            if not -2**31 <= int(value) < 2**31:  # fmi2Integer is a C int; ctypes would wrap it silently
                raise ValueError
            return int(value)
        if var.type == "Boolean":
            if not isinstance(value, bool):
                raise TypeError
            return value
        return str(value)
    except (TypeError, ValueError, OverflowError):
        raise BadInput(f"{var.name}: {value!r} is not a valid finite {var.type} value") from None
