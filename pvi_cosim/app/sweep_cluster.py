"""The dask cluster a sweep runs on: a TLS-secured LocalCluster, or a checked connection to a scheduler.

**Local cluster.** dask's scheduler and workers run pickled tasks from whoever connects to them, and
binding to 127.0.0.1 only keeps other machines out, not other users of this one. So the local
cluster speaks TLS with mutual authentication: `distributed.security.Security.temporary()` makes a
fresh self-signed key and certificate in memory for every sweep, and only processes that hold them
(this client and the workers it starts) can connect. dask writes the PEM text to a file only while
it builds an SSL context, inside a `tempfile.TemporaryDirectory` (mode 0700, removed at once).

**Existing scheduler.** `--scheduler` is checked before dask sees it: `tcp://HOST:PORT`,
`tls://HOST:PORT` (with certificates: `--tls-ca-file/--tls-cert/--tls-key`, or dask's
`distributed.comm.tls.*` configuration), or a bare `HOST:PORT` (read as tcp://). Any other scheme
(ws, inproc, ucx, file, ...) or a host without a port is refused in one line. Then a probe asks the
address for dask's `identity` handshake on a thread that is given up on after `connect_timeout`: a
peer that never answers, or answers with something else than a dask scheduler, is refused in one
line before any `Client` exists (a Client that fails half-way prints a traceback from `__del__`).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import os
import re
import signal
import threading
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

from pvi_cosim.core.errors import BadInput

#: Schemes a sweep connects to; dask's others need a transport we do not install (ucx), exist only
#: inside one process (inproc) or are not offered by `dask scheduler` without extra set-up (ws).
SCHEMES = ("tcp", "tls")

_HOST_PORT = re.compile(r"(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_.-]+):([0-9]{1,5})")


@dataclass(frozen=True)
class TlsFiles:
    """The client's TLS material for a `tls://` scheduler (paths; None: from dask's configuration)."""

    ca_file: str | None = None
    cert: str | None = None
    key: str | None = None


def scheduler_address(text: str) -> str:
    """`text` as a dask address `scheme://host:port`, or BadInput naming what to write instead."""
    where = f"--scheduler {text}"
    scheme, sep, rest = text.strip().partition("://")
    if not sep:
        scheme, rest = "tcp", text.strip()
    scheme = scheme.lower()
    if scheme not in SCHEMES:
        raise BadInput(f"{where}: the {scheme}:// protocol is not supported; give tcp://HOST:PORT or "
                       "tls://HOST:PORT (with --tls-ca-file, --tls-cert, --tls-key; docs/sweeps.md)")
    match = _HOST_PORT.fullmatch(rest.rstrip("/"))
    if match is None or not 0 < int(match.group(2)) < 65536:
        raise BadInput(f"{where}: not HOST:PORT; give the scheduler's address as {scheme}://HOST:PORT "
                       "(`dask scheduler` listens on port 8786 unless told otherwise)")
    return f"{scheme}://{match.group(1)}:{int(match.group(2))}"


def client_security(address: str, tls: TlsFiles | None) -> Any:
    """The `distributed.security.Security` to reach `address` with, or None for plain tcp."""
    from distributed.security import Security

    given = tls if tls is not None and any((tls.ca_file, tls.cert, tls.key)) else None
    if not address.startswith("tls://"):
        if given is not None:
            raise BadInput(f"--tls-ca-file/--tls-cert/--tls-key: only for a tls:// scheduler, not {address}")
        return None
    if given is None:
        sec = Security()  # dask's configuration: distributed.comm.tls.ca-file, .client.cert, .client.key
        if not (sec.tls_ca_file and sec.tls_client_cert):
            raise BadInput(f"--scheduler {address}: a tls:// scheduler needs the cluster's CA and a client "
                           "certificate: --tls-ca-file CA.pem --tls-cert CERT.pem [--tls-key KEY.pem] "
                           "(or dask's distributed.comm.tls configuration; docs/sweeps.md)")
        return sec
    for flag, path in (("--tls-ca-file", given.ca_file), ("--tls-cert", given.cert), ("--tls-key", given.key)):
        if path is not None and not os.path.isfile(path):
            raise BadInput(f"{flag}: {path}: no such file")
    if not (given.ca_file and given.cert):
        raise BadInput("--tls-ca-file and --tls-cert: both are needed for a tls:// scheduler")
    return Security(tls_ca_file=given.ca_file, tls_client_cert=given.cert, tls_client_key=given.key,
                    require_encryption=True)


def probe(address: str, security: Any, timeout: float) -> None:
    """Ask `address` for dask's identity within `timeout` seconds; BadInput unless a scheduler answers."""
    box: dict[str, Any] = {}

    async def ask() -> Any:
        from distributed.comm import connect

        kwargs = security.get_connection_args("client") if security is not None else {}
        comm = await connect(address, timeout=timeout, **kwargs)
        try:
            await comm.write({"op": "identity", "reply": True})
            return await comm.read()
        finally:
            comm.abort()

    def run() -> None:
        try:
            box["reply"] = asyncio.run(asyncio.wait_for(ask(), timeout))
        except BaseException as exc:  # noqa: BLE001 - handed to the calling thread
            box["error"] = exc

    # A daemon thread: a peer that accepts and never answers must not keep the process from exiting.
    thread = threading.Thread(target=run, name="pvi-probe", daemon=True)
    thread.start()
    thread.join(timeout + 1.0)
    where = f"--scheduler {address}"
    if "reply" not in box and ("error" not in box or isinstance(box["error"], TimeoutError)):
        raise BadInput(f"{where}: no answer from a dask scheduler within {timeout:g} s (--connect-timeout); "
                       "check the address and that the scheduler is running")
    if "error" in box:
        exc = box["error"]
        text = " ".join(str(exc).split()) or type(exc).__name__
        raise BadInput(f"{where}: cannot connect ({text[:300]})")
    reply = box["reply"]
    if not (isinstance(reply, dict) and reply.get("type") == "Scheduler"):
        raise BadInput(f"{where}: the peer there is not a dask scheduler (it did not answer dask's identity "
                       "request); check the address and port")


def connect(text: str, timeout: float, tls: TlsFiles | None = None) -> Any:
    """A Client of the scheduler at `text` (checked, probed), or BadInput in one line."""
    from distributed import Client

    if not (math.isfinite(timeout) and 0 < timeout <= 3600):
        raise BadInput(f"--connect-timeout: {timeout:g} is not a number of seconds in (0, 3600]")
    address = scheduler_address(text)
    security = client_security(address, tls)
    probe(address, security, timeout)
    try:
        return Client(address, timeout=f"{timeout}s", set_as_default=False, security=security)
    except (OSError, ValueError, TimeoutError) as exc:  # the scheduler went away since the probe
        raise BadInput(f"--scheduler {address}: cannot connect ({' '.join(str(exc).split())[:300]})") from None


@contextlib.contextmanager
def dask_client(scheduler: str | None = None, workers: int | None = None, *, connect_timeout: float = 30.0,
                dashboard: bool = False, tls: TlsFiles | None = None) -> Iterator[Any]:
    """A dask Client: on the cluster at `scheduler`, else on a TLS-secured LocalCluster of `workers`
    processes (default: one per core) with one thread each. pythonfmu FMUs embed Python in the host
    process, so every worker process gets its own FMU instances; threads would share one interpreter."""
    if scheduler is not None:
        if workers is not None:
            raise BadInput("--workers: sizes the local cluster; an existing cluster (--scheduler) has its own")
        client = connect(scheduler, connect_timeout, tls)
        try:
            yield client
        finally:
            _close(client)
        return
    if tls is not None and any((tls.ca_file, tls.cert, tls.key)):
        raise BadInput("--tls-ca-file/--tls-cert/--tls-key: only with --scheduler tls://...; the local "
                       "cluster makes its own certificates")
    with local_cluster(workers, dashboard) as cluster:
        from distributed import Client

        with Client(cluster, set_as_default=False) as client:
            yield client


@contextlib.contextmanager
def local_cluster(workers: int | None, dashboard: bool) -> Iterator[Any]:
    """A LocalCluster on 127.0.0.1 speaking TLS with a fresh in-memory certificate."""
    from distributed import LocalCluster
    from distributed.security import Security

    n = workers if workers is not None else (os.cpu_count() or 1)
    if n < 1:
        raise BadInput(f"--workers: must be at least 1, got {n}")
    security = Security.temporary()
    # Worker processes inherit an ignored SIGINT: Ctrl-C in a terminal reaches the whole process
    # group, and only the client should handle it (stop, keep what finished, close the cluster)
    # instead of every worker dying with a traceback.
    main = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN) if main else None
    try:
        # dashboard_address=None does not turn the dashboard off (dask/distributed#8136): the
        # scheduler's HTTP server always starts, so it gets a free loopback port and, unless asked
        # for, no dashboard pages (only dask's health endpoint answers there).
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                               protocol="tls://", security=security, dashboard_address="127.0.0.1:0",
                               scheduler_kwargs={"dashboard": bool(dashboard)}, silence_logs=logging.ERROR)
    finally:
        if main:
            signal.signal(signal.SIGINT, previous)
    with cluster:
        yield cluster


def silence_dask() -> None:
    """Mute dask's loggers for the rest of the process: once the sweep has said in one line that the
    scheduler went away, dask's reconnect attempts and their tracebacks on close are noise."""
    names = [n for n in logging.root.manager.loggerDict if n == "distributed" or n.startswith("distributed.")]
    for name in ["distributed", *names]:
        logging.getLogger(name).setLevel(logging.CRITICAL + 1)


def _close(client: Any) -> None:
    if client.status != "running":
        silence_dask()
    try:
        client.close(timeout=5)
    except Exception:  # noqa: BLE001 - closing a client of a dead scheduler; nothing left to save
        pass
