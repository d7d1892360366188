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


def test_resume_after_kill_equals_uninterrupted_run(tmp_path, tiny_spec):
    reference = tmp_path / "reference"
    assert main(["study", "run", str(tiny_spec), "--out", str(reference)]) == 0
    out = tmp_path / "killed"
    proc = subprocess.Popen([sys.executable, "-m", "lmplace", "study", "run", str(tiny_spec),
                             "--out", str(out), "--executor", "serial"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    journal = out / "trials.jsonl"
    deadline = time.time() + 120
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
    assert rows == _rows(reference)
    # A third run has nothing left to do.
    assert main(["study", "run", str(tiny_spec), "--out", str(out)]) == 0
    assert _rows(out) == rows


def test_report_writes_figures_tables_and_markdown(tmp_path, tiny_spec, capsys):
    out = tmp_path / "study"
    assert main(["study", "run", str(tiny_spec), "--out", str(out)]) == 0
    assert main(["study", "report", str(out)]) == 0
    report = out / "report"
    text = (report / "report.md").read_text()
    assert "Welch t-tests" in text and "| rooms |" in text
    for name in ("summary.csv", "ttests.csv", "fig2-rooms.png", "fig2-rooms.svg",
                 "fig3-rooms.png", "fig4-rooms-2.png", "fig4-rooms-2.svg"):
        assert (report / name).stat().st_size > 0, name
    with (report / "ttests.csv").open() as fh:
        tests = list(csv.DictReader(fh))
    assert {t["versus"] for t in tests} == {"none", "random"}
    assert {int(t["step"]) for t in tests} == {2, 3}
    assert (out / "versions.yaml").read_text().startswith("python:")


def test_resume_with_another_spec_is_refused(tmp_path, tiny_spec, capsys):
    out = tmp_path / "study"
    assert main(["study", "run", str(tiny_spec), "--out", str(out)]) == 0
    tiny_spec.write_text(tiny_spec.read_text().replace("seed = 3", "seed = 4"))
    assert main(["study", "run", str(tiny_spec), "--out", str(out)]) == 2
    assert "different spec" in capsys.readouterr().err
