"""An FMU instance in a server process of ours: `RemoteInstance` has `FmuInstance`'s call surface.

The server (`pvi_cosim/toolchain/server/fmuserver.c`) loads the FMU's binary and makes the FMI calls;
this client sends it batches of requests over two pipes (its standard input and output) and reads one
reply per batch (docs/fmu-hosts.md, "Isolation", has the frame layout). A crash, an `abort()` or an
`exit()` in the FMU ends the server, not us: the pipe closes, and the call raises `SimulationError`
naming the component, the FMU, how the process ended and in which call (the server tells which one
with a last frame written from its signal handler or atexit hook), and the FMU's last log lines. A
call that does not answer within `timeout` seconds has its server killed and raises the same way.

Cost: one round trip per batch. Inputs set with `set_real` (or a typed port's `set()`) are queued and
go with the next call; a `do_step` also reads back every output port read since, so the `get_real`
that follows costs a copy and no round trip. The values are those a direct call would give: the
outputs are read right after the step, before any other call to that FMU, and a queued set or any
other call between the step and the read discards them.

The master's Python loop calls the hot-path callables of `fast` (FMI 2.0) and the typed loop the
typed ports' functions; both are Python functions here, so the C kernel, which calls FMU functions
by address, is never used for a remote unit (`FastPath.is_native()` is False: the Python loop runs).
"""

from __future__ import annotations

import ctypes
import shutil
import struct
import tempfile
import urllib.parse
from collections import deque
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from pvi_cosim.core import archive
from pvi_cosim.core.errors import BadInput, FinishedEarly, SimulationError
from pvi_cosim.fmi.fmu import _STATUS, FastPath, FmuInfo, RealPort, coerce, unit_failure
from pvi_cosim.fmi.remote_channel import (
    HEAD,
    OP_BOOLEAN_STATUS,
    OP_DEBUG_LOGGING,
    OP_DO_STEP,
    OP_ENTER_INIT,
    OP_EXIT_INIT,
    OP_FREE,
    OP_FREE_STATE,
    OP_GET,
    OP_GET_STATE,
    OP_INSTANTIATE,
    OP_LOAD,
    OP_QUIT,
    OP_SET,
    OP_SET_STATE,
    OP_SETUP_EXPERIMENT,
    OP_TERMINATE,
    TYPE_CODES,
    U32,
    VARIABLE_SIZE,
    Channel,
    ServerGone,
    sub,
    waiting,
)
from pvi_cosim.fmi.typed_port import TypedPort

_WARNING, _DISCARD, _FATAL = 1, 2, 4
_FMI2_TERMINATED = 3  # fmi2StatusKind

__all__ = ["Channel", "RemoteInstance", "RemoteState", "ServerGone", "sub", "waiting"]


class _Port:
    """One (type, value references, buffer) batch the master set or reads, with its prepared requests."""

    def __init__(self, version: str, access: str, vrs: ctypes.Array, size: int, values: ctypes.Array,
                 n_values: int) -> None:
        code = TYPE_CODES[(version, access)]
        self.values = values
        self.nbytes = ctypes.sizeof(values) // len(values) * n_values
        vr_bytes = bytes(vrs)[: 4 * size]
        body = struct.pack("<III", code, size, n_values) + vr_bytes
        self.set_head = HEAD.pack(OP_SET, len(body) + self.nbytes) + body
        self.get_op = sub(OP_GET, body)
        v = version[0]
        self.setter, self.getter = f"fmi{v}Set{access}", f"fmi{v}Get{access}"
        self.prefetch = False
        self.pre_epoch = -1
        self.pre_status = 0
        self.pre_data: bytes = b""


class RemoteState:
    """An FMU state held by the server (`get_state`): a handle, valid while the instance lives."""

    def __init__(self, handle: int) -> None:
        self.handle = handle


class RemoteInstance:
    """An FMU instance in a server process (`argv`, `env`: how to start it; `platform`: the binaries
    folder to load; `host_path`: a path as the server sees it). `timeout` [s] bounds every call
    (instantiation and initialization too); `startup_timeout` the server's start (wine's first start
    creates its prefix). Otherwise as `FmuInstance`; use it as a context manager."""

    def __init__(self, info: FmuInfo, instance_name: str, *, argv: list[str], env: dict[str, str] | None,
                 platform: str, host_path: Callable[[Path], str], logging_on: bool | Sequence[str] = False,
                 log_size: int = 200, timeout: float | None = None, startup_timeout: float = 120.0) -> None:
        self.info = info
        self.name = instance_name
        self.version = info.version
        self.platform = platform
        self.log: deque[str] = deque(maxlen=log_size)
        self.logging_on = bool(logging_on)
        self.time = 0.0
        self.in_step = False
        #: the call in progress outside stepping (the step watchdog reads it; a remote unit's own timeout ends it)
        self.in_call: str | None = None
        self.timeout = timeout
        self.fast: FastPath | None = None
        self._unzipdir: str | None = tempfile.mkdtemp(prefix="pvi-fmu-")
        self._channel: Channel | None = None
        self._instantiated = self._initialized = self._failed = self._fatal = False
        self._pending: list[bytes] = []
        self._pending_what: list[str] = []
        self._ports: dict[int, _Port] = {}
        self._prefetch: list[_Port] = []
        self._epoch = 0
        self._c_obj = ctypes.c_void_p(id(self))
        try:
            self._instantiate(argv, env, host_path, logging_on, startup_timeout)
        except SimulationError:
            self.close()
            raise
        except Exception as exc:
            self.close()
            raise SimulationError(f"{instance_name}: cannot instantiate {info.path.name} in a server process: "
                                  f"{exc}", component=instance_name, time=None, log=list(self.log)) from None
        if self.version == "2.0":
            self.fast = FastPath(self._c_obj, self._setter("Real"), self._getter("Real"), self._fast_step, 0, 0, 0)

    def _instantiate(self, argv: list[str], env: dict[str, str] | None, host_path: Callable[[Path], str],
                     logging_on: bool | Sequence[str], startup_timeout: float) -> None:
        """Extract the FMU, start the server, load the binary and instantiate, in two round trips."""
        assert self._unzipdir is not None
        info, name, platform, v = self.info, self.name, self.platform, self.version[0]
        archive.extract(info.path, Path(self._unzipdir), "FMU")
        md = info.model_description
        folder = Path(self._unzipdir)
        suffix = ".dll" if "win" in platform else ".so"
        lib = folder / "binaries" / platform / f"{md.coSimulation.modelIdentifier}{suffix}"
        if not lib.is_file():
            raise SimulationError(f"{name}: {info.path.name} has no {platform} binary (binaries/{platform}/{lib.name})",
                                  component=name, time=None)
        self._channel = Channel(argv, env, self._on_log)
        self._run([], [], "starting the FMU server", startup_timeout)
        where = host_path(folder / "resources")
        if self.version == "2.0":  # a file URI; FMI 3.0 takes the folder's path with a trailing separator
            location = "file:///" + urllib.parse.quote(where.replace("\\", "/").lstrip("/"), safe="/:")
        else:
            location = where + ("\\" if "win" in platform else "/")
        ops = [sub(OP_LOAD, U32.pack(int(v)) + host_path(lib).encode() + b"\0"),
               sub(OP_INSTANTIATE, U32.pack(int(self.logging_on)) + b"\0".join(
                   s.encode() for s in (name, md.guid or "", location)) + b"\0")]
        whats = [f"loading {platform}/{lib.name}", f"fmi{v}Instantiate"]
        if not isinstance(logging_on, bool) and list(logging_on):
            cats = list(logging_on)
            ops.append(sub(OP_DEBUG_LOGGING, HEAD.pack(1, len(cats)) + b"".join(c.encode() + b"\0" for c in cats)))
            whats.append(f"fmi{v}SetDebugLogging")
        self._run(ops, whats, f"fmi{v}Instantiate", self.timeout)
        self._instantiated = True

    # -- the channel -------------------------------------------------------------------------------

    def _on_log(self, status: int, category: str, message: str) -> None:
        label = _STATUS[status] if 0 <= status < len(_STATUS) else str(status)
        self.log.append(f"[{label}] {message}" if category != "pvi-server" else f"[server] {message}")

    def _run(self, ops: list[bytes], whats: list[str], main: str, timeout: float | None) -> tuple[int, int, memoryview]:
        """Send the queued sets and `ops` as one batch. A failing queued set raises its own error; a
        failing op of `ops` is returned as (index in ops, status, outputs) for the caller to report."""
        pending, names = self._pending, self._pending_what
        self._pending, self._pending_what = [], []
        self._epoch += 1
        assert self._channel is not None
        try:
            n, status, out = self._channel.call(b"".join(pending) + b"".join(ops), timeout)
        except ServerGone as gone:
            all_whats = [*names, *whats]
            what = all_whats[gone.index] if gone.index is not None and gone.index < len(all_whats) else main
            raise self._gone(gone, what) from None
        if pending and n <= len(pending) and status > _WARNING:
            raise self.fail(names[max(n, 1) - 1], status)
        return n - len(pending), status, out

    def _gone(self, gone: ServerGone, what: str) -> SimulationError:
        self._failed = self._fatal = True
        msg = f"{self.name}: {self.info.path.name}: its server process {gone.reason} in {what} at t = {self.time:.6g} s"
        if gone.reason.startswith("did not answer"):
            msg += " (killed)"
        tail = self.log_tail()
        err = self._channel.stderr_tail() if self._channel is not None else ""
        if tail:
            msg += f"; FMU log: {tail}"
        elif not self.logging_on:
            msg += f"; FMU logging is off (--fmu-log or `fmu_logging: {{{self.name}: on}}` shows its messages)"
        if err:
            msg += f"; its stderr: {err}"
        err = SimulationError(msg, component=self.name, time=self.time, log=list(self.log))
        err.server_gone = True  # type: ignore[attr-defined] # a failed run (exit 1) even before its first row
        return err

    def _call(self, ops: list[bytes], whats: list[str], main: str) -> memoryview:
        """Run `ops`; raise the instance's error for the first that fails."""
        n, status, out = self._run(ops, whats, main, self.timeout)
        if status > _WARNING:
            raise self.fail(whats[n - 1] if 0 < n <= len(whats) else main, status)
        return out

    @property
    def busy(self) -> bool:
        """True while a call waits for the server (its own timeout ends it)."""
        return self._channel is not None and self._channel.busy

    # -- errors, as FmuInstance's ------------------------------------------------------------------

    def fail(self, what: str, status: int | None = None, detail: str | None = None) -> SimulationError:
        return unit_failure(self, what, status, detail)

    def log_tail(self, n: int = 3) -> str:
        return " | ".join(" ".join(m.split()) for m in list(self.log)[-n:])

    # -- values ------------------------------------------------------------------------------------

    def _encode(self, name: str, value: Any) -> bytes:
        var = self.info.variable(name)
        value = coerce(var, value)
        code = TYPE_CODES[(self.version, var.fmi.access)]
        head = struct.pack("<IIII", code, 1, 1, var.vr)
        if code in VARIABLE_SIZE:
            data = value if isinstance(value, bytes | bytearray) else str(value).encode() + b"\0"
            return sub(OP_SET, head + U32.pack(len(data)) + bytes(data))
        return sub(OP_SET, head + bytes((var.fmi.ctype * 1)(value)))

    def set_values(self, values: dict[str, Any]) -> None:
        """Set variables by name with their declared types (parameters, start values, inputs)."""
        ops = [self._encode(n, v) for n, v in values.items()]
        if ops:
            self._call(ops, [f"setting {n}" for n in values], "setting values")

    def get_values(self, names: Sequence[str]) -> list[Any]:
        """Read variables of any type by name (not for the hot path): floats, ints, bools, str, bytes."""
        ops, kinds = [], []
        for name in names:
            var = self.info.variable(name)
            code = TYPE_CODES[(self.version, var.fmi.access)]
            ops.append(sub(OP_GET, struct.pack("<IIII", code, 1, 1, var.vr)))
            kinds.append((code, var))
        out = self._call(ops, [f"getting {n}" for n in names], "getting values")
        values, at = [], 0
        for code, var in kinds:
            if code in VARIABLE_SIZE:
                (length,) = U32.unpack_from(out, at)
                data = bytes(out[at + 4:at + 4 + length])
                at += 4 + length
                values.append(data if code == 22 else data.decode("utf-8", "replace"))
            else:
                size = ctypes.sizeof(var.fmi.ctype)
                item = var.fmi.ctype.from_buffer_copy(bytes(out[at:at + size])).value
                at += size
                values.append(bool(item) if var.fmi.kind == "bool" else item)
        return values

    def _port(self, access: str, vrs: ctypes.Array, size: int, values: ctypes.Array, n_values: tuple) -> _Port:
        rec = self._ports.get(id(values))
        if rec is None or rec.values is not values:
            count = _int(n_values[0]) if n_values else size  # FMI 3.0 passes nValues (arrays: > nvr)
            rec = self._ports[id(values)] = _Port(self.version, access, vrs, size, values, count)
        return rec

    def _setter(self, access: str) -> Callable[..., int]:
        def set_values(_c: Any, vrs: ctypes.Array, size: Any, values: ctypes.Array, *n_values: Any) -> int:
            rec = self._port(access, vrs, _int(size), values, n_values)
            self._pending.append(rec.set_head + bytes(values)[: rec.nbytes])
            self._pending_what.append(rec.setter)
            self._epoch += 1
            return 0

        return set_values

    def _getter(self, access: str) -> Callable[..., int]:
        def get_values(_c: Any, vrs: ctypes.Array, size: Any, values: ctypes.Array, *n_values: Any) -> int:
            rec = self._port(access, vrs, _int(size), values, n_values)
            if rec.pre_epoch == self._epoch:
                rec.pre_epoch = -1
                if rec.pre_status <= _WARNING:
                    ctypes.memmove(values, rec.pre_data, rec.nbytes)
                return rec.pre_status
            if not rec.prefetch:
                rec.prefetch = True
                self._prefetch.append(rec)
            n, status, out = self._run([rec.get_op], [rec.getter], rec.getter, self.timeout)
            if status <= _WARNING:
                ctypes.memmove(values, bytes(out[: rec.nbytes]), rec.nbytes)
            return status

        return get_values

    def port(self, names: Sequence[str]) -> RealPort:
        """A reusable batch of FMI 2.0 Real variables (the Python loop's port)."""
        for n in names:
            if self.info.variable(n).type != "Real":
                raise BadInput(f"{self.name}.{n}: only Real variables can be connected or recorded")
        return RealPort(self, names)

    def typed_port(self, names: Sequence[str]) -> TypedPort:
        """A reusable batch of variables of any scalar type (the typed loop's port)."""
        variables = [(n, (v := self.info.variable(n)).vr, v.fmi, v.size) for n in names]
        prefix = f"fmi{self.version[0]}"
        functions: dict[str, Any] = {}
        for _, _, t, _ in variables:
            functions[f"{prefix}Set{t.access}"] = self._setter(t.access)
            functions[f"{prefix}Get{t.access}"] = self._getter(t.access)
        return TypedPort(self.version, self._c_obj, functions, variables, lambda f: f)

    def set_real(self, port: RealPort) -> None:
        if port.size:
            self._check("fmi2SetReal", self.fast.set_real(*port.call_args))  # type: ignore[union-attr]

    def get_real(self, port: RealPort) -> None:
        if port.size:
            self._check("fmi2GetReal", self.fast.get_real(*port.call_args))  # type: ignore[union-attr]

    def _check(self, what: str, status: int) -> None:
        if status > _WARNING:
            raise self.fail(what, status)

    def get_reals(self, names: Sequence[str]) -> list[float]:
        port = self.port(names)
        self.get_real(port)
        return [port.values[i] for i in range(port.size)]

    # -- stepping ----------------------------------------------------------------------------------

    def _step(self, t: float, h: float) -> tuple[int, int]:
        """doStep, and the outputs read back; (status of the step, FMI 3.0 flags)."""
        self.time = t
        ops = [sub(OP_DO_STEP, struct.pack("<ddI", t, h, 1)), *[p.get_op for p in self._prefetch]]
        whats = [f"fmi{self.version[0]}DoStep", *[p.getter for p in self._prefetch]]
        n, status, out = self._run(ops, whats, whats[0], self.timeout)
        if n == 1 and status > _WARNING:
            return status, 0
        at, flags = 0, 0
        if self.version == "3.0":
            (flags,) = U32.unpack_from(out, 0)
            at = 12
        epoch = self._epoch
        for i, p in enumerate(self._prefetch, start=1):
            if i >= n:
                break  # not read: the batch stopped at the read before
            if i == n - 1 and status > _WARNING:
                p.pre_epoch, p.pre_status = epoch, status  # this read failed: reported when it is asked for
                break
            p.pre_data = bytes(out[at:at + p.nbytes])
            p.pre_epoch, p.pre_status = epoch, 0
            at += p.nbytes
        return 0, flags

    def _fast_step(self, _c: Any, t: ctypes.c_double, h: ctypes.c_double, _no_prior: Any) -> int:
        return self._step(t.value, h.value)[0]

    def do_step(self, t: float, h: float) -> None:
        self.in_step = True
        try:
            status, flags = self._step(t, h)
        finally:
            self.in_step = False
        if status > _WARNING:
            raise self.step_error(t, h, status)
        self.time = t + h
        if flags & 2:
            raise self.ended(t, h)

    def step_error(self, t: float, h: float, status: int) -> SimulationError:
        """The error of a doStep from `t` over `h` that returned `status`, as FmuInstance's: `FinishedEarly`
        for an FMI 2.0 fmi2Discard whose fmi2GetBooleanStatus(fmi2Terminated) is true, else the failure."""
        self.time = t
        call = f"fmi{self.version[0]}DoStep({t:.6g}, {h:.6g})"
        if status == _DISCARD and self.version == "2.0" and self.terminated():
            return FinishedEarly(f"{self.name}: {call} returned discard with fmi2Terminated: the FMU ended the "
                                 f"simulation at t = {t:.6g} s", component=self.name, time=t, log=list(self.log))
        return self.fail(call, status)

    def ended(self, t: float, h: float) -> FinishedEarly:
        """What an FMI 3.0 doStep from `t` over `h` that set terminateSimulation raises."""
        self.time = t + h
        return FinishedEarly(f"{self.name}: fmi3DoStep({t:.6g}, {h:.6g}) set terminateSimulation: the FMU ended "
                             f"the simulation at t = {t + h:.6g} s", component=self.name, time=t + h,
                             log=list(self.log))

    def terminated(self) -> bool:
        """fmi2GetBooleanStatus(fmi2Terminated): after a discarded doStep, whether the FMU ended the
        simulation (False when it cannot say)."""
        try:
            out = self._call([sub(OP_BOOLEAN_STATUS, U32.pack(_FMI2_TERMINATED))], ["fmi2GetBooleanStatus"],
                             "fmi2GetBooleanStatus")
        except SimulationError:
            self._failed = False  # the question failed, not the FMU's step
            return False
        return bool(U32.unpack_from(out)[0])

    def initialize(self, start: float, stop: float | None, parameters: dict[str, Any],
                   inputs: dict[str, Any] | None = None, tolerance: float | None = None) -> None:
        """As FmuInstance.initialize, in one round trip."""
        self.time = start
        v = f"fmi{self.version[0]}"
        experiment = struct.pack("<IIddd", tolerance is not None, stop is not None, tolerance or 0.0, start,
                                 stop if stop is not None else 0.0)
        ops, whats = [], []
        if self.version == "2.0":
            ops.append(sub(OP_SETUP_EXPERIMENT, experiment))
            whats.append("fmi2SetupExperiment")
        for name, value in parameters.items():
            ops.append(self._encode(name, value))
            whats.append(f"setting {name}")
        ops.append(sub(OP_ENTER_INIT, experiment))
        whats.append(f"{v}EnterInitializationMode")
        for name, value in (inputs or {}).items():
            ops.append(self._encode(name, value))
            whats.append(f"setting {name}")
        ops.append(sub(OP_EXIT_INIT))
        whats.append(f"{v}ExitInitializationMode")
        self._call(ops, whats, "initialization")
        self._initialized = True

    # -- state -------------------------------------------------------------------------------------

    def get_state(self) -> RemoteState:
        out = self._call([sub(OP_GET_STATE)], [f"fmi{self.version[0]}GetFMUState"], "GetFMUState")
        return RemoteState(struct.unpack_from("<Q", out)[0])

    def set_state(self, state: RemoteState) -> None:
        self._call([sub(OP_SET_STATE, struct.pack("<Q", state.handle))], [f"fmi{self.version[0]}SetFMUState"],
                   "SetFMUState")

    def free_state(self, state: RemoteState) -> None:
        self._call([sub(OP_FREE_STATE, struct.pack("<Q", state.handle))], [f"fmi{self.version[0]}FreeFMUState"],
                   "FreeFMUState")

    # -- tear-down ---------------------------------------------------------------------------------

    def close(self) -> None:
        """Terminate and free the instance, end the server (killed if it does not end within the
        timeout) and remove the extracted files; safe to call twice."""
        channel, self._channel = self._channel, None
        try:
            if channel is not None:
                ops = []
                if not self._fatal:
                    if self._initialized and not self._failed:
                        ops.append(sub(OP_TERMINATE))
                    if self._instantiated:
                        ops.append(sub(OP_FREE))
                ops.append(sub(OP_QUIT))
                channel.close(b"".join(ops), self.timeout or 10.0)
        finally:
            if self._unzipdir is not None:
                shutil.rmtree(self._unzipdir, ignore_errors=True)
                self._unzipdir = None

    def remove_files(self) -> None:
        """For a process about to exit without unwinding (the step watchdog): end the server, remove the files."""
        if self._channel is not None:
            self._channel.kill()
        if self._unzipdir is not None:
            shutil.rmtree(self._unzipdir, ignore_errors=True)

    def __enter__(self) -> RemoteInstance:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _int(size: Any) -> int:
    return size.value if hasattr(size, "value") else int(size)
