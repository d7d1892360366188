"""Uniqueness figures: per-cell mean/min, colours off the U_n scale, numbered landmarks, masks."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from matplotlib.colors import to_rgba  # noqa: E402
from tiny_maps import grid_map, symmetric_room  # noqa: E402

from lmplace.errors import InputError  # noqa: E402
from lmplace.types import Raster, StateSpace  # noqa: E402
from lmplace.uniqueness.figures import (  # noqa: E402
    MASKED_COLOUR,
    WALL_COLOUR,
    cell_reduce,
    draw_uniqueness,
    figure_size,
)
from lmplace.uniqueness.problem import build_problem  # noqa: E402


def test_cell_mean_and_minimum():
    raster = Raster(0.0, 0.0, 0.0, 1.0, 1, 3)
    states = StateSpace(xy=np.zeros((4, 2)), theta=np.zeros(4), cell_ids=np.array([0, 0, 2, 2]),
                        heading_index=np.array([0, 1, 0, 1]), n_theta=2)
    u = np.array([0.2, 0.6, 1.0, 0.0])
    assert cell_reduce(states, u, raster)[0].tolist()[::2] == pytest.approx([0.4, 0.5])
    assert cell_reduce(states, u, raster, "min")[0].tolist()[::2] == [0.2, 0.0]
    assert np.isnan(cell_reduce(states, u, raster)[0, 1])
    with pytest.raises(InputError, match="mean, min"):
        cell_reduce(states, u, raster, "max")


def _pixel(ax, fig, xy):
    """RGBA of the rendered figure at map point ``xy``."""
    fig.canvas.draw()
    rgba = np.asarray(fig.canvas.buffer_rgba())
    px, py = ax.transData.transform(xy)
    h = rgba.shape[0]
    return rgba[int(round(h - py)), int(round(px))] / 255.0


def test_walls_masks_and_zero_uniqueness_look_different(small_sensor):
    m = grid_map(symmetric_room())
    problem = build_problem(m, small_sensor)
    u = np.zeros(len(problem.states))  # every state maximally ambiguous: darkest colour
    sites = m.candidates()
    masked = sites.ids[:3]
    fig, ax = plt.subplots(figsize=(4, 4), dpi=100)
    draw_uniqueness(ax, m, problem.states, u, sites.positions[3:5], vmax=1.0,
                    masked_site_ids=masked)
    wall = _pixel(ax, fig, sites.positions[10])
    mask = _pixel(ax, fig, sites.positions[0])
    state = _pixel(ax, fig, problem.states.xy[0])
    assert wall[:3] == pytest.approx(to_rgba(WALL_COLOUR)[:3], abs=0.02)
    assert mask[:3] == pytest.approx(to_rgba(MASKED_COLOUR)[:3], abs=0.02)
    assert state[:3] == pytest.approx(plt.get_cmap("viridis")(0.0)[:3], abs=0.02)
    assert np.abs(wall[:3] - state[:3]).max() > 0.2
    # landmarks are numbered in order
    numbers = [c for c in ax.collections if c.get_gid() == "landmark numbers"]
    assert [n for c in numbers for n in c.numbers] == ["1", "2"]
    plt.close(fig)


def test_figure_size_grows_with_the_floor():
    w30, _ = figure_size((0, 0, 30, 15))
    w90, h90 = figure_size((0, 0, 90, 30), panels=2)
    assert w90 > w30 and w90 >= 14.0
    # at 130 dpi a 0.5 m cell of the 90 m floor gets several pixels
    assert (w90 - 1.3) * 130 / (90 / 0.5) >= 8
    assert h90 > 2 * 0.9


@pytest.mark.parametrize("value, end", [(1.5, 1.0), (-0.5, 0.0)])
def test_values_past_the_scale_take_its_end_colours_not_a_wall_or_mask_colour(small_sensor,
                                                                               value, end):
    # walls and masked sites are drawn as values below and above the U_n scale in the one
    # image: a U_n past an end of the scale must still read as that end
    m = grid_map(symmetric_room())
    problem = build_problem(m, small_sensor)
    fig, ax = plt.subplots(figsize=(4, 4), dpi=100)
    draw_uniqueness(ax, m, problem.states, np.full(len(problem.states), value), vmax=1.0,
                    masked_site_ids=m.candidates().ids[:3])
    state = _pixel(ax, fig, problem.states.xy[0])
    assert state[:3] == pytest.approx(plt.get_cmap("viridis")(end)[:3], abs=0.02)
    assert len(ax.images) == 1
    plt.close(fig)
