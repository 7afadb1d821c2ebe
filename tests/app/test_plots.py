"""The scenario figures show the recorded data: the plotted lines are the CSV columns, not just a PNG."""

from __future__ import annotations

from pathlib import Path

import matplotlib.image
import numpy as np
import pytest
from matplotlib.figure import Figure

from pvi_cosim.app.runner import run_scenario
from pvi_cosim.io.atomic import read_csv
from pvi_cosim.scenario.schema import Scenario

ROOT = Path(__file__).resolve().parents[2]


def _spy(monkeypatch: pytest.MonkeyPatch) -> list[Figure]:
    saved: list[Figure] = []
    real = Figure.savefig

    def spy(self: Figure, fname, *args, **kwargs):  # noqa: ANN001, ANN002, ANN003, ANN202
        saved.append(self)  # fname may be a path or an open (atomic) file
        return real(self, fname, *args, **kwargs)

    monkeypatch.setattr(Figure, "savefig", spy)
    return saved


def test_response_figure_plots_the_recorded_data(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    saved = _spy(monkeypatch)
    sc = Scenario.load(ROOT / "scenarios" / "hammer.yaml", ["experiment.stop=2.5"])
    run = run_scenario(sc, tmp_path, cases=["passive", "tdc"], progress=False, plots=True)
    (fig,) = [f for f in saved if f._suptitle is not None and "hammer blow" in f._suptitle.get_text()]
    (blow_a, tail_a), (blow_v, tail_v), (blow_x, tail_x) = np.reshape(fig.axes, (3, 2))
    assert "[m/s²]" in blow_a.get_ylabel() and "[V]" in blow_v.get_ylabel() and "[mm]" in blow_x.get_ylabel()
    bands = []
    for case in ("passive", "tdc"):
        d = read_csv(tmp_path / f"{case}.csv")
        t = d["time"] - 1.0  # the blow is at 1 s
        for ax, col, scale in ((blow_a, "plant.a_p", 1.0), (tail_a, "plant.a_p", 1.0),
                               (tail_v, "controller.V_valve", 1.0), (tail_x, "plant.x_p", 1e3)):
            line = next(ln for ln in ax.get_lines() if ln.get_label() == case)
            lo, hi = ax.get_xlim()
            sel = (t >= lo) & (t <= hi)
            np.testing.assert_allclose(line.get_xdata(), t[sel], atol=1e-12)
            np.testing.assert_array_equal(line.get_ydata(), d[col][sel] * scale)
        bands.append(0.02 * np.max(np.abs(d["plant.a_p"][t >= 0])))
    # The tail's y-scale is set by the 2 % band, not by the blow; the band is drawn.
    band = max(bands)
    assert tail_a.get_ylim() == pytest.approx((-6 * band, 6 * band))
    (span,) = [p for p in tail_a.patches]
    assert span.get_y() == pytest.approx(-band) and span.get_height() == pytest.approx(2 * band)
    # Settling instants: a marker on the tail at each case's metric, and the window shows all of them.
    ts = {c.name: c.metrics["settling_time_2pct_s"] for c in run.cases}
    assert ts["tdc"] is not None
    markers = sorted(float(ln.get_xdata()[0]) for ln in tail_a.get_lines() if ln.get_marker() == "v")
    assert markers == sorted(v for v in ts.values() if v is not None)
    assert tail_a.get_xlim()[1] >= max(v for v in ts.values() if v is not None)
    # The legend is the figure's, outside every panel, and names each settling time.
    texts = [t.get_text() for t in fig.legends[0].get_texts()]
    assert f"tdc: settles in {ts['tdc']:.3g} s" in texts and any(t.startswith("2 % band") for t in texts)
    assert not any(ax.get_legend() for ax in fig.axes)
    # The file is that figure: its pixel size is figsize x dpi and it is not blank.
    image = matplotlib.image.imread(tmp_path / "response.png")
    width, height = fig.get_size_inches() * 110
    assert image.shape[:2] == (round(height), round(width))
    assert np.std(image[..., :3]) > 0.05


def test_a_case_the_figures_do_not_know_gets_a_style_of_its_own() -> None:
    from pvi_cosim.app.plots import CASE_STYLE, case_styles

    styles = case_styles(["tdc", "mine", "yours", "passive"])
    assert styles["tdc"] == CASE_STYLE["tdc"] and styles["passive"] == CASE_STYLE["passive"]
    shipped = {(s["color"], s["ls"]) for s in CASE_STYLE.values()}
    own = [(styles[c]["color"], styles[c]["ls"]) for c in ("mine", "yours")]
    assert len(set(own)) == 2 and not set(own) & shipped
    assert not {s["color"] for s in CASE_STYLE.values()} & {c for c, _ in own}
