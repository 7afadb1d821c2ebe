"""The channel to one FMU server process (`pvi_cosim/toolchain/server/fmuserver.c`): the process, its two
pipes, the frames, and how the process ended when it did.

A request is one frame {u32 OP_BATCH, u32 length} of sub-requests {u32 op, u32 length, payload}; the
server answers with log frames (written the moment the FMU logs) and one reply frame {i32 run, i32
worst status, outputs}. A DIED frame, written by the server's signal handler, atexit hook or
unhandled-exception filter, says which sub-request it was running when it ended.
"""

from __future__ import annotations

import contextlib
import os
import select
import signal
import struct
import subprocess
import tempfile
import time
from collections.abc import Callable

OP_BATCH, OP_LOAD, OP_INSTANTIATE, OP_DEBUG_LOGGING, OP_SETUP_EXPERIMENT, OP_ENTER_INIT = 100, 1, 2, 3, 4, 5
OP_EXIT_INIT, OP_SET, OP_GET, OP_DO_STEP, OP_GET_STATE, OP_SET_STATE, OP_FREE_STATE = 6, 7, 8, 9, 10, 11, 12
OP_TERMINATE, OP_FREE, OP_QUIT, OP_BOOLEAN_STATUS = 13, 14, 15, 16
FRAME_REPLY, FRAME_LOG, FRAME_DIED = 1, 2, 3
DIED_SIGNAL, DIED_EXIT, DIED_EXCEPTION = 1, 2, 3

#: wire code of each (FMI version, accessor)
TYPE_CODES = {("2.0", "Real"): 0, ("2.0", "Integer"): 1, ("2.0", "Boolean"): 2, ("2.0", "String"): 3,
              **{("3.0", a): 10 + i for i, a in enumerate(
                  ["Float64", "Float32", "Int8", "UInt8", "Int16", "UInt16", "Int32", "UInt32", "Int64", "UInt64",
                   "Boolean", "String", "Binary"])}}
VARIABLE_SIZE = {3, 21, 22}  # strings and binaries: a u32 length before each value

#: Windows exception codes a crashing win64 FMU may end with
_EXCEPTIONS = {0xC0000005: "access violation", 0xC0000094: "integer division by zero", 0xC00000FD: "stack overflow",
               0xC000001D: "illegal instruction", 0xC0000409: "stack buffer overrun", 0x80000003: "breakpoint"}
#: calls waiting for a server in this process (read by the step watchdog, which leaves them to their timeout)
_WAITING = [0]
U32 = struct.Struct("<I")
HEAD = struct.Struct("<II")
_REPLY = struct.Struct("<ii")


def sub(op: int, payload: bytes = b"") -> bytes:
    """One sub-request of a batch."""
    return HEAD.pack(op, len(payload)) + payload


def waiting() -> bool:
    """True while a call of this process waits for a server (its own timeout will end it)."""
    return _WAITING[0] > 0


class ServerGone(Exception):
    """The server process ended (or was killed for not answering); `reason` says how, `index` is the
    sub-request it was running when it said so (None: it did not say)."""

    def __init__(self, reason: str, index: int | None = None) -> None:
        super().__init__(reason)
        self.reason = reason
        self.index = index


class Channel:
    """The pipes to one server process, and the process."""

    def __init__(self, argv: list[str], env: dict[str, str] | None,
                 on_log: Callable[[int, str, str], None]) -> None:
        self.stderr = tempfile.TemporaryFile(prefix="pvi-server-")
        # its own session: a Ctrl-C at the terminal reaches the master, which ends the run itself
        self.proc = subprocess.Popen([*argv, str(os.getpid())], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     stderr=self.stderr, env=env, close_fds=True, start_new_session=True)
        assert self.proc.stdin is not None and self.proc.stdout is not None
        self._out = self.proc.stdin.fileno()
        self._in = self.proc.stdout.fileno()
        self._poll = select.poll()
        self._poll.register(self._in, select.POLLIN)
        self._buf = bytearray()
        self._on_log = on_log
        self.died: tuple[int, int, int] | None = None
        self.gone: ServerGone | None = None
        #: True while a request waits for its reply (the master's step watchdog leaves it to our timeout)
        self.busy = False
        #: a call was abandoned before its reply: the next reply would answer it, so the process is only killed
        self.lost = False

    def call(self, payload: bytes, timeout: float | None) -> tuple[int, int, memoryview]:
        """Send one batch; (sub-requests run, worst status, their outputs). ServerGone if the process ends."""
        if self.gone is not None:
            raise self.gone
        if self.lost:
            raise ServerGone("lost its place in the conversation (a call was interrupted) and was killed")
        self.busy = True
        _WAITING[0] += 1
        try:
            data = HEAD.pack(OP_BATCH, len(payload)) + payload
            try:
                while data:
                    data = data[os.write(self._out, data):]
            except (BrokenPipeError, OSError):
                self._ended(None)
            deadline = None if timeout is None else time.monotonic() + timeout
            while True:
                kind, body = self._frame(deadline, timeout)
                if kind == FRAME_REPLY:
                    n, status = _REPLY.unpack_from(body)
                    return n, status, body[8:]
                if kind == FRAME_LOG:
                    (status,) = struct.unpack_from("<i", body)
                    category, _, rest = bytes(body[4:]).partition(b"\0")
                    self._on_log(status, category.decode("utf-8", "replace"),
                                 rest.rstrip(b"\0").decode("utf-8", "replace"))
                elif kind == FRAME_DIED:
                    self.died = struct.unpack_from("<IIi", body)
        except BaseException as exc:
            if not isinstance(exc, ServerGone):  # e.g. a second Ctrl-C: the reply may still come, unread
                self.lost = True
            raise
        finally:
            self.busy = False
            _WAITING[0] -= 1

    def _frame(self, deadline: float | None, timeout: float | None) -> tuple[int, memoryview]:
        buf = self._buf
        while True:
            if len(buf) >= 8:
                kind, length = HEAD.unpack_from(buf)
                if len(buf) >= 8 + length:
                    body = memoryview(bytes(buf[8:8 + length]))
                    del buf[:8 + length]
                    return kind, body
            if deadline is not None:
                left = deadline - time.monotonic()
                if left <= 0 or not self._poll.poll(max(1, int(left * 1000) + 1)):
                    if time.monotonic() >= deadline:
                        self.kill()
                        self._ended(f"did not answer within the step timeout of {timeout:g} s")
                    continue
            chunk = os.read(self._in, 1 << 16)
            if not chunk:
                self._ended(None)
            buf += chunk

    def _ended(self, reason: str | None) -> None:
        """Reap the process and raise ServerGone saying how it ended."""
        try:
            rc = self.proc.wait(timeout=5)
        except subprocess.TimeoutExpired:  # it closed the pipe but lives on
            self.kill()
            rc = self.proc.returncode
        index = None
        if self.died is not None:
            how, code, at = self.died
            index = at if at >= 0 else None
            if how == DIED_EXCEPTION and reason is None:
                reason = f"crashed with exception 0x{code:08x} ({_EXCEPTIONS.get(code, 'unhandled')})"
            elif how == DIED_SIGNAL and reason is None and (rc is None or rc >= 0):  # Windows: abort()
                reason = "was ended by abort() (SIGABRT)" if code == 22 else f"was ended by signal {code}"
        if reason is None:
            if rc is not None and rc < 0:
                try:
                    name = signal.Signals(-rc).name
                except ValueError:
                    name = f"signal {-rc}"
                reason = f"was killed by {name}"
            else:
                reason = f"exited with code {rc}"
        self.gone = ServerGone(reason, index)
        raise self.gone

    def stderr_tail(self, lines: int = 3, limit: int = 400) -> str:
        """The last lines the server (and the FMU in it) wrote on standard error, on one line."""
        try:
            self.stderr.seek(0, os.SEEK_END)
            size = self.stderr.tell()
            self.stderr.seek(max(0, size - 4096))
            text = self.stderr.read().decode("utf-8", "replace")
        except (OSError, ValueError):
            return ""
        kept = [" ".join(x.split()) for x in text.splitlines() if x.strip()][-lines:]
        out = " | ".join(kept)
        return out if len(out) <= limit else "..." + out[-limit:]

    def kill(self) -> None:
        if self.proc.poll() is None:
            with contextlib.suppress(OSError):
                self.proc.kill()
            with contextlib.suppress(subprocess.TimeoutExpired):
                self.proc.wait(timeout=5)

    def close(self, payload: bytes | None, timeout: float) -> None:
        """Send the last batch (if the process lives), wait for it to exit, kill it if it does not."""
        if self.lost:
            self.kill()
        elif self.gone is None and payload is not None:
            with contextlib.suppress(ServerGone, OSError):
                self.call(payload, timeout)
        for f in (self.proc.stdin, self.proc.stdout):
            with contextlib.suppress(OSError):
                f.close()  # type: ignore[union-attr]
        try:
            self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.kill()
        self.stderr.close()
