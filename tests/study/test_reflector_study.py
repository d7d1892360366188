"""Studies under the reflector localizer: a tiny study end to end (layouts placed with the
laser's uniqueness, coverage judged by the reflector, fixes recorded per scan, the fix table
with the trajectory as the unit), and the false-fix metric on a symmetric constellation where
a single scan cannot tell the truth from its mirror."""

from __future__ import annotations

import csv
import json
import math
import textwrap

import numpy as np
import pytest

from lmplace.localization.reflector import ConstellationMatcher
from lmplace.study.reflector import (
    FIX_COLUMNS,
    fix_outcome,
    fix_tables,
    is_wrong,
    trajectory_metrics,
)


@pytest.fixture
def reflector_spec(tmp_path, tiny_map):
    path = tmp_path / "reflector.toml"
    path.write_text(textwrap.dedent(f"""
        name = "tiny-reflector"
        seed = 5

        [[environments]]
        map = "{tiny_map.relative_to(tmp_path)}"
        name = "rooms"

        [sensor]
        plugin = "reflector"
        max_range_m = 10.0
        false_negative_rate = 0.05
        false_positive_rate = 0.002

        [placement]
        placers = ["coverage-uniqueness", "coverage", "random"]
        counts = "auto"
        count_placer = "coverage-uniqueness"

        [placement.sensor]
        plugin = "likelihood-field"
        n_beams = 21
        max_range_m = 6.0

        [placement.options.coverage-uniqueness]
        coverage_sensor = "reflector"
        coverage_sensor_options = {{max_range_m = 10.0}}
        tie_break = "site"
        min_visible = 2
        swap_rounds = 0  # with swaps its gradient rule adds none here: the coverage layout

        [placement.options.coverage]
        coverage_sensor = "reflector"
        coverage_sensor_options = {{max_range_m = 10.0}}
        tie_break = "site"
        min_visible = 2

        [localization]
        plugin = "reflector"
        particles = 20
        trajectories = 3
        steps = 4
        report_steps = [2, 4]

        [executor]
        plugin = "serial"
    """))
    return path


def test_tiny_reflector_study_end_to_end(reflector_spec, tmp_path):
    from lmplace.localization.trials import path_trial
    from lmplace.maps import load_map
    from lmplace.registry import get_registry
    from lmplace.study.report import make_report
    from lmplace.study.runner import run_study
    from lmplace.study.spec import load_spec

    spec = load_spec(reflector_spec)
    assert spec.placement_sensor == "likelihood-field" and spec.localizer == "reflector"
    out = tmp_path / "out"
    run = run_study(spec, out)
    layouts = {r["placer"]: r for r in json.loads((out / "layouts.json").read_text())}
    count = json.loads((out / "layouts" / "rooms" / "count.json").read_text())["count"]
    assert {r["count"] for r in layouts.values()} == {count}
    assert len(layouts["coverage-uniqueness"]["site_ids"]) == count
    assert run.n_trials == 3 * 3 and run.n_run == 9
    saved = json.loads((out / "layouts" / "rooms" / f"coverage-{count}.json").read_text())
    assert saved["info"]["swap_rounds"] >= 1  # the coverage placer swapped (its default)
    with (out / "results.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 9 * 4 and set(FIX_COLUMNS) <= set(rows[0])
    for r in rows:
        assert int(r["scan_fix"]) + int(r["scan_false"]) + int(r["scan_refused"]) <= 1
        assert int(r["fix_wrong"]) <= int(r["tracking"])
        # a reported fix is wrong exactly when the estimate is off by the thresholds
        wrong = float(r["error_m"]) > 1.0 or float(r["heading_error_deg"]) > 10.0
        assert int(r["fix_wrong"]) == int(bool(int(r["tracking"])) and wrong)
    # same seeds as every study's path trial: the estimates are path_trial's
    layout = layouts["coverage"]
    m = load_map(str(out / ".." / "maps" / "rooms.yaml"), working_resolution_m=0.5)
    sensor = get_registry().create("sensor", "reflector", **spec.sensor_options)
    trace = path_trial(m, sensor, layout["site_ids"], seed=spec.seed, trajectory=1, steps=4,
                       particles=20, make_localizer=get_registry().get(
                           "localizer", "reflector").factory)
    mine = sorted((r for r in rows if r["placer"] == "coverage" and r["trajectory"] == "1"),
                  key=lambda r: int(r["step"]))
    np.testing.assert_allclose([float(r["error_m"]) for r in mine], trace.error_m, atol=1e-9)
    report = make_report(out)
    text = report.markdown.read_text()
    assert "## Fixes" in text and "Unit: the trajectory" in text
    with (out / "report" / "fix_summary.csv").open() as fh:
        summary = list(csv.DictReader(fh))
    assert {r["placer"] for r in summary} == {"coverage-uniqueness", "coverage", "random"}
    assert all(r["n"] == "3" and r["unit"] == "trajectory" and r["scans"] == "12"
               for r in summary)
    again = run_study(spec, out)  # resume: nothing is run twice
    assert again.n_run == 0


def test_reflector_study_placers_swap_as_the_place_cli_does(tmp_path):
    """The study's coverage placers end with the swaps of ``place --objective coverage``: with
    the same flags on a tiny map the same layout (and the swaps change it)."""
    import yaml

    from lmplace.cli import main
    from lmplace.maps import load_map
    from lmplace.maps.ros import write_ros_map
    from lmplace.placement import build_placement_problem
    from lmplace.registry import get_registry
    from lmplace.testing import make_tiny_grid

    path = write_ros_map(make_tiny_grid(), tmp_path / "map.yaml")
    out = tmp_path / "out"
    code = main(["place", str(path), "--sensor", "reflector", "--objective", "coverage",
                 "--min-visible", "2", "--tie-sensor", "likelihood-field", "--swap-rounds", "2",
                 "--swap-shortlist", "6", "--out", str(out)])
    assert code in (0, None)
    doc = yaml.safe_load((out / "landmarks.yaml").read_text())
    cli_ids = tuple(int(r["id"]) for r in doc["landmarks"])
    assert doc["swaps"] >= 1
    reg = get_registry()
    m = load_map(str(path), working_resolution_m=0.5)
    problem = build_placement_problem(m, reg.create("sensor", "likelihood-field"),
                                      objective=reg.create("objective", "avg"))

    def place(name, **options):
        return reg.create("placer", name, coverage_sensor="reflector", min_visible=2,
                          **options).place(problem, None)

    swapped = place("coverage", swap_rounds=2, swap_shortlist=6)
    assert swapped.landmark_ids == cli_ids
    assert swapped.info["swaps"] == doc["swaps"] and swapped.info["swap_stop"] == doc["swap_stop"]
    assert swapped.info["uniqueness_after_swaps"] == pytest.approx(
        doc["uniqueness_after_swaps"], abs=1e-6)
    assert place("coverage", swap_rounds=0).landmark_ids != cli_ids  # the swaps did something
    from lmplace.placement.coverage_swap import SWAP_ROUNDS

    assert place("coverage").info["swap_rounds"] <= SWAP_ROUNDS  # on by default here
    # coverage-uniqueness starts from the same swapped layout
    both = place("coverage-uniqueness", swap_rounds=2, swap_shortlist=6, epsilon=0.05)
    assert both.landmark_ids[:len(cli_ids)] == cli_ids


def _observe(xy, pose):
    d = np.asarray(xy, float) - pose[:2]
    return np.hypot(d[:, 0], d[:, 1]), np.arctan2(d[:, 1], d[:, 0]) - pose[2]


def test_false_fix_metric_on_a_symmetric_constellation():
    # a 12 x 6 m rectangle of reflectors: a scan from a pose is the scan from its mirror
    # (turned by 180° about the centre), so one scan cannot tell them apart
    xy = np.array([[0, 0], [12, 0], [12, 6], [0, 6]], float)
    poses = [np.array([3.0, 2.0, 0.4]), np.array([5.0, 1.0, -1.0]), np.array([2.0, 4.5, 2.5])]
    refusing = ConstellationMatcher(xy, max_range_m=30.0)
    guessing = ConstellationMatcher(xy, max_range_m=30.0, ambiguity_log_ratio=0.0)
    for pose in poses:
        mirror = np.array([12 - pose[0], 6 - pose[1], pose[2] + math.pi])
        r, b = _observe(xy, pose)
        rm, bm = _observe(xy, mirror)  # the same scan (as a set of detections)
        np.testing.assert_allclose(sorted(zip(rm, np.mod(bm, 2 * math.pi), strict=True)),
                                   sorted(zip(r, np.mod(b, 2 * math.pi), strict=True)),
                                   atol=1e-9)
        # the matcher refuses: neither a fix nor a false fix
        assert fix_outcome(refusing.match(r, b), pose) == "refused"
        assert fix_outcome(refusing.match(r, b), mirror) == "refused"
        # a matcher that takes its best guess takes one pose for both: for one of the two
        # places it is a false fix, and the metric says which
        fix = guessing.match(r, b)
        assert fix.pose is not None
        outcomes = {fix_outcome(fix, pose), fix_outcome(fix, mirror)}
        assert outcomes == {"fix", "false"}
    assert not is_wrong([0.0, 0.0, 0.0], [0.9, 0.0, math.radians(9)])
    assert is_wrong([0.0, 0.0, 0.0], [1.1, 0.0, 0.0])
    assert is_wrong([0.0, 0.0, 0.0], [0.0, 0.0, math.radians(11)])


def _rows(tracking, wrong, err, scan_false=None, trajectory=0, placer="p"):
    n = len(tracking)
    sf = scan_false or [0] * n
    return [{"environment": "e", "placer": placer, "count": 3, "trajectory": trajectory,
             "run": 0, "step": t + 1, "tracking": tracking[t], "fix_wrong": wrong[t],
             "error_m": err[t], "scan_fix": 1 - sf[t], "scan_false": sf[t],
             "scan_refused": 0, "layout": f"{placer}-3"} for t in range(n)]


def test_route_metrics_of_constructed_runs():
    m = trajectory_metrics(_rows([0, 1, 1, 0, 1], [0, 1, 0, 0, 0],
                                 [9.0, 5.0, 0.1, 3.0, 0.3]))
    assert m["first_fix"] == 3  # the first *correct* fix; the wrong one at step 2 is not
    assert m["first_wrong"] == 1.0  # the first fix reported was wrong
    assert m["route_false"] == pytest.approx(1 / 5)
    assert m["lost"] == pytest.approx(1 / 2)  # after step 3: lost at 4, right at 5
    assert m["rmse_m"] == pytest.approx(0.3)
    never = trajectory_metrics(_rows([0, 0], [0, 0], [4.0, 4.0]))
    assert math.isnan(never["first_fix"]) and math.isnan(never["first_wrong"])


def test_fix_table_has_the_trajectory_as_unit():
    # two trajectories of 4 scans: one false single-scan fix in the first, none in the second
    rows = (_rows([1] * 4, [0] * 4, [0.1] * 4, [1, 0, 0, 0], 0)
            + _rows([1] * 4, [0] * 4, [0.1] * 4, [0, 0, 0, 0], 1)
            + _rows([1] * 2, [0] * 2, [0.1] * 2, [1, 1], 0, "coverage-uniqueness")
            + _rows([1] * 2, [0] * 2, [0.1] * 2, [0, 0], 1, "coverage-uniqueness"))
    t = fix_tables(rows)
    s = {r["placer"]: r for r in t["summary"]}
    assert s["p"]["n"] == 2 and s["p"]["scans"] == 8 and s["p"]["scan_false_count"] == 1
    assert s["p"]["scan_false"] == pytest.approx((0.25 + 0.0) / 2)
    # the mean of trajectory means, not of the 6 pooled scans (2 of 6)
    assert s["coverage-uniqueness"]["scan_false"] == pytest.approx((1.0 + 0.0) / 2)
    test = [x for x in t["tests"] if x["metric"] == "scan_false"][0]
    assert test["units"] == 2 and test["versus"] == "p"


@pytest.mark.parametrize("table, expect", [
    ('[placement.sensor]\nplugin = "nope"\n', "placement.sensor.plugin"),
    ('[placement.sensor]\nplugin = "likelihood-field"\nfov_degg = 90\n', "fov_degg"),
    ('[placement.sensor]\nn_beams = 9\n', "placement.sensor.plugin"),
    ('[placement]\ncount_placer = "coverage"\n', "placement.count_placer"),
])
def test_placement_sensor_and_count_placer_are_checked_at_load(tmp_path, table, expect):
    from lmplace.errors import InputError
    from lmplace.study.spec import load_spec

    path = tmp_path / "s.toml"
    path.write_text('[[environments]]\nsynthetic = "symmetric"\n' + table)
    with pytest.raises(InputError, match=expect):
        load_spec(path)
