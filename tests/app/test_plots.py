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


def test_response_figure_plots_the_recorded_payload_acceleration(tmp_path: Path,
                                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    saved: list[Figure] = []
    real = Figure.savefig

    def spy(self: Figure, fname, *args, **kwargs):  # noqa: ANN001, ANN002, ANN003, ANN202
        saved.append(self)  # fname may be a path or an open (atomic) file
        return real(self, fname, *args, **kwargs)

    monkeypatch.setattr(Figure, "savefig", spy)
    sc = Scenario.load(ROOT / "scenarios" / "hammer.yaml", ["experiment.stop=1.5"])
    run_scenario(sc, tmp_path, cases=["passive", "tdc"], progress=False, plots=True)
    (fig,) = [f for f in saved if f.axes and f.axes[0].get_title().endswith("payload acceleration")]
    whole, zoom = fig.axes
    for case in ("passive", "tdc"):
        d = read_csv(tmp_path / f"{case}.csv")
        line = next(ln for ln in whole.get_lines() if ln.get_label() == case)
        np.testing.assert_array_equal(line.get_xdata(), d["time"])
        np.testing.assert_array_equal(line.get_ydata(), d["plant.a_p"])
        # the zoom: time after the blow at 1 s, from 0.2 s before it
        zl = next(ln for ln in zoom.get_lines() if ln.get_label().startswith(f"{case}:"))
        sel = d["time"] >= 0.8
        np.testing.assert_allclose(zl.get_xdata(), d["time"][sel] - 1.0, atol=1e-12)
        np.testing.assert_array_equal(zl.get_ydata(), d["plant.a_p"][sel])
    labels = [ln.get_label() for ln in zoom.get_lines()]
    assert "passive: not settled" in labels and any(lb.startswith("tdc: 2% settling 0.10 s") for lb in labels)
    # The file is that figure: its pixel size is figsize x dpi and it is not blank.
    image = matplotlib.image.imread(tmp_path / "response.png")
    width, height = fig.get_size_inches() * 110
    assert image.shape[:2] == (round(height), round(width))
    assert np.std(image[..., :3]) > 0.05
