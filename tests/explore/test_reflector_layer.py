"""The explorer's reflector layer (``lmplace explore --sensor reflector``): reflectors seen per
place, ambiguous places from the landmark engine, the hover's reasons; in the state, over the
API and in the browser (waiting on the page's ``lmplace:updated`` event only)."""

from __future__ import annotations

import os
import threading
from pathlib import Path

import numpy as np
import pytest
from explore_helpers import CHROMIUM, HANG_S, small_sensor

from lmplace.cli import main


@pytest.fixture(scope="module")
def reflector_problem(symmetric_map, symmetric_file):
    from lmplace.explore import build_explorer
    from lmplace.registry import get_registry

    state = build_explorer(symmetric_map, small_sensor(),
                           reflector_sensor=get_registry().create("sensor", "reflector"),
                           meta={"map": str(symmetric_file), "working_resolution_m": 0.5})
    return state.problem, state.meta, state.reflector_layer


@pytest.fixture
def reflector_explorer(reflector_problem):
    from lmplace.explore import ExplorerState

    problem, meta, layer = reflector_problem
    return ExplorerState(problem, meta=meta, reflector_layer=layer)


def _layout(layer, n):
    """``n`` candidate sites of the reflector problem spread over the map."""
    ids = layer.problem.candidates.ids
    return tuple(int(s) for s in ids[:: max(1, len(ids) // n)][:n])


def test_layer_counts_and_ambiguity_match_the_landmark_reference(reflector_problem):
    """Per place: the reflectors the sensor itself says it detects, and U_n of the slow
    literal landmark engine; per drawn cell the worst place (a loop over the places)."""
    from lmplace.uniqueness import make_engine

    _, _, layer = reflector_problem
    ids = _layout(layer, 4)
    report, place_u = layer.evaluate(ids)
    refl = layer.sensor.reflectors(layer.problem.map, np.array(sorted(ids)))
    places = np.column_stack([layer.place_xy, np.zeros(len(layer.place_xy))])
    direct = layer.sensor.landmark_visibility(layer.problem.map, places, refl).reason
    assert np.array_equal(report.counts, (direct == 0).sum(1))
    slow = make_engine("landmark", layer.problem).evaluate(
        tuple(s for s in ids if s in set(layer.problem.candidates.ids.tolist()))).u_n
    expected = np.full(len(places), np.inf)
    for state, place in enumerate(layer.state_place):
        expected[place] = min(expected[place], slow[state])
    assert np.allclose(place_u, expected, rtol=1e-9, atol=1e-12)
    payload = layer.payload(ids)
    assert payload["n_ambiguous"] == int((expected < layer.ambiguous_u_n).sum())
    assert payload["covered_share"] == pytest.approx(float(np.mean(report.counts >= 3)))
    cell_of = layer._cell_of_place
    for k in range(len(layer.cells)):
        members = np.flatnonzero(cell_of == k)
        worst = min(members, key=lambda p: (report.counts[p], place_u[p]))
        assert payload["seen"][k] == report.counts[worst]
        assert payload["ambiguous"][k] == bool(place_u[worst] < layer.ambiguous_u_n)
    # no reflector: nothing seen, every place ambiguous (all states score alike)
    empty = layer.payload(())
    assert set(empty["seen"]) == {0} and empty["n_ambiguous"] == empty["n_places"]


def test_state_snapshots_carry_the_layer_and_the_hover_says_why(reflector_explorer):
    st = reflector_explorer
    layer = st.reflector_layer
    assert st.map_payload()["reflector"]["cells"] == [int(c) for c in layer.cells]
    for site in _layout(layer, 3):
        if site in st._candidates:
            st.add(site)
    ids = (*st.existing_ids, *st.layout)
    assert st.snapshot()["reflector"] == layer.payload(ids)
    report, _ = layer.evaluate(ids)
    bad = int(np.flatnonzero(~report.covered)[0])
    cell = int(layer.cells[layer._cell_of_place[bad]])
    doc = st.reflector_place(cell)
    assert doc["why"] == report.why(doc["place"])
    assert sum(doc["not_seen"].values()) + doc["seen"] == len(ids)
    from lmplace.errors import InputError

    with pytest.raises(InputError, match="holds no place"):
        st.reflector_place(-5)


def test_explore_reflector_flags_need_the_reflector_sensor(symmetric_file, tmp_path, capsys):
    assert main(["explore", str(symmetric_file), "--incidence-limit-deg", "40",
                 "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--incidence-limit-deg is for the reflector layer: add --sensor " \
        "reflector" in err[0]
    assert main(["explore", str(symmetric_file), "--sensor", "ray-beam",
                 "--out", str(tmp_path)]) == 2
    assert "expected likelihood-field or a landmark-only sensor" in capsys.readouterr().err


def test_explore_sensor_reflector_serves_the_layer(symmetric_file, tmp_path):
    """``lmplace explore MAP --sensor reflector`` as a process: the map and state carry the
    layer with the flags' rule, a place answers why, Ctrl-C stops it."""
    import json
    import signal
    import subprocess
    import sys
    import urllib.request

    from explore_helpers import SENSOR_ARGS

    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen(
        [sys.executable, "-m", "lmplace", "explore", str(symmetric_file), "--port", "0",
         "--out", str(tmp_path / "out"), "--sensor", "reflector", "--min-visible", "2",
         "--reflector-range", "12", *SENSOR_ARGS],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    try:
        line = proc.stdout.readline()
        assert line.startswith("explorer at http://127.0.0.1:"), line + proc.stderr.read()
        url = line.split()[2]

        def get(path):
            with urllib.request.urlopen(url + path, timeout=HANG_S) as res:
                return json.loads(res.read())

        refl = get("api/map")["reflector"]
        assert refl["min_visible"] == 2 and refl["max_range_m"] == 12.0
        state = get("api/state")["reflector"]
        assert state["n_covered"] == 0 and len(state["seen"]) == len(refl["cells"])
        place = get(f"api/reflector?cell={refl['cells'][0]}")
        assert place["seen"] == 0 and place["covered"] is False
        proc.send_signal(signal.SIGINT)
        assert proc.wait(30) == 130
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


# -- in the browser ------------------------------------------------------------------------

sync_api = pytest.importorskip("playwright.sync_api", reason="pip install playwright (dev extra)")


@pytest.fixture
def reflector_page(reflector_explorer, tmp_path):
    from test_browser import open_page

    from lmplace.explore import make_server

    if not os.access(CHROMIUM, os.X_OK):
        pytest.skip(f"{CHROMIUM} not found")
    srv = make_server(reflector_explorer, tmp_path / "export", port=0)
    thread = threading.Thread(target=srv.serve_forever, kwargs={"poll_interval": 0.05},
                              daemon=True)
    thread.start()
    try:
        with sync_api.sync_playwright() as pw:
            browser, page, errors = open_page(pw, srv.url)
            page.set_default_timeout(HANG_S * 1000)
            yield page
            assert errors == []
            browser.close()
    finally:
        srv.shutdown()
        srv.server_close()
        thread.join(10)


REFL_RGB = {"none": [185, 28, 28], "few": [245, 158, 11], "ambiguous": [192, 38, 211],
            "ok": [22, 163, 74]}


def _class(payload, k, min_visible):
    seen = payload["seen"][k]
    if seen == 0:
        return "none"
    if seen < min_visible:
        return "few"
    return "ambiguous" if payload["ambiguous"][k] else "ok"


def test_the_page_draws_coverage_and_ambiguity_and_hover_says_why(reflector_page,
                                                                  reflector_explorer, tmp_path):
    from test_browser import _click_cell, _pixel, _screen, settled

    page, st = reflector_page, reflector_explorer
    shots = Path(os.environ.get("LMPLACE_SCREENSHOTS", tmp_path))
    layer = st.reflector_layer
    assert page.is_visible("#layer") and page.input_value("#layer") == "reflectors"
    sites = [s for s in _layout(layer, 12) if s in st._candidates][:4]
    for site in sites:  # add by clicking the candidates' cells
        _click_cell(page, int(st.problem.map.site_cells([site])[0]))
    assert st.layout == tuple(sites)
    snap = st.snapshot()["reflector"]
    assert float(page.get_attribute("#covered", "data-value")) == snap["covered_share"]
    assert int(page.get_attribute("#ambiguous", "data-value")) == snap["n_ambiguous"]
    k_of = {cls: k for k in range(len(layer.cells))
            for cls in [_class(snap, k, layer.min_visible)]}
    assert len(k_of) >= 2  # the picture shows at least two kinds of place
    drawn = {int(c) for c in st.problem.map.site_cells(list(sites))}
    for cls, k in k_of.items():
        cell = int(layer.cells[k])
        if cell in drawn:
            continue
        got = _pixel(page, cell)  # blended over the native map (alpha 200 of 255)
        assert np.argmax(got) == np.argmax(REFL_RGB[cls]), (cls, got)
    # hover a place that is not covered: the panel says what it sees and why not the rest
    report, _ = layer.evaluate((*st.existing_ids, *st.layout))
    bad = int(np.flatnonzero(~report.covered)[0])
    cell = int(layer.cells[layer._cell_of_place[bad]])
    doc = st.reflector_place(cell)
    page.mouse.move(*_screen(page, cell))
    page.wait_for_function(f"document.getElementById('hover-seen') && "
                           f"document.getElementById('hover-seen').textContent === "
                           f"'{doc['seen']}'")
    assert page.text_content("#hover-covered") == "not covered"
    why = page.text_content("#hover-why")
    for reason, n in doc["not_seen"].items():
        assert f"{n} {reason}" in why
    assert page.text_content("#hover-ambiguous") == ("ambiguous" if doc["ambiguous"]
                                                     else "unique")
    page.screenshot(path=str(shots / "explore-reflector.png"))
    # the laser's U_n layer is one switch away, and back
    detail = settled(page, lambda: page.select_option("#layer", "uniqueness"))
    assert detail["reason"] == "layer"
    settled(page, lambda: page.select_option("#layer", "reflectors"))


def test_suggest_in_the_reflector_layer_is_the_coverage_greedy_pick(reflector_explorer):
    """Suggest by coverage gives ``place --objective coverage``'s next pick (the candidate
    seen by most places below K, ties by the laser's uniqueness gain) step by step; Auto runs
    that greedy until every coverable place is covered."""
    from lmplace.placement.coverage import place_coverage

    st = reflector_explorer
    layer = st.reflector_layer
    _, placed, _ = place_coverage(st.problem.map, layer.sensor, min_visible=layer.min_visible,
                                  n_theta=st.problem.uniqueness.states.n_theta,
                                  allowed_site_ids=st.problem.candidates.ids, max_count=3,
                                  tie_sensor=small_sensor())
    assert len(placed.landmark_ids) == 3
    for pick in placed.landmark_ids:
        doc = st.suggest(objective="coverage")
        assert doc["objective"] == "coverage" and doc["candidates"][0]["site"] == pick
        gains = [c["gain"] for c in doc["candidates"]]
        assert gains[0] == max(gains) and gains[1:] == sorted(gains[1:], reverse=True)
        st.add(pick)
    # from a layout whose reflectors hide each other from afar (two 0.5 m apart), the step is
    # place's repair step: the greedy on the layout as installed sees it
    from lmplace.placement.coverage import _uniqueness_tie_break, coverage_greedy
    from lmplace.uniqueness import build_problem
    from lmplace.uniqueness.coverage import LandmarkVisibility, landmark_visibility

    chosen = (*st.existing_ids, *st.layout)
    cand = layer.coverage_candidates(st.problem.candidates.ids)
    vis = landmark_visibility(layer.problem, np.union1d(cand, chosen), resolve=False)
    lay = landmark_visibility(layer.problem, chosen)
    merged = LandmarkVisibility(vis.site_ids, vis.landmark_xy, vis.place_xy, vis.reason.copy(),
                                vis.state_place, vis.per_state)
    merged.reason[:, vis.columns(chosen)] = lay.reason[:, lay.columns(chosen)]
    tie = _uniqueness_tie_break(build_problem(st.problem.map, small_sensor(),
                                              n_theta=st.problem.uniqueness.states.n_theta),
                                "fast", None)
    step = coverage_greedy(merged, min_visible=layer.min_visible, existing_ids=chosen,
                           candidate_ids=cand, max_count=1, tie_break=tie)
    assert st.suggest(objective="coverage")["candidates"][0]["site"] == step.landmark_ids[0]
    assert st.suggest()["objective"] == "coverage"  # the layer's default
    assert st.suggest(objective="uniqueness")["objective"] == st.problem.objective.name
    # the gain is the places below K that see the candidate (a loop over the places)
    report, _ = layer.evaluate((*st.existing_ids, *st.layout))
    top = st.suggest(objective="coverage")["candidates"][0]
    sees = layer.sensor.landmark_visibility(
        layer.problem.map, np.column_stack([layer.place_xy, np.zeros(len(layer.place_xy))]),
        layer.sensor.reflectors(layer.problem.map, np.array([top["site"]]))).reason[:, 0] == 0
    below = [p for p in range(len(sees)) if sees[p] and report.counts[p] < layer.min_visible]
    assert top["places"] == len(below)  # every place is coverable here (Auto covers all)
    states = np.bincount(layer.state_place, minlength=len(layer.place_xy))
    assert top["gain"] == sum(states[p] for p in below)  # a place weighs its states
    status = st.start_auto(objective="coverage")
    assert status["mode"] == "coverage"
    st.wait_auto()
    job = st.auto_status()
    assert job["stopped_by"] == "rule" and job["picks"] >= 1 and job["objective"] == 1.0, job
    assert st.suggest(objective="coverage")["candidates"] == []  # nothing more to cover
    snap = st.snapshot()["reflector"]
    assert snap["n_uncovered"] == len(layer.place_xy) - snap["n_covered"]
    report, _ = layer.evaluate((*st.existing_ids, *st.layout))
    assert [w["why"] for w in snap["worst"]] == [report.why(p) for p in report.worst(5)]
    from lmplace.errors import InputError

    with pytest.raises(InputError, match="objective"):
        st.suggest(objective="best")


def test_the_page_suggests_by_coverage_in_the_reflector_layer_and_lists_the_worst(
        reflector_page, reflector_explorer):
    """In the reflector layer Suggest lists the coverage greedy's picks (the state's), the
    panel the worst places with why they fail; in the U_n layer Suggest is the laser's."""
    from test_browser import settled

    page, st = reflector_page, reflector_explorer
    assert page.input_value("#layer") == "reflectors"
    settled(page, lambda: page.click("#suggest"))
    items = page.locator("#suggestions li")
    want = st.suggest(objective="coverage")["candidates"]
    assert items.count() == len(want) == 5
    assert [int(items.nth(k).get_attribute("data-site")) for k in range(5)] == \
        [c["site"] for c in want]
    assert page.get_attribute("#suggestions", "data-objective") == "coverage"
    assert f"seen by {want[0]['places']} places below" in items.nth(0).text_content()
    settled(page, lambda: items.nth(0).click())  # one click away
    assert st.layout == (want[0]["site"],)
    snap = st.snapshot()["reflector"]
    worst = page.locator("#refl-worst li")
    assert worst.count() == len(snap["worst"]) > 0
    assert [worst.nth(k).text_content() for k in range(worst.count())] == \
        [w["why"] for w in snap["worst"]]
    assert "not seen:" in snap["worst"][0]["why"]  # the reasons: out of range, occluded, ...
    assert page.text_content("#refl-uncovered") == str(snap["n_uncovered"])
    settled(page, lambda: page.select_option("#layer", "uniqueness"))
    settled(page, lambda: page.click("#suggest"))
    best, _ = st.session.best_candidate(st.problem.objective)
    assert int(items.nth(0).get_attribute("data-site")) == best
    assert page.get_attribute("#suggestions", "data-objective") == st.problem.objective.name
