"""Landmark layout files: round trip, matching positions to sites, bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from lmplace.errors import InputError
from lmplace.placement.landmarks import (
    layout_records,
    match_sites,
    read_landmarks,
    read_positions,
    write_landmarks,
)
from lmplace.types import Sites


class SiteMap:
    """The part of a MapModel that layout files need: sites on a 0.5 m lattice."""

    working_resolution_m = 0.5

    def __init__(self, n=12):
        ij = np.array([(i, j) for i in range(n) for j in range(n)])
        self._sites = Sites(ids=(ij[:, 0] * 100 + ij[:, 1]).astype(np.int64),
                            positions=(ij + 0.5) * 0.5)

    def candidates(self):
        return self._sites


@settings(max_examples=25, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(st.integers(0, 143), min_size=0, max_size=20, unique=True),
       st.integers(0, 5), st.sampled_from(["landmarks.yaml", "landmarks.csv"]))
def test_round_trip_yaml_and_csv(tmp_path, picks, n_existing, name):
    m = SiteMap()
    sites = m.candidates()
    ids = [int(sites.ids[i]) for i in picks]
    existing, new = ids[:n_existing], ids[n_existing:]
    positions = sites.positions[picks].reshape(-1, 2)
    gains = np.linspace(0.1, 0.01, len(new))
    records = layout_records(new, positions, existing_ids=existing, gains=gains)
    out = tmp_path / f"r{len(ids)}-{n_existing}"
    write_landmarks(records, out, meta={"placer": "greedy"})
    assert list(read_landmarks(out / name, m)) == ids
    assert [r.order for r in records] == [0] * len(existing) + list(range(1, len(new) + 1))
    assert all(math.isnan(r.gain) for r in records[: len(existing)])


def test_positions_within_half_a_cell_match_and_farther_fail(tmp_path):
    m = SiteMap()
    assert list(match_sites(np.array([[0.25 + 0.2, 0.25 - 0.2]]), m)) == [0]
    path = tmp_path / "far.yaml"
    path.write_text("landmarks:\n  - {x: 0.25, y: 0.25}\n  - {x: -3.0, y: 0.25}\n")
    with pytest.raises(InputError, match=r"far.yaml: landmarks\[1\]: position \(-3.000, 0.250\)"):
        read_landmarks(path, m)


def test_plain_list_of_pairs_is_accepted(tmp_path):
    path = tmp_path / "list.yaml"
    path.write_text("- [0.25, 0.25]\n- {x: 0.75, y: 0.25}\n")
    assert read_positions(path).tolist() == [[0.25, 0.25], [0.75, 0.25]]


@pytest.mark.parametrize("text, field", [
    ("landmarks: 3\n", "landmarks"),
    ("landmarks:\n  - {x: 1}\n", r"landmarks\[0\]"),
    ("landmarks:\n  - [a, b]\n", r"landmarks\[0\]"),
    ("landmarks: [\n", "not valid YAML"),
])
def test_bad_yaml_names_field(tmp_path, text, field):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(InputError, match=field):
        read_positions(path)


def test_bad_csv(tmp_path):
    path = tmp_path / "bad.csv"
    path.write_text("id,u,v\n1,2,3\n")
    with pytest.raises(InputError, match="header"):
        read_positions(path)
    path.write_text("id,x,y\n1,0.25,zz\n")
    with pytest.raises(InputError, match="line 2"):
        read_positions(path)


def test_missing_file(tmp_path):
    with pytest.raises(InputError, match="file not found"):
        read_positions(tmp_path / "nope.yaml")


finite = st.floats(-50, 50, allow_nan=False)


@settings(max_examples=25, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(st.tuples(st.integers(0, 143), finite, finite, st.floats(-math.pi, math.pi),
                          st.floats(0.01, 3), st.integers(0, 10_000)),
                min_size=1, max_size=8, unique_by=lambda t: t[0]),
       st.sampled_from(["landmarks.yaml", "landmarks.csv"]), st.booleans())
def test_mounts_round_trip(tmp_path, rows, name, one_missing):
    from lmplace.placement.landmarks import read_layout
    from lmplace.placement.mounts import MountPoint

    m = SiteMap()
    sites = m.candidates()
    ids = [int(sites.ids[r[0]]) for r in rows]
    mounts = [MountPoint(site, x, y, math.cos(a), math.sin(a), 0.3, w, 0.1, beams, 0.4, 7.5,
                         beams // 3)
              for site, (_, x, y, a, w, beams) in zip(ids, rows, strict=True)]
    if one_missing:
        mounts[0] = None  # a clutter site placed with --allow-clutter
    records = layout_records(ids, sites.positions[[r[0] for r in rows]], mounts=mounts)
    out = tmp_path / f"m{len(rows)}{one_missing}"
    write_landmarks(records, out)
    layout = read_layout(out / name)
    assert [r.id for r in layout.records] == ids
    for want, got in zip(mounts, [r.mount for r in layout.records], strict=True):
        if want is None:
            assert got is None
            continue
        assert got.site_id == want.site_id and got.beams == want.beams
        assert got.beams_behind == want.beams_behind
        assert np.allclose([got.x_m, got.y_m, got.normal_x, got.normal_y, got.width_m],
                           [want.x_m, want.y_m, want.normal_x, want.normal_y, want.width_m],
                           atol=1e-5)


def test_old_layouts_without_mounts_still_read(tmp_path):
    from lmplace.placement.landmarks import matched_layout, read_layout

    path = tmp_path / "old.yaml"
    path.write_text("frame: map\nlandmarks:\n  - {id: 0, x: 0.25, y: 0.25, order: 1, gain: 0.1}\n"
                    "  - {x: 0.75, y: 0.25, tolerance_m: 0.4}\n")
    layout = read_layout(path)
    assert [r.mount for r in layout.records] == [None, None]
    assert layout.records[1].extra == {"tolerance_m": 0.4}
    assert layout.meta == {"frame": "map"}
    assert [r.id for r in matched_layout(path, SiteMap()).records] == [0, 100]
    assert list(read_landmarks(path, SiteMap())) == [0, 100]
    bad = tmp_path / "bad.yaml"
    bad.write_text("landmarks:\n  - {x: 0.25, y: 0.25, mount: {x: 1, y: 2, normal: [0, 0]}}\n")
    with pytest.raises(InputError, match=r"landmarks\[0\]\.mount\.normal"):
        read_layout(bad)
