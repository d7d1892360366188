"""The map figures' one-pass tight save (lmplace._io.save_figure): the same pixels as
matplotlib's ``savefig(bbox_inches="tight")`` (which lays out and draws the figure twice),
on the uniqueness figure of a yawed map with numbered landmarks and on a two-panel figure."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from PIL import Image  # noqa: E402

import lmplace._io as io_  # noqa: E402
from lmplace.maps.grid import OccupancyGrid, OccupancyGridMap  # noqa: E402
from lmplace.sensing.likelihood_field import LikelihoodFieldSensor  # noqa: E402
from lmplace.types import Raster  # noqa: E402
from lmplace.uniqueness.figures import (  # noqa: E402
    draw_uniqueness,
    figure_size,
    plot_uniqueness,
    uniqueness_colorbar,
)
from lmplace.uniqueness.problem import build_problem  # noqa: E402


@pytest.fixture(scope="module")
def problem():
    c = np.zeros((24, 40), np.int8)
    c[0, :] = c[-1, :] = c[:, 0] = c[:, -1] = 1
    c[8:14, 15:18] = 1
    c[16:, 28] = 1
    grid = OccupancyGrid(c, Raster(-3.0, 1.0, 0.3, 0.25, 24, 40))
    sensor = LikelihoodFieldSensor(fov_deg=180, n_beams=13, max_range_m=6.0)
    return build_problem(OccupancyGridMap(grid, 0.5), sensor, n_theta=4)


def _pixels(path):
    with Image.open(path) as image:
        return np.asarray(image.convert("RGBA")), image.info.get("dpi")


def _two_passes(monkeypatch):
    """matplotlib's own tight save, twice drawn."""
    monkeypatch.setattr(io_, "_one_pass_tight", lambda fig, args: False)


def test_the_uniqueness_figure_is_the_same_pixels(problem, tmp_path, monkeypatch):
    u_n = np.random.default_rng(3).uniform(0.0, 1.0, len(problem.states))
    ids = problem.candidates.ids[:12]
    one = plot_uniqueness(problem, u_n, tmp_path / "one.png", landmark_ids=ids)
    drawn = []
    real = io_._one_pass_tight
    monkeypatch.setattr(io_, "_one_pass_tight",
                        lambda fig, args: drawn.append(1) or real(fig, args))
    plot_uniqueness(problem, u_n, tmp_path / "again.png", landmark_ids=ids)
    assert drawn == [1]  # the one-pass save ran
    _two_passes(monkeypatch)
    two = plot_uniqueness(problem, u_n, tmp_path / "two.png", landmark_ids=ids)
    (a, dpi_a), (b, dpi_b) = _pixels(one), _pixels(two)
    assert a.shape == b.shape and dpi_a == dpi_b
    assert np.array_equal(a, b)


def test_a_two_panel_figure_is_the_same_pixels(problem, tmp_path, monkeypatch):
    u_n = np.random.default_rng(4).uniform(0.0, 1.0, len(problem.states))

    def draw(path):
        fig, axes = plt.subplots(2, 1, figsize=figure_size(problem.map.bounds, 2),
                                 layout="constrained")
        draw_uniqueness(axes[0], problem.map, problem.states, u_n, title="before", vmax=1.0)
        shown = draw_uniqueness(axes[1], problem.map, problem.states, u_n[::-1],
                                problem.map.candidates().positions[:5], title="after",
                                vmax=1.0)
        uniqueness_colorbar(fig, shown, list(axes))
        io_.save_figure(fig, path, dpi=130, bbox_inches="tight", pad_inches=0.1)
        engine = fig.get_layout_engine()
        plt.close(fig)
        return engine

    engine = draw(tmp_path / "one.png")
    assert type(engine).__name__ == "ConstrainedLayoutEngine"  # restored after the save
    _two_passes(monkeypatch)
    draw(tmp_path / "two.png")
    assert np.array_equal(_pixels(tmp_path / "one.png")[0], _pixels(tmp_path / "two.png")[0])


def test_other_saves_are_matplotlibs(tmp_path, monkeypatch):
    called = []
    monkeypatch.setattr(io_, "_one_pass_tight", lambda fig, args: called.append(1) or False)
    fig, ax = plt.subplots()  # no layout engine: nothing to replace
    ax.plot([0, 1], [0, 1])
    io_.save_figure(fig, tmp_path / "plain.png", dpi=50)  # not tight: not asked
    assert called == []
    plt.close(fig)
    monkeypatch.undo()
    fig, ax = plt.subplots()
    ax.plot([0, 1], [0, 1])
    args = {"bbox_inches": "tight"}
    assert io_._one_pass_tight(fig, args) is False and args == {"bbox_inches": "tight"}
    plt.close(fig)
