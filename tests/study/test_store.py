"""The append-only result store: resume, no duplicates, torn lines."""

from __future__ import annotations

import csv

from lmplace.study.store import JOURNAL, TABLE, ResultStore

COLUMNS = ["trial", "step", "value"]


def _rows(key, n=3):
    return [{"trial": key, "step": s, "value": s * 0.5} for s in range(n)]


def _table(folder):
    with (folder / TABLE).open() as fh:
        return list(csv.DictReader(fh))


def test_add_and_reopen(tmp_path):
    store = ResultStore(tmp_path, COLUMNS)
    store.add("a", _rows("a"))
    store.add("b", _rows("b"))
    store.add("a", _rows("a"))  # already done: ignored
    again = ResultStore(tmp_path, COLUMNS)
    assert again.done == {"a", "b"}
    assert len(_table(tmp_path)) == 6


def test_torn_journal_line_and_orphan_rows_are_dropped(tmp_path):
    store = ResultStore(tmp_path, COLUMNS)
    store.add("a", _rows("a"))
    # A crash while writing trial b: half a journal line, and rows in the table.
    with (tmp_path / JOURNAL).open("a") as fh:
        fh.write('{"key": "b", "rows": [{"tri')
    with (tmp_path / TABLE).open("a") as fh:
        fh.write("b,0,0.0\nb,1,0.5\n")
    reopened = ResultStore(tmp_path, COLUMNS)
    assert reopened.done == {"a"}
    assert [r["trial"] for r in _table(tmp_path)] == ["a"] * 3
    reopened.add("b", _rows("b"))
    final = ResultStore(tmp_path, COLUMNS)
    assert final.done == {"a", "b"}
    assert len(_table(tmp_path)) == 6
    assert (tmp_path / JOURNAL).read_text().count("\n") == 2
