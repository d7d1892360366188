"""A grey map image is classified from its value once (lmplace.maps.ros._read_planes) with the
same bits as from the value repeated into three channels (read_image, the reference)."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from PIL import Image

from lmplace.maps.ros import (
    MODES,
    _read_planes,
    _shade_and_occupancy,
    classify,
    read_image,
    read_ros_map,
)

thresholds = st.tuples(st.floats(0.0, 0.49), st.floats(0.51, 1.0))


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 9), st.integers(1, 9), st.sampled_from([255, 65535, 7]),
       st.sampled_from(MODES), st.booleans(), st.booleans(), thresholds, st.integers(0, 2**31))
def test_grey_planes_classify_as_three_channels(h, w, maxval, mode, negate, with_alpha,
                                                 thresh, seed):
    rng = np.random.default_rng(seed)
    grey = rng.integers(0, maxval + 1, (h, w)) / float(maxval)
    alpha = rng.integers(0, 256, (h, w)) / 255.0 if with_alpha else None
    rgb = np.repeat(grey[:, :, None], 3, axis=2)
    for a, b in zip(_shade_and_occupancy(grey, alpha, mode=mode, negate=negate),
                    _shade_and_occupancy(rgb, alpha, mode=mode, negate=negate), strict=True):
        assert np.array_equal(a.view(np.uint64), b.view(np.uint64))  # the same bits
    free, occupied = thresh
    kwargs = {"mode": mode, "negate": negate, "occupied_thresh": occupied,
              "free_thresh": free}
    assert np.array_equal(classify(grey, alpha, **kwargs), classify(rgb, alpha, **kwargs))


def test_a_grey_file_reads_once_and_the_map_is_the_same(tmp_path):
    rng = np.random.default_rng(5)
    values = rng.choice(np.array([0, 100, 205, 254, 160, 40], np.uint8), (30, 41))
    alpha = rng.integers(0, 256, values.shape).astype(np.uint8)
    for name, image in (("grey.pgm", Image.fromarray(values, "L")),
                        ("grey.png", Image.fromarray(values, "L")),
                        ("ga.png", Image.fromarray(np.dstack([values, alpha]), "LA"))):
        image.save(tmp_path / name)
        planes, a = _read_planes(tmp_path / name)
        rgb, a3 = read_image(tmp_path / name)
        assert planes.shape == values.shape and rgb.shape == (*values.shape, 3)
        assert np.array_equal(np.repeat(planes[:, :, None], 3, axis=2), rgb)
        assert (a is None) == (a3 is None) and (a is None or np.array_equal(a, a3))
        for mode in MODES:
            yaml = tmp_path / f"{name}.{mode}.yaml"
            yaml.write_text(f"image: {name}\nmode: {mode}\nresolution: 0.05\n"
                            "origin: [0.0, 0.0, 0.0]\nnegate: 0\noccupied_thresh: 0.65\n"
                            "free_thresh: 0.196\n", encoding="utf-8")
            cells = np.asarray(read_ros_map(yaml, check_thresholds=False).cells)
            expected = classify(rgb, a3, mode=mode, negate=False, occupied_thresh=0.65,
                                free_thresh=0.196)[::-1]
            assert np.array_equal(cells, expected), (name, mode)
