"""The FMU build cache: reused while the sources are unchanged, rebuilt when one changes."""

from __future__ import annotations

import shutil
import zipfile

from pvi_cosim.toolchain import build


def test_cache_reuses_and_rebuilds_on_source_change(tmp_path, monkeypatch):
    sources = tmp_path / "fmus"
    shutil.copytree(build.FMU_SOURCES, sources, ignore=shutil.ignore_patterns("__pycache__"))
    monkeypatch.setattr(build, "FMU_SOURCES", sources)
    out = tmp_path / "out"
    first = build.build_fmu("TdcController", out)
    stamp = (out / "TdcController.fmu.sha256").read_text()
    mtime = first.stat().st_mtime_ns
    again = build.build_fmu("TdcController", out)
    assert again == first and again.stat().st_mtime_ns == mtime  # cache hit: not rewritten
    law = sources / "tdc_controller" / "tdc_law.py"
    law.write_text(law.read_text() + "\n# changed\n")
    rebuilt = build.build_fmu("TdcController", out)
    assert (out / "TdcController.fmu.sha256").read_text() != stamp
    with zipfile.ZipFile(rebuilt) as z:
        assert "# changed" in z.read("resources/tdc_law.py").decode()
        assert "resources/sample_clock.py" in z.namelist()  # shared helpers are packed too
        md = z.read("modelDescription.xml").decode()
    assert 'unit="V/(m/s3)"' in md and "<UnitDefinitions>" in md
