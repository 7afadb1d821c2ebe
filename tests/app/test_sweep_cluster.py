"""Sweeps on a cluster: real `dask scheduler` / `dask worker` processes on loopback (a worker SIGKILLed
mid-sweep, the scheduler going away, resuming), the TLS-secured local cluster, `--scheduler` checks,
and a hanging point under experiment.step_timeout."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections import Counter
from pathlib import Path

import pytest
import yaml

from pvi_cosim.app.cli import main
from pvi_cosim.app.sweep import dask_client, read_table, run_sweep
from pvi_cosim.app.sweep_table import PointStore
from pvi_cosim.app.sweepfile import Sweep

ROOT = Path(__file__).resolve().parents[2]
HAMMER = ROOT / "scenarios" / "hammer.yaml"
BIN = Path(sys.executable).parent


def write_sweep(tmp_path: Path, n: int, stop: float) -> Path:
    # Runs of `stop` s take about 25 us per simulated ms here: long enough to kill a worker in one.
    doc = {"name": "c", "scenario": str(HAMMER), "case": "tdc",
           "set": {"experiment.stop": stop, "disturbances.blow.times": [0.05]},
           "grid": {"controller.Mbar_p": [round(0.08 + 0.01 * i, 3) for i in range(n)]}}
    path = tmp_path / "sweep.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


class Cluster:
    """`dask scheduler` and `dask worker --nworkers 2` as a lab would start them, on 127.0.0.1."""

    def __init__(self, folder: Path, tls: dict[str, str] | None = None) -> None:
        self.file = folder / f"scheduler-{time.monotonic_ns()}.json"
        quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL}
        secure = [] if tls is None else ["--protocol", "tls", "--tls-ca-file", tls["ca"], "--tls-cert", tls["cert"],
                                         "--tls-key", tls["key"]]
        self.scheduler = subprocess.Popen([str(BIN / "dask"), "scheduler", "--host", "127.0.0.1", "--port", "0",
                                           "--no-dashboard", "--scheduler-file", str(self.file), *secure], **quiet)
        deadline = time.monotonic() + 60
        while not self.file.is_file() and time.monotonic() < deadline:
            time.sleep(0.1)
        self.address = json.loads(self.file.read_text())["address"]
        self.workers = subprocess.Popen([str(BIN / "dask"), "worker", self.address, "--nworkers", "2",
                                         "--nthreads", "1", "--host", "127.0.0.1", "--no-dashboard", *secure[2:]],
                                        **quiet)
        from distributed import Client
        from distributed.security import Security

        security = None if tls is None else Security(tls_ca_file=tls["ca"], tls_client_cert=tls["cert"],
                                                     tls_client_key=tls["key"], require_encryption=True)
        self.client = Client(self.address, timeout="30s", set_as_default=False, security=security)
        self.client.wait_for_workers(2, timeout=60)

    def kill_scheduler(self) -> None:
        self.scheduler.send_signal(signal.SIGKILL)
        self.scheduler.wait(10)

    def close(self) -> None:
        for proc in (self.workers, self.scheduler):
            if proc.poll() is None:
                proc.terminate()
        try:
            self.client.close(timeout=5)
        except Exception:  # noqa: BLE001 - the scheduler may be gone already
            pass
        for proc in (self.workers, self.scheduler):
            try:
                proc.wait(20)
            except subprocess.TimeoutExpired:
                proc.kill()


@pytest.fixture
def cluster(tmp_path):
    c = Cluster(tmp_path)
    yield c
    c.close()


def wait_for(cond, timeout: float = 120.0) -> None:
    deadline = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > deadline:
            raise AssertionError("timed out waiting")
        time.sleep(0.05)


def test_sweep_on_a_scheduler_survives_a_killed_worker(tmp_path, cluster, monkeypatch):
    sweep = Sweep.load(write_sweep(tmp_path, 8, 15.0))
    out = tmp_path / "out"
    writes: Counter[str] = Counter()
    original = PointStore.write

    def counting(self, doc):  # noqa: ANN001, ANN202
        writes[doc["key"]] += 1
        return original(self, doc)

    monkeypatch.setattr(PointStore, "write", counting)
    box: dict = {}
    thread = threading.Thread(target=lambda: box.update(run=run_sweep(sweep, out, scheduler=cluster.address,
                                                                      progress=False, plots=False)))
    thread.start()
    wait_for(lambda: sum(writes.values()) >= 1)
    # SIGKILL a worker while it runs a point: dask re-runs that point on a worker that is alive.
    busy = {w: keys for w, keys in cluster.client.processing().items() if keys}
    pids = cluster.client.run(os.getpid)
    victim = next(iter(busy))
    killed_key = busy[victim][0]
    os.kill(pids[victim], signal.SIGKILL)
    thread.join(300)
    run = box["run"]
    rows = read_table(out / "sweep.parquet")
    assert [r["status"] for r in rows] == ["ok"] * 8, [r["reason"] for r in rows]
    assert sorted(writes.values()) == [1] * 8  # every point stored once
    assert len(list((out / "points").glob("*.json"))) == 8
    retried = {r["key"]: r["retries"] for r in rows}
    assert retried[killed_key.removeprefix("pvi-point-")] == 1
    # dask gives a one-thread worker up to two points at a time (worker-saturation 1.1): each point
    # that was on the dead worker, running or queued, ran again
    assert 1 <= sum(retried.values()) == run.retried <= len(busy[victim])


def test_scheduler_going_away_ends_the_sweep_in_one_line_and_a_rerun_resumes(tmp_path, cluster):
    path = write_sweep(tmp_path, 10, 10.0)
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "pvi_cosim", "sweep", str(path), "--out", str(out), "--quiet", "--no-plots",
           "--scheduler", cluster.address]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    wait_for(lambda: len(list((out / "points").glob("*.json"))) >= 2 if (out / "points").is_dir() else False)
    cluster.kill_scheduler()
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 1, stderr
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in stderr, stderr
    assert "the scheduler went away" in lines[0] and "the same command runs the rest" in lines[0]
    kept = {p.stem for p in (out / "points").glob("*.json")}
    assert 2 <= len(kept) < 10
    rows = read_table(out / "sweep.parquet")
    assert sum(r["status"] == "ok" for r in rows) == len(kept)
    assert sum(r["status"] == "pending" for r in rows) == 10 - len(kept)
    # a new cluster; the same command runs only the points not stored
    cluster.close()
    again = Cluster(tmp_path)
    try:
        p = subprocess.run([*cmd[:-1], again.address], capture_output=True, text=True, timeout=300)
    finally:
        again.close()
    assert p.returncode == 0, p.stderr
    assert f"({10 - len(kept)} run now, {len(kept)} already done): ok 10" in p.stdout


def test_sweep_on_a_tls_scheduler_with_certificate_flags(tmp_path):
    from distributed.security import Security

    # One self-signed certificate as the cluster's CA and everyone's certificate, as dask's own
    # Security.temporary() does; the key file is the user's alone.
    sec = Security.temporary()
    files = {"ca": tmp_path / "ca.pem", "cert": tmp_path / "cert.pem", "key": tmp_path / "key.pem"}
    for name, text in (("ca", sec.tls_ca_file), ("cert", sec.tls_client_cert), ("key", sec.tls_client_key)):
        files[name].touch(mode=0o600)
        files[name].write_text(text)
    tls = {k: str(v) for k, v in files.items()}
    cluster = Cluster(tmp_path, tls)
    try:
        assert cluster.address.startswith("tls://")
        args = ["sweep", str(write_sweep(tmp_path, 2, 0.3)), "--out", str(tmp_path / "o"), "--quiet", "--no-plots",
                "--scheduler", cluster.address]
        p = _cli([*args, "--tls-ca-file", tls["ca"], "--tls-cert", tls["cert"], "--tls-key", tls["key"]])
        assert p.returncode == 0, p.stderr
        assert "2 points (2 run now, 0 already done): ok 2" in p.stdout
        # without the flags: one line naming them
        p = _cli([*args, "--out", str(tmp_path / "o2")])
        assert p.returncode == 2 and "--tls-ca-file" in p.stderr and p.stderr.count("\n") == 1, p.stderr
    finally:
        cluster.close()


# -- the local cluster is secured with TLS ---------------------------------------------------------


def test_local_cluster_refuses_a_client_without_its_certificates():
    from distributed import Client
    from distributed.security import Security

    with dask_client(None, 1) as client:
        address = client.scheduler.address
        assert address.startswith("tls://127.0.0.1:")
        assert client.submit(sum, [1, 2], key="ours").result(timeout=60) == 3
        # the certificate and key live in memory (PEM text), not in files someone else could read
        sec = client.security
        assert "BEGIN CERTIFICATE" in sec.tls_ca_file and "PRIVATE KEY" in sec.tls_client_key
        for kwargs in ({"address": address}, {"address": address.replace("tls://", "tcp://")},
                       {"address": address, "security": Security.temporary()}):  # a certificate of its own
            with pytest.raises((OSError, TimeoutError, TypeError)):  # TypeError: tls:// with no certificate
                Client(**kwargs, timeout="3s", set_as_default=False)


# -- --scheduler addresses and peers that are not a dask scheduler ----------------------------------


def _cli(args: list[str], timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "pvi_cosim", *args], capture_output=True, text=True,
                          timeout=timeout, cwd=ROOT)


@pytest.mark.parametrize("address, expected", [
    ("ws://127.0.0.1:8786", "the ws:// protocol is not supported"),
    ("inproc://127.0.0.1/1/1", "the inproc:// protocol is not supported"),
    ("ucx://127.0.0.1:8786", "the ucx:// protocol is not supported"),
    ("file:///tmp/scheduler", "the file:// protocol is not supported"),
    ("localhost", "not HOST:PORT"),
    ("tcp://127.0.0.1:99999", "not HOST:PORT"),
    ("tls://127.0.0.1:8786", "a tls:// scheduler needs the cluster's CA and a client certificate"),
])
def test_scheduler_address_is_checked_in_one_line(tmp_path, capsys, address, expected):
    rc = main(["sweep", str(write_sweep(tmp_path, 1, 0.2)), "--out", str(tmp_path / "o"), "--quiet",
               "--scheduler", address])
    err = capsys.readouterr().err
    assert rc == 2, err
    assert err.count("\n") == 1 and f"--scheduler {address}" in err and expected in err, err


def test_a_peer_speaking_garbage_is_refused_in_one_line(tmp_path):
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen()

    def serve() -> None:
        while True:
            try:
                conn, _ = server.accept()
            except OSError:
                return
            conn.sendall(b"HTTP/1.1 400 Bad Request\r\n\r\n" + os.urandom(64))
            conn.close()

    threading.Thread(target=serve, daemon=True).start()
    try:
        p = _cli(["sweep", str(write_sweep(tmp_path, 1, 0.2)), "--out", str(tmp_path / "o"), "--quiet",
                  "--scheduler", f"127.0.0.1:{server.getsockname()[1]}", "--connect-timeout", "5"])
    finally:
        server.close()
    assert p.returncode == 2, p.stderr
    assert p.stderr.count("\n") == 1 and "Traceback" not in p.stderr and "__del__" not in p.stderr, p.stderr
    assert "--scheduler tcp://127.0.0.1:" in p.stderr


# -- experiment.step_timeout in a sweep ------------------------------------------------------------


def test_a_hanging_point_is_recorded_and_does_not_hang_the_sweep(tmp_path, test_fmus):
    doc = {"name": "faulty",
           "components": {"bad": {"fmu": str(test_fmus["Faulty"]), "parameters": {"mode": 0, "fault_at": 0.02}},
                          "plant": {"fmu": str(test_fmus["Accumulator"]), "parameters": {"x0": 1.0}}},
           "connections": [{"from": "plant.x", "to": "bad.u"}],
           "experiment": {"stop": 0.05, "step": 0.01, "order": ["bad", "plant"], "step_timeout": 1.0},
           "record": {"variables": ["bad.y", "plant.x"]}}
    (tmp_path / "faulty.yaml").write_text(yaml.safe_dump(doc))
    sweep = {"name": "hang", "scenario": "faulty.yaml", "case": "default", "grid": {"bad.mode": [0, 4, 0]}}
    (tmp_path / "sweep.yaml").write_text(yaml.safe_dump(sweep))
    t0 = time.monotonic()
    run = run_sweep(Sweep.load(tmp_path / "sweep.yaml"), tmp_path / "out", workers=2, progress=False, plots=False)
    assert time.monotonic() - t0 < 90
    rows = read_table(tmp_path / "out" / "sweep.parquet")
    assert [r["status"] for r in rows] == ["ok", "failed", "ok"]
    assert "did not return within the step timeout of 1 s" in rows[1]["reason"]
    assert rows[1]["retries"] == 1 and run.retried == 1  # the watchdog ended its worker; the re-run reads the outcome
    assert not list((tmp_path / "out" / "points").glob("*.timeout"))
