"""Maps whose origin has a yaw: a yawed copy of a map places, mounts, draws and exports the same
as the map itself, up to the rotation (docs/maps.md, "Origins with a yaw")."""

from __future__ import annotations

import math
import re
from pathlib import Path
from types import SimpleNamespace

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402
from wall_maps import room_grid, sensor  # noqa: E402

from lmplace.maps.grid import OccupancyGridMap, rotate_xy, yawed_grid  # noqa: E402
from lmplace.maps.ros import read_ros_map, write_ros_map, write_yawed_ros_map  # noqa: E402
from lmplace.maps.synthetic import make_environment  # noqa: E402
from lmplace.placement.exports import geojson, marker_array, mount_mask  # noqa: E402
from lmplace.placement.landmarks import read_layout  # noqa: E402
from lmplace.placement.mounts import mount_points, wall_ends  # noqa: E402
from lmplace.placement.place import PlaceJob, run_place_job  # noqa: E402
from lmplace.placement.sheet import _facts, build_sheet  # noqa: E402
from lmplace.uniqueness import build_problem  # noqa: E402
from lmplace.uniqueness.figures import WALL_VALUE, draw_uniqueness  # noqa: E402

SHARED_MAPS = ["tb3-world/map.yaml", "nav2-depot/depot.yaml", "intel/intel_res0.05.yaml"]
#: With 4 headings a quarter turn maps the state set onto itself, so the layout is the same
#: site for site; other yaws change which headings are sampled (tested for mounts below).
YAWS = [math.pi, math.pi / 2]


def _wrap(a: float) -> float:
    return math.atan2(math.sin(a), math.cos(a))


def test_yawed_grid_and_yaml_copy_agree(tmp_path):
    grid = make_environment("symmetric")
    write_ros_map(grid, tmp_path / "m.yaml")
    out = write_yawed_ros_map(tmp_path / "m.yaml", tmp_path / "yawed" / "m.yaml", 0.7)
    assert read_ros_map(out) == yawed_grid(grid, 0.7)
    # a map point of the original is the rotated point of the copy, cell for cell
    r0, r1 = grid.raster, yawed_grid(grid, 0.7).raster
    centres = r0.centres(np.arange(r0.size))
    assert np.allclose(r1.centres(np.arange(r1.size)), rotate_xy(centres, 0.7), atol=1e-9)


def _check_same_layout(job0: PlaceJob, job1: PlaceJob, yaw: float, map1) -> None:
    """Same sites, positions and mounts rotated by ``yaw``, same wall ends and exports."""
    a, b = read_layout(job0.out + "/landmarks.yaml"), read_layout(job1.out + "/landmarks.yaml")
    assert [r.id for r in a.records] == [r.id for r in b.records]
    assert len(a.records) > 0
    assert np.allclose(rotate_xy(a.positions, yaw), b.positions, atol=1e-5)
    map0 = OccupancyGridMap.from_yaml(job0.map_path)
    for ra, rb in zip(a.records, b.records, strict=True):
        assert (ra.mount is None) == (rb.mount is None)
        if ra.mount is None:
            continue
        ma, mb = ra.mount, rb.mount
        assert np.allclose(rotate_xy([ma.x_m, ma.y_m], yaw), [mb.x_m, mb.y_m], atol=1e-5)
        assert np.allclose(rotate_xy([ma.normal_x, ma.normal_y], yaw),
                           [mb.normal_x, mb.normal_y], atol=1e-5)
        assert abs(_wrap(ma.yaw_rad + yaw - mb.yaw_rad)) < 1e-4  # faces yaw, map frame
        assert ma.width_m == mb.width_m
        # the re-cast rays are quantized in the raster frame (mounts.raster_rays): with a yaw
        # that is a multiple of 2π/n_theta they are the same rays bit for bit
        assert (mb.beams, mb.beams_behind) == (ma.beams, ma.beams_behind)
        assert (mb.range_min_m, mb.range_max_m) == pytest.approx((ma.range_min_m,
                                                                   ma.range_max_m), abs=1e-9)
        # the sheet's distances to the wall ends, from the rounded coordinates of the file
        ea, eb = wall_ends(map0.grid, ma), wall_ends(map1.grid, mb)
        assert ea is not None and eb is not None, "a mount read back is not on a wall face"
        for end_a, end_b in zip(ea, eb, strict=True):
            assert end_a.kind == end_b.kind
            assert end_a.distance_m == pytest.approx(end_b.distance_m, abs=1e-4)
    mounts_a = [r.mount for r in a.records]
    mounts_b = [r.mount for r in b.records]
    # exports: RViz markers and GeoJSON rotate with the map, the mask marks the same pixels
    for ma_, mb_ in zip(marker_array(mounts_a)["markers"], marker_array(mounts_b)["markers"],
                        strict=True):
        pa, pb = ma_["pose"]["position"], mb_["pose"]["position"]
        assert np.allclose(rotate_xy([pa["x"], pa["y"]], yaw), [pb["x"], pb["y"]], atol=1e-5)
        qa, qb = ma_["pose"]["orientation"], mb_["pose"]["orientation"]
        if ma_["type"] != 9:  # labels face the viewer
            assert abs(_wrap(2 * math.atan2(qa["z"], qa["w"]) + yaw
                             - 2 * math.atan2(qb["z"], qb["w"]))) < 1e-4
    for fa, fb in zip(geojson(mounts_a)["features"], geojson(mounts_b)["features"], strict=True):
        ca = np.asarray(fa["geometry"]["coordinates"], dtype=float)
        cb = np.asarray(fb["geometry"]["coordinates"], dtype=float)
        assert np.allclose(rotate_xy(ca, yaw), cb, atol=1e-5)
    assert np.array_equal(mount_mask(map0.grid, mounts_a).cells,
                          mount_mask(map1.grid, mounts_b).cells)
    assert mount_mask(map0.grid, mounts_a).occupied.sum() == sum(m is not None for m in mounts_a)
    _check_same_sheet(map0, a, map1, b, yaw)


_NUMBER = re.compile(r"[-+]?\d+(?:\.\d+)?")
#: Card lines whose numbers are map-frame coordinates or headings (they turn with the map).
_TURNING = {"site", "mount point (map frame)", "wall faces"}


def _check_same_sheet(map0, layout0, map1, layout1, yaw: float) -> None:
    """The installer sheet of the yawed copy: the same cards, word for word, except the
    map-frame coordinates and the heading, which turn with the map."""
    sheets = build_sheet(map0, layout0), build_sheet(map1, layout1)
    assert sheets[0].notes == sheets[1].notes
    for ea, eb in zip(*(s.entries for s in sheets), strict=True):
        fa, fb = _facts(sheets[0], ea), _facts(sheets[1], eb)
        assert [k for k, _ in fa] == [k for k, _ in fb]
        for (key, ta), (_, tb) in zip(fa, fb, strict=True):
            if key not in _TURNING:
                assert ta == tb, (ea.number, key)  # wall ends, stripe, beams, warnings
                continue
            assert _NUMBER.sub("#", ta) == _NUMBER.sub("#", tb), (ea.number, key)
        if ea.mount is None:
            continue
        xa, xb = (np.array([e.mount.x_m, e.mount.y_m]) for e in (ea, eb))
        assert np.allclose(rotate_xy(xa, yaw), xb, atol=1e-5)
        assert abs(_wrap(ea.mount.yaw_rad + yaw - eb.mount.yaw_rad)) < 1e-4
        assert [e.distance_m for e in ea.ends] == pytest.approx(
            [e.distance_m for e in eb.ends], abs=1e-4)


def _place_job(path, out, *, count=3, n_beams=31) -> PlaceJob:
    job = PlaceJob(map_path=str(path), out=str(out),
                   placer_options={} if count is None else {"count": count},
                   sensor_options={} if n_beams is None else {"n_beams": n_beams})
    run_place_job(job)
    assert (Path(job.out) / "placement.png").stat().st_size > 0
    return job


def _place_both(tmp_path, yaml_path, yaw, *, count=3, n_beams=31, plain=None):
    """The map and its copy turned by ``yaw`` placed alike (``plain``: the map's job, placed
    earlier with the same options)."""
    yawed = write_yawed_ros_map(yaml_path, tmp_path / "yawed.yaml", yaw)
    if plain is None:
        plain = _place_job(yaml_path, tmp_path / "plain", count=count, n_beams=n_beams)
    jobs = [plain, _place_job(yawed, tmp_path / "yawed", count=count, n_beams=n_beams)]
    return jobs, OccupancyGridMap.from_yaml(yawed)


@pytest.fixture(scope="module")
def office_placed(tmp_path_factory):
    """The office placed once for every yaw (only read by the tests)."""
    folder = tmp_path_factory.mktemp("office")
    write_ros_map(make_environment("office"), folder / "office.yaml")
    return folder / "office.yaml", _place_job(folder / "office.yaml", folder / "plain")


@pytest.mark.parametrize("yaw", YAWS)
def test_yawed_synthetic_map_places_the_same(tmp_path, office_placed, yaw):
    office, plain = office_placed
    jobs, map1 = _place_both(tmp_path, office, yaw, plain=plain)
    _check_same_layout(*jobs, yaw, map1)


@pytest.mark.parametrize("name", SHARED_MAPS)
def test_yawed_shared_maps_place_the_same(tmp_path, shared_data, name):
    jobs, map1 = _place_both(tmp_path, shared_data / "maps" / name, math.pi)
    _check_same_layout(*jobs, math.pi, map1)


def test_yawed_depot_with_the_defaults_places_the_same(tmp_path, shared_data):
    """The defaults (61 beams, automatic stop) on the Nav2 depot turned by π: before the
    re-cast rays were quantized, one of its 9 mount points moved by a native pixel (a ray
    through a pixel corner went the other way) and several beam counts differed."""
    jobs, map1 = _place_both(tmp_path, shared_data / "maps" / "nav2-depot" / "depot.yaml",
                             math.pi, count=None, n_beams=None)
    _check_same_layout(*jobs, math.pi, map1)


def test_every_depot_site_mounts_the_same_on_a_copy_turned_by_pi(shared_data):
    """All visible sites of the depot, not only the placed ones: the same mount points and
    beam counts bit for bit (7 of 370 moved and 144 counted other beams before)."""
    from lmplace.registry import get_registry

    path = shared_data / "maps" / "nav2-depot" / "depot.yaml"
    map0 = OccupancyGridMap.from_yaml(path)
    map1 = OccupancyGridMap(yawed_grid(map0.grid, math.pi), map0.working_resolution_m)
    sensor_ = get_registry().create("sensor", "likelihood-field")
    p0, p1 = build_problem(map0, sensor_), build_problem(map1, sensor_)
    sites = [int(s) for s in np.unique(p0.scans.hit_ids[p0.scans.hit_ids >= 0])]
    assert len(sites) > 300
    for a, b in zip(mount_points(p0, sites, strict=False), mount_points(p1, sites, strict=False),
                    strict=True):
        assert (a is None) == (b is None), a or b
        if a is None:
            continue
        assert np.allclose(rotate_xy([a.x_m, a.y_m], math.pi), [b.x_m, b.y_m], atol=1e-9)
        assert (a.beams, a.beams_behind) == (b.beams, b.beams_behind), a.site_id
        assert a.range_min_m == pytest.approx(b.range_min_m, abs=1e-12)


@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(yaw=st.floats(-math.pi, math.pi))
def test_mounts_of_the_same_beams_rotate_with_the_map(yaw):
    """Any yaw: with the headings turned with the map (the same beams in the raster frame),
    every mount point, normal and wall end turns with it."""
    grid = room_grid(blobs=[(12, 14), (12, 15), (13, 14), (13, 15)])
    m0, m1 = (OccupancyGridMap(g, 0.5) for g in (grid, yawed_grid(grid, yaw)))
    p0 = build_problem(m0, sensor())
    # the same beams on the yawed copy: states turned with the map (positions and headings)
    p1 = SimpleNamespace(map=m1, sensor=p0.sensor, scans=p0.scans,
                         states=SimpleNamespace(xy=rotate_xy(p0.states.xy, yaw),
                                                theta=p0.states.theta + yaw))
    sites = [int(s) for s in np.unique(p0.scans.hit_ids[p0.scans.hit_ids >= 0])[::7]]
    for a, b in zip(mount_points(p0, sites, strict=False), mount_points(p1, sites, strict=False),
                    strict=True):
        assert (a is None) == (b is None)
        if a is None:
            continue
        assert np.allclose(rotate_xy([a.x_m, a.y_m], yaw), [b.x_m, b.y_m], atol=1e-9)
        assert np.allclose(rotate_xy([a.normal_x, a.normal_y], yaw), [b.normal_x, b.normal_y],
                           atol=1e-9)
        ea, eb = wall_ends(m0.grid, a), wall_ends(m1.grid, b)
        assert [e.kind for e in ea] == [e.kind for e in eb]
        assert np.allclose([e.distance_m for e in ea], [e.distance_m for e in eb], atol=1e-9)


@pytest.mark.parametrize("yaw", [0.0, 0.6, math.pi, -2.0])
def test_uniqueness_figure_draws_landmarks_on_their_walls(yaw):
    """The axes hold every landmark and the drawn cell under each one is its wall cell
    (checked through the image's own transform, not pixels)."""
    m = OccupancyGridMap(yawed_grid(make_environment("symmetric"), yaw), 0.5)
    problem = build_problem(m, sensor())
    sites = m.candidates()
    xy = sites.positions[:: max(1, len(sites) // 6)]
    fig, ax = plt.subplots()
    try:
        draw_uniqueness(ax, m, problem.states, np.full(len(problem.states), 0.5), xy, vmax=1.0)
        x0, x1 = ax.get_xlim()
        y0, y1 = ax.get_ylim()
        assert ((xy[:, 0] > x0) & (xy[:, 0] < x1) & (xy[:, 1] > y0) & (xy[:, 1] < y1)).all()
        (cells,) = ax.images  # one image: U_n, and walls below its scale
        kind = cells.get_array()
        to_image = (cells.get_transform() - ax.transData).inverted()
        local = to_image.transform(xy) / m.working.raster.resolution_m
        cols, rows = np.floor(local).astype(int).T
        assert (kind[rows, cols] == WALL_VALUE).all()  # a wall cell under every landmark
        # the landmarks' markers, at their sites (the numbers beside them and their boxes are
        # collections of their own, offset from the sites)
        offsets = [np.asarray(c.get_offsets()) for c in ax.collections]
        assert any(o.shape == xy.shape and np.allclose(o, xy) for o in offsets)
    finally:
        plt.close(fig)
