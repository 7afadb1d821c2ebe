"""Issue #16, security classes: each test crafts its own hostile input (SSP archives naming files
outside themselves, zip bombs streamed from zeros, lying zip directories, symlinks and devices in
the output folder, path-like names) and checks the one mechanism that refuses it.
"""

from __future__ import annotations

import os
import shutil
import struct
import tempfile
import zipfile
from pathlib import Path

import numpy as np
import pytest
import yaml

from pvi_cosim.app.cli import main
from pvi_cosim.core import archive, limits
from pvi_cosim.toolchain.build import builtin_path

ROOT = Path(__file__).resolve().parents[2]
HAMMER = yaml.safe_load((ROOT / "scenarios" / "hammer.yaml").read_text())
SHORT = ["--set", "experiment.stop=0.05", "--set", "disturbances.blow.times=[0.01]"]


def one_error_line(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert "Traceback" not in err[0]
    return err[0]


def scenario_file(tmp_path: Path, **changes: object) -> Path:
    doc = yaml.safe_load(yaml.safe_dump(HAMMER))
    doc["experiment"]["stop"] = 0.05
    doc["disturbances"]["blow"]["times"] = [0.01]
    doc["cases"] = {"tdc": doc["cases"]["tdc"]}
    doc.update(changes)
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


@pytest.fixture(scope="module")
def exported_ssp(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("ssp") / "hammer.ssp"
    assert main(["export-ssp", "scenarios/hammer.yaml", "--case", "tdc", *SHORT, "-o", str(out)]) == 0
    return out


def rewrite_ssp(src: Path, dst: Path, edit_ssd=None, extra: dict[str, bytes] | None = None) -> Path:  # noqa: ANN001
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as zout:
        for info in zin.infolist():
            data = zin.read(info)
            if info.filename == "SystemStructure.ssd" and edit_ssd is not None:
                data = edit_ssd(data.decode()).encode()
            zout.writestr(info, data)
        for name, data in (extra or {}).items():
            zout.writestr(name, data)
    return dst


# -- 1. files named by an SSP resolve inside the archive ----------------------------------------


@pytest.mark.parametrize("kind", ["csv", "table"])
@pytest.mark.parametrize("where", ["absolute", "dotdot"])
def test_ssp_scenario_cannot_read_files_outside_the_archive(tmp_path, exported_ssp, capsys, where, kind):
    secret = tmp_path / ("secret.txt" if kind == "csv" else "secret.csv")
    secret.write_text("TOP-SECRET-LINE,1\n2,3\n")
    target = str(secret) if where == "absolute" else "../" * 12 + str(secret).lstrip("/")

    def add_csv(ssd: str) -> str:
        # The embedded scenario gains a csv disturbance naming a file outside the archive.
        spec = f"  rec: {{kind: {kind}, path: '{target}'}}\n"
        return ssd.replace("disturbances:\n", "disturbances:\n" + spec, 1)

    evil = rewrite_ssp(exported_ssp, tmp_path / "evil.ssp", add_csv)
    real_open = open
    opened: list[str] = []

    def spy(file, *a, **k):  # noqa: ANN001, ANN002, ANN003
        opened.append(str(file))
        return real_open(file, *a, **k)

    import builtins

    builtins.open = spy
    try:
        rc = main(["run", str(evil), "--out", str(tmp_path / "out"), "--quiet", "--no-plots"])
    finally:
        builtins.open = real_open
    assert rc == 2
    line = one_error_line(capsys)
    assert "disturbances.rec.path" in line and ("leaves the archive" in line or "not a path inside" in line)
    assert "TOP-SECRET" not in line
    assert str(secret) not in opened  # refused without opening it


def test_csv_errors_never_quote_the_file(tmp_path, capsys):
    rec = tmp_path / "rec.csv"
    rec.write_text("t,a\n" + "".join(f"{i * 0.01},{i}\n" for i in range(10)) + "0.2,SECRET-VALUE\n")
    path = scenario_file(tmp_path, disturbances={"rec": {"kind": "csv", "path": str(rec)}})
    assert main(["run", str(path), "--out", str(tmp_path / "o"), "--quiet", "--no-plots"]) == 2
    line = one_error_line(capsys)
    assert "SECRET" not in line and "data row 11, column 1: not a number" in line


# -- 2. archive caps: checked from the directory, enforced while writing -------------------------


def bomb(src: Path, dst: Path, size: int, name: str = "resources/zeros.bin") -> Path:
    """`src` plus a member of `size` zero bytes, streamed (the test never holds it in memory)."""
    shutil.copyfile(src, dst)
    with zipfile.ZipFile(dst, "a", zipfile.ZIP_DEFLATED) as zf, zf.open(name, "w", force_zip64=True) as out:
        block = bytes(1 << 20)
        for _ in range(size >> 20):
            out.write(block)
    return dst


def test_fmu_bomb_is_refused_from_its_directory(tmp_path, capsys, monkeypatch):
    # A 64 MiB bomb against a cap lowered to 32 MiB: the same code path as 3 GiB against 1 GiB.
    monkeypatch.setattr(archive, "MAX_UNPACKED_BYTES", 32 << 20)
    fmu = bomb(builtin_path("PviPlant"), tmp_path / "Bomb.fmu", 64 << 20)
    assert fmu.stat().st_size < 2 << 20
    path = scenario_file(tmp_path)
    doc = yaml.safe_load(path.read_text())
    doc["components"]["plant"]["fmu"] = str(fmu)
    path.write_text(yaml.safe_dump(doc))
    private = tmp_path / "tmp"
    private.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(private))
    assert main(["run", str(path), "--out", str(tmp_path / "out"), "--quiet", "--no-plots"]) == 2
    line = one_error_line(capsys)
    assert "components.plant.fmu" in line and "unpacks to" in line
    assert list(private.iterdir()) == []


def _lie_about_size(path: Path, member: str, declared: int) -> None:
    """Rewrite the sizes of `member` in both its local header and the central directory."""
    data = bytearray(path.read_bytes())
    name = member.encode()
    for sig, size_at in ((b"PK\x03\x04", 22), (b"PK\x01\x02", 24)):
        i = data.find(sig)
        while i >= 0:
            n = struct.unpack_from("<H", data, i + (26 if sig == b"PK\x03\x04" else 28))[0]
            start = i + (30 if sig == b"PK\x03\x04" else 46)
            if data[start:start + n] == name:
                struct.pack_into("<I", data, i + size_at, declared)
            i = data.find(sig, i + 4)
    path.write_bytes(bytes(data))


def test_member_lying_about_its_size_is_refused_and_leaves_nothing(tmp_path):
    src = tmp_path / "a.zip"
    with zipfile.ZipFile(src, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("ok.txt", b"fine")
        zf.writestr("liar.bin", bytes(1 << 20))
    _lie_about_size(src, "liar.bin", 100)
    dest = tmp_path / "x"
    dest.mkdir()
    with pytest.raises(archive.BadInput, match="liar.bin"):
        archive.extract(src, dest)
    assert list(dest.iterdir()) == []


def test_too_many_members_and_bad_names(tmp_path, monkeypatch):
    monkeypatch.setattr(archive, "MAX_ARCHIVE_MEMBERS", 5)
    many = tmp_path / "many.zip"
    with zipfile.ZipFile(many, "w") as zf:
        for i in range(6):
            zf.writestr(f"f{i}", b"")
    with pytest.raises(archive.BadInput, match="6 members"):
        with archive.open_archive(many):
            pass
    for bad in ("/etc/x", "../x", "a/../../x", "C:/x", "a\\b"):
        z = tmp_path / "bad.zip"
        with zipfile.ZipFile(z, "w") as zf:
            zf.writestr(zipfile.ZipInfo(bad), b"x")
        with pytest.raises(archive.BadInput, match="refused"):
            with archive.open_archive(z):
                pass


def test_ssp_bomb_counts_fmus_inside(tmp_path, exported_ssp, capsys, monkeypatch):
    monkeypatch.setattr(archive, "MAX_UNPACKED_BYTES", 16 << 20)
    evil = tmp_path / "evil.ssp"
    bomb(exported_ssp, evil, 32 << 20, "resources/zeros.bin")
    assert main(["run", str(evil), "--out", str(tmp_path / "o"), "--quiet", "--no-plots"]) == 2
    assert "unpacks to" in one_error_line(capsys)


# -- 3. XML size caps before reading ---------------------------------------------------------


def test_huge_ssd_is_refused_before_it_is_read(tmp_path, exported_ssp, capsys, monkeypatch):
    monkeypatch.setattr(archive, "MAX_XML_BYTES", 1 << 20)
    evil = rewrite_ssp(exported_ssp, tmp_path / "big.ssp", lambda ssd: ssd + "<!--" + "x" * (2 << 20) + "-->")
    assert main(["run", str(evil), "--out", str(tmp_path / "o"), "--quiet", "--no-plots"]) == 2
    line = one_error_line(capsys)
    assert "SystemStructure.ssd is" in line and "more than the 1048576" in line


def test_huge_model_description_is_refused(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(archive, "MAX_XML_BYTES", 1 << 20)
    fmu = tmp_path / "Big.fmu"
    with zipfile.ZipFile(builtin_path("PviPlant")) as zin, zipfile.ZipFile(fmu, "w", zipfile.ZIP_DEFLATED) as zout:
        for info in zin.infolist():
            data = zin.read(info)
            if info.filename == "modelDescription.xml":
                data += b"<!--" + b" " * (2 << 20) + b"-->"
            zout.writestr(info, data)
    path = scenario_file(tmp_path)
    doc = yaml.safe_load(path.read_text())
    doc["components"]["plant"]["fmu"] = str(fmu)
    path.write_text(yaml.safe_dump(doc))
    assert main(["run", str(path), "--out", str(tmp_path / "o"), "--quiet", "--no-plots"]) == 2
    assert "modelDescription.xml is" in one_error_line(capsys)


# -- 4. the recorder's memory is estimated before the run --------------------------------------


def test_record_that_does_not_fit_is_refused_before_the_run(tmp_path, capsys):
    import time

    t0 = time.perf_counter()
    rc = main(["run", "scenarios/hammer.yaml", "--case", "tdc", "--out", str(tmp_path / "o"), "--quiet",
               "--set", "experiment.stop=50", "--set", "experiment.step=1e-6", "--set", "record.interval=1e-6"])
    assert rc == 2
    line = one_error_line(capsys)
    assert "record:" in line and "GiB" in line and "coarser record.interval" in line
    assert time.perf_counter() - t0 < 10
    assert not (tmp_path / "o").exists()


def test_memory_estimate_matches_the_record():
    # 1000 steps, every step, 3 columns + time: 1001 rows x 4 doubles, twice (record + CSV stack).
    assert limits.run_bytes(1000, 1, 3, False) == 2 * 1001 * 4 * 8


# -- 5, 6. one atomic writer: links and FIFOs refused, never replaced or followed; devices written through


def test_symlinks_in_out_are_refused_not_replaced_nor_written_through(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    victims = {}
    for name in ("tdc.csv", "metrics.json"):
        victim = tmp_path / f"victim-{name}"
        victim.write_text("precious")
        (out / name).symlink_to(victim)
        victims[name] = victim
    assert main(["run", str(scenario_file(tmp_path)), "--out", str(out), "--quiet"]) == 2
    assert "tdc.csv: exists and is a symbolic link" in one_error_line(capsys)  # before the run
    for name, victim in victims.items():
        assert victim.read_text() == "precious", name
        assert (out / name).is_symlink()
    assert not list(out.glob(".*partial"))


@pytest.mark.parametrize("command", ["export-ssp", "export-fmu"])
@pytest.mark.parametrize("kind", ["fifo", "folder", "link"])
def test_output_that_is_not_a_regular_file_is_refused(tmp_path, capsys, command, kind):
    target = tmp_path / "target"
    if kind == "fifo":
        os.mkfifo(target)
    elif kind == "folder":
        target.mkdir()
    else:
        target.symlink_to(tmp_path / "elsewhere")
    rc = main([command, "scenarios/hammer.yaml", "--case", "tdc", "-o", str(target)])
    assert rc == 2
    line = one_error_line(capsys)
    assert str(target) in line and "exists and is" in line
    assert target.is_fifo() if kind == "fifo" else True
    assert target.is_symlink() and not (tmp_path / "elsewhere").exists() if kind == "link" else True


@pytest.mark.parametrize("command", ["export-ssp", "export-fmu"])
def test_output_to_a_character_device_is_written_through(capsys, command):
    assert main([command, "scenarios/hammer.yaml", "--case", "tdc", "-o", "/dev/null"]) == 0
    assert Path("/dev/null").is_char_device()  # written to, not replaced by a file


def test_fifo_in_out_is_refused_before_the_run(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    os.mkfifo(out / "tdc.csv")
    assert main(["run", str(scenario_file(tmp_path)), "--out", str(out), "--quiet"]) == 2
    assert "tdc.csv: exists and is a FIFO" in one_error_line(capsys)


# -- 7. dask on loopback, dashboard off -----------------------------------------------------------


def test_local_cluster_binds_loopback_without_dashboard():
    import urllib.error
    import urllib.request

    from pvi_cosim.app.sweep import dask_client

    with dask_client(None, 1) as client:
        info = client.scheduler_info()
        # TLS since issue #25 (tests/app/test_sweep_cluster.py: a client without the certificate is refused)
        assert client.scheduler.address.startswith("tls://127.0.0.1:")
        assert all(w.startswith("tls://127.0.0.1:") for w in info["workers"])
        # The scheduler's HTTP server (health, metrics) always runs: on loopback, without the dashboard.
        http = client.cluster.scheduler.http_server
        assert {s.getsockname()[0] for s in http._sockets.values()} == {"127.0.0.1"}
        port = info["services"]["dashboard"]
        with pytest.raises(urllib.error.HTTPError) as exc:
            urllib.request.urlopen(f"http://127.0.0.1:{port}/status", timeout=10)
        assert exc.value.code == 404


# -- 8. names that become path components -------------------------------------------------------


@pytest.mark.parametrize("name", ["..", ".", "a/b", "../x", ".hidden", "a\nb", "a\\b", "x" * 200])
def test_path_like_names_are_refused(tmp_path, capsys, monkeypatch, name):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "metrics.json").write_text("keep")
    assert main(["run", str(scenario_file(tmp_path, name=name)), "--quiet", "--no-plots"]) == 2
    assert "name:" in one_error_line(capsys)
    assert (tmp_path / "metrics.json").read_text() == "keep"


def test_ssp_system_name_dotdot_falls_back(tmp_path, exported_ssp, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    evil = rewrite_ssp(exported_ssp, tmp_path / "n.ssp",
                       lambda ssd: ssd.replace(">name: hammer\n", ">name: ..\n", 1))
    assert main(["run", str(evil), "--quiet", "--no-plots"]) == 2
    assert "name:" in one_error_line(capsys)


def test_name_rule():
    assert limits.name_problem("hammer_native-2.v1") is None
    for bad in ("", ".", "..", "-", "a/b", "a\x00", "a b", "é"):
        assert limits.name_problem(bad) is not None or bad == "-"
    assert np.all([limits.name_problem(n) is None for n in ("a", "A1", "_x", "x.y")])
