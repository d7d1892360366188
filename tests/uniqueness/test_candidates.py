"""Candidate sets: the sites an ideal beam hits (default) or every occupied cell (the paper's)."""

from __future__ import annotations

import numpy as np
import pytest
from tiny_maps import grid_map, room

from lmplace.errors import InputError
from lmplace.uniqueness import ENGINES
from lmplace.uniqueness.problem import build_problem


def _hidden_site_room():
    """A room with a solid 3 x 3 pillar: its centre cell is a site no beam can reach."""
    cells = room(12, 14)
    cells[4:7, 5:8] = 1
    return grid_map(cells)


def test_visible_is_the_hit_sites_and_occupied_is_every_site(small_sensor):
    m = _hidden_site_room()
    visible = build_problem(m, small_sensor)
    occupied = build_problem(m, small_sensor, candidates="occupied")
    hit = np.unique(visible.scans.hit_ids[visible.scans.hit_ids >= 0])
    assert visible.candidates.ids.tolist() == sorted(hit.tolist())
    assert occupied.candidates.ids.tolist() == sorted(m.candidates().ids.tolist())
    hidden = 5 * 14 + 6  # the pillar's centre cell (row 5, col 6)
    assert hidden in occupied.candidates.ids and hidden not in visible.candidates.ids
    assert len(occupied.candidates) - len(visible.candidates) == 1  # only the pillar's centre
    assert occupied.info["n_visible"] == len(visible.candidates)
    assert occupied.candidate_set == "occupied" and visible.candidate_set == "visible"
    np.testing.assert_allclose(
        occupied.candidates.positions,
        m.candidates().positions[np.argsort(m.candidates().ids)])


def test_an_unseen_candidate_changes_nothing_and_n_scales_the_stop_rule(small_sensor):
    from lmplace.placement import build_placement_problem
    from lmplace.registry import get_registry

    m = _hidden_site_room()
    problem = build_problem(m, small_sensor, candidates="occupied")
    hidden = 5 * 14 + 6
    # the engines for a laser's problem (the landmark engine takes landmark-only sensors)
    for engine in ENGINES.values():
        if getattr(engine, "observes", "beams") != "beams":
            continue
        eng = engine(problem)
        assert eng.evaluate([hidden]).average == pytest.approx(eng.evaluate([]).average,
                                                               rel=1e-12)
    reg = get_registry()
    n = {}
    for cand in ("visible", "occupied"):
        # clutter exclusion (no wall face) would drop the unseen site from both sets
        pp = build_placement_problem(m, small_sensor, objective=reg.create("objective", "avg"),
                                     candidates=cand, allow_clutter=True)
        placement = reg.create("placer", "greedy", epsilon=1.0).place(
            pp, np.random.default_rng(0))
        n[cand] = placement.n_candidates
        assert hidden not in placement.selected_ids
    assert n["occupied"] > n["visible"]


def test_bad_candidate_set_is_one_clear_error(small_sensor):
    with pytest.raises(InputError, match="visible, occupied"):
        build_problem(_hidden_site_room(), small_sensor, candidates="all")
