"""Clutter: a mount needs a straight wall face as long as the stripe plus a margin, at native
resolution; specks and short pieces are not candidates unless allowed (docs/installing.md)."""

from __future__ import annotations

import numpy as np
import pytest
from wall_maps import room, sensor

from lmplace.maps.grid import OccupancyGridMap
from lmplace.placement.landmarks import read_layout
from lmplace.placement.mounts import (
    MountOptions,
    mount_points,
    straight_face_m,
    wall_ends,
    wall_site_mask,
)
from lmplace.placement.place import PlaceJob, run_place_job
from lmplace.placement.problem import build_placement_problem
from lmplace.uniqueness import build_problem
from lmplace.uniqueness.objectives import AverageUniqueness

SHARED_MAPS = ["tb3-world/map.yaml", "nav2-depot/depot.yaml", "intel/intel_res0.05.yaml"]


def _face_reference(grid, mount) -> float:
    """Slow, obvious: walk the face line pixel by pixel (no staircase steps) both ways while
    the pixel behind is occupied and the one in front is not."""
    r = grid.raster
    p = r.to_local([mount.x_m, mount.y_m]) / r.resolution_m
    n = np.rint(r.to_local(np.array([mount.normal_x, mount.normal_y]) + [r.origin_x_m,
                                                                         r.origin_y_m]))
    t = np.array([-n[1], n[0]])
    length = 1  # the mount's own face
    for sign in (-1, 1):
        j = 1
        while True:
            q = p + sign * j * t  # the next face centre along the line
            behind, front = q - 0.25 * n, q + 0.25 * n
            rb, cb = int(np.floor(behind[1])), int(np.floor(behind[0]))
            rf, cf = int(np.floor(front[1])), int(np.floor(front[0]))
            if not (0 <= rb < r.rows and 0 <= cb < r.cols and 0 <= rf < r.rows
                    and 0 <= cf < r.cols):
                break
            if grid.cells[rb, cb] != 1 or grid.cells[rf, cf] == 1:
                break
            j += 1
        length += j - 1
    return length * r.resolution_m


def test_a_speck_and_a_short_piece_are_clutter_a_wall_is_not():
    # a 0.1 m speck and a 0.2 m x 0.1 m piece of furniture in the open floor
    m = room(blobs=[(15, 20), (8, 10), (8, 11)])
    problem = build_problem(m, sensor())
    speck, piece = int(m.native_to_working[15, 20]), int(m.native_to_working[8, 10])
    ids = list(problem.candidates.ids)
    keep = wall_site_mask(problem, ids)
    assert not keep[ids.index(speck)] and not keep[ids.index(piece)]
    options = MountOptions()
    need = options.min_face_m(sensor().max_range_m)
    for site, ok in zip(ids, keep, strict=True):
        mount = mount_points(problem, [site], strict=False)[0]
        if ok:  # every wall site's face holds the stripe and margin
            assert straight_face_m(m.grid, mount) >= need
    placed = build_placement_problem(m, sensor(), objective=AverageUniqueness())
    assert speck not in placed.candidates.ids and piece not in placed.candidates.ids
    allowed = build_placement_problem(m, sensor(), objective=AverageUniqueness(),
                                      allow_clutter=True)
    assert speck in allowed.candidates.ids


def test_a_finer_laser_lets_a_shorter_face_hold_the_stripe():
    """A 0.3 m pillar: too short for the stripe of a 2° laser (0.52 m at 5 m), long enough for
    a 0.25° one (0.07 m + 0.1 m)."""
    blobs = [(r, c) for r in range(14, 17) for c in range(19, 22)]
    m = room(blobs=blobs)
    problem = build_problem(m, sensor())
    site = int(m.native_to_working[15, 20])
    assert not wall_site_mask(problem, [site], options=MountOptions(angular_resolution_deg=2))[0]
    assert wall_site_mask(problem, [site], options=MountOptions(angular_resolution_deg=0.25))[0]


def test_straight_face_matches_a_pixel_walk_on_axis_aligned_faces():
    m = room(blobs=[(r, c) for r in range(12, 15) for c in range(15, 22)])
    problem = build_problem(m, sensor())
    ids = problem.candidates.ids
    for mount in mount_points(problem, ids, strict=False):
        if mount is None or min(abs(mount.normal_x), abs(mount.normal_y)) > 1e-9:
            continue
        assert straight_face_m(m.grid, mount) == pytest.approx(_face_reference(m.grid, mount),
                                                               abs=1e-9)


@pytest.mark.parametrize("name", SHARED_MAPS)
def test_no_mount_on_the_shared_maps_sits_on_a_piece_shorter_than_the_stripe(tmp_path,
                                                                           shared_data, name):
    yaml_path = shared_data / "maps" / name
    job = PlaceJob(map_path=str(yaml_path), out=str(tmp_path / "p"),
                   placer_options={"count": 8}, sensor_options={"n_beams": 31})
    run_place_job(job)
    layout = read_layout(tmp_path / "p" / "landmarks.yaml")
    grid = OccupancyGridMap.from_yaml(yaml_path).grid
    options = MountOptions()
    need = options.min_face_m(10.0)
    assert len(layout.records) == 8
    for record in layout.records:
        mount = record.mount
        assert mount is not None
        assert mount.width_m <= 0.4  # the default laser's stripe is installable
        ends = wall_ends(grid, mount)  # what the sheet prints
        assert ends[0].distance_m + ends[1].distance_m >= need - 1e-6, (record.id, ends)


def _sheet_facts(m, native_rc):
    """The card of a hand-written landmark (no mount: the sheet computes it) at a native pixel."""
    from lmplace.placement.landmarks import LandmarkRecord, Layout
    from lmplace.placement.sheet import _facts, build_sheet

    site = int(m.native_to_working[native_rc])
    x, y = m.working.raster.centres([site])[0]
    sheet = build_sheet(m, Layout([LandmarkRecord(site, float(x), float(y), 1, 0.0)], {}),
                        sensor=sensor())
    return _facts(sheet, sheet.entries[0])


def test_the_sheet_never_says_tape_both_faces_for_a_speck():
    """A speck seen from all round is a free-standing piece, not a wall to tape on both faces;
    a thin partition seen from both rooms still is."""
    speck = _sheet_facts(room(blobs=[(15, 20)]), (15, 20))
    text = " ".join(v for _, v in speck)
    assert "tape both faces" not in text
    assert "free-standing speck or piece of furniture, not a wall to tape" in text
    wall = [(r, 20) for r in range(2, 28) if not 13 <= r <= 16]  # a partition with a door
    partition = _sheet_facts(room(blobs=wall), (8, 20))
    text = " ".join(v for _, v in partition)
    assert "tape both faces" in text and "free-standing" not in text
