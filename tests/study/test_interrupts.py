"""Interrupts and killed processes (kind 8 of docs/reliability.md): Ctrl-C or SIGTERM ends in
one line and exit 130, leaves no half-written file and the study resumes; killing the main
process (SIGKILL) takes its pool workers down with it."""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from lmplace.cli import main


def _rows(folder):
    with (folder / "results.csv").open() as fh:
        return sorted(map(tuple, (r.values() for r in csv.DictReader(fh))))


def _start(spec, out, *extra):
    return subprocess.Popen([sys.executable, "-m", "lmplace", "study", "run", str(spec),
                             "--out", str(out), *extra], stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)


def _wait_for_trials(proc, out, n, timeout_s=900.0):  # a hang guard, not a timing
    journal = out / "trials.jsonl"
    deadline = time.time() + timeout_s
    while time.time() < deadline and proc.poll() is None:
        if journal.exists() and journal.read_text().count("\n") >= n:
            return
        time.sleep(0.05)
    pytest.fail("the run finished (or hung) before it could be interrupted")


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_interrupt_is_one_line_exit_130_and_resumes(tmp_path, tiny_spec, tiny_reference,
                                                    signum):
    out = tmp_path / "study"
    proc = _start(tiny_spec, out, "--executor", "serial")
    _wait_for_trials(proc, out, 3)
    os.kill(proc.pid, signum)
    _, err = proc.communicate(timeout=600)
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    last = err.strip().splitlines()[-1]
    assert last.startswith("interrupted; ") and " of 18 trials done" in last
    assert f"resume with: lmplace study run {tiny_spec} --out {out}" in last
    leftovers = [p for p in out.rglob("*") if p.name.endswith(".tmp") or ".tmp" in p.name]
    assert leftovers == []
    assert main(["study", "run", str(tiny_spec), "--out", str(out)]) == 0
    assert _rows(out) == _rows(tiny_reference)


def test_study_run_and_report_chain_stops_on_interrupt(tmp_path, tiny_spec):
    out = tmp_path / "study"
    shell = subprocess.Popen(
        ["bash", "-c", f"{sys.executable} -m lmplace study run {tiny_spec} --out {out} "
                       f"--executor serial && touch {tmp_path / 'reported'}"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    _wait_for_trials(shell, out, 2)
    os.killpg(shell.pid, signal.SIGINT)
    shell.wait(timeout=600)
    assert shell.returncode != 0 and not (tmp_path / "reported").exists()


def test_interrupt_in_any_command_exits_130_with_a_line(capsys, monkeypatch, tmp_path):
    import lmplace.maps

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(lmplace.maps, "load_map", interrupted)
    status = main(["maps", "show", str(tmp_path / "m.yaml"), "--out", str(tmp_path / "x.png")])
    assert status == 130
    assert capsys.readouterr().err.strip().splitlines()[-1] == "interrupted"
    assert not (tmp_path / "x.png").exists()


def test_interrupt_inside_a_compiled_callback_is_still_an_interrupt(capsys, monkeypatch,
                                                                    tmp_path):
    import lmplace.maps

    def interrupted_in_numba(*args, **kwargs):
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt as exc:
            raise SystemError("_numba_unpickle returned a result with an exception set") \
                from exc

    monkeypatch.setattr(lmplace.maps, "load_map", interrupted_in_numba)
    status = main(["maps", "show", str(tmp_path / "m.yaml"), "--out", str(tmp_path / "x.png")])
    assert status == 130
    err = capsys.readouterr().err
    assert "Traceback" not in err and err.strip().splitlines()[-1] == "interrupted"


def _children(pid: int) -> list[int]:
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                found.append(int(entry.name))
    return found


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="needs /proc (Linux)")
def test_killing_the_main_process_takes_the_workers_down(tmp_path, tiny_spec):
    out = tmp_path / "study"
    proc = _start(tiny_spec, out, "--executor", "process", "--workers", "2")
    _wait_for_trials(proc, out, 1)
    children = _children(proc.pid)
    assert len(children) >= 2  # two workers (and the resource tracker)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    deadline = time.time() + 120  # a hang guard: workers notice the dead parent
    while time.time() < deadline and any(_alive(c) for c in children):
        time.sleep(0.1)
    assert not any(_alive(c) for c in children)
