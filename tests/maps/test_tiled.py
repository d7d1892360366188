"""Tiled synthetic buildings: deterministic, closed, T copies joined, alike but not identical."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from lmplace.errors import InputError
from lmplace.maps.synthetic import design_grid, make_environment, tiled_design


@pytest.mark.parametrize("tiles", [1, 2, 4, 8])
def test_tiled_office_is_deterministic_closed_and_connected(tiles):
    a = tiled_design("office", tiles)
    assert np.array_equal(a, tiled_design("office", tiles))
    base = tiled_design("office", 1)
    free = a == 1
    assert free.sum() == pytest.approx(tiles * (base == 1).sum(), rel=0.02)
    # closed: no free cell touches the exterior or the edge; one connected free space
    ext = np.pad(a == 0, 1, constant_values=True)
    near_ext = ndimage.binary_dilation(ext, structure=np.ones((3, 3)))[1:-1, 1:-1]
    assert not np.any(free & near_ext)
    assert ndimage.label(free)[1] == 1
    if tiles > 1:  # the copies differ (seeded pillars)
        h, w = base.shape
        assert not np.array_equal(a[:h, w - 1:2 * w - 1], base)


def test_named_tiled_kind_and_bad_tiles():
    g = make_environment("office-tiled-2")
    assert g == make_environment("office-tiled-2")
    assert design_grid("office-tiled-2").raster.rows == 24
    assert np.array_equal(tiled_design("symmetric", 1), tiled_design("symmetric", 1))
    with pytest.raises(InputError, match="tiles"):
        tiled_design("office", 0)
    with pytest.raises(InputError, match="unknown environment"):
        make_environment("castle-tiled-2")
