"""Coverage objectives and the coverage greedy: GDOP, the multi-cover greedy on hand-made
visibility, laser and reflector visibility, the objective's contract and the CLI."""

from __future__ import annotations

import math

import numpy as np
import pytest
import yaml

from lmplace.cli import main
from lmplace.maps.ros import write_ros_map
from lmplace.placement.coverage import coverage_greedy, coverage_report
from lmplace.testing import check_objective, make_tiny_grid, write_ascii_map
from lmplace.uniqueness.coverage import (
    CoverageObjective,
    LandmarkVisibility,
    gdop,
    landmark_visibility,
)


def _vis(seen: np.ndarray, landmark_xy=None, place_xy=None) -> LandmarkVisibility:
    p, n = seen.shape
    place_xy = np.zeros((p, 2)) if place_xy is None else np.asarray(place_xy, float)
    if landmark_xy is None:  # spread around every place so any two span the plane
        a = np.linspace(0, 2 * np.pi, n, endpoint=False) + 0.3
        landmark_xy = 5 * np.column_stack([np.cos(a), np.sin(a)])
    reason = np.where(seen, 0, 1).astype(np.int8)
    return LandmarkVisibility(np.arange(n) * 10, np.asarray(landmark_xy, float), place_xy,
                              reason, np.arange(p), True)


def test_gdop_of_even_and_collinear_sets():
    ring = [[np.cos(a), np.sin(a)] for a in np.linspace(0, 2 * np.pi, 4, endpoint=False)]
    assert gdop([0, 0], ring) == pytest.approx(math.sqrt(4 / 4))
    assert gdop([0, 0], [[1, 0], [-2, 0], [5, 0]]) == math.inf  # on one line through the place
    assert gdop([0, 0], [[1, 0]]) == math.inf
    assert gdop([0, 0], [[1, 0], [0, 1]]) == pytest.approx(math.sqrt(2))


def test_greedy_meets_every_demand_with_the_fewest_on_a_known_instance():
    # 4 places need 2 each; landmark 0 and 1 are seen by all, 2 and 3 by two places each
    seen = np.array([[1, 1, 1, 0], [1, 1, 1, 0], [1, 1, 0, 1], [1, 1, 0, 1]], bool)
    r = coverage_greedy(_vis(seen), min_visible=2)
    assert r.landmark_ids == (0, 10) and r.stop_reason == "covered"
    np.testing.assert_allclose(r.share_trace, [0, 0, 1])


def test_greedy_stops_at_what_can_be_covered_and_reports_it():
    seen = np.array([[1, 1, 1], [1, 0, 0], [0, 1, 1]], bool)
    r = coverage_greedy(_vis(seen), min_visible=2)
    assert r.coverable_share == pytest.approx(2 / 3)
    assert r.share_trace[-1] == pytest.approx(2 / 3) and r.stop_reason == "covered"
    rep = coverage_report(_vis(seen), r.selected_ids, min_visible=2)
    assert rep.worst(5) == [1] and "sees 0 of 2" in rep.why(1)


def test_ties_go_to_the_tie_break_then_the_lowest_id():
    seen = np.array([[1, 1, 1]], bool)
    assert coverage_greedy(_vis(seen), min_visible=1).landmark_ids == (0,)
    r = coverage_greedy(_vis(seen), min_visible=1,
                        tie_break=lambda ids, picks: np.asarray(ids, float))
    assert r.landmark_ids == (20,)


def test_traffic_weights_and_existing_landmarks():
    seen = np.array([[1, 0], [0, 1]], bool)
    r = coverage_greedy(_vis(seen), min_visible=1, weights=np.array([1.0, 3.0]))
    assert r.landmark_ids[0] == 10 and r.share_trace[1] == pytest.approx(0.75)
    kept = coverage_greedy(_vis(seen), min_visible=1, existing_ids=(10,))
    assert kept.landmark_ids == (0,) and kept.share_trace[0] == pytest.approx(0.5)


def test_max_gdop_asks_for_a_better_spread():
    place = np.zeros((1, 2))
    lm = np.array([[5.0, 0.0], [5.0, 0.3], [0.0, 5.0], [-5.0, 0.0]])
    seen = np.ones((1, 4), bool)
    plain = coverage_greedy(_vis(seen, lm, place), min_visible=2)
    geo = coverage_greedy(_vis(seen, lm, place), min_visible=2, max_gdop=1.5)
    assert len(plain.landmark_ids) == 2
    picked = lm[[i // 10 for i in geo.selected_ids]]
    assert gdop(place[0], picked) <= 1.5


def test_laser_visibility_follows_the_ideal_beams(tiny_problem):
    problem = tiny_problem.uniqueness
    vis = landmark_visibility(problem)
    h = problem.scans.hit_ids
    x = 5
    hit = set(h[x][h[x] >= 0].tolist())
    seen = set(vis.site_ids[vis.visible[x]].tolist())
    assert seen == hit & set(vis.site_ids.tolist())
    assert vis.per_state and len(vis.place_xy) == len(problem.states)


def test_coverage_objective_contract():
    check_objective(CoverageObjective(min_visible=2))


def test_place_coverage_from_the_cli(tmp_path, capsys):
    grid = write_ros_map(make_tiny_grid(), tmp_path / "map" / "map.yaml")
    out = tmp_path / "out"
    assert main(["place", str(grid), "--sensor", "reflector", "--objective", "coverage",
                 "--min-visible", "3", "-o", str(out)]) == 0
    text = capsys.readouterr().out
    assert "coverage: 100.00 % of places see >= 3 landmarks" in text
    doc = yaml.safe_load((out / "landmarks.yaml").read_text())
    assert doc["objective"] == "coverage" and doc["objective_after"] == 1.0
    first = doc["landmarks"][0]["mount"]
    assert abs(math.hypot(*first["normal"]) - 1) < 1e-5
    rows = (out / "coverage.csv").read_text().splitlines()
    assert rows[0].startswith("x,y,seen,gdop,covered") and len(rows) > 40
    assert (out / "coverage.png").is_file()


def test_place_coverage_refuses_flags_that_do_not_apply(tmp_path, capsys):
    grid = write_ros_map(make_tiny_grid(), tmp_path / "map" / "map.yaml")
    assert main(["place", str(grid), "--objective", "coverage", "--epsilon", "2",
                 "-o", str(tmp_path / "o")]) == 2
    assert "--epsilon does not apply to --objective coverage" in capsys.readouterr().err
    assert main(["place", str(grid), "--min-visible", "2", "-o", str(tmp_path / "o")]) == 2
    assert "apply only to --objective coverage" in capsys.readouterr().err


def test_laser_coverage_breaks_ties_by_uniqueness(tiny_map, tiny_sensor):
    from lmplace.placement.coverage import place_coverage
    from lmplace.uniqueness import make_engine

    problem, r, vis = place_coverage(tiny_map, tiny_sensor, min_visible=2, count=3)
    assert r.info["tie_break"] == "uniqueness (fast)" and len(r.landmark_ids) == 3
    plain = place_coverage(tiny_map, tiny_sensor, min_visible=2, count=3, tie_break=None)[1]
    eng = make_engine("fast", problem)
    # the first pick: among the candidates of the highest demand, the one of best avg U_n
    gains = vis.visible[:, vis.columns(problem.candidates.ids)].sum(0)
    tied = problem.candidates.ids[gains == gains.max()]
    best = max(tied, key=lambda s: (eng.evaluate([s]).average, -s))
    assert r.landmark_ids[0] == best and plain.landmark_ids[0] == tied.min()


def test_the_layout_meets_the_rule_with_its_own_angular_separation(tiny_map):
    from lmplace.placement.coverage import place_coverage
    from lmplace.sensing.reflector import ReflectorSensor

    # a coarse resolving power makes installed reflectors hide each other
    sensor = ReflectorSensor(min_separation_deg=12.0)
    problem, r, vis = place_coverage(tiny_map, sensor, min_visible=3)
    layout = landmark_visibility(problem, r.selected_ids)
    rep = coverage_report(layout, r.selected_ids, min_visible=3)
    assert rep.share == pytest.approx(r.share_trace[-1])
    assert (layout.reason == 5).any()  # the test did bite
    plain = coverage_greedy(vis, min_visible=3, candidate_ids=problem.candidates.ids)
    unrepaired = coverage_report(landmark_visibility(problem, plain.selected_ids),
                                 plain.selected_ids, min_visible=3)
    assert r.info["repair_picks"] > 0 and rep.share > unrepaired.share


def test_coverage_with_traffic_counts_where_robots_drive(tmp_path, capsys):
    """Two rooms joined by a door; robots drive only in the left one: with --traffic the
    layout covers the left room (share 100 %) with fewer reflectors than both rooms need."""

    def write_log(path, poses):  # a CARMEN log of these poses (as tests/placement/test_traffic)
        path.write_text("".join(f"FLASER 3 1.0 1.0 1.0 {x} {y} {t} {x} {y} {t} {k}.0 host "
                                f"{k}.0\n" for k, (x, y, t) in enumerate(poses)))
        return path

    rows = ["#################",
            "#.......#.......#",
            "#...............#",
            "#.......#.......#",
            "#.......#.......#",
            "#################"]
    map_yaml = write_ascii_map(rows, tmp_path / "map.yaml")
    log = write_log(tmp_path / "left.log", [(x, y, t) for x in (1.0, 1.8, 2.6, 3.4)
                                            for y in (1.2, 2.0) for t in (0.0, 3.14)])
    base = ["place", str(map_yaml), "--sensor", "reflector", "--objective", "coverage"]
    assert main([*base, "--traffic", str(log), "-o", str(tmp_path / "w")]) == 0
    assert "coverage: 100.00 %" in capsys.readouterr().out
    weighted = yaml.safe_load((tmp_path / "w" / "landmarks.yaml").read_text())
    assert main([*base, "-o", str(tmp_path / "u")]) == 0
    plain = yaml.safe_load((tmp_path / "u" / "landmarks.yaml").read_text())
    assert weighted["traffic"] == str(log)
    assert len(weighted["landmarks"]) < len(plain["landmarks"])


def test_the_uniqueness_tie_break_scores_only_the_tied_candidates(tiny_map, tiny_sensor):
    from lmplace.placement.coverage import _uniqueness_tie_break
    from lmplace.uniqueness import build_problem, make_engine
    from lmplace.uniqueness.objectives import AverageUniqueness

    problem = build_problem(tiny_map, tiny_sensor)
    ids = problem.candidates.ids
    score = _uniqueness_tie_break(problem, "fast", None)
    picks = (int(ids[0]), int(ids[3]))
    tied = ids[[5, 1, 8]]
    values = score(tied, picks)
    every = make_engine("fast", problem).session(picks).candidate_values(AverageUniqueness())
    np.testing.assert_allclose(values, every[[5, 1, 8]], rtol=0, atol=1e-12)
    assert score.state["evaluated"] == 3
    # the same picks again: cached; one more pick: the session moves on, the values are new
    np.testing.assert_array_equal(score(tied[:2], picks), values[:2])
    assert score.state["evaluated"] == 3
    later = score(tied[1:], (*picks, int(ids[5])))
    every = make_engine("fast", problem).session((*picks, int(ids[5]))).candidate_values(
        AverageUniqueness())
    np.testing.assert_allclose(later, every[[1, 8]], rtol=0, atol=1e-12)
    assert score.state["evaluated"] == 5
    # placed candidates are NaN, as candidate_values gives them
    assert np.isnan(score(ids[[0]], picks)).all()


def test_reflector_candidates_need_a_reflector_wide_face_not_a_stripe(tiny_map):
    from lmplace.placement.coverage import place_coverage
    from lmplace.placement.mounts import MountOptions, wall_site_mask
    from lmplace.sensing.reflector import ReflectorSensor
    from lmplace.uniqueness import build_problem

    sensor = ReflectorSensor()
    full = build_problem(tiny_map, sensor, n_theta=4)
    stripe = wall_site_mask(full, full.candidates.ids)  # a 30 m laser's stripe: ~0.9 m of face
    o = MountOptions()
    small = wall_site_mask(full, full.candidates.ids,
                           min_face_m=o.stripe_height_m + o.wall_margin_m)
    assert (small >= stripe).all() and small.sum() > stripe.sum()
    problem = place_coverage(tiny_map, sensor, min_visible=3)[0]
    assert set(problem.candidates.ids.tolist()) == set(full.candidates.ids[small].tolist())


def test_tie_share_lets_the_tie_break_trade_a_little_coverage():
    seen = np.zeros((10, 2), bool)
    seen[:, 0] = True
    seen[:9, 1] = True
    prefer_high_id = lambda ids, picks: np.asarray(ids, float)  # noqa: E731
    exact = coverage_greedy(_vis(seen), min_visible=1, tie_break=prefer_high_id)
    loose = coverage_greedy(_vis(seen), min_visible=1, tie_break=prefer_high_id, tie_share=0.15)
    tight = coverage_greedy(_vis(seen), min_visible=1, tie_break=prefer_high_id, tie_share=0.05)
    assert exact.landmark_ids == (0,) and tight.landmark_ids == (0,)
    assert loose.landmark_ids == (10, 0) and loose.share_trace[-1] == 1.0


def test_reflector_coverage_ties_by_the_lasers_uniqueness(tiny_map, tiny_sensor):
    from lmplace.errors import InputError
    from lmplace.placement.coverage import place_coverage
    from lmplace.sensing.reflector import ReflectorSensor

    refl = ReflectorSensor(max_range_m=8.0, n_beams=36)
    plain = place_coverage(tiny_map, refl, min_visible=2)[1]
    assert plain.info["tie_break"] == "lowest site id"
    _, r, _ = place_coverage(tiny_map, refl, min_visible=2, tie_sensor=tiny_sensor,
                             tie_share=0.3)
    assert r.info["tie_break"] == ("uniqueness (fast, likelihood-field), gains within 30 % "
                                   "tied")
    assert r.share_trace[-1] == 1.0
    with pytest.raises(InputError, match="share"):
        place_coverage(tiny_map, refl, tie_share=1.0)
