"""uniqueness.csv: the one-pass writer gives byte for byte what ``csv.writer`` row by row gave."""

from __future__ import annotations

import csv
from types import SimpleNamespace

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from tiny_maps import grid_map, odd_room

from lmplace.uniqueness.fast import FastEngine
from lmplace.uniqueness.figures import write_uniqueness_csv
from lmplace.uniqueness.problem import build_problem


def reference_csv(problem, result, path):
    """The writer as it was: one ``csv.writer`` row per state (the slow obvious reference)."""
    s = problem.states
    u, u_n = result.u, result.u_n
    with open(path, "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(["x", "y", "theta", "U", "U_n"])
        for i in range(len(s.theta)):
            writer.writerow([f"{s.xy[i, 0]:.6f}", f"{s.xy[i, 1]:.6f}", f"{s.theta[i]:.6f}",
                             f"{u[i]:.9g}", f"{u_n[i]:.9g}"])
    return path


def test_csv_of_a_small_map_is_byte_identical(tmp_path, small_sensor):
    problem = build_problem(grid_map(odd_room(), origin=(-3.25, 1.5)), small_sensor)
    result = FastEngine(problem).evaluate(tuple(problem.candidates.ids[:2].tolist()))
    new = write_uniqueness_csv(problem, result, tmp_path / "new.csv").read_bytes()
    old = reference_csv(problem, result, tmp_path / "old.csv").read_bytes()
    assert new == old
    assert new.count(b"\r\n") == len(problem.states) + 1


floats = st.floats(allow_nan=True, allow_infinity=True, width=64)


@settings(max_examples=50, deadline=None)
@given(st.lists(st.tuples(floats, floats, floats, floats, floats), min_size=0, max_size=20),
       st.sampled_from([np.float64, np.float32]))
def test_any_values_are_written_as_the_reference_writes_them(tmp_path_factory, rows, dtype):
    # NaN, infinities, -0.0, subnormals and float32 positions: the same text either way
    a = np.asarray(rows, dtype=np.float64).reshape(-1, 5)
    with np.errstate(over="ignore"):
        problem = SimpleNamespace(states=SimpleNamespace(xy=a[:, :2].astype(dtype),
                                                         theta=a[:, 2].astype(dtype)))
    result = SimpleNamespace(u=a[:, 3], u_n=a[:, 4])
    folder = tmp_path_factory.mktemp("csv")
    new = write_uniqueness_csv(problem, result, folder / "new.csv").read_bytes()
    assert new == reference_csv(problem, result, folder / "old.csv").read_bytes()
