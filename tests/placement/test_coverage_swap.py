"""Swaps after coverage (lmplace.placement.coverage_swap): the layout's own coverage equals the
sensor's, swaps keep the covered share and never lower uniqueness, the search equals an
exhaustive reference swap search with the reference engine, and it is deterministic."""

from __future__ import annotations

import math

import numpy as np
import pytest
import yaml

from lmplace.placement.coverage import (
    coverage_greedy,
    coverage_report,
    place_coverage,
    shortlist_options,
)
from lmplace.placement.coverage_swap import SHORTLIST, LayoutCoverage, swap_search
from lmplace.sensing.reflector import ReflectorSensor
from lmplace.uniqueness import build_problem, make_engine
from lmplace.uniqueness.coverage import landmark_visibility
from lmplace.uniqueness.objectives import AverageUniqueness


def _reflector_case(tiny_map, tiny_sensor, *, separation_deg=1.0, min_visible=2, count=None):
    refl = ReflectorSensor(max_range_m=8.0, n_beams=36, min_separation_deg=separation_deg)
    problem, result, vis = place_coverage(tiny_map, refl, min_visible=min_visible,
                                          tie_sensor=tiny_sensor, count=count)
    laser = build_problem(tiny_map, tiny_sensor)
    cand = np.intersect1d(problem.candidates.ids, laser.candidates.ids)
    return problem, result, vis, laser, cand


def _layout_share(problem, ids, k, max_gdop=None) -> float:
    lay = landmark_visibility(problem, ids)
    return coverage_report(lay, ids, min_visible=k, max_gdop=max_gdop).share


def test_layout_coverage_equals_the_sensors_own_separation_test(tiny_map):
    sensor = ReflectorSensor(max_range_m=8.0, n_beams=36, min_separation_deg=12.0)
    problem = build_problem(tiny_map, sensor)
    vis = landmark_visibility(problem, resolve=False)
    rng = np.random.default_rng(4)
    bit = False
    for size in (1, 2, 5, 9, 14):
        ids = np.sort(rng.choice(vis.site_ids, size, replace=False))
        for k, gd in ((1, None), (2, None), (3, 2.5)):
            cov = LayoutCoverage(vis, vis.columns(ids), min_visible=k, max_gdop=gd,
                                 place_weights=vis.place_weights(), min_separation_rad=math.
                                 radians(12.0))
            lay = landmark_visibility(problem, ids)
            rep = coverage_report(lay, ids, min_visible=k, max_gdop=gd)
            np.testing.assert_array_equal(cov.counts, rep.counts)
            np.testing.assert_array_equal(cov.covered, rep.covered)
            bit |= bool((lay.reason == 5).any())
        # a swap's covered weight equals a fresh layout's
        out, new = int(ids[0]), int(np.setdiff1d(vis.site_ids, ids)[size])
        weight = cov.swapped(int(vis.columns([out])[0]), int(vis.columns([new])[0]))[0]
        swapped = np.sort(np.append(ids[1:], new))
        fresh = coverage_report(landmark_visibility(problem, swapped), swapped, min_visible=3,
                                max_gdop=2.5)
        assert weight / cov.w.sum() == pytest.approx(fresh.share)
    assert bit  # the separation test did hide reflectors


def _reference_swaps(problem, laser, ids, fixed, cand, k, rounds, epsilon):
    """The obvious search: for each placed landmark in order, every candidate instead of it,
    scored by a fresh reference-engine evaluation and a fresh coverage report of the layout;
    the best (lowest id among equals) that raises the average by more than ``epsilon`` and
    keeps the covered share."""
    ref = make_engine("reference", laser)
    layout = list(ids)
    value = ref.evaluate([*fixed, *layout]).average
    target = _layout_share(problem, [*fixed, *layout], k)
    swaps = []
    for _ in range(rounds):
        changed = False
        for r in list(layout):
            best = None
            for c in cand:
                if c in layout or c in fixed:
                    continue
                trial = [c if s == r else s for s in layout]
                v = ref.evaluate([*fixed, *trial]).average
                if v <= value + epsilon or _layout_share(problem, [*fixed, *trial], k) < \
                        target - 1e-12:
                    continue
                if best is None or v > best[1] + 1e-12:
                    best = (int(c), v)
            if best is not None:
                layout[layout.index(r)] = best[0]
                value = best[1]
                swaps.append((r, best[0]))
                changed = True
        if not changed:
            break
    return tuple(layout), swaps, value


@pytest.mark.parametrize("options", [{"shortlist": 10 ** 6, "near": 0}, {},
                                     shortlist_options(48)],
                         ids=["every-candidate", "default", "shortlist-48"])
def test_the_swap_search_equals_an_exhaustive_reference_search(tiny_map, tiny_sensor,
                                                               options):
    problem, result, vis, laser, cand = _reflector_case(tiny_map, tiny_sensor, count=3)
    cand = cand[::3]  # a dozen candidates keep the reference's evaluations few
    ids = tuple(s for s in result.landmark_ids)
    cand = np.union1d(cand, ids)
    # no more candidates than the default shortlist: every option scores all of them
    assert len(cand) <= SHORTLIST
    k = 2
    cov = LayoutCoverage(vis, vis.columns(ids), min_visible=k, max_gdop=None,
                         place_weights=vis.place_weights(), min_separation_rad=math.radians(1))
    session = make_engine("fast", laser).session(ids)
    got = swap_search(cov, session, AverageUniqueness(), ids, candidate_ids=cand,
                      max_rounds=2, epsilon=1e-6, **options)
    want, swaps, value = _reference_swaps(problem, laser, ids, (), [int(c) for c in cand], k,
                                          2, 1e-6)
    assert swaps  # the case has swaps to find
    assert got.landmark_ids == want
    assert [(r, c) for r, c, _ in got.swaps] == swaps
    assert got.value_after == pytest.approx(value, abs=1e-9)


def test_swaps_keep_coverage_and_never_lower_uniqueness(tiny_map, tiny_sensor):
    problem, result, vis, laser, _ = _reflector_case(tiny_map, tiny_sensor, separation_deg=8.0)
    k = 2
    before = _layout_share(problem, result.selected_ids, k)
    _, swapped, _ = place_coverage(tiny_map, problem.sensor, min_visible=k,
                                   tie_sensor=tiny_sensor, swap_rounds=3)
    done = swapped.info["swaps"]
    fast = make_engine("fast", laser)
    assert done.value_after >= done.value_before
    values = [done.value_before, *[v for _, _, v in done.swaps]]
    assert all(b > a for a, b in zip(values, values[1:], strict=False))
    assert len(swapped.selected_ids) == len(result.selected_ids)
    assert fast.evaluate(swapped.selected_ids).average == pytest.approx(done.value_after,
                                                                         abs=1e-9)
    assert fast.evaluate(result.selected_ids).average == pytest.approx(done.value_before,
                                                                        abs=1e-9)
    after = _layout_share(problem, swapped.selected_ids, k)
    assert after >= before - 1e-12 and done.share_after == pytest.approx(after)
    assert swapped.share_trace[-1] == pytest.approx(after)
    # deterministic: the same run again gives the same swaps
    again = place_coverage(tiny_map, problem.sensor, min_visible=k, tie_sensor=tiny_sensor,
                           swap_rounds=3)[1]
    assert again.selected_ids == swapped.selected_ids
    assert again.info["swaps"].swaps == done.swaps


def test_installed_landmarks_are_never_swapped_and_a_partial_share_is_kept(tiny_map,
                                                                           tiny_sensor):
    refl = ReflectorSensor(max_range_m=8.0, n_beams=36)
    problem = build_problem(tiny_map, refl)
    vis = landmark_visibility(problem, resolve=False)
    first = coverage_greedy(vis, min_visible=3, count=2,
                            candidate_ids=problem.candidates.ids).landmark_ids
    existing = first[:1]
    _, r, _ = place_coverage(tiny_map, refl, min_visible=3, tie_sensor=tiny_sensor,
                             existing_ids=existing, count=2, swap_rounds=2)
    done = r.info["swaps"]
    assert r.existing_ids == existing and existing[0] not in [s for s, _, _ in done.swaps]
    assert done.share_after >= done.share_before - 1e-12 and done.share_before < 1.0
    assert r.selected_ids[0] == existing[0] and len(r.selected_ids) == 3
    assert _layout_share(problem, r.selected_ids, 3) == pytest.approx(done.share_after)


def test_a_shortlist_scores_fewer_candidates_and_keeps_the_rule(tiny_map, tiny_sensor):
    problem, result, vis, laser, _ = _reflector_case(tiny_map, tiny_sensor, separation_deg=8.0)
    k = 2
    before = _layout_share(problem, result.selected_ids, k)
    runs = {size: place_coverage(tiny_map, problem.sensor, min_visible=k,
                                 tie_sensor=tiny_sensor, swap_rounds=3,
                                 swap_shortlist=size)[1] for size in (1, 2, None, 10 ** 6)}
    scored = {size: r.info["swaps"].info["scored"] for size, r in runs.items()}
    assert scored[1] < scored[None] and scored[2] <= scored[None] <= scored[10 ** 6]
    fast = make_engine("fast", laser)
    for r in runs.values():
        done = r.info["swaps"]
        assert done.value_after >= done.value_before
        assert fast.evaluate(r.selected_ids).average == pytest.approx(done.value_after,
                                                                      abs=1e-9)
        assert _layout_share(problem, r.selected_ids, k) >= before - 1e-12
    assert shortlist_options(24) == {"shortlist": 24, "near": 12}
    assert shortlist_options(1) == {"shortlist": 1, "near": 0}
    from lmplace.errors import InputError

    for bad in (0, -3, 2.5, True):
        with pytest.raises(InputError, match="swap_shortlist"):
            place_coverage(tiny_map, problem.sensor, min_visible=k, tie_sensor=tiny_sensor,
                           swap_rounds=1, swap_shortlist=bad)


def test_swaps_need_a_likelihood_field_uniqueness(tiny_map):
    from lmplace.errors import InputError

    with pytest.raises(InputError, match="likelihood-field"):
        place_coverage(tiny_map, ReflectorSensor(), min_visible=2, swap_rounds=1)
    with pytest.raises(ValueError, match="max_rounds"):
        swap_search(None, None, None, (), candidate_ids=(), max_rounds=-1)


def test_place_swaps_from_the_cli(tmp_path, capsys):
    from lmplace.cli import main
    from lmplace.maps.ros import write_ros_map
    from lmplace.testing import make_tiny_grid

    grid = write_ros_map(make_tiny_grid(), tmp_path / "map" / "map.yaml")
    out = tmp_path / "out"
    args = ["place", str(grid), "--sensor", "reflector", "--objective", "coverage",
            "--min-visible", "2", "--max-range", "8", "--tie-sensor", "likelihood-field",
            "--beams", "19", "--swap-rounds", "2", "-o", str(out)]
    assert main(args) == 0
    text = " ".join(capsys.readouterr().out.split())  # the console wraps long lines
    assert "swaps: " in text and "average uniqueness" in text
    doc = yaml.safe_load((out / "landmarks.yaml").read_text())
    assert doc["uniqueness_after_swaps"] >= doc["uniqueness_before_swaps"]
    assert doc["objective_after"] >= doc["objective_before"] or doc["objective_after"] == 1.0
    rows = (out / "swaps.csv").read_text().splitlines()
    assert rows[0] == "swap,removed_site_id,added_site_id,uniqueness_avg"
    assert len(rows) == doc["swaps"] + 2
    assert main(["place", str(grid), "--sensor", "reflector", "--objective", "coverage",
                 "--swap-rounds", "1", "-o", str(tmp_path / "o2")]) == 2
    assert "--tie-sensor likelihood-field" in capsys.readouterr().err
    assert main(["place", str(grid), "--swap-rounds", "1", "-o", str(tmp_path / "o3")]) == 2
    assert "apply only to --objective coverage" in capsys.readouterr().err
    coverage = args[:-2]
    assert main([*coverage, "--swap-shortlist", "4", "-o", str(tmp_path / "o4")]) == 0
    assert yaml.safe_load((tmp_path / "o4" / "landmarks.yaml").read_text())["swap_rounds"] >= 1
    capsys.readouterr()
    assert main([*coverage, "--swap-shortlist", "0", "-o", str(tmp_path / "o5")]) == 2
    assert "--swap-shortlist" in capsys.readouterr().err
    at = coverage.index("--swap-rounds")
    no_rounds = coverage[:at] + coverage[at + 2:]
    assert main([*no_rounds, "--swap-shortlist", "4", "-o", str(tmp_path / "o6")]) == 2
    assert "give --swap-rounds" in " ".join(capsys.readouterr().err.split())
