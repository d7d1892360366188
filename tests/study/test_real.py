"""Studies on recorded logs (paper VI-C): landmark detection on real scans, spec keys, and a
tiny synthetic CARMEN log through spec -> run -> resume -> report."""

from __future__ import annotations

import csv
import math
import textwrap

import numpy as np
import pytest

from lmplace.errors import InputError
from lmplace.maps import load_map
from lmplace.sensing.likelihood_field import LikelihoodFieldSensor
from lmplace.study.real import composed_odometry, detect_landmarks, update_indices
from lmplace.study.report import make_report
from lmplace.study.runner import run_study
from lmplace.study.spec import load_spec, parse_spec
from lmplace.types import Scan


def test_detect_landmarks_flags_beams_ending_near_a_landmark():
    # robot at (1, 0) facing +x; beams at -90, 0, +90 deg with ranges 2, 3, 1 and one no-return
    bearings = np.array([-np.pi / 2, 0.0, np.pi / 2, np.pi / 4])
    scan = Scan(np.array([2.0, 3.0, 1.0, np.inf]), np.zeros(4, dtype=bool), bearings)
    pose = np.array([1.0, 0.0, 0.0])
    # near beam 1's endpoint (4, 0) and beam 0's (1, -2)
    landmarks = np.array([[4.2, 0.1], [1.0, -2.5]])
    rng = np.random.default_rng(0)
    out = detect_landmarks(scan, pose, landmarks, 0.3, rng)
    assert out.landmark.tolist() == [False, True, False, False]
    out = detect_landmarks(scan, pose, landmarks, 0.6, rng)
    assert out.landmark.tolist() == [True, True, False, False]
    np.testing.assert_array_equal(out.ranges, scan.ranges)
    # beyond the range limit nothing is flagged
    out = detect_landmarks(scan, pose, landmarks, 0.6, rng, max_range_m=2.5)
    assert out.landmark.tolist() == [True, False, False, False]
    # every detection missed / every plain return a false positive
    out = detect_landmarks(scan, pose, landmarks, 0.3, rng, false_negative_rate=1.0)
    assert not out.landmark.any()
    out = detect_landmarks(scan, pose, np.zeros((0, 2)), 0.3, rng, false_positive_rate=1.0)
    assert out.landmark.tolist() == [True, True, True, False]


def test_update_rule_composes_odometry():
    odo = np.zeros((8, 3))
    odo[1:, 0] = 0.2                       # 0.2 m per scan straight ahead
    idx = update_indices(odo, 0.5, 30.0)
    assert idx.tolist() == [0, 3, 6]
    np.testing.assert_allclose(composed_odometry(odo, idx), [[0, 0, 0], [0.6, 0, 0],
                                                             [0.6, 0, 0]])


def _write_log(path, map_yaml, n_beams=37):
    """A CARMEN log of a robot driving along the rooms' doorway row and back."""
    grid = load_map(map_yaml)
    sensor = LikelihoodFieldSensor(fov_deg=180.0, n_beams=n_beams, max_range_m=8.0,
                                   range_noise_m=0.0)
    xs = np.arange(1.0, 5.55, 0.1)
    poses = [(x, 1.75, 0.0) for x in xs] + [(x, 1.75, math.pi) for x in xs[::-1]]
    rng = np.random.default_rng(1)
    lines = ["# synthetic", "PARAM robot_frontlaser_offset 0.0 nohost 0"]
    for k, (x, y, th) in enumerate(poses):
        scan = sensor.simulate(grid, np.zeros(0, dtype=np.int64), np.array([x, y, th]), rng)
        r = np.where(np.isfinite(scan.ranges), scan.ranges, 81.83)
        ox, oy = x + 0.01 * rng.standard_normal(), y + 0.01 * rng.standard_normal()
        lines.append(f"ODOM {ox:.4f} {oy:.4f} {th:.4f} 0 0 0 {k:.1f} h {k:.1f}")
        lines.append(f"FLASER {n_beams} " + " ".join(f"{v:.3f}" for v in r)
                     + f" {x:.4f} {y:.4f} {th:.4f} {x:.4f} {y:.4f} {th:.4f} {k + 0.5:.1f} h "
                       f"{k + 0.5:.1f}")
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.fixture
def log_spec(tmp_path, tiny_map):
    (tmp_path / "data").mkdir()
    log = _write_log(tmp_path / "data" / "rooms.log", tiny_map)
    path = tmp_path / "specs" / "real.toml"
    path.parent.mkdir()
    path.write_text(textwrap.dedent(f"""
        name = "real-tiny"
        seed = 5

        [[environments]]
        log = "../data/{log.name}"
        name = "rooms-log"
        resolution_m = 0.1
        map_range_m = 8.0
        max_range_m = 6.0
        parts = 2
        update_min_m = 0.3
        tracking_particles = 200

        [sensor]
        n_beams = 21

        [placement]
        placers = ["none", "greedy", "random"]
        counts = [2]

        [localization]
        particles = 300
        runs = 2
        steps = 4
        report_steps = [2, 3]

        [executor]
        plugin = "serial"
    """))
    return path


def test_log_study_runs_resumes_and_reports(tmp_path, log_spec):
    spec = load_spec(log_spec)
    env = spec.environments[0]
    assert env.log.endswith("rooms.log") and env.parts == 2 and env.simulate
    out = tmp_path / "out"
    first = run_study(spec, out)
    assert (out / "maps" / "rooms-log" / "map.yaml").exists()
    # 3 layouts x (global: 2 sources x 2 parts x 2 runs + tracking: 1 run)
    assert first.n_trials == 3 * (2 * 2 * 2 + 1) and first.n_run == first.n_trials
    with (out / "results.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert {r["mode"] for r in rows} == {"global", "tracking"}
    assert {r["source"] for r in rows} == {"real", "sim"}
    glob = [r for r in rows if r["mode"] == "global"]
    assert {int(r["step"]) for r in glob} == {1, 2, 3, 4}
    greedy = [r for r in rows if r["placer"] == "greedy" and r["source"] == "real"]
    assert sum(int(r["landmark_beams"]) for r in greedy) > 0
    # without landmarks only false positives are reported (rate 0.01 by default)
    none = [int(r["landmark_beams"]) for r in rows if r["placer"] == "none"]
    assert sum(none) < sum(int(r["landmark_beams"]) for r in rows if r["placer"] == "greedy")
    # resume: nothing is redone, results unchanged
    before = (out / "results.csv").read_text()
    again = run_study(spec, out)
    assert again.n_run == 0 and again.n_skipped == first.n_trials
    assert (out / "results.csv").read_text() == before
    # a killed run's torn journal line is dropped and the trial redone identically
    journal = out / "trials.jsonl"
    lines = journal.read_text().splitlines(keepends=True)
    journal.write_text("".join(lines[:-1]) + lines[-1][: len(lines[-1]) // 2])
    redo = run_study(spec, out)
    assert redo.n_run == 1
    with (out / "results.csv").open() as fh:
        assert sorted(map(str, csv.DictReader(fh))) == sorted(map(str, rows))
    report = make_report(out)
    text = report.markdown.read_text()
    assert "Real data" in text and "tracking" in text
    assert "| lost | RMSE of the runs not lost" in text
    # what the numbers rest on: the design, all trials, and the unit and n of each row
    assert "Log rooms-log: global localization from 2 parts x 2 runs (real and sim scans" in text
    assert "position tracking over the whole log, 1 run" in text and "trajectories" not in text
    assert f"All {first.n_trials} trials of the spec finished." in text
    assert "Unit: the part of the log; 'parts x runs'" in text
    assert "| real | greedy | 2 | 2 x 2 |" in text and "| sim | none | 0 | 2 x 2 |" in text
    names = {p.name for p in report.figures}
    assert {"fig6-rooms-log.png", "fig7-rooms-log.png", "fig8-rooms-log.png"} <= names
    assert (report.folder / "real_summary.csv").exists()
    assert (report.folder / "real_tracking.csv").exists()
    # logs only: no tables of simulated trials, not even empty ones
    assert not (report.folder / "summary.csv").exists()
    assert not (report.folder / "tests.csv").exists()


@pytest.mark.parametrize("extra, field", [
    ('parts = 0', "environments[0].parts"),
    ('modes = ["global", "slam"]', "environments[0].modes"),
    ('simulate = "yes"', "environments[0].simulate"),
    ('landmark_radius_m = -1', "environments[0].landmark_radius_m"),
    ('kind = "grid"', "environments[0].kind"),
    ('colour = 3', "environments[0].colour"),
    ('map = "x.yaml"', "environments[0].map"),
])
def test_bad_log_keys_name_the_key(tmp_path, tiny_map, extra, field):
    log = _write_log(tmp_path / "rooms.log", tiny_map, n_beams=5)
    doc = {"environments": [{"log": str(log)}]}
    key, _, value = extra.partition(" = ")
    import tomllib

    doc["environments"][0].update(tomllib.loads(f"{key} = {value}"))
    with pytest.raises(InputError) as info:
        parse_spec(doc, source="spec.toml")
    msg = str(info.value)
    assert "\n" not in msg and field in msg and msg.startswith("spec.toml")


def test_missing_log_names_the_key(tmp_path):
    with pytest.raises(InputError, match=r"environments\[0\]\.log"):
        parse_spec({"environments": [{"log": "nope.log.gz"}]}, source="spec.toml",
                   base=tmp_path)


def test_localize_on_a_log_is_the_study_log_trial(tmp_path, tiny_map):
    """``lmplace localize --log LOG --landmarks L`` simulates detections on the real scans as the
    study does: it differs from the run without landmarks and equals the study's log trial of
    the same seed (layout greedy-2, and the layout without landmarks)."""
    from lmplace.cli import main

    (tmp_path / "data").mkdir()
    log = _write_log(tmp_path / "data" / "rooms.log", tiny_map)
    spec_path = tmp_path / "real.toml"
    spec_path.write_text(textwrap.dedent(f"""
        seed = 5
        [[environments]]
        log = "{log}"
        name = "rooms-log"
        resolution_m = 0.1
        map_range_m = 8.0
        max_range_m = 6.0
        update_min_m = 0.3
        modes = ["tracking"]
        simulate = false
        tracking_particles = 200
        [placement]
        placers = ["none", "greedy"]
        counts = [2]
        [executor]
        plugin = "serial"
    """))
    out = tmp_path / "study"
    run_study(load_spec(spec_path), out)
    with (out / "results.csv").open() as fh:
        study = list(csv.DictReader(fh))

    def localize(name, *extra):
        folder = tmp_path / name
        assert main(["localize", str(out / "maps" / "rooms-log" / "map.yaml"), "--log",
                     str(log), "--mode", "tracking", "--particles", "200", "--seed", "5",
                     "--max-range", "6.0", "--update-min-m", "0.3", *extra,
                     "--out", str(folder)]) == 0
        with (folder / "localization.csv").open() as fh:
            return list(csv.DictReader(fh))

    with_lm = localize("with", "--landmarks",
                       str(out / "layouts" / "rooms-log" / "greedy-2" / "landmarks.yaml"))
    without = localize("without")
    assert sum(int(r["landmark_beams"]) for r in with_lm) > sum(
        int(r["landmark_beams"]) for r in without)
    assert [r["error_m"] for r in with_lm] != [r["error_m"] for r in without]
    for placer, rows in (("greedy", with_lm), ("none", without)):
        trial = [r for r in study if r["placer"] == placer]
        assert len(trial) == len(rows) > 3
        for a, b in zip(trial, rows, strict=True):
            assert a["step"] == b["step"] and a["landmark_beams"] == b["landmark_beams"]
            for key in ("error_m", "heading_error_deg", "fraction_within"):
                assert float(a[key]) == pytest.approx(float(b[key]), rel=1e-5, abs=1e-9)


def test_a_tracking_only_log_study_reports_tracking_only(tmp_path, log_spec, capsys):
    """``modes = ["tracking"]`` (as examples/freiburg-tracking-*.toml): report.md has the
    tracking table with each comparison's pairs and no empty global tables, and the console
    does not claim '0 of 0 comparisons'."""
    from lmplace.cli import main

    log_spec.write_text(log_spec.read_text().replace(
        "tracking_particles = 200", 'tracking_particles = 200\nmodes = ["tracking"]\n'
                                    "tracking_runs = 2"))
    out = tmp_path / "tracking"
    assert main(["study", "run", str(log_spec), "--out", str(out)]) == 0
    assert main(["study", "report", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "0 of 0" not in printed and "no global-localization comparisons" in printed
    assert "All 6 trials of the spec finished." in printed
    text = (out / "report" / "report.md").read_text()
    assert "fraction within" not in text and "Paired tests" not in text
    assert "### rooms-log: position tracking" in text
    assert "(2 pairs) |" in text and "| real | greedy | 2 | 2 |" in text
