"""`pvi-cosim bench` runs end to end and writes its JSON (no timing is asserted: the machine is shared)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from pvi_cosim.app.cli import main


def test_bench_quick_writes_json(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "bench.json"
    # past the blow at 1 s: before it a_p is all zeros and any two loops agree
    assert main(["bench", "--quick", "--stop", "1.1", "--json", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert set(doc) >= {"rows", "ratios"}
    names = [r["name"] for r in doc["rows"]]
    for prefix in ("a) ours, pythonfmu, [controller, plant]", "a) ours, pythonfmu, [plant, controller]",
                   "b) libcosim", "d) plain Python loop", "t) as a), typed path"):
        assert any(n.startswith(prefix) for n in names), (prefix, names)
    for row in doc["rows"]:
        assert set(row) == {"name", "us_per_step", "realtime_factor", "peak_rss_mb"}
        for key in ("us_per_step", "realtime_factor", "peak_rss_mb"):
            assert math.isfinite(row[key]) and row[key] > 0, (row["name"], key, row[key])
        # the realtime factor is the step (1 ms) over the time per step
        assert row["realtime_factor"] == pytest.approx(1e3 / row["us_per_step"], rel=1e-9)
    # native_vs_ecos_native only with the optional peers installed (pip install .[peers])
    assert set(doc["ratios"]) - {"native_vs_ecos_native"} == {"ours_vs_libcosim", "ours_vs_plain_loop",
                                                              "native_vs_ours", "typed_vs_kernel_pythonfmu",
                                                              "typed_vs_kernel_native"}
    has_native = any(n.startswith("e)") for n in names)
    if has_native:  # the native plant through both of its interfaces, side by side
        assert any(n.startswith("f) ") for n in names) and any(n.startswith("f') ") for n in names), names
        assert doc["notes"]["native_me_cost_vs_cs"] > 0
    for key, value in doc["ratios"].items():
        if key in ("native_vs_ours", "typed_vs_kernel_native") and not has_native:
            assert value is None
        else:
            assert math.isfinite(value) and value > 0, (key, value)
    # every result format was written and timed against the run, and the MF4 reader took one channel back
    assert set(doc["formats"]["formats"]) == {"csv", "mat", "mf4", "parquet"}
    assert all(f["write_s"] > 0 and f["size_mb"] > 0 for f in doc["formats"]["formats"].values())
    assert doc["formats"]["mf4_read_one_channel"]["peak_mb"] > 0
    # the plain loop computes what the master computes
    assert doc["notes"]["a_vs_d_max_rel_diff_a_p"] <= 1e-12
    # every row but ours was checked against our master in its coupling before it was timed
    checked = doc["notes"]["agreement"]
    assert {n[:2] for n in checked} >= {"b)", "d)"} and all(v <= 1e-9 for v in checked.values()), checked
    assert doc["notes"]["a_max_abs_a_p"] > 1.0  # the blow (peak 2.2 m/s2) is in the compared record
    # units out of process (#23): rows x and y, z with wine, and the bare round trip of the channel
    from pvi_cosim.toolchain import native, server

    wine = server.wine() is not None and native.cross_compiler() is not None
    for prefix in ("x) ours, pythonfmu, the plant in a server process",
                   "y) ours, native C FMUs, the plant in a server process", *(["z) "] if wine else [])):
        assert any(n.startswith(prefix) for n in names), (prefix, names)
    trips = doc["server_round_trip_us"]
    assert isinstance(trips["linux64"], float) and trips["linux64"] > 0
    assert isinstance(trips["win64"], float) if wine else isinstance(trips["win64"], str)
    text = capsys.readouterr().out
    assert "ratios" in text and "where a step of (a) goes" in text and "coupling of each row" in text


def test_bench_rejects_bad_stop(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["bench", "--stop", "-1"]) == 2
    assert "--stop" in capsys.readouterr().err
