"""Checkpoints of placement runs: atomic writes, input checks, and greedy continued from
checkpointed picks equals the uninterrupted run; per-pick progress; several-maps helpers."""

from __future__ import annotations

import os

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lmplace.errors import InputError
from lmplace.maps.grid import OccupancyGrid
from lmplace.maps.ros import write_ros_map
from lmplace.placement import GreedyPlacer, MinUniquenessPlacer, build_placement_problem, place
from lmplace.placement.checkpoint import (
    Checkpoint,
    CheckpointWriter,
    changed_inputs,
    check_resumable,
    map_sha256,
    read_checkpoint,
    write_checkpoint,
)
from lmplace.placement.place import map_folder_names, map_seed
from lmplace.types import Raster
from lmplace.uniqueness.objectives import AverageUniqueness

INPUTS = {"map": {"file": "floor.yaml", "sha256": "ab"}, "existing": {"sha256": None},
          "options": {"placer": "greedy", "epsilon": 1.0, "seed": 0}}


@settings(max_examples=30, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 2**31 - 1), st.floats(allow_nan=False)), max_size=20),
       st.booleans())
def test_checkpoint_round_trip_is_exact(tmp_path_factory, picks, done):
    path = tmp_path_factory.mktemp("cp") / "checkpoint.json"
    write_checkpoint(path, Checkpoint(INPUTS, picks, done, {"landmarks": 3} if done else None))
    back = read_checkpoint(path)
    assert back.picks == [(int(s), float(v)) for s, v in picks]  # floats bit for bit
    assert back.inputs == INPUTS and back.done == done
    assert [p.name for p in path.parent.iterdir()] == ["checkpoint.json"]  # no temp left


def test_interrupted_write_keeps_the_previous_checkpoint(tmp_path, monkeypatch):
    path = tmp_path / "checkpoint.json"
    write_checkpoint(path, Checkpoint(INPUTS, [(5, 0.5)]))

    def killed(*_args):
        raise KeyboardInterrupt  # the process dies between writing the temp file and rename

    monkeypatch.setattr(os, "replace", killed)
    with pytest.raises(KeyboardInterrupt):
        write_checkpoint(path, Checkpoint(INPUTS, [(5, 0.5), (7, 0.75)]))
    monkeypatch.undo()
    assert read_checkpoint(path).picks == [(5, 0.5)]
    assert [p.name for p in tmp_path.iterdir()] == ["checkpoint.json"]
    # a temp file a SIGKILL left behind is ignored
    (tmp_path / "checkpoint.json.x1.tmp").write_text('{"format": "lmpl')
    assert read_checkpoint(path).picks == [(5, 0.5)]


def test_bad_checkpoint_file_is_one_clear_error(tmp_path):
    path = tmp_path / "checkpoint.json"
    assert read_checkpoint(path) is None
    path.write_text("{ not json")
    with pytest.raises(InputError, match="checkpoint.json: not a placement checkpoint"):
        read_checkpoint(path)
    path.write_text('{"format": "something else"}')
    with pytest.raises(InputError, match="format: not a placement checkpoint"):
        read_checkpoint(path)


def test_changed_inputs_name_what_changed(tmp_path):
    new = {**INPUTS, "map": {"file": "floor.yaml", "sha256": "cd"},
           "options": {"placer": "greedy", "epsilon": 2.0, "seed": 0, "count": 4}}
    assert changed_inputs(INPUTS, new) == ["map file content changed", "count unset -> 4",
                                           "epsilon 1.0 -> 2.0"]
    assert changed_inputs(INPUTS, dict(INPUTS)) == []
    check_resumable(Checkpoint(INPUTS), dict(INPUTS), tmp_path / "c.json")
    with pytest.raises(InputError) as err:
        check_resumable(Checkpoint(INPUTS), new, tmp_path / "c.json")
    message = str(err.value)
    assert "\n" not in message and "c.json: cannot resume" in message
    assert "epsilon 1.0 -> 2.0" in message and "map file content changed" in message


def test_map_hash_follows_yaml_and_image(tmp_path):
    cells = np.zeros((6, 8), dtype=np.int8)
    cells[0] = 1
    yaml_path = write_ros_map(OccupancyGrid(cells, Raster(0.0, 0.0, 0.0, 0.1, 6, 8)),
                              tmp_path / "m.yaml")
    first = map_sha256(yaml_path)
    assert map_sha256(yaml_path) == first
    cells[1] = 1
    write_ros_map(OccupancyGrid(cells, Raster(0.0, 0.0, 0.0, 0.1, 6, 8)), yaml_path)
    assert map_sha256(yaml_path) != first  # only the image changed


def test_checkpoint_writer_appends_new_picks_only(tmp_path):
    path = tmp_path / "checkpoint.json"
    writer = CheckpointWriter(path, Checkpoint(INPUTS, [(3, 0.25)]), every_s=0)
    writer(1, 3, 0.25, 0.25, None)  # the replayed pick of a resumed run
    writer(2, 9, 0.5, 0.25, None)
    assert read_checkpoint(path).picks == [(3, 0.25), (9, 0.5)]
    slow = CheckpointWriter(tmp_path / "slow.json", Checkpoint(INPUTS), every_s=3600)
    slow.flush()
    slow(1, 4, 0.1, 0.1, None)
    assert read_checkpoint(tmp_path / "slow.json").picks == []  # not yet due
    slow.flush()
    assert read_checkpoint(tmp_path / "slow.json").picks == [(4, 0.1)]
    with pytest.raises(InputError, match="checkpoint_every_s"):
        CheckpointWriter(path, Checkpoint(INPUTS), every_s=-1)


@pytest.mark.parametrize("make", [
    lambda: GreedyPlacer(count=5),
    lambda: GreedyPlacer(epsilon=1.0),
    lambda: GreedyPlacer(epsilon=1.0, extend_to=7),
    lambda: MinUniquenessPlacer(count=4),
], ids=["count", "auto", "extend", "min-u"])
def test_greedy_from_checkpointed_picks_equals_uninterrupted(small_map, small_sensor, make):
    def problem():  # a fresh engine, as in a new process
        return build_placement_problem(small_map, small_sensor, objective=AverageUniqueness(),
                                       existing_ids=())

    full = make().place(problem())
    done = list(zip(full.landmark_ids, full.objective_trace[1:], strict=True))
    for k in sorted({0, 1, len(done) // 2, len(done)}):
        seen = []
        placer = make()
        placer.on_pick = lambda i, site, value, gain, session, seen=seen: seen.append(
            (i, site, value))
        resumed = placer.place(problem(), initial_picks=done[:k])
        assert resumed.landmark_ids == full.landmark_ids
        assert resumed.stop_count == full.stop_count
        np.testing.assert_array_equal(resumed.objective_trace, full.objective_trace)
        assert seen == [(i + 1, s, v) for i, (s, v) in enumerate(done)]


def test_progress_reports_each_pick(twin_map, small_sensor):
    events = []
    result = place(twin_map, sensor=small_sensor, placer_options={"epsilon": 0.5},
                   progress=events.append)
    placement = result.placement
    n = placement.n_candidates
    assert [e.picks for e in events] == list(range(1, len(placement.landmark_ids) + 1))
    assert [e.site_id for e in events] == list(placement.landmark_ids)
    np.testing.assert_allclose([e.gain_times_n for e in events], placement.gains * n)
    assert all(e.epsilon == 0.5 and e.count is None and e.n_candidates == n for e in events)
    # with the unweighted avg objective the average U_n is the objective itself
    np.testing.assert_allclose([e.mean_u_n for e in events], placement.objective_trace[1:])
    counted = []
    place(twin_map, sensor=small_sensor, placer_options={"count": 2}, progress=counted.append)
    assert [e.count for e in counted] == [2, 2]


def test_baselines_cannot_continue_from_picks(twin_map, small_sensor):
    with pytest.raises(InputError, match="cannot continue"):
        place(twin_map, sensor=small_sensor, placer="space", placer_options={"count": 2},
              initial_picks=[(1, 0.5)])


def test_map_folder_names_are_unique_and_deterministic(tmp_path):
    paths = [tmp_path / "a" / "floor.yaml", tmp_path / "b" / "floor.yaml",
             tmp_path / "lab.yaml", tmp_path / "a" / "floor.yaml"]
    names = map_folder_names(paths)
    assert names == ["a-floor", "b-floor", "lab", "a-floor-2"]
    assert map_folder_names(paths) == names
    assert map_folder_names([tmp_path / "x.yaml"]) == ["x"]


def test_map_seeds_depend_on_seed_and_index_only():
    assert map_seed(0, 1) == map_seed(0, 1)
    assert len({map_seed(0, 0), map_seed(0, 1), map_seed(1, 0)}) == 3


def test_initial_picks_are_replayed_not_searched(twin_map, small_sensor):
    problem = build_placement_problem(twin_map, small_sensor, objective=AverageUniqueness())
    free = GreedyPlacer(count=2).place(problem)
    other = next(int(s) for s in problem.candidates.ids if int(s) not in free.landmark_ids)
    forced = GreedyPlacer(count=2).place(problem, initial_picks=[(other, 0.125)])
    assert forced.landmark_ids[0] == other and forced.objective_trace[1] == 0.125
    assert forced.landmark_ids[1] != other
