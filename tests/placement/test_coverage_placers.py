"""The placers of the integrator's rules: ``coverage`` (coverage first, the rule raised past full
coverage) and ``coverage-uniqueness`` (coverage, then the greedy on uniqueness until the
gradient rule stops), on a tiny map with the reflector judging coverage; and the CLI."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from lmplace.cli import main
from lmplace.maps.ros import write_ros_map
from lmplace.placement import build_placement_problem
from lmplace.placement.coverage import place_coverage
from lmplace.registry import get_registry
from lmplace.testing import make_tiny_grid


@pytest.fixture(scope="module")
def problem():
    from lmplace.maps.grid import OccupancyGridMap

    reg = get_registry()
    m = OccupancyGridMap(make_tiny_grid(), 0.5)
    sensor = reg.create("sensor", "likelihood-field", n_beams=21, max_range_m=6.0)
    return build_placement_problem(m, sensor, objective=reg.create("objective", "avg"))


def _place(problem, name, **options):
    options.setdefault("swap_rounds", 0)  # the greedy alone (swaps: tests/study)
    return get_registry().create("placer", name, coverage_sensor="reflector",
                                 tie_break="site", **options).place(problem, None)


def test_coverage_placer_is_the_coverage_greedy_and_raises_the_rule_past_full_coverage(problem):
    reflector = get_registry().create("sensor", "reflector")
    _, plain, _ = place_coverage(problem.map, reflector, min_visible=2,
                                 allowed_site_ids=problem.candidates.ids, tie_break=None)
    own = _place(problem, "coverage", min_visible=2)
    assert own.landmark_ids == plain.landmark_ids and own.info["min_visible_final"] == 2
    more = _place(problem, "coverage", min_visible=2, count=len(plain.landmark_ids) + 3)
    assert len(more.landmark_ids) == len(plain.landmark_ids) + 3
    assert more.landmark_ids[:len(plain.landmark_ids)] == plain.landmark_ids
    assert more.info["min_visible_final"] > 2  # redundancy, not uniqueness
    fewer = _place(problem, "coverage", min_visible=2, count=2)
    assert fewer.landmark_ids == plain.landmark_ids[:2]


def test_coverage_uniqueness_covers_first_then_raises_uniqueness_until_the_rule_stops(problem):
    cov = _place(problem, "coverage", min_visible=2)
    both = _place(problem, "coverage-uniqueness", min_visible=2, epsilon=0.05)
    n = len(cov.landmark_ids)
    assert both.landmark_ids[:n] == cov.landmark_ids
    assert both.info["uniqueness_picks"] == len(both.landmark_ids) - n > 0
    # the continuation is the greedy with the coverage picks installed, gradient rule intact
    trace = both.objective_trace
    assert np.all(np.diff(trace[n:]) * problem.n_candidates >= 0.05 - 1e-9)
    assert trace[-1] > trace[n]
    exact = _place(problem, "coverage-uniqueness", min_visible=2, count=n + 1)
    assert exact.landmark_ids == both.landmark_ids[:n + 1]


def test_bad_rule_options_are_refused():
    from lmplace.errors import InputError

    with pytest.raises(InputError, match="min_visible"):
        get_registry().create("placer", "coverage", min_visible=0)
    with pytest.raises(InputError, match="tie_break"):
        get_registry().create("placer", "coverage-uniqueness", tie_break="best")
    for bad in ({"swap_rounds": -1}, {"swap_rounds": 1.5}, {"swap_shortlist": 0},
                {"swap_rounds": 0, "swap_shortlist": 8}):
        with pytest.raises(InputError, match=next(iter(bad)) if len(bad) == 1 else
                           "swap_shortlist"):
            get_registry().create("placer", "coverage", **bad)


def test_swaps_need_the_problem_sensor_to_be_a_likelihood_field():
    from lmplace.errors import InputError
    from lmplace.maps.grid import OccupancyGridMap
    from lmplace.placement.coverage_placers import swap_rounds_for

    reg = get_registry()
    m = OccupancyGridMap(make_tiny_grid(), 0.5)
    own = build_placement_problem(m, reg.create("sensor", "reflector"),
                                  objective=reg.create("objective", "avg"), engine="landmark")
    assert swap_rounds_for(own, None) == 0  # nothing for swaps to raise: off by default
    with pytest.raises(InputError, match="swap_rounds"):
        reg.create("placer", "coverage", min_visible=2, swap_rounds=1).place(own, None)


def test_place_cli_with_the_coverage_uniqueness_placer(tmp_path):
    path = write_ros_map(make_tiny_grid(), tmp_path / "map.yaml")
    out = tmp_path / "out"
    code = main(["place", str(path), "--placer", "coverage-uniqueness", "--min-visible", "2",
                 "--beams", "21", "--max-range", "6", "--out", str(out)])
    assert code in (0, None)
    doc = yaml.safe_load((out / "landmarks.yaml").read_text())
    assert doc["placer"] == "coverage-uniqueness"
    assert doc["objective_after"] > doc["objective_before"] and len(doc["landmarks"]) >= 2


def test_coverage_placers_meet_the_placer_contract(problem):
    from lmplace.testing import check_placer

    for name in ("coverage", "coverage-uniqueness"):
        check_placer(get_registry().create("placer", name, coverage_sensor="reflector",
                                           tie_break="site", min_visible=2), problem)
