"""The explorer's state: incremental adds against fresh sessions, removal, undo/redo, Suggest
against the exact greedy step, Auto against GreedyPlacer, hover confusions against the
reference engine, export against ``lmplace place``."""

from __future__ import annotations

import math
import threading

import numpy as np
import pytest
import yaml
from explore_helpers import assert_same_layout_format, small_sensor

from lmplace.errors import InputError
from lmplace.explore import BusyError, ExplorerState
from lmplace.placement.greedy import GreedyPlacer
from lmplace.uniqueness.reference import ReferenceEngine


def _sites(explorer, *picks):
    ids = explorer.problem.candidates.ids
    return [int(ids[k]) for k in picks]


def test_add_matches_a_fresh_session_and_remove_restores_exactly(explorer):
    engine = explorer.problem.engine
    before = explorer.session.u_n.copy()
    a, b = _sites(explorer, 7, 150)
    snap = explorer.add(a)
    explorer.add(b)
    fresh = engine.session([a, b])
    assert np.array_equal(explorer.session.u_n, fresh.u_n)
    assert snap["average"] == float(np.mean(engine.session([a]).u_n))
    # the per-state values the page decodes are the engine's, bit for bit
    import base64
    decoded = np.frombuffer(base64.b64decode(explorer.snapshot()["u_n"]), "<f8")
    assert np.array_equal(decoded, fresh.u_n)
    explorer.remove(b)
    explorer.remove(a)
    assert explorer.layout == ()
    assert np.array_equal(explorer.session.u_n, before)
    assert explorer.snapshot()["average"] == float(np.mean(before))


def test_removing_a_middle_landmark_equals_the_session_without_it(explorer):
    a, b, c = _sites(explorer, 3, 90, 200)
    for s in (a, b, c):
        explorer.add(s)
    snap = explorer.remove(b)
    assert explorer.layout == (a, c)
    assert [lm["number"] for lm in snap["landmarks"]] == [1, 2]
    assert np.array_equal(explorer.session.u_n,
                          explorer.problem.engine.session([a, c]).u_n)


def test_undo_redo_walk_the_layouts_and_restore_values(explorer):
    a, b, c = _sites(explorer, 3, 90, 200)
    values = [explorer.session.u_n.copy()]
    for s in (a, b, c):
        explorer.add(s)
        values.append(explorer.session.u_n.copy())
    explorer.remove(b)  # a removal in the middle; undo must restore the order a, b, c
    assert explorer.undo()["can_redo"]
    assert explorer.layout == (a, b, c)
    assert np.array_equal(explorer.session.u_n, values[3])
    explorer.undo()
    explorer.undo()
    assert explorer.layout == (a,)
    assert np.array_equal(explorer.session.u_n, values[1])
    explorer.redo()
    assert explorer.layout == (a, b)
    assert np.array_equal(explorer.session.u_n, values[2])
    explorer.add(c)  # a new change drops the redo branch
    assert not explorer.snapshot()["can_redo"]
    with pytest.raises(InputError, match="nothing to redo"):
        explorer.redo()
    for _ in range(3):
        explorer.undo()
    assert explorer.layout == ()
    with pytest.raises(InputError, match="nothing to undo"):
        explorer.undo()


def test_suggest_is_the_exact_greedy_step(explorer):
    explorer.add(_sites(explorer, 11)[0])
    out = explorer.suggest()
    problem = explorer.problem
    session = explorer.session
    best, value = session.best_candidate(problem.objective)
    assert len(out["candidates"]) == 5
    assert out["candidates"][0]["site"] == best
    assert out["candidates"][0]["value"] == pytest.approx(value, rel=1e-12)
    values = session.candidate_values(problem.objective)
    ids = problem.uniqueness.candidates.ids
    current = problem.objective(session.u_n)
    for c in out["candidates"]:
        v = values[np.flatnonzero(ids == c["site"])[0]]
        assert c["value"] == v
        assert c["gain"] == pytest.approx(v - current, abs=1e-15)
    got = [c["value"] for c in out["candidates"][1:]]
    assert got == sorted(got, reverse=True)
    # the fifth-best value is at least every candidate left out
    finite = values[np.isfinite(values)]
    assert np.sum(finite > out["candidates"][-1]["value"] + 1e-12) <= 4


def test_auto_is_greedy_placement_from_the_current_layout(explorer_problem):
    import dataclasses

    problem, meta = explorer_problem
    start = [int(problem.candidates.ids[20])]
    explorer = ExplorerState(problem, start, epsilon=15.0, meta=meta)
    status = explorer.start_auto()
    assert status["running"]
    explorer.wait_auto(120)
    status = explorer.auto_status()
    assert status["stopped_by"] == "rule" and not status["running"]
    # the same as `lmplace place --existing <start>` with the same stop rule
    rest = ~np.isin(problem.candidates.ids, start)
    from lmplace.types import Sites

    reference = dataclasses.replace(
        problem, existing_ids=tuple(start),
        candidates=Sites(problem.candidates.ids[rest], problem.candidates.positions[rest]))
    placement = GreedyPlacer(epsilon=15.0).place(reference)
    picks = placement.landmark_ids[:placement.stop_count]
    assert explorer.layout == (*start, *picks)
    assert status["picks"] == len(picks) > 0
    explorer.undo()  # Auto is one step of the history
    assert explorer.layout == tuple(start)


def test_auto_stops_on_request_and_blocks_other_changes(explorer):
    explorer.start_auto()
    with pytest.raises(BusyError):
        explorer.add(_sites(explorer, 5)[0])
    explorer.stop_auto()
    explorer.wait_auto(120)
    status = explorer.auto_status()
    assert status["stopped_by"] == "user"
    assert status["picks"] == len(explorer.layout) == 1  # the pick in progress is kept
    free = next(s for s in _sites(explorer, 5, 6) if s not in explorer.layout)
    assert len(explorer.add(free)["landmarks"]) == 2  # not busy any more


def test_confusions_are_the_reference_posterior(explorer):
    problem = explorer.problem
    explorer.add(_sites(explorer, 40)[0])
    reference = ReferenceEngine(problem.uniqueness)
    u_n = explorer.session.u_n
    rows = np.argsort(u_n)[[0, 10, len(u_n) // 2]]
    for row in rows:
        conf = explorer.confusions(int(row))
        assert conf["u_n"] == u_n[row]
        # "self" normalization: U_n is the posterior of the true state
        assert conf["self_share"] == pytest.approx(u_n[row], rel=1e-9)
        ll = reference.loglik_row(int(row), explorer.session.landmark_ids)
        post = np.exp(ll - ll.max())
        post /= post.sum()
        for c in conf["confused_with"]:
            assert c["share"] == pytest.approx(post[c["state"]], rel=1e-6, abs=1e-12)
        others = np.delete(np.arange(len(post)), row)
        top = others[np.argsort(-post[others], kind="stable")][:len(conf["confused_with"])]
        assert np.allclose(sorted(post[top]), sorted(c["share"] for c in conf["confused_with"]),
                           rtol=1e-6)
    ambiguous = explorer.confusions(int(rows[0]))
    assert ambiguous["confused_with"], "the most ambiguous state is confused with others"


def test_bad_inputs_are_input_errors(explorer):
    site = _sites(explorer, 2)[0]
    for bad in (True, 1.5, "3", None, [site]):
        with pytest.raises(InputError, match="integer site id"):
            explorer.add(bad)
    with pytest.raises(InputError, match="not a candidate"):
        explorer.add(-1)
    with pytest.raises(InputError, match="holds no landmark"):
        explorer.remove(site)
    explorer.add(site)
    with pytest.raises(InputError, match="already holds a landmark"):
        explorer.add(site)
    m = explorer.problem.uniqueness.n_states
    for bad in (-1, m, True, "0"):
        with pytest.raises(InputError, match="state"):
            explorer.confusions(bad)
    with pytest.raises(InputError, match="not a candidate"):
        ExplorerState(explorer.problem, [10**9])


def test_export_equals_lmplace_place(explorer, place_output, tmp_path):
    picks = [e["id"] for e in yaml.safe_load(
        (place_output / "landmarks.yaml").read_text())["landmarks"]]
    for s in picks:
        explorer.add(s)
    out = explorer.export(tmp_path / "explored")
    assert [p.rsplit("/", 1)[1] for p in out["files"]] == ["landmarks.yaml", "landmarks.csv"]
    assert_same_layout_format(tmp_path / "explored", place_output)
    from lmplace.placement.landmarks import read_landmarks

    assert list(read_landmarks(tmp_path / "explored" / "landmarks.csv",
                               explorer.problem.map)) == picks


def test_existing_landmarks_stay_and_export_first(explorer_problem, symmetric_map, tmp_path):
    from lmplace.explore import build_explorer

    problem, _ = explorer_problem
    existing = int(problem.candidates.ids[0])
    state = build_explorer(symmetric_map, small_sensor(), existing_ids=[existing])
    assert existing not in state.problem.candidates.ids
    with pytest.raises(InputError, match="existing landmark"):
        state.remove(existing)
    with pytest.raises(InputError, match="existing landmark"):
        state.add(existing)
    pick = int(state.problem.candidates.ids[30])
    state.add(pick)
    state.export(tmp_path)
    doc = yaml.safe_load((tmp_path / "landmarks.yaml").read_text())
    assert [(e["id"], e["order"], e["gain"] is None) for e in doc["landmarks"]] == \
        [(existing, 0, True), (pick, 1, False)]


def test_readers_follow_auto_pick_by_pick(explorer_problem):
    problem, meta = explorer_problem
    explorer = ExplorerState(problem, epsilon=15.0, meta=meta)
    seen = []
    original = explorer._snapshot

    def spy():
        snap = original()
        if threading.current_thread().name == "lmplace-auto":
            seen.append(snap)
        return snap

    explorer._snapshot = spy
    explorer.start_auto()
    while explorer.auto_status()["running"]:  # readable without waiting for the engine
        snap = explorer.snapshot()
        assert snap["version"] <= explorer.version
    explorer.wait_auto(120)
    picks = explorer.auto_status()["picks"]
    # one snapshot per pick and one at the end, each with one more landmark
    assert [len(s["landmarks"]) for s in seen] == [*range(1, picks + 1), picks]
    final = explorer.snapshot()
    assert final["average"] == float(np.mean(explorer.session.u_n))
    assert final["can_undo"] and len(final["landmarks"]) == picks


def test_native_map_and_mounts_for_the_page(explorer, tmp_path):
    """The page gets the native grid whole (or at a stride for huge maps) and a landmark's
    mount as Export / ``lmplace sheet`` compute it."""
    import base64

    from lmplace.explore.state import native_payload
    from lmplace.maps.grid import OccupancyGrid
    from lmplace.placement.landmarks import read_layout
    from lmplace.types import Raster

    grid = explorer.problem.map.grid
    doc = explorer.map_payload()["native"]
    cells = np.frombuffer(base64.b64decode(doc["cells"]), dtype=np.int8)
    assert (doc["rows"], doc["cols"], doc["stride"]) == (*grid.cells.shape, 1)
    assert np.array_equal(cells.reshape(grid.cells.shape), grid.cells)
    # a huge map: blocks, occupied where any pixel is, free where any is and none occupied
    big = np.zeros((2100, 2100), dtype=np.int8)
    big[0, 0] = 1
    big[4:, 4:] = -1
    strided = native_payload(OccupancyGrid(big, Raster(0.0, 0.0, 0.3, 0.05, *big.shape)))
    assert strided["stride"] == 2 and strided["resolution_m"] == pytest.approx(0.1)
    small = np.frombuffer(base64.b64decode(strided["cells"]), dtype=np.int8).reshape(1050, 1050)
    assert small[0, 0] == 1 and small[0, 1] == 0 and small[2, 2] == -1
    assert strided["yaw_rad"] == pytest.approx(0.3)
    # mounts: the same as the exported layout's
    sites = [int(s) for s in explorer.problem.candidates.ids[[5, 40]]]
    for s in sites:
        explorer.add(s)
    explorer.export(tmp_path)
    exported = {r.id: r.mount for r in read_layout(tmp_path / "landmarks.yaml").records}
    for s in sites:
        m = explorer.mount(s)
        assert m["mount"]["x"] == pytest.approx(exported[s].x_m, abs=1e-6)
        assert m["mount"]["width_m"] == pytest.approx(exported[s].width_m, abs=1e-6)
        (x0, y0), (x1, y1) = m["stripe"]
        # the layout file keeps 6 decimals
        assert math.hypot(x1 - x0, y1 - y0) == pytest.approx(exported[s].width_m, abs=1e-6)
        assert [e["side"] for e in m["ends"]] == ["left", "right"]
    with pytest.raises(InputError, match="not a candidate"):
        explorer.mount(-5)
