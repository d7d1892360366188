"""Study runs: same results on every executor, resume after a kill, report."""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
import time

import pytest

from lmplace.cli import main
from lmplace.registry import get_registry
from lmplace.study.runner import run_study
from lmplace.study.spec import load_spec


def _rows(folder):
    with (folder / "results.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    return sorted(rows, key=lambda r: (r["placer"], int(r["trajectory"]), int(r["run"]),
                                       int(r["step"])))


def test_executors_give_identical_results(tmp_path, tiny_spec):
    spec = load_spec(tiny_spec)
    results = {}
    for name, options in (("serial", {}), ("process", {"workers": 2}),
                          ("dask", {"workers": 2})):
        out = tmp_path / name
        with get_registry().create("executor", name, **options) as ex:
            run = run_study(spec, out, executor=ex)
        assert run.n_trials == 3 * 3 * 2 and run.n_run == run.n_trials
        results[name] = _rows(out)
    assert len(results["serial"]) == 3 * 3 * 2 * 3
    assert results["serial"] == results["process"] == results["dask"]


def test_resume_after_kill_equals_uninterrupted_run(tmp_path, tiny_spec, tiny_reference):
    out = tmp_path / "killed"
    proc = subprocess.Popen([sys.executable, "-m", "lmplace", "study", "run", str(tiny_spec),
                             "--out", str(out), "--executor", "serial"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    journal = out / "trials.jsonl"
    deadline = time.time() + 900  # a hang guard
    while time.time() < deadline and proc.poll() is None:
        if journal.exists() and journal.read_text().count("\n") >= 4:
            break
        time.sleep(0.05)
    if proc.poll() is not None:
        pytest.fail("the run finished before it could be killed")
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    partial = journal.read_text().count("\n")
    assert 4 <= partial < 18
    assert main(["study", "run", str(tiny_spec), "--out", str(out)]) == 0
    rows = _rows(out)
    keys = [(r["placer"], r["trajectory"], r["run"], r["step"]) for r in rows]
    assert len(keys) == len(set(keys))
    assert rows == _rows(tiny_reference)
    # A third run has nothing left to do.
    assert main(["study", "run", str(tiny_spec), "--out", str(out)]) == 0
    assert _rows(out) == rows


def test_report_writes_figures_tables_and_markdown(tmp_path, tiny_spec, capsys):
    out = tmp_path / "study"
    assert main(["study", "run", str(tiny_spec), "--out", str(out)]) == 0
    assert main(["study", "report", str(out)]) == 0
    report = out / "report"
    text = (report / "report.md").read_text()
    assert "Paired tests" in text and "| rooms |" in text and "## Headline" in text
    assert "statistically equal" not in text and "avg-u" not in text
    for name in ("summary.csv", "tests.csv", "fig2-rooms.png", "fig2-rooms.svg",
                 "fig3-rooms.png", "fig4-rooms-2.png", "fig4-rooms-2.svg"):
        assert (report / name).stat().st_size > 0, name
    with (report / "tests.csv").open() as fh:
        tests = list(csv.DictReader(fh))
    assert {t["versus"] for t in tests} == {"none", "random"}
    assert {int(t["step"]) for t in tests} == {2, 3}
    assert {int(t["pairs"]) for t in tests} == {3 * 2}
    assert {(t["unit"], int(t["units"]), int(t["runs_per_unit"])) for t in tests} == {
        ("trajectory", 3, 2)}
    assert "Unit: the trajectory" in text
    assert "All 18 trials of the spec finished." in text and "Incomplete" not in text
    assert all(float(t["p_w_holm"]) >= float(t["p_w"]) or t["p_w"] == "nan" for t in tests)
    printed = capsys.readouterr().out
    assert "All 18 trials of the spec finished." in printed
    assert "headline: rooms, step 3: greedy" in printed
    assert (out / "versions.yaml").read_text().startswith("python:")


def test_baseline_seeds_are_layouts_averaged_before_pairing(tmp_path, tiny_spec, capsys):
    """``baseline_seeds = 3``: the random baseline gets three layouts from independent seeds
    (the first is the single-seed one), each run on every trajectory; the report averages the
    three per (trajectory, run) and pairs the means with greedy's runs."""
    single = tmp_path / "single"
    assert main(["study", "run", str(tiny_spec), "--out", str(single)]) == 0
    tiny_spec.write_text(tiny_spec.read_text().replace('counts = [2]',
                                                       'counts = [2]\nbaseline_seeds = 3'))
    out = tmp_path / "seeds"
    assert main(["study", "run", str(tiny_spec), "--out", str(out)]) == 0
    layouts = {p.stem for p in (out / "layouts" / "rooms").glob("*.json")
               if p.stem != "curve"}
    assert layouts == {"none-0", "greedy-2", "random-2", "random-2-s1", "random-2-s2"}
    site_sets = {tuple(__import__("json").loads(
        (out / "layouts" / "rooms" / f"{n}.json").read_text())["site_ids"])
        for n in ("random-2", "random-2-s1", "random-2-s2")}
    assert len(site_sets) > 1
    rows = _rows(out)
    assert {r["layout"] for r in rows if r["placer"] == "random"} == {
        "random-2", "random-2-s1", "random-2-s2"}
    # seed 0 is the layout of the single-seed study
    one = [r for r in _rows(single) if r["placer"] == "random"]
    assert [r["fraction_within"] for r in rows if r["layout"] == "random-2"] == \
        [r["fraction_within"] for r in one]
    from lmplace.study.report import make_report

    report = make_report(out)
    by = {(t["versus"], t["step"]): t for t in report.tests}
    t = by[("random", 3)]
    want = {}
    for r in rows:
        if r["placer"] == "random" and r["step"] == "3":
            want.setdefault((r["trajectory"], r["run"]), []).append(float(r["fraction_within"]))
    assert t["pairs"] == 6
    assert t["versus_mean"] == pytest.approx(sum(sum(v) / 3 for v in want.values()) / 6)
    summary = {(r["placer"], r["step"]): r for r in report.summary}
    assert summary[("random", 3)]["seeds"] == 3 and summary[("random", 3)]["n"] == 3
    assert summary[("random", 3)]["runs_per_unit"] == 2 and t["units"] == 3
    assert summary[("greedy", 3)]["seeds"] == 1


def test_resume_with_another_spec_is_refused(tmp_path, tiny_spec, capsys):
    out = tmp_path / "study"
    assert main(["study", "run", str(tiny_spec), "--out", str(out)]) == 0
    tiny_spec.write_text(tiny_spec.read_text().replace("seed = 3", "seed = 4"))
    assert main(["study", "run", str(tiny_spec), "--out", str(out)]) == 2
    assert "different spec" in capsys.readouterr().err


def test_report_of_a_partial_study_says_what_it_rests_on(tmp_path, tiny_spec, capsys):
    """A study interrupted after 7 of its 18 trials: the report says so in report.md and on
    the console, with the finished and expected trials of every unfinished layout, and its
    tests rest on the pairs finished (their n says how many)."""
    from lmplace.errors import Interrupted
    from lmplace.study.report import make_report

    out = tmp_path / "partial"

    def stop_after_seven(done, total):
        if done >= 7:
            raise KeyboardInterrupt

    with pytest.raises(Interrupted, match="7 of 18 trials done"):
        run_study(load_spec(tiny_spec), out, on_trial=stop_after_seven)
    report = make_report(out)
    text = (out / "report" / "report.md").read_text()
    assert "**Incomplete study: 7 of the spec's 18 trials finished.**" in text
    # the trials run layout by layout (none, greedy, random), 6 each
    assert "- rooms greedy-2: 1 of 6" in text and "- rooms random-2: 0 of 6" in text
    assert "rooms none-0" not in text
    assert report.completeness[0].startswith("**Incomplete study: 7 of")
    by = {t["versus"]: t for t in report.tests}
    assert set(by) == {"none"} and by["none"]["pairs"] == 1 and by["none"]["units"] == 1
    assert main(["study", "report", str(out)]) == 0
    assert "Incomplete study: 7 of the spec's 18 trials finished." in capsys.readouterr().out
    # finishing the run makes it complete
    run_study(load_spec(tiny_spec), out)
    assert make_report(out).completeness == ["All 18 trials of the spec finished."]
