"""Append-only result store of a study's output folder.

Files
-----
``trials.jsonl``
    The journal: one JSON line per finished trial (its key and all its rows). A line is
    appended and flushed to disk in one write when the trial finishes; a torn last line left by
    a crash is dropped on the next open. This is the source of truth.
``results.csv``
    Tidy table, one row per trial and time step, appended as trials finish. On open it is
    rewritten from the journal, so rows of a trial that never reached the journal vanish and no
    row appears twice.
"""

from __future__ import annotations

import csv
import json
import os
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

JOURNAL = "trials.jsonl"
TABLE = "results.csv"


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
        if not path.exists():
            return
        good_bytes = 0
        with path.open("rb") as fh:
            for raw in fh:
                try:
                    record = json.loads(raw)
                    key = record["key"]
                except (ValueError, KeyError, TypeError):
                    break  # torn last line of a crash: drop it and what follows
                if not raw.endswith(b"\n"):
                    break
                self._records.setdefault(key, record)
                good_bytes += len(raw)
        if good_bytes != path.stat().st_size:
            with path.open("r+b") as fh:
                fh.truncate(good_bytes)

    def _rewrite_table(self) -> None:
        tmp = self.folder / (TABLE + ".tmp")
        with tmp.open("w", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=self.columns, extrasaction="ignore")
            writer.writeheader()
            for record in self._records.values():
                writer.writerows(record["rows"])
        os.replace(tmp, self.folder / TABLE)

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
        line = (json.dumps(record, separators=(",", ":"), allow_nan=True) + "\n").encode()
        with (self.folder / JOURNAL).open("ab") as fh:
            fh.write(line)
            fh.flush()
            os.fsync(fh.fileno())
        with (self.folder / TABLE).open("a", newline="") as fh:
            csv.DictWriter(fh, fieldnames=self.columns, extrasaction="ignore").writerows(
                record["rows"])
        self._records[key] = record
