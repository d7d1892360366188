"""Per-row values of the greedy step's bounds, kept between steps (docs/design.md, section 4,
"Greedy step").

A greedy step bounds every candidate's gain before it evaluates the few that can win. The
bounds are sums over rows: the new ``U_n'`` of each row a candidate changes. A commit changes
the rows hitting its landmark (on the Infinite Corridor map about 140 of 45,720) and, much
more widely, raises pairs of other rows (5-17 % of the rows there), and it changes the landmark
field only within ``d_max`` of itself. The raises keep every kept value an upper bound
(:func:`~lmplace.uniqueness._kernels.candidate_bounds` says why). So the values a step computes
are kept here and bound the same candidate at later steps, row by row, without being computed
again, while they are still valid:

* ``ub1`` values of the rows hitting each candidate, per entry of the inverted index
  (``row_ub``; valid while no commit hits the row);
* a *record* per candidate of every row its last richer evaluation (the outside part of
  ``ub2``, or the exact value) changed: the new ``log U_n`` of the rows hitting the candidate,
  the rise of the row sum of the others and their row sum then (valid while no commit hits
  the row; a row a commit within ``2 d_max`` of the candidate changed is bounded through its
  recorded sum with the candidate instead of its rise).

The clock is the number of commits of the session: ``row_hit_step[x]`` is the last commit
whose landmark row ``x`` hits, ``row_changed_step[x]`` the last one that changed its pairs,
``near[c]`` the last one within ``2 d_max`` of candidate ``c``,
and each kept value carries the commit count when it was computed.
"""

from __future__ import annotations

import numpy as np

from lmplace.uniqueness._kernels import KeptBounds, RowRecords

#: Rows one candidate-kernel slot can record per call at most (int32 + float64 each).
SLOT_CAPACITY = 1 << 21
#: Candidates per slot and recording call.
PER_SLOT = 128


def _slot_capacity(n_states: int) -> int:
    """Rows each slot's record buffer holds: :data:`PER_SLOT` candidates of up to every row,
    within :data:`SLOT_CAPACITY`."""
    return int(min(SLOT_CAPACITY, max(1 << 16, PER_SLOT * n_states)))


class BoundStore:
    """The kept per-row bound values of one :class:`~lmplace.uniqueness.fast.FastSession`.

    Parameters
    ----------
    n_entries : int
        Entries of the engine's inverted index (one ``ub1`` value each).
    n_candidates, n_states : int
        Candidates and states of the problem.
    slots : int
        Scratch slots (parallel workers) of the candidate kernels.
    """

    def __init__(self, n_entries: int, n_candidates: int, n_states: int, slots: int):
        if min(n_entries, n_candidates, n_states, slots) < 0 or slots < 1:
            raise ValueError("expected non-negative sizes and at least one slot")
        self.row_ub = np.full(n_entries, np.inf)
        self.ub_step = np.full(n_candidates, -1, np.int64)
        self.near = np.zeros(n_candidates, np.int64)
        self.row_hit_step = np.zeros(n_states, np.int64)
        self.row_changed_step = np.zeros(n_states, np.int64)
        self.rec_start = np.zeros(n_candidates, np.int64)
        self.rec_len = np.full(n_candidates, -1, np.int64)
        self.rec_step = np.full(n_candidates, -1, np.int64)
        self.rec_rows = np.zeros(1 << 16, np.int32)
        self.rec_vals = np.zeros(1 << 16)
        self.rec_base = np.zeros(1 << 16)
        self.used = 0
        cap = _slot_capacity(n_states)
        self._slot_rows = np.zeros((slots, cap), np.int32)
        self._slot_vals = np.zeros((slots, cap))
        self._slot_base = np.zeros((slots, cap))

    @staticmethod
    def estimate_bytes(n_entries: int, n_candidates: int, n_states: int, slots: int) -> int:
        """Bytes of a store before it holds records: the ``ub1`` values, the clocks and the
        slots' record buffers (records themselves stay small: a few hundred rows per
        candidate once the negligible ones are left out)."""
        cap = _slot_capacity(n_states)
        return (8 * n_entries + 8 * (5 * n_candidates + 2 * n_states)
                + 20 * (slots * cap + (1 << 16)))

    @property
    def nbytes(self) -> int:
        """Bytes held (for the memory estimate)."""
        return sum(a.nbytes for a in (
            self.row_ub, self.ub_step, self.near, self.row_hit_step, self.row_changed_step,
            self.rec_start, self.rec_len, self.rec_step, self.rec_rows, self.rec_vals,
            self.rec_base, self._slot_rows, self._slot_vals, self._slot_base))

    def chunk(self) -> int:
        """Candidates per candidate-kernel call that records rows (a candidate whose rows find
        no room in its slot is not recorded, and is computed again next time)."""
        return len(self._slot_rows) * PER_SLOT

    def cache(self, take: np.ndarray) -> KeptBounds:
        """The ``cache`` argument of :func:`~lmplace.uniqueness._kernels.candidate_bounds`
        for candidate indices ``take``."""
        return KeptBounds(self.row_ub, self.ub_step[take], self.near[take], self.row_hit_step,
                          self.rec_rows, self.rec_vals, self.rec_start[take],
                          self.rec_len[take], self.rec_step[take], self.rec_base,
                          self.row_changed_step)

    def level_one(self) -> RowRecords:
        """The ``store`` argument of :func:`~lmplace.uniqueness._kernels.candidate_values`
        that writes ``ub1`` values (:meth:`computed_level_one` afterwards)."""
        return RowRecords(self.row_ub, self._slot_rows[:1, :0], self._slot_vals[:1, :0],
                          np.zeros((0, 2), np.int64), self._slot_base[:1, :0])

    def computed_level_one(self, take: np.ndarray, commits: int) -> None:
        """The ``ub1`` values of candidate indices ``take`` were written after ``commits``."""
        self.ub_step[take] = commits

    def recording(self, n: int) -> RowRecords:
        """The ``store`` argument that records the rows of ``n`` candidates (at most
        :meth:`chunk`; :meth:`keep` afterwards)."""
        return RowRecords(np.zeros(0), self._slot_rows, self._slot_vals,
                          np.full((n, 2), -1, np.int64), self._slot_base)

    def keep(self, take: np.ndarray, store: RowRecords, commits: int) -> None:
        """Keep the records a :meth:`recording` call made for candidate indices ``take``."""
        slot_rows, slot_vals, pos = store.rec_rows, store.rec_vals, store.rec_pos
        slot_base = store.rec_base
        slots = len(slot_rows)
        ok = pos[:, 1] >= 0
        slot = np.arange(len(take)) % slots
        ends = np.zeros(slots, np.int64)
        np.maximum.at(ends, slot[ok], pos[ok, 0] + pos[ok, 1])
        self._room(int(ends.sum()))
        offset = np.zeros(slots, np.int64)
        for s in range(slots):
            offset[s] = self.used
            self.rec_rows[self.used:self.used + ends[s]] = slot_rows[s, :ends[s]]
            self.rec_vals[self.used:self.used + ends[s]] = slot_vals[s, :ends[s]]
            self.rec_base[self.used:self.used + ends[s]] = slot_base[s, :ends[s]]
            self.used += int(ends[s])
        self.rec_start[take[ok]] = offset[slot[ok]] + pos[ok, 0]
        self.rec_len[take] = np.where(ok, pos[:, 1], -1)
        self.rec_step[take] = commits

    def _room(self, n: int) -> None:
        """Make room for ``n`` more recorded rows: drop the records no candidate points to,
        then grow."""
        if self.used + n <= len(self.rec_rows):
            return
        live = np.flatnonzero(self.rec_len > 0)
        total = int(self.rec_len[live].sum())
        size = max(len(self.rec_rows), 3 * (total + n))
        rows, vals, base = np.zeros(size, np.int32), np.zeros(size), np.zeros(size)
        if len(live):
            starts, lens = self.rec_start[live], self.rec_len[live]
            new_starts = np.cumsum(lens) - lens
            src = np.repeat(starts - new_starts, lens) + np.arange(total)
            rows[:total], vals[:total] = self.rec_rows[src], self.rec_vals[src]
            base[:total] = self.rec_base[src]
            self.rec_start[live] = new_starts
        self.rec_rows, self.rec_vals, self.rec_base, self.used = rows, vals, base, total

    def committed(self, hit_rows: np.ndarray, near: np.ndarray, commits: int,
                  changed_rows: np.ndarray | None = None) -> None:
        """Commit number ``commits``: ``hit_rows`` hit its landmark, ``near`` are the
        candidates within ``2 d_max`` of it, ``changed_rows`` the rows whose pairs it changed
        (default: every row)."""
        self.row_hit_step[hit_rows] = commits
        if changed_rows is None:
            self.row_changed_step[:] = commits
        else:
            self.row_changed_step[changed_rows] = commits
        self.near[near] = commits
