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


def _reference_pair_move(problem, ref, vis, layout, cand, k, value, target, epsilon, tries,
                         r1, r2):
    """The obvious pair move for ``(r1, r2)``: every candidate ``c1`` by the average of the
    layout less both plus ``c1`` (fresh reference evaluations, descending, lowest id first);
    the first ``tries`` of them from which some candidate can restore the target (one landmark
    adds at most one to a place's count, judged on a fresh coverage report) are examined, each
    with every second candidate ``c2`` by a fresh evaluation and a fresh report; the best pair
    that raises the average by more than ``epsilon`` and meets the target."""
    base = [s for s in layout if s not in (r1, r2)]
    pool = [int(c) for c in cand if c not in layout]
    w = vis.place_weights()
    w = w / w.sum()
    firsts = sorted(pool, key=lambda c: (-ref.evaluate([*base, c]).average, c))
    best, examined = None, 0
    for c1 in firsts:
        if examined >= tries:
            break
        lay = landmark_visibility(problem, [*base, c1])
        rep = coverage_report(lay, [*base, c1], min_visible=k)
        need = target - rep.share
        seen = vis.visible
        short = ~rep.covered & (rep.counts >= k - 1)
        seconds = [c for c in pool if c != c1 and (
            need <= 0 or float(np.dot(w, short & seen[:, vis.columns([c])[0]])) >=
            need - 1e-9)]
        if not seconds:
            continue
        examined += 1
        found = None
        for c2 in seconds:
            v = ref.evaluate([*base, c1, c2]).average
            if v <= value + epsilon or _layout_share(problem, [*base, c1, c2], k) < \
                    target - 1e-12:
                continue
            if found is None or v > found[0] + 1e-12 or (abs(v - found[0]) <= 1e-12 and
                                                        c2 < found[2]):
                found = (v, c1, c2)
        if found is not None and (best is None or found[0] > best[0] + 1e-12):
            best = found
    return best


def _reference_search(problem, laser, vis, ids, cand, k, rounds, epsilon, pair_near, tries):
    """:func:`_reference_swaps` with pair moves: after a round without a single swap, each
    placed landmark (in order) with each of its ``pair_near`` nearest placed ones (distance,
    then id; each unordered pair once a round), the first pair move that gains made."""
    ref = make_engine("reference", laser)
    layout, swaps, value = list(ids), [], ref.evaluate(list(ids)).average
    target = _layout_share(problem, layout, k)
    for _ in range(rounds):
        after, done, value = _reference_swaps(problem, laser, tuple(layout), (), cand, k, 1,
                                              epsilon)
        layout = list(after)
        swaps += done
        if done:
            continue
        tried = set()
        for r1 in list(layout):
            if r1 not in layout:
                continue
            xy = vis.landmark_xy
            others = sorted((s for s in layout if s != r1), key=lambda s: (
                float(np.hypot(*(xy[vis.columns([s])[0]] - xy[vis.columns([r1])[0]]))), s))
            for r2 in others[:pair_near]:
                if (min(r1, r2), max(r1, r2)) in tried:
                    continue
                tried.add((min(r1, r2), max(r1, r2)))
                move = _reference_pair_move(problem, ref, vis, layout, cand, k, value, target,
                                            epsilon, tries, r1, r2)
                if move is not None:
                    value, c1, c2 = move
                    layout[layout.index(r1)], layout[layout.index(r2)] = c1, c2
                    swaps += [(r1, c1), (r2, c2)]
                    done = True
                    break
        if not done:
            break
    return tuple(layout), swaps, value


def test_pair_moves_equal_an_exhaustive_reference_search(tiny_map, tiny_sensor):
    """Pair moves (remove two nearby, add two) past the single swaps' local optimum: the fast
    search with every candidate scored equals the obvious search with fresh reference-engine
    evaluations and fresh coverage reports, its values equal a fresh engine's, it keeps the
    covered share, and it is deterministic."""
    problem, result, vis, laser, cand = _reflector_case(tiny_map, tiny_sensor, min_visible=3,
                                                        count=5)
    ids = tuple(result.landmark_ids)
    cand = np.union1d(cand[::4], ids)
    k = 3

    def run(pair_near):
        cov = LayoutCoverage(vis, vis.columns(ids), min_visible=k, max_gdop=None,
                             place_weights=vis.place_weights(),
                             min_separation_rad=math.radians(1))
        session = make_engine("fast", laser).session(ids)
        return swap_search(cov, session, AverageUniqueness(), ids, candidate_ids=cand,
                           max_rounds=6, epsilon=1e-6, shortlist=10 ** 6, near=0,
                           pair_near=pair_near, pair_tries=2)

    single, got = run(0), run(2)
    assert got.info["pair_moves"]  # the case has pair moves to find
    assert got.value_after > single.value_after + 1e-3  # past the single swaps' optimum
    want, swaps, value = _reference_search(problem, laser, vis, ids, [int(c) for c in cand],
                                           k, 6, 1e-6, 2, 2)
    assert got.landmark_ids == want
    assert [(r, c) for r, c, _ in got.swaps] == swaps
    assert got.value_after == pytest.approx(value, abs=1e-9)
    fresh = make_engine("fast", laser).evaluate(got.landmark_ids).average
    assert fresh == pytest.approx(got.value_after, abs=1e-9)
    assert _layout_share(problem, got.landmark_ids, k) >= got.share_before - 1e-12
    assert run(2).swaps == got.swaps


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
                 "--tie-sensor", "none", "--swap-rounds", "1", "-o", str(tmp_path / "o2")]) == 2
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
    no_rounds = [*coverage[:at], "--swap-rounds", "0", *coverage[at + 2:]]
    assert main([*no_rounds, "--swap-shortlist", "4", "-o", str(tmp_path / "o6")]) == 2
    assert "give --swap-rounds" in " ".join(capsys.readouterr().err.split())


def test_the_issues_command_swaps_by_default_and_the_old_runs_stay_reachable(tmp_path,
                                                                             capsys):
    """``place MAP --sensor reflector --objective coverage``: ties and swaps by the laser's
    uniqueness without extra flags; ``--swap-pairs 2`` adds pair moves; ``--swap-rounds 0`` is
    the greedy with laser ties alone, ``--tie-sensor none`` the greedy with lowest-id ties (the
    old default), all with the same count."""
    from lmplace.cli import main
    from lmplace.maps.ros import write_ros_map
    from lmplace.testing import make_tiny_grid

    grid = write_ros_map(make_tiny_grid(), tmp_path / "map" / "map.yaml")
    base = ["place", str(grid), "--sensor", "reflector", "--objective", "coverage",
            "--min-visible", "3", "--max-range", "8", "--beams", "36"]
    runs = {}
    for name, extra in (("default", []), ("no swaps", ["--swap-rounds", "0"]),
                        ("old", ["--tie-sensor", "none"]),
                        ("pairs", ["--swap-pairs", "2"])):
        assert main([*base, *extra, "-o", str(tmp_path / name)]) == 0
        text = " ".join(capsys.readouterr().out.split())
        doc = yaml.safe_load((tmp_path / name / "landmarks.yaml").read_text())
        runs[name] = (text, doc, (tmp_path / name / "swaps.csv").is_file())
    text, doc, wrote = runs["default"]
    assert "ties by uniqueness (fast, likelihood-field)" in text and "0 pair moves" in text
    assert wrote and doc["swap_rounds"] >= 1 and doc["swap_pair_moves"] == 0
    assert doc["uniqueness_after_swaps"] >= doc["uniqueness_before_swaps"]
    text, doc, wrote = runs["no swaps"]
    assert "ties by uniqueness (fast, likelihood-field)" in text and not wrote
    assert "swaps" not in doc
    text, doc, wrote = runs["old"]
    assert "ties by lowest site id" in text and not wrote
    counts = {name: len(d["landmarks"]) for name, (_, d, _) in runs.items()}
    assert counts["default"] == counts["no swaps"] == counts["pairs"], counts
    # the same greedy layout before the swaps; pair moves only after the single swaps stop
    pairs = runs["pairs"][1]
    assert pairs["uniqueness_before_swaps"] == runs["default"][1]["uniqueness_before_swaps"]
    assert pairs["uniqueness_after_swaps"] >= runs["default"][1]["uniqueness_after_swaps"]
