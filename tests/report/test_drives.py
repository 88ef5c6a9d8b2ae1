"""The drive picture: shaded relief with a colour bar of heights in metres and a scale bar."""

from pathlib import Path

import numpy as np
import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from mlnav.grid import Grid
from mlnav.report.drives import drive_figure, plot_drive
from mlnav.report.pictures import NO_DATA_RGB, shaded_relief
from mlnav.sim.drive import drive_from_config
from tests.sim.test_drive import SMALL

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def small_drive():
    """A 10 m baseline drive on a 24 m benign terrain (tests/sim/test_drive.py's SMALL)."""
    overrides = ["experiment=baseline", "seed=2", *SMALL]
    with initialize_config_dir(str(ROOT / "conf"), version_base="1.3"):
        cfg = compose("drive", overrides=overrides)
    trial, planner, truth, _ = drive_from_config(OmegaConf.to_container(cfg, resolve=True))
    return trial, planner, truth


def test_the_drive_figure_has_a_height_colour_bar_in_metres_and_scale_bars(small_drive):
    import matplotlib.pyplot as plt
    from mpl_toolkits.axes_grid1.anchored_artists import AnchoredSizeBar

    trial, planner, truth = small_drive
    # A flat patch of a Mars DEM (a few cm of relief about -4450 m), where matplotlib would
    # label the ticks "+4.45e3"-offset: the colour bar reads the heights as they are.
    mars = Grid(0.02 * truth.height - 4450.0, truth.resolution, truth.origin)
    fig = drive_figure(trial, planner, mars, "test drive")
    try:
        panels = [a for a in fig.axes if a.get_ylabel() == "y north (m)"]
        bars = [a for a in fig.axes if a.get_ylabel() == "height (m)"]
        assert len(panels) == 2 and len(bars) == 1
        lo, hi = sorted(bars[0].get_ylim())
        assert lo == pytest.approx(float(mars.height.min()), abs=1e-4)
        assert hi == pytest.approx(float(mars.height.max()), abs=1e-4)
        fig.canvas.draw()
        labels = [t.get_text().replace("\N{MINUS SIGN}", "-") for t in bars[0].get_yticklabels()]
        assert labels and all(lo - 0.1 <= float(t) <= hi + 0.1 for t in labels)
        texts = [
            [a.txt_label.get_text() for a in p.artists if isinstance(a, AnchoredSizeBar)]
            for p in panels
        ]
        # 1, 2 or 5 × 10^n m within a quarter of the width: 24 m map -> 5 m, 16 m zoom -> 2 m
        assert texts == [["5 m"], ["2 m"]]
    finally:
        plt.close(fig)


def test_plot_drive_writes_the_png(small_drive, tmp_path):
    trial, planner, truth = small_drive
    png = plot_drive(trial, planner, truth, "test drive", tmp_path / "drive.png")
    assert png.stat().st_size > 20_000 and not list(tmp_path.glob("*.tmp*"))


def test_shaded_relief_greys_unknown_cells_and_colours_the_known_range():
    y, x = np.mgrid[0:40, 0:40] * 0.1
    height = (-4450.0 + 0.3 * np.sin(x) * np.cos(y)).astype(np.float32)
    height[:5, :5] = np.nan
    rgb, heights = shaded_relief(height, 0.1)
    assert rgb.shape == (40, 40, 3) and np.isfinite(rgb).all()
    assert np.allclose(rgb[:5, :5], NO_DATA_RGB)
    known = rgb[5:, 5:]
    assert known.min() >= 0.0 and known.max() <= 1.0 and known.std() > 0.02
    assert heights.norm.vmin == pytest.approx(np.nanmin(height))
    assert heights.norm.vmax == pytest.approx(np.nanmax(height))
