"""Append-only result store of a study's output folder.

Files
-----
``trials.jsonl``
    The journal: one JSON line per finished trial (its key and all its rows). A line is
    appended and flushed to disk in one write when the trial finishes. This is the source of
    truth. On open, a line that does not parse as a trial record (torn by a crash or a full
    disk, emptied, edited) is skipped *alone* with a warning naming its line, and the journal
    is rewritten without it, so that trial runs again and every other trial is kept.
``results.csv``
    Tidy table, one row per trial and time step, appended as trials finish. On open it is
    rewritten from the journal, so rows of a trial that never reached the journal vanish and no
    row appears twice; :func:`rebuild_table` does the same for a report that finds it corrupt.
``.lock``
    :class:`StudyLock`: held (``flock``) by the one process running the study, with its pid.

See docs/reliability.md.
"""

from __future__ import annotations

import csv
import json
import os
import warnings
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from lmplace._io import LOCK_NAME, FolderLock, atomic_write
from lmplace.errors import LmplaceWarning

#: The columns of ``results.csv`` for simulated trials (log trials add
#: :data:`lmplace.study.real.LOG_COLUMNS`): one tidy row per trial and step.
COLUMNS = ["environment", "placer", "count", "trajectory", "run", "step", "fraction_within",
           "error_m", "heading_error_deg", "n_eff", "n_landmarks", "particles", "layout"]

JOURNAL = "trials.jsonl"
TABLE = "results.csv"
LOCK = LOCK_NAME


def _parse_record(raw: bytes) -> dict[str, Any] | None:
    """A journal line as a trial record, or None if it is not one."""
    if not raw.endswith(b"\n"):
        return None
    try:
        record = json.loads(raw)
    except ValueError:
        return None
    if (not isinstance(record, dict) or not isinstance(record.get("key"), str)
            or not isinstance(record.get("rows"), list)
            or not all(isinstance(r, dict) for r in record["rows"])):
        return None
    return record


def read_journal(folder: Path | str) -> tuple[dict[str, dict[str, Any]], list[int]]:
    """Trial records of a journal by key (first occurrence wins), and the 1-based numbers of
    the lines skipped as unreadable (empty lines are ignored silently)."""
    path = Path(folder) / JOURNAL
    records: dict[str, dict[str, Any]] = {}
    bad: list[int] = []
    if not path.exists():
        return records, bad
    with path.open("rb") as fh:
        for lineno, raw in enumerate(fh, start=1):
            if not raw.strip():
                if not raw.endswith(b"\n"):
                    bad.append(lineno)
                continue
            record = _parse_record(raw)
            if record is None:
                bad.append(lineno)
                continue
            records.setdefault(record["key"], record)
    return records, bad


def _write_table(folder: Path, columns: Sequence[str], records: Iterable[dict]) -> None:
    with atomic_write(folder / TABLE, newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(columns), extrasaction="ignore")
        writer.writeheader()
        for record in records:
            writer.writerows(record["rows"])


def rebuild_table(folder: Path | str, columns: Sequence[str] | None = None) -> int:
    """Rewrite ``results.csv`` from the journal (a corrupt table); returns the rows written.

    ``columns`` default to the row keys in order of first appearance.
    """
    folder = Path(folder)
    records, _ = read_journal(folder)
    if columns is None:
        seen: dict[str, None] = {}
        for record in records.values():
            for row in record["rows"]:
                seen.update(dict.fromkeys(row))
        columns = list(seen)
    _write_table(folder, columns, records.values())
    return sum(len(r["rows"]) for r in records.values())


class StudyLock(FolderLock):
    """Exclusive lock of a study folder: ``OUT/.lock`` held with ``flock`` by one process
    (:class:`lmplace._io.FolderLock`; a lock left by a dead process is taken over).

    Raises
    ------
    StudyLockedError
        From :meth:`acquire` when another live process holds the folder.
    """

    def __init__(self, folder: Path | str):
        super().__init__(folder, kind="study", command="lmplace study run")


class ResultStore:
    """Results of finished trials, keyed by a string trial key.

    Parameters
    ----------
    folder : path
        Output folder (created).
    columns : sequence of str
        Columns of ``results.csv``, in order.
    """

    def __init__(self, folder: Path | str, columns: Sequence[str]):
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.columns = list(columns)
        self._records: dict[str, dict[str, Any]] = {}
        self._load_journal()
        self._rewrite_table()

    # -- reading ---------------------------------------------------------------------------
    def _load_journal(self) -> None:
        path = self.folder / JOURNAL
        self._records, bad = read_journal(self.folder)
        if not path.exists():
            return
        n_lines = len(self._records)
        if bad or n_lines != _count_lines(path):
            if bad:
                shown = ", ".join(map(str, bad[:5])) + (", ..." if len(bad) > 5 else "")
                warnings.warn(
                    f"{path}: skipped {len(bad)} unreadable line(s) (line {shown}: torn by a "
                    "crash or a full disk?); those trials will run again, all others are kept",
                    LmplaceWarning, stacklevel=3)
            with atomic_write(path, "wb") as fh:
                for record in self._records.values():
                    fh.write(_line(record))

    def _rewrite_table(self) -> None:
        _write_table(self.folder, self.columns, self._records.values())

    @property
    def done(self) -> set[str]:
        """Keys of finished trials."""
        return set(self._records)

    def __contains__(self, key: str) -> bool:
        return key in self._records

    def __len__(self) -> int:
        return len(self._records)

    def records(self) -> list[dict[str, Any]]:
        """Finished trial records (``key``, ``rows``, and any extra fields), journal order."""
        return list(self._records.values())

    def rows(self) -> list[dict[str, Any]]:
        """All tidy rows."""
        return [row for record in self._records.values() for row in record["rows"]]

    # -- writing ---------------------------------------------------------------------------
    def add(self, key: str, rows: Iterable[dict[str, Any]], **extra: Any) -> None:
        """Record a finished trial (ignored if ``key`` is already done)."""
        if key in self._records:
            return
        record = {"key": key, "rows": list(rows), **extra}
        line = _line(record)
        with (self.folder / JOURNAL).open("ab") as fh:
            fh.write(line)
            fh.flush()
            os.fsync(fh.fileno())
        with (self.folder / TABLE).open("a", newline="") as fh:
            csv.DictWriter(fh, fieldnames=self.columns, extrasaction="ignore").writerows(
                record["rows"])
        self._records[key] = record


def _line(record: dict[str, Any]) -> bytes:
    return (json.dumps(record, separators=(",", ":"), allow_nan=True) + "\n").encode()


def _count_lines(path: Path) -> int:
    """Non-empty lines of a file (what a clean journal has: one per distinct trial)."""
    with path.open("rb") as fh:
        return sum(1 for raw in fh if raw.strip())


def completeness_warnings(folder: Path | str) -> list[str]:
    """What a report on ``folder`` should warn about: environments of the spec without
    finished trials, and groups (environment, layout, mode, source) whose numbers of finished
    trials differ (an interrupted or partial study: its comparisons are not balanced)."""
    folder = Path(folder)
    records, bad = read_journal(folder)
    lines = []
    if bad:
        lines.append(f"{folder / JOURNAL}: {len(bad)} unreadable line(s) skipped; run `lmplace "
                     "study run` again to recompute those trials")
    groups: dict[tuple, int] = {}
    for record in records.values():
        rows = record["rows"]
        if not rows:
            continue
        r = rows[0]
        # a layout per baseline seed (random-29-s1, ...): each is a group of its own
        layout = r.get("layout") or f"{r.get('placer')}-{r.get('count')}"
        key = (str(r.get("environment")), str(layout), str(r.get("mode") or ""),
               str(r.get("source") or ""))
        groups[key] = groups.get(key, 0) + 1
    try:
        spec = json.loads((folder / "spec.json").read_text())
        names = [str(e["name"]) for e in spec["environments"]]
    except (OSError, ValueError, KeyError, TypeError):
        names = []
    seen = {k[0] for k in groups}
    missing = [n for n in names if n not in seen]
    if missing:
        lines.append(f"no finished trials for environment(s) {', '.join(missing)}: the report "
                     "leaves them out (is the study complete? re-run `lmplace study run`)")
    by_env: dict[tuple, dict[str, int]] = {}
    for (env, layout, mode, source), n in groups.items():
        by_env.setdefault((env, mode, source), {})[layout] = n
    for (env, mode, source), sizes in sorted(by_env.items()):
        if len(set(sizes.values())) > 1:
            what = " ".join(p for p in (env, mode, source) if p)
            shown = ", ".join(f"{k} n={v}" for k, v in sorted(sizes.items()))
            lines.append(f"{what}: unequal numbers of finished trials ({shown}); the study "
                         "looks partial, so comparisons are unbalanced (re-run `lmplace study "
                         "run` to finish it)")
    return lines
