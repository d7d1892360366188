"""The report's units: trajectories as the unit, one converged definition, deterministic
placers shown once, and old study folders read with a note (issue #22)."""

from __future__ import annotations

import numpy as np
import pytest

from lmplace.study.comparisons import paired_comparisons, summarize
from lmplace.study.report import _migrate, layout_duplicates
from lmplace.study.runner import Layout, baseline_seeds, is_deterministic, mark_duplicates
from lmplace.study.spec import StudySpec


def _rows(n_traj=6, runs=3, seeds=None, seed=0):
    """Synthetic result rows: greedy, random (``seeds`` layouts), none; one step."""
    rng = np.random.default_rng(seed)
    rows = []
    seeds = seeds or {"greedy": 1, "random": 2, "none": 1}
    for placer, k in seeds.items():
        for s in range(k):
            for i in range(n_traj):
                for j in range(runs):
                    rows.append({"environment": "e", "placer": placer,
                                 "count": 0 if placer == "none" else 4, "trajectory": i,
                                 "run": j, "step": 3,
                                 "fraction_within": float(rng.random() < 0.6) * rng.random(),
                                 "layout": f"{placer}-{4}" + (f"-s{s}" if s else ""),
                                 "seed_index": s, "mode": ""})
    return rows


def test_tests_and_summary_state_the_unit_and_use_one_converged_definition():
    rows = _rows()
    tests = paired_comparisons(rows, {3})
    summary = {(r["placer"], r["count"]): r for r in summarize(rows)}
    for t in tests:
        assert (t["unit"], t["units"], t["runs_per_unit"], t["pairs"]) == (
            "trajectory", 6, 3, 18)
        assert t["family"] == 2
        other = summary[(t["versus"], 0 if t["versus"] == "none" else 4)]
        assert t["converged"] == pytest.approx(summary[("greedy", 4)]["converged"])
        assert t["versus_converged"] == pytest.approx(other["converged"])
        assert t["versus_mean"] == pytest.approx(other["mean"])
    r = summary[("random", 4)]
    assert (r["unit"], r["n"], r["runs_per_unit"], r["seeds"]) == ("trajectory", 6, 3, 2)
    # by hand: converged = the per-run 0/1 indicator, averaged over seeds, runs, trajectories
    ind = [x["fraction_within"] >= 0.5 for x in rows if x["placer"] == "random"]
    assert r["converged"] == pytest.approx(np.mean(ind))


def test_the_test_is_on_trajectory_means():
    rows = _rows(n_traj=8, runs=4, seeds={"greedy": 1, "none": 1}, seed=2)
    t = paired_comparisons(rows, {3})[0]
    a = {(r["trajectory"], r["run"]): r["fraction_within"] for r in rows if r["placer"] == "greedy"}
    b = {(r["trajectory"], r["run"]): r["fraction_within"] for r in rows if r["placer"] == "none"}
    means = np.array([np.mean([a[i, j] - b[i, j] for j in range(4)]) for i in range(8)])
    from scipy import stats

    assert t["p_w"] == pytest.approx(stats.wilcoxon(means).pvalue)
    assert t["difference"] == pytest.approx(means.mean())


def test_space_is_deterministic_and_placed_once():
    spec = StudySpec.__new__(StudySpec)
    object.__setattr__(spec, "baseline_seeds", 3)
    assert is_deterministic("space") and is_deterministic("min-u")
    assert not is_deterministic("random") and not is_deterministic("contour")
    assert baseline_seeds(spec, "space") == 1 and baseline_seeds(spec, "random") == 3
    assert not is_deterministic("no-such-placer")


def test_equal_deterministic_layouts_are_one_layout():
    lays = [Layout("e", "none", 0, ()), Layout("e", "greedy", 3, (5, 1, 9)),
            Layout("e", "min-u", 3, (1, 5, 9)), Layout("e", "space", 3, (1, 5, 8)),
            Layout("e", "random", 3, (1, 5, 9)), Layout("f", "min-u", 3, (1, 5, 9))]
    marked = {(x.environment, x.placer): x.same_as for x in mark_duplicates(lays)}
    assert marked == {("e", "none"): None, ("e", "greedy"): None, ("e", "min-u"): "greedy-3",
                      ("e", "space"): None, ("e", "random"): None, ("f", "min-u"): None}


def test_an_old_folder_is_read_with_notes():
    """A folder of an older version: space placed 3 times (copies), min-u equal to greedy and
    run, no ``same_as`` in layouts.json. The report leaves the copies and the duplicate out."""
    layouts = [{"environment": "e", "placer": "greedy", "count": 4, "seed_index": 0,
                "site_ids": [3, 1]},
               {"environment": "e", "placer": "min-u", "count": 4, "seed_index": 0,
                "site_ids": [1, 3]}]
    layouts += [{"environment": "e", "placer": "space", "count": 4, "seed_index": s,
                 "site_ids": [2, 7]} for s in range(3)]
    assert layout_duplicates(layouts) == {("e", "min-u", 4): "greedy-4"}
    rows = _rows(seeds={"greedy": 1, "min-u": 1, "space": 3, "none": 1})
    kept, notes = _migrate(rows, layouts)
    assert {(r["placer"], r["seed_index"]) for r in kept} == {
        ("greedy", 0), ("space", 0), ("none", 0)}
    assert len(notes) == 2
    assert "space is deterministic" in notes[0] and "space-4-s1, space-4-s2" in notes[0]
    assert "min-u places the same 4 landmarks as greedy-4" in notes[1]
    tests = paired_comparisons(kept, {3})
    assert {t["versus"] for t in tests} == {"space", "none"}
    # a new folder says so itself
    new = [dict(layouts[1], same_as="greedy-4"), layouts[0]]
    assert layout_duplicates(new) == {("e", "min-u", 4): "greedy-4"}


def _log_spec(**env):
    base = {"name": "fr", "log": "/x/fr.log.gz", "parts": 4, "modes": ["global", "tracking"],
            "simulate": True, "simulate_tracking": False, "tracking_runs": 5,
            "tracking_particles": 100}
    return {"name": "s", "seed": 1, "trajectories": 7, "runs": 3, "particles": 10, "steps": 2,
            "radius_m": 1.5, "resolution_m": 0.5, "n_theta": 4, "report_steps": [2],
            "environments": [{**base, **env}, {"name": "sym", "log": None}]}


def test_expected_trials_follow_the_spec():
    from lmplace.study.report import completeness, expected_trials

    layouts = [{"environment": e, "placer": p, "count": c, "seed_index": s, "site_ids": ids,
                "same_as": same}
               for e, p, c, s, ids, same in (
                   ("fr", "none", 0, 0, [], None), ("fr", "greedy", 3, 0, [1, 2, 3], None),
                   ("fr", "min-u", 3, 0, [1, 2, 3], "greedy-3"),
                   ("fr", "random", 3, 1, [4, 5, 6], None), ("sym", "greedy", 3, 0, [1], None))]
    want = expected_trials(_log_spec(), layouts)
    assert want == {
        ("fr", "none-0", "global", "real"): 12, ("fr", "none-0", "global", "sim"): 12,
        ("fr", "none-0", "tracking", "real"): 5,
        ("fr", "greedy-3", "global", "real"): 12, ("fr", "greedy-3", "global", "sim"): 12,
        ("fr", "greedy-3", "tracking", "real"): 5,
        ("fr", "random-3-s1", "global", "real"): 12, ("fr", "random-3-s1", "global", "sim"): 12,
        ("fr", "random-3-s1", "tracking", "real"): 5, ("sym", "greedy-3", "", ""): 21}
    only = expected_trials(_log_spec(modes=["tracking"], simulate_tracking=True), layouts[:1])
    assert only == {("fr", "none-0", "tracking", "real"): 5,
                    ("fr", "none-0", "tracking", "sim"): 5}
    # tracking finished for none (5 runs, one row per update), nothing else
    rows = [{"environment": "fr", "layout": "none-0", "placer": "none", "count": 0,
             "mode": "tracking", "source": "real", "trajectory": 0, "run": j, "step": k}
            for j in range(5) for k in range(1, 4)]
    lines = completeness(_log_spec(), layouts, rows)
    assert lines[0].startswith("**Incomplete study: 5 of the spec's 108 trials finished.**")
    assert "- fr none-0 global real: 0 of 12" in lines
    assert not any("none-0 tracking" in x for x in lines)
    assert completeness(_log_spec(), [], rows)[0].startswith("5 trials finished; the folder "
                                                              "has no layouts.json")


def test_a_log_only_report_describes_its_design_and_the_correction():
    from lmplace.study.report import _design_lines

    spec = _log_spec(modes=["tracking"], simulate=False, odometry_sign_from_truth=True)
    spec["environments"] = spec["environments"][:1]
    lines = _design_lines(spec)
    assert "trajectories" not in lines[0]
    assert lines[1] == "Log fr: position tracking over the whole log, 5 runs (100 particles)."
    assert "restored from the truth" in lines[2] and "correction of the log" in lines[2]
    # an older spec.json without the newer keys reads at the defaults
    old = _log_spec(modes=["global"])
    for key in ("simulate_tracking", "tracking_runs", "tracking_particles"):
        del old["environments"][0][key]
    lines = _design_lines(old)
    assert "7 trajectories x 3 runs" in lines[0] and "sym" in lines[0]
    assert lines[1].startswith("Log fr: global localization from 4 parts x 3 runs (real and "
                               "sim scans")


def test_tracking_verdicts_say_better_and_worse_by_rmse():
    """Per filter run, greedy's RMSE below none's and above contour's in all 8 runs: greedy
    better than none and worse than contour (Holm over the log's 2 comparisons), and
    report.md's p column says so with the pairs."""
    from lmplace.study import report_real

    rng = np.random.default_rng(4)
    rows = []
    for placer, level in (("greedy", 0.2), ("none", 0.5), ("contour", 0.1)):
        for run in range(8):
            noise = rng.uniform(0, 0.01)
            for step in range(1, 11):
                rows.append({"environment": "log", "source": "real", "mode": "tracking",
                             "placer": placer, "count": 0 if placer == "none" else 3,
                             "trajectory": 0, "run": run, "step": step,
                             "error_m": level + noise, "layout": f"{placer}-3"})
    track = {t["placer"]: t for t in report_real.tables(rows, {2})["tracking"]}
    assert track["none"]["better"] and not track["none"]["worse"]
    assert track["contour"]["worse"] and not track["contour"]["better"]
    assert track["none"]["pairs"] == 8 and track["none"]["p_w_holm"] < 0.05
    text = "\n".join(report_real._tracking_lines({"tracking": list(track.values())}, "log"))
    assert "(8 pairs, greedy better) |" in text and "(8 pairs, greedy worse) |" in text
