"""One FMI 2.0 or 3.0 co-simulation FMU instance, loaded with fmpy, with checked calls and fast value paths.

`FmuInfo` reads a model description without loading any binary (for validating scenarios);
`FmuInstance` extracts, instantiates and drives the FMU. Every FMI status is checked: anything worse
than a warning raises `SimulationError` naming the instance, the simulation time and the messages
the FMU logged (or, with logging off, how to switch it on). The hot paths call the C functions
directly with preallocated ctypes buffers: `RealPort` (FMI 2.0 Reals: the C kernel's and the
Python loop's) and `TypedPort` (any type of either version: the typed loop's).

FMI 3.0 FMUs run in co-simulation without event mode (eventModeUsed = false, no early return, no
intermediate update): the standard requires such an FMU to handle its events inside doStep. FMUs
that cannot run that way (clocks, array variables in use) are refused with a message.
"""

from __future__ import annotations

import contextlib
import ctypes
import io
import math
import os
import re
import shutil
import tempfile
import zipfile
from collections import deque
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import fmpy
import numpy as np
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
)
from fmpy.fmi3 import FMU3Slave
from fmpy.model_description import ModelDescription, read_model_description

from pvi_cosim.core import archive, si_units
from pvi_cosim.core.errors import BadInput, FinishedEarly, SimulationError
from pvi_cosim.fmi import types
from pvi_cosim.fmi.typed_port import TypedPort
from pvi_cosim.fmi.types import FmiType, fmi_type

_STATUS = ["ok", "warning", "discard", "error", "fatal", "pending"]
_OK, _WARNING, _DISCARD, _FATAL = 0, 1, 2, 4
_FMI2_TERMINATED = 3  # fmi2StatusKind fmi2Terminated
#: FMUs that reported fmi2Fatal: never freed (the standard forbids any further call, and
#: pythonfmu's fmi2FreeInstance after a fatal doStep crashed the process in about one run in
#: ten); kept referenced so their library is not unloaded under them.
_ABANDONED: list[Any] = []


@dataclass(frozen=True)
class Variable:
    """What the master needs to know of one scalar variable."""

    name: str
    vr: int
    type: str  # FMI 2.0: Real, Integer, Boolean, String, Enumeration; 3.0: Float64, Int8, ..., Binary, Clock
    causality: str
    variability: str
    unit: str | None
    start: Any
    description: str | None
    version: str = "2.0"
    #: an Enumeration's items as (name, value)
    items: tuple[tuple[str, int], ...] = ()
    #: an FMI 3.0 array variable (pvi-cosim connects and sets scalars only; records fixed-size arrays)
    array: bool = False
    #: an array's dimensions (the start values of those a structural parameter sets); () for a scalar
    shape: tuple[int, ...] = ()
    #: the structural parameters that set an array's dimensions (then its size may change)
    sized_by: tuple[str, ...] = ()

    @property
    def fmi(self) -> FmiType:
        """The variable's FMI type (C representation, range, accessor)."""
        return fmi_type(self.version, self.type)

    @property
    def size(self) -> int:
        """Number of scalar values (1 for a scalar)."""
        n = 1
        for d in self.shape:
            n *= d
        return n

    def element_names(self) -> list[str]:
        """The recorded columns of the variable: its name for a scalar; for an array one per element,
        1-based and in row-major order, `y[1]`, `y[2]`, ... (`m[1,2]` for two dimensions)."""
        if not self.array:
            return [self.name]
        index = [()]  # type: list[tuple[int, ...]]
        for d in self.shape:
            index = [(*i, j) for i in index for j in range(1, d + 1)]
        return [f"{self.name}[{','.join(map(str, i))}]" for i in index]


#: DefaultExperiment attributes, all numbers (fmpy keeps them as text; float() of "abc" came later)
_EXPERIMENT = ("startTime", "stopTime", "tolerance", "stepSize")


def _precheck(xml: bytes, path: Path, runnable: bool = True) -> None:
    """What fmpy's reader turns into a traceback, refused first with the element and attribute:
    another FMI version, no ModelVariables, a DefaultExperiment value that is not a number, an
    Outputs/Unknown index that names no variable."""
    import xml.etree.ElementTree as ET

    where = f"{path}: modelDescription.xml"
    try:
        root = ET.fromstring(xml)
    except ET.ParseError as exc:
        raise BadInput(f"{where}: not well-formed XML ({exc})") from None
    version = root.get("fmiVersion") or ""
    if runnable and not (version.startswith("2.") or version.startswith("3.")):
        raise BadInput(f"{where}: fmiVersion={version!r}; pvi-cosim runs FMI 2.0 and 3.0 co-simulation FMUs")
    variables = root.find("ModelVariables")
    if variables is None:
        raise BadInput(f"{where}: no <ModelVariables> element; an FMU declares its variables there")
    experiment = root.find("DefaultExperiment")
    for attr in _EXPERIMENT if experiment is not None else ():
        text = experiment.get(attr)  # type: ignore[union-attr]
        if text is not None:
            try:
                value = float(text)
            except ValueError:
                value = math.nan
            if not math.isfinite(value):
                raise BadInput(f"{where}: DefaultExperiment {attr}={text[:40]!r}: not a finite number")
    if version.startswith("2."):
        n = len(variables)
        structure = root.find("ModelStructure")
        for unknown in structure.iter("Unknown") if structure is not None else ():
            index = unknown.get("index", "")
            if not index.isdigit() or not 1 <= int(index) <= n:
                raise BadInput(f"{where}: ModelStructure Unknown index={index[:20]!r}: not the index of one of "
                               f"the {n} ScalarVariables (1..{n})")


def _items(path: Path, sv: Any) -> tuple[tuple[str, int], ...]:
    if sv.type != "Enumeration" or sv.declaredType is None:
        return ()
    out = []
    for item in sv.declaredType.items:
        try:
            out.append((item.name, int(item.value)))
        except (TypeError, ValueError):
            raise BadInput(f"{path}: modelDescription.xml: Enumeration {sv.declaredType.name!r} item "
                           f"{item.name!r}: value={str(item.value)[:20]!r} is not an integer") from None
    return tuple(out)


def read_description(path: Path, runnable: bool = False) -> ModelDescription:
    """fmpy's reading of the model description of the FMU file `path`, any FMI version and interface,
    after the archive's limits and CRCs are checked (pvi_cosim.core.archive) and what fmpy's reader
    turns into a traceback is refused (`_precheck`; `runnable`: also an FMI version pvi-cosim cannot
    run); BadInput naming the file."""
    if not path.is_file():
        raise BadInput(f"{path}: FMU file not found")
    with archive.open_archive(path, "FMU") as zf:
        xml = archive.read_member(zf, "modelDescription.xml", str(path))
        archive.verify(zf, str(path))  # CRCs and real sizes: refused now, not at instantiation
    _precheck(xml, path, runnable)
    staged = io.BytesIO()  # fmpy reads the XML from a zip: hand it one holding only the checked bytes
    with zipfile.ZipFile(staged, "w") as one:
        one.writestr("modelDescription.xml", xml)
    try:
        return read_model_description(staged, validate=False)
    except Exception as exc:  # fmpy raises bare Exceptions for malformed archives
        raise BadInput(f"{path}: not a readable FMU ({exc})") from None


class FmuInfo:
    """The model description of an FMU file: its variables, by name. Loads no binary."""

    def __init__(self, path: Path | str) -> None:
        self.path = Path(path)
        md = read_description(self.path, runnable=True)
        if md.fmiVersion not in ("2.0", "3.0"):
            raise BadInput(f"{self.path}: FMI {md.fmiVersion} FMU; pvi-cosim runs FMI 2.0 and 3.0 co-simulation FMUs")
        if md.coSimulation is None and md.modelExchange is None:
            raise BadInput(f"{self.path}: FMU has neither a co-simulation nor a model-exchange interface "
                           "(scheduled execution only), which pvi-cosim cannot run")
        self.version = md.fmiVersion
        self.model_description = md
        self.model_name = md.modelName
        #: units the FMU defines (UnitDefinitions), as SI exponents, factor and offset
        self.units = si_units.definitions(md.unitDefinitions)
        self.variables: dict[str, Variable] = {}
        for sv in md.modelVariables:
            unit = sv.unit if sv.unit is not None else (sv.declaredType.unit if sv.declaredType else None)
            items = _items(self.path, sv)
            if sv.name in self.variables:
                raise BadInput(f"{self.path}: modelDescription.xml: variable {sv.name!r} is declared twice; "
                               "variable names must be unique (FMI 2.0 2.2.7, FMI 3.0 2.4.7)")
            dims = list(getattr(sv, "dimensions", None) or [])
            self.variables[sv.name] = Variable(
                name=sv.name, vr=sv.valueReference, type=sv.type, causality=sv.causality,
                variability=sv.variability, unit=unit or None, start=sv.start, description=sv.description,
                version=self.version, items=items, array=bool(dims),
                shape=tuple(int(x) for x in getattr(sv, "shape", ()) or ()) if dims else (),
                sized_by=tuple(d.variable.name for d in dims if d.start is None and d.variable is not None),
            )
        clocks = [v.name for v in self.variables.values() if v.type == "Clock"]
        if clocks:
            raise BadInput(f"{self.path}: FMI 3.0 FMU with clocks ({', '.join(clocks[:3])}): clocks need event "
                           "mode, which pvi-cosim does not use (it runs co-simulation without event mode)")

    @property
    def interfaces(self) -> tuple[str, ...]:
        """The FMU's interfaces pvi-cosim can run: "co-simulation", "model-exchange" or both."""
        md = self.model_description
        return tuple(name for name, part in (("co-simulation", md.coSimulation), ("model-exchange", md.modelExchange))
                     if part is not None)

    def interface(self, wanted: str = "auto") -> str:
        """The interface a run uses: `wanted`, or with "auto" co-simulation when the FMU has it, else
        model exchange; BadInput when the FMU does not have the one asked for."""
        have = self.interfaces
        if wanted == "auto":
            return have[0]
        if wanted not in have:
            raise BadInput(f"{self.path}: FMU has no {wanted} interface (only {' and '.join(have)})")
        return wanted

    @property
    def default_tolerance(self) -> float | None:
        """The DefaultExperiment tolerance, if the FMU gives one."""
        de = self.model_description.defaultExperiment
        value = getattr(de, "tolerance", None) if de is not None else None
        return float(value) if value not in (None, "") else None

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
    log.append(f"[{label}] {log_text(message)}")


#: ANSI escape sequences (CSI, OSC, single-character escapes) and the other control characters
_CONTROL = re.compile(r"\x1b\[[0-?]*[ -/]*[@-~]|\x1b\][^\x07\x1b]*(?:\x07|\x1b\\)?|\x1b.?"
                      r"|[\x00-\x08\x0b-\x1f\x7f-\x9f]")


def log_text(message: bytes | None) -> str:
    """An FMU's log message as text safe for a terminal: escape sequences removed (an FMU must not
    recolour, retitle or clear the user's terminal, or hide text), other control characters shown
    as `?`, line breaks as spaces."""
    text = message.decode("utf-8", "replace") if message else ""
    text = _CONTROL.sub(lambda m: "?" if len(m.group()) == 1 and m.group() != "\x1b" else "", text)
    return text.replace("\r", " ").replace("\n", " ")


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


@contextlib.contextmanager
def same_cwd() -> Iterator[None]:
    """Restore the working directory after FMU code ran: fmpy changes into binaries/<platform> to
    load a library and stays there when loading fails, and an FMU may call chdir() itself. (Every
    path a run writes is absolute before an FMU is loaded, so a chdir during the steps moves nothing.)"""
    try:
        before = os.getcwd()
    except OSError:
        before = None
    try:
        yield
    finally:
        if before is not None:
            try:
                moved = os.getcwd() != before
            except OSError:  # the folder we were moved into is gone
                moved = True
            if moved:
                with contextlib.suppress(OSError):
                    os.chdir(before)


class RealPort:
    """A preallocated batch of Real value references for fast repeated get/set."""

    def __init__(self, instance: FmuInstance, names: Sequence[str]) -> None:
        self.names = list(names)
        #: position of each name in the batch (looked up once per connection and recorded variable)
        self.index = {name: i for i, name in enumerate(self.names)}
        n = len(self.names)
        self.size = n
        self._vrs = (ctypes.c_uint * max(n, 1))(*[instance.info.variable(x).vr for x in self.names])
        self.values = (ctypes.c_double * max(n, 1))()
        #: the arguments of fmi2Set/GetReal as ready ctypes objects (see FmuInstance: raw calls)
        self.call_args = (instance.fast.c_obj, self._vrs, ctypes.c_size_t(n), self.values)


def unit_failure(unit: Any, what: str, status: int | None = None, detail: str | None = None) -> SimulationError:
    """Mark `unit` (an FmuInstance or a unit with its fields: name, time, log, logging_on, log_tail,
    _failed, _fatal) failed and make the error to raise: the instance, the call, its status, the time
    and the FMU's last log lines."""
    unit._failed = True
    unit._fatal = unit._fatal or status == _FATAL
    label = f" returned {_STATUS[status] if status is not None and 0 <= status < 6 else status}"
    msg = f"{unit.name}: {what}{label if status is not None else ''} at t = {unit.time:.6g} s"
    if detail:
        msg += f": {' '.join(detail.split()).rstrip('.')}"
    if unit.log:
        msg += f"; FMU log: {unit.log_tail()}"
    elif not unit.logging_on:
        msg += (f"; FMU logging is off: switch it on with --fmu-log (or `fmu_logging: {{{unit.name}: on}}` "
                "in the scenario) to see the FMU's messages")
    return SimulationError(msg, component=unit.name, time=unit.time, log=list(unit.log))


class FmuInstance:
    """An instantiated FMU. Use as a context manager so it is freed and its files removed on every path.

    `logging_on`: False (default: the FMU logs nothing, which keeps chatty FMUs fast), True, or the
    log categories to switch on (fmi2/3SetDebugLogging).
    """

    def __init__(self, info: FmuInfo, instance_name: str, *, logging_on: bool | Sequence[str] = False,
                 log_size: int = 200) -> None:
        self.info = info
        self.name = instance_name
        self.version = info.version
        self.log: deque[str] = deque(maxlen=log_size)
        self.logging_on = bool(logging_on)
        self.time = 0.0
        self._unzipdir: str | None = tempfile.mkdtemp(prefix="pvi-fmu-")
        self._fmu: FMU2Slave | FMU3Slave | None = None
        self._instantiated = False
        self._initialized = False
        self._failed = False  # after an Error status the FMU may only be freed or reset (FMI 2.0, 2.1.3)
        self._fatal = False  # after Fatal no function may be called at all, not even FreeInstance
        self._route: int | None = None
        #: True while a doStep call is in progress (read by the master's step watchdog).
        self.in_step = False
        #: the FMI call ending the instance while it runs (fmi2Terminate, fmi2FreeInstance), for the watchdog
        self.in_call: str | None = None
        #: the Real fast path of the C kernel and the Python loop (FMI 2.0 only)
        self.fast: FastPath | None = None
        try:
            with same_cwd():
                self._load(info, instance_name, logging_on)
        except (SimulationError, BadInput):
            self.close()
            raise
        except Exception as exc:
            self.close()
            raise SimulationError(f"{instance_name}: cannot instantiate {info.path.name}: {exc}",
                                  component=instance_name, time=None, log=list(self.log)) from None
        self._fn = self._fmu._functions
        self._c_obj = ctypes.c_void_p(self._fmu.component)
        self._bind()

    def _load(self, info: FmuInfo, instance_name: str, logging_on: bool | Sequence[str]) -> None:
        """Extract, load and instantiate (fmpy changes into binaries/<platform> to load the library)."""
        assert self._unzipdir is not None
        archive.extract(info.path, Path(self._unzipdir), "FMU")
        self._instantiate(instance_name)
        if not isinstance(logging_on, bool) and list(logging_on):
            self._call(f"fmi{self.version[0]}SetDebugLogging", self._fmu.setDebugLogging, True,
                       list(logging_on))

    def _instantiate(self, instance_name: str) -> None:
        """Load the FMU's co-simulation interface and instantiate it (a model-exchange unit overrides this)."""
        md = self.info.model_description
        if md.coSimulation is None:
            raise BadInput(f"{self.info.path}: FMU has no co-simulation interface (model exchange only): run it "
                           "with interface: model-exchange (or auto)")
        ident = md.coSimulation.modelIdentifier
        if self.version == "2.0":
            self._fmu = FMU2Slave(guid=md.guid, unzipDirectory=self._unzipdir, modelIdentifier=ident,
                                  instanceName=instance_name)
            self._callbacks = self._make_callbacks()
            self._fmu.instantiate(callbacks=self._callbacks, loggingOn=self.logging_on)
        else:
            self._fmu = FMU3Slave(guid=md.guid, unzipDirectory=self._unzipdir, modelIdentifier=ident,
                                  instanceName=instance_name)
            # No event mode, no early return, no intermediate update: the FMU handles its
            # events inside doStep (FMI 3.0, co-simulation without event mode).
            self._fmu.instantiate(loggingOn=self.logging_on, eventModeUsed=False, earlyReturnAllowed=False,
                                  logMessage=self._log3)
        self._instantiated = True

    def _bind(self) -> None:
        """The hot path's entry points, after instantiation."""
        fn = self._fn

        def addr(name: str) -> int:
            return ctypes.cast(fn[name], ctypes.c_void_p).value or 0

        if self.version == "2.0":
            # Hot path: the same C functions called through prototypes without argtypes, with arguments
            # prepared once as ctypes objects (RealPort.call_args), and keeping the GIL. fmpy's
            # prototypes convert every argument on every call and release the GIL, which a pythonfmu
            # FMU takes straight back: together 3 of the 14 us of the six calls of a plant-controller step.
            self.fast = FastPath(self._c_obj, _raw(fn["fmi2SetReal"]),
                                 _raw(fn["fmi2GetReal"]), _raw(fn["fmi2DoStep"]), addr("fmi2SetReal"),
                                 addr("fmi2GetReal"), addr("fmi2DoStep"))
        #: the address of fmi2DoStep / fmi3DoStep and of the instance, for the typed C kernel
        self.c_step = (addr(f"fmi{self.version[0]}DoStep"), self._c_obj.value or 0)
        if self.version != "2.0":
            self._do_step3 = _raw(fn["fmi3DoStep"])
            self._step3_flags = (ctypes.c_bool(), ctypes.c_bool(), ctypes.c_bool(), ctypes.c_double())
            self._step3_refs = tuple(ctypes.byref(x) for x in self._step3_flags)

    def _log3(self, _env: Any, status: int, _category: bytes, message: bytes) -> None:
        # FMI 3.0's logger takes a finished string (no varargs), so a per-instance callback is safe.
        label = _STATUS[status] if 0 <= status < len(_STATUS) else str(status)
        self.log.append(f"[{label}] {log_text(message)}")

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
        return unit_failure(self, what, status, detail)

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
        """Set variables by name with their declared types (parameters, start values, inputs)."""
        assert self._fmu is not None
        for name, value in values.items():
            var = self.info.variable(name)
            setter = getattr(self._fmu, f"set{var.fmi.access}")
            self._call(f"setting {name}", setter, [var.vr], [coerce(var, value)])

    def initialize(self, start: float, stop: float | None, parameters: dict[str, Any],
                   inputs: dict[str, Any] | None = None, tolerance: float | None = None) -> None:
        """As the standard orders it: the experiment, parameters and start values, enter
        initialization mode, the inputs at the start time, exit initialization mode."""
        with same_cwd():
            self._initialize(start, stop, parameters, inputs, tolerance)

    def _initialize(self, start: float, stop: float | None, parameters: dict[str, Any],
                    inputs: dict[str, Any] | None, tolerance: float | None) -> None:
        assert self._fmu is not None
        self.time = start
        v = f"fmi{self.version[0]}"
        if self.version == "2.0":
            self._call("fmi2SetupExperiment", self._fmu.setupExperiment, tolerance, start, stop)
            self.set_values(parameters)
            self._call("fmi2EnterInitializationMode", self._fmu.enterInitializationMode)
        else:
            self.set_values(parameters)
            self._call("fmi3EnterInitializationMode", self._fmu.enterInitializationMode, tolerance, start, stop)
        self.set_values(inputs or {})
        self._call(f"{v}ExitInitializationMode", self._fmu.exitInitializationMode)
        self._initialized = True

    # -- hot path ------------------------------------------------------------------------------

    def typed_port(self, names: Sequence[str]) -> TypedPort:
        """A reusable batch of variables of any scalar type, and fixed-size arrays (the typed loop's port)."""
        variables = [(n, (v := self.info.variable(n)).vr, v.fmi, v.size) for n in names]
        return TypedPort(self.version, self._c_obj, self._fn, variables, _raw)

    def port(self, names: Sequence[str]) -> RealPort:
        """A reusable batch of FMI 2.0 Real variables (the C kernel's and the Python loop's port)."""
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
        if self.fast is not None:
            status = self.fast.do_step(self.fast.c_obj, ctypes.c_double(t), ctypes.c_double(h), _TRUE)
        else:
            status = self._do_step3(self._c_obj, ctypes.c_double(t), ctypes.c_double(h), _TRUE3, *self._step3_refs)
        self.in_step = False
        if status > _WARNING:
            raise self.step_error(t, h, status)
        self.time = t + h
        if self.fast is None and self._step3_flags[1].value:
            raise self.ended(t, h)

    def ended(self, t: float, h: float) -> FinishedEarly:
        """What an FMI 3.0 doStep from `t` over `h` that set terminateSimulation raises."""
        self.time = t + h
        return FinishedEarly(f"{self.name}: fmi3DoStep({t:.6g}, {h:.6g}) set terminateSimulation: the FMU ended "
                             f"the simulation at t = {t + h:.6g} s", component=self.name, time=t + h,
                             log=list(self.log))

    def step_error(self, t: float, h: float, status: int) -> SimulationError:
        """The error of a doStep from `t` over `h` that returned `status`: `FinishedEarly` for an
        FMI 2.0 fmi2Discard whose fmi2GetBooleanStatus(fmi2Terminated) is true (the FMU ended the
        simulation; the step did not complete), else the failure (`fail`)."""
        self.time = t
        call = f"fmi{self.version[0]}DoStep({t:.6g}, {h:.6g})"
        if status == _DISCARD and self.version == "2.0" and not self._pythonfmu() and self._terminated():
            return FinishedEarly(f"{self.name}: {call} returned discard with fmi2Terminated: the FMU ended the "
                                 f"simulation at t = {t:.6g} s", component=self.name, time=t, log=list(self.log))
        return self.fail(call, status)

    def _pythonfmu(self) -> bool:
        """pythonfmu 0.7's binary answers fmi2Terminated = true after every do_step that returned False
        (its Python API has no other way to fail a step), so for its FMUs the answer says nothing: a
        plant error would end the run as finished early. Its discards are failures."""
        return "pythonfmu" in (self.info.model_description.generationTool or "").lower()

    def _terminated(self) -> bool:
        logged = len(self.log)
        try:
            return bool(self._fmu.getBooleanStatus(_FMI2_TERMINATED))  # type: ignore[union-attr]
        except Exception:  # noqa: BLE001 - an FMU that cannot say has not asked to terminate
            # pythonfmu logs "Invalid status inquiry": not the FMU's account of the failed step
            while len(self.log) > logged:
                self.log.pop()
            return False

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
        v = f"fmi{self.version[0]}"
        try:
            with same_cwd():
                if fmu is not None and self._fatal:
                    _ABANDONED.append(fmu)
                elif fmu is not None:
                    if self._initialized and not self._failed:
                        self.in_call = f"{v}Terminate"
                        with contextlib.suppress(Exception):  # a failing FMU must still be freed
                            fmu.terminate()
                    self.in_call = f"{v}FreeInstance"
                    if self._instantiated:
                        with contextlib.suppress(Exception):
                            fmu.freeInstance()
                    else:
                        with contextlib.suppress(Exception):
                            fmu.freeLibrary()
        finally:
            self.in_call = None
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
_TRUE3 = ctypes.c_bool(True)


def _raw(fn: Any) -> Any:
    """`fn` (an fmpy ctypes function returning fmi2Status) as a GIL-keeping prototype without argtypes.

    Keeping the GIL is safe for FMI co-simulation calls, which return before the master goes on; a
    pythonfmu FMU re-enters the interpreter with PyGILState_Ensure, which nests."""
    return ctypes.PYFUNCTYPE(ctypes.c_int)(ctypes.cast(fn, ctypes.c_void_p).value)


def coerce(var: Variable, value: Any) -> Any:
    """Convert a scenario value to the variable's FMI type; BadInput if it does not fit."""
    if var.array:
        raise BadInput(f"{var.name}: an array variable; pvi-cosim sets, connects and records scalars only")
    if isinstance(value, np.generic):
        value = value.item()
    try:
        return types.coerce(var.fmi, value, var.items)
    except ValueError as exc:
        raise BadInput(f"{var.name}: {exc}") from None
