"""Landmark numbers on uniqueness figures: drawn as two collections, legible, laid out."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402
from tiny_maps import grid_map, odd_room  # noqa: E402

from lmplace.uniqueness.figures import draw_uniqueness  # noqa: E402
from lmplace.uniqueness.problem import build_problem  # noqa: E402


def _render(problem, m, landmark_xy, number):
    fig, ax = plt.subplots(figsize=(4, 3), dpi=150, layout="constrained")
    draw_uniqueness(ax, m, problem.states, np.ones(len(problem.states)), landmark_xy,
                    vmax=1.0, number=number)
    fig.canvas.draw()
    return fig, ax, np.asarray(fig.canvas.buffer_rgba())[..., :3].astype(int)


def test_numbers_are_drawn_beside_each_landmark(small_sensor):
    m = grid_map(odd_room())
    problem = build_problem(m, small_sensor)
    xy = m.candidates().positions[[0, 5, 9]]
    fig, ax, with_numbers = _render(problem, m, xy, True)
    _, _, without = _render(problem, m, xy, False)
    numbers = [c for c in ax.collections if c.get_gid() == "landmark numbers"]
    assert len(numbers) == 1 and numbers[0].numbers == ["1", "2", "3"]
    assert len(numbers[0].get_paths()) == 3, "one collection of glyphs, one path per landmark"
    # each number darkens pixels just above-right of its landmark (where the text was)
    height = with_numbers.shape[0]
    offset = 0.6 * m.distance_grid(working=True).raster.resolution_m
    for x, y in xy + offset:
        px, py = ax.transData.transform((x, y))
        r0, c0 = int(height - py), int(px)
        box = (slice(max(r0 - 12, 0), r0 + 2), slice(c0, c0 + 12))
        changed = np.abs(with_numbers[box] - without[box]).sum(axis=-1) > 60
        dark = with_numbers[box].sum(axis=-1) < 200
        assert changed.any() and dark.any(), (x, y)
    plt.close("all")


def test_a_number_beyond_the_axes_is_given_room_by_the_layout(small_sensor):
    m = grid_map(odd_room())
    problem = build_problem(m, small_sensor)
    xmax = m.distance_grid(working=True).raster
    right = xmax.origin_x_m + xmax.cols * xmax.resolution_m
    sites = m.candidates().positions
    xy = sites[[int(np.argmax(sites[:, 0]))]]  # on the right wall: its number lies outside
    fig, ax, _ = _render(problem, m, xy, True)
    (glyphs,) = [c for c in ax.collections if c.get_gid() == "landmark numbers"]
    extent = glyphs.get_window_extent()
    assert extent.width > 0 and extent.x1 > ax.transData.transform((right, 0))[0]
    assert ax.get_tightbbox().x1 >= extent.x1 - 0.5  # counted by the constrained layout
    plt.close(fig)


@settings(max_examples=60, deadline=None)
@given(number=st.integers(min_value=1, max_value=10**6),
       fontsize=st.sampled_from([5.0, 6.0, 8.5]))
def test_a_number_composed_from_cached_digits_is_its_text_path(number, fontsize):
    """The glyphs of a landmark number are built from per-digit paths laid out once: the same
    vertices and codes as matplotlib's own ``TextPath`` of the number."""
    from matplotlib.font_manager import FontProperties
    from matplotlib.textpath import TextPath

    from lmplace.uniqueness.figures import _digit_paths, _number_path

    want = TextPath((0.0, 0.0), str(number), prop=FontProperties(size=fontsize))
    got = _number_path(str(number), _digit_paths(fontsize))
    assert got.vertices.shape == want.vertices.shape
    assert np.allclose(got.vertices, want.vertices, rtol=0.0, atol=1e-9)
    assert np.array_equal(got.codes, want.codes)
