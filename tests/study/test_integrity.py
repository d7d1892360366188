"""The store keeps every finished trial and never mixes runs (kind 6 of docs/reliability.md):
locking, torn and empty journal lines, a corrupt table, changed inputs, names that leave the
output folder, atomic files, a full disk, and partial studies in the report."""

from __future__ import annotations

import csv
import errno
import json
import os
import subprocess
import sys
import textwrap

import pytest

from lmplace._io import atomic_write
from lmplace.cli import main
from lmplace.errors import InputError, StudyLockedError
from lmplace.study import runner
from lmplace.study.runner import env_folder, run_study
from lmplace.study.spec import load_spec, parse_spec
from lmplace.study.store import JOURNAL, LOCK, ResultStore, StudyLock, completeness_warnings


def _rows(folder):
    with (folder / "results.csv").open() as fh:
        return sorted(map(tuple, (r.values() for r in csv.DictReader(fh))))


@pytest.fixture
def finished(tmp_path, tiny_spec):
    out = tmp_path / "study"
    run = run_study(load_spec(tiny_spec), out)
    assert run.n_run == 18
    return out


def test_a_second_run_is_refused_naming_the_holders_pid(tmp_path, tiny_spec, capsys):
    out = tmp_path / "study"
    out.mkdir()
    holder = subprocess.Popen(
        [sys.executable, "-c", textwrap.dedent(f"""
            import sys, time
            from lmplace.study.store import StudyLock
            StudyLock({str(out)!r}).acquire()
            print("locked", flush=True)
            time.sleep(60)
        """)], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        assert main(["study", "run", str(tiny_spec), "--out", str(out)]) == 2
        err = capsys.readouterr().err.strip()
        assert err.count("\n") == 0 and f"pid {holder.pid}" in err
        assert not (out / JOURNAL).exists()
    finally:
        holder.kill()
        holder.wait()
    # The holder died: its lock is taken over.
    assert main(["study", "run", str(tiny_spec), "--out", str(out)]) == 0


def test_a_stale_lock_file_of_a_dead_pid_is_taken_over(tmp_path):
    (tmp_path / LOCK).write_text("999999999 somehost\n")
    with StudyLock(tmp_path):
        with pytest.raises(StudyLockedError, match=f"pid {os.getpid()}"):
            StudyLock(tmp_path).acquire()
    StudyLock(tmp_path).acquire().release()


def test_a_torn_line_in_the_middle_skips_only_that_trial(finished, tiny_spec, recwarn):
    before = _rows(finished)
    lines = (finished / JOURNAL).read_bytes().splitlines(keepends=True)
    lines[5] = lines[5][: len(lines[5]) // 2] + b"\n"  # torn, followed by good lines
    lines.insert(9, b"\n")  # and an empty line
    (finished / JOURNAL).write_bytes(b"".join(lines))
    with pytest.warns(match=r"skipped 1 unreadable line\(s\) \(line 6"):
        run = run_study(load_spec(tiny_spec), finished)
    assert run.n_run == 1 and run.n_skipped == 17
    assert _rows(finished) == before
    assert len(ResultStore(finished, runner.COLUMNS)) == 18


def test_a_corrupt_results_table_is_rebuilt_from_the_journal(finished, capsys):
    good = _rows(finished)
    text = (finished / "results.csv").read_text().splitlines()
    text[3] = "rooms,greedy,notanumber,0,0,1,xx,,,2"
    (finished / "results.csv").write_text("\n".join(text))
    assert main(["study", "report", str(finished)]) == 0
    assert "rebuilt from trials.jsonl" in capsys.readouterr().err
    assert _rows(finished) == good


def test_a_changed_input_file_refuses_the_resume_naming_it(finished, tiny_spec, tiny_map,
                                                           capsys):
    image = tiny_map.parent / "rooms.pgm"
    data = bytearray(image.read_bytes())
    data[-1] ^= 1
    image.write_bytes(bytes(data))
    assert main(["study", "run", str(tiny_spec), "--out", str(finished)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and f"input file {image.resolve()} changed" in err


@pytest.mark.parametrize("name", ["../../x", "/tmp/abs", "..", "a/b", ".hidden"])
def test_environment_names_that_leave_the_output_folder_are_refused(tmp_path, name):
    doc = {"environments": [{"synthetic": "symmetric", "name": name}]}
    with pytest.raises(InputError, match="plain name"):
        parse_spec(doc)
    if name != ".hidden":
        with pytest.raises(InputError, match="outside the output folder"):
            env_folder(tmp_path, "maps", name)


def test_atomic_write_leaves_the_old_file_on_failure(tmp_path):
    target = tmp_path / "curve.json"
    target.write_text("old")
    with pytest.raises(KeyboardInterrupt):
        with atomic_write(target) as fh:
            fh.write("half")
            raise KeyboardInterrupt
    assert target.read_text() == "old"
    assert os.listdir(tmp_path) == ["curve.json"]


def test_a_full_disk_is_one_line_and_the_study_resumes(tmp_path, tiny_spec, capsys,
                                                       monkeypatch, tiny_reference):
    out = tmp_path / "study"
    real_add = ResultStore.add
    calls = {"n": 0}

    def add_until_full(self, key, rows, **extra):
        calls["n"] += 1
        if calls["n"] > 5:
            with (self.folder / JOURNAL).open("ab") as fh:  # the write tears mid-line
                fh.write(b'{"key": "rooms/gre')
            raise OSError(errno.ENOSPC, "No space left on device", str(self.folder / JOURNAL))
        return real_add(self, key, rows, **extra)

    monkeypatch.setattr(ResultStore, "add", add_until_full)
    assert main(["study", "run", str(tiny_spec), "--out", str(out)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("error: ") and "no space left on device" in err[-1]
    assert "Traceback" not in "\n".join(err)
    monkeypatch.setattr(ResultStore, "add", real_add)  # the disk was freed
    assert len(ResultStore(out, runner.COLUMNS)) == 5
    assert main(["study", "run", str(tiny_spec), "--out", str(out)]) == 0
    assert _rows(out) == _rows(tiny_reference)


def test_report_on_a_partial_study_warns(finished, capsys):
    lines = (finished / JOURNAL).read_text().splitlines(keepends=True)
    (finished / JOURNAL).write_text("".join(lines[:-2]))
    warnings_ = completeness_warnings(finished)
    assert any("unequal numbers of finished trials" in w for w in warnings_)
    spec = json.loads((finished / "spec.json").read_text())
    spec["environments"].append({**spec["environments"][0], "name": "hall"})
    (finished / "spec.json").write_text(json.dumps(spec))
    ResultStore(finished, runner.COLUMNS)  # the table follows the journal
    assert main(["study", "report", str(finished)]) == 0
    err = capsys.readouterr().err
    assert "no finished trials for environment(s) hall" in err
    assert "unequal numbers of finished trials" in err


def test_an_unreadable_saved_layout_or_curve_is_recomputed(finished, tiny_spec):
    before = (finished / "layouts" / "rooms" / "greedy-2.json").read_text()
    (finished / "layouts" / "rooms" / "greedy-2.json").write_text('{"site_ids": [1, 2')
    (finished / "layouts" / "rooms" / "curve.json").write_text("")
    with pytest.warns(match="unreadable; computing it again"):
        run = run_study(load_spec(tiny_spec), finished)
    assert run.n_run == 0
    again = json.loads((finished / "layouts" / "rooms" / "greedy-2.json").read_text())
    assert again["site_ids"] == json.loads(before)["site_ids"]
    assert "stop_count" in json.loads((finished / "layouts" / "rooms" / "curve.json").read_text())


def test_baseline_seeds_are_groups_of_their_own(tmp_path):
    """Two seeds of a random baseline double its trials, not a partial study."""
    store = ResultStore(tmp_path, runner.COLUMNS)
    for layout, placer, runs in (("greedy-2", "greedy", 2), ("random-2-s0", "random", 2),
                                 ("random-2-s1", "random", 2)):
        for run in range(runs):
            store.add(f"rooms/{layout}/t0/r{run}", [{
                "environment": "rooms", "placer": placer, "count": 2, "trajectory": 0,
                "run": run, "step": 1, "fraction_within": 0.5, "error_m": 1.0,
                "heading_error_deg": 1.0, "n_eff": 1.0, "n_landmarks": 2, "particles": 10,
                "layout": layout}])
    assert not [w for w in completeness_warnings(tmp_path) if "unequal" in w]
    store.add("rooms/random-2-s1/t0/r2", [{
        "environment": "rooms", "placer": "random", "count": 2, "trajectory": 0, "run": 2,
        "step": 1, "fraction_within": 0.5, "error_m": 1.0, "heading_error_deg": 1.0,
        "n_eff": 1.0, "n_landmarks": 2, "particles": 10, "layout": "random-2-s1"}])
    assert [w for w in completeness_warnings(tmp_path) if "unequal" in w]
