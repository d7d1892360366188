"""The example plugin: registered through its entry point, and passing lmplace's contracts.

``tiny_problem`` and the ``check_*`` functions come from ``lmplace.testing`` (a pytest plugin
installed with lmplace).
"""

from __future__ import annotations

import numpy as np
import pytest
from lmplace_example.placer import FarthestPointPlacer

from lmplace.errors import InputError
from lmplace.registry import get_registry
from lmplace.testing import check_placer


def test_registered_through_the_entry_point():
    entry = get_registry().get("placer", "farthest-point")
    assert entry.distribution == "lmplace-example"
    assert isinstance(entry.factory(count=2), FarthestPointPlacer)


def test_passes_the_placer_contract(tiny_problem):
    check_placer(FarthestPointPlacer(count=4), tiny_problem)
    check_placer(get_registry().create("placer", "farthest-point", count=2), tiny_problem)


def test_picks_spread_out(tiny_problem):
    placement = FarthestPointPlacer(count=5).place(tiny_problem, np.random.default_rng(3))
    pos = tiny_problem.positions(placement.landmark_ids)
    # farthest-first: each pick is at least as far from the earlier picks as any later pick is
    gaps = [np.linalg.norm(pos[:k] - pos[k], axis=1).min() for k in range(1, 5)]
    assert all(a >= b - 1e-12 for a, b in zip(gaps, gaps[1:], strict=False))
    assert np.isfinite(placement.objective_trace).all()


def test_count_is_required_and_checked(tiny_problem):
    with pytest.raises(InputError, match="count"):
        FarthestPointPlacer()
    with pytest.raises(InputError, match="count"):
        FarthestPointPlacer(count=10_000).place(tiny_problem, np.random.default_rng(0))


def test_cli(tmp_path, capsys, tiny_grid):
    from lmplace.cli import main
    from lmplace.maps.ros import write_ros_map

    yaml = write_ros_map(tiny_grid, tmp_path / "map.yaml")
    assert main(["plugins", "--kind", "placer"]) == 0
    assert "farthest-point" in capsys.readouterr().out
    assert main(["place", str(yaml), "--placer", "farthest-point", "--count", "3",
                 "--out", str(tmp_path / "out")]) == 0
    assert (tmp_path / "out" / "landmarks.yaml").is_file()
