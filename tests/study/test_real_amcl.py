"""Studies on logs with AMCL's settings (``amcl_params``, ``preset = "amcl"``): AMCL's update
trigger and the file's filter options reach the log trials, as in ``lmplace localize --log``;
and ``odometry_sign_from_truth``, the explicit correction of a log whose odometry lost its sign."""

from __future__ import annotations

import math
import textwrap

import numpy as np
import pytest

from lmplace.errors import InputError
from lmplace.localization.amcl import nav2_update_indices
from lmplace.localization.trials import update_indices
from lmplace.maps import load_map
from lmplace.maps.carmen import odometry_sign_from_truth, read_carmen_log
from lmplace.sensing.likelihood_field import LikelihoodFieldSensor
from lmplace.study.real import expand_log_trials, read_log
from lmplace.study.runner import check_study_folder, run_study
from lmplace.study.spec import load_spec

# the signless log is meant to be warned about
pytestmark = pytest.mark.filterwarnings("ignore:.*odometry never goes backward")


def _write_log(path, map_yaml, *, signless=False, n_beams=21):
    """A CARMEN log along the rooms' doorway row: 0.1 m steps forward, then backward
    (reversing, same heading). ``signless``: the ODOM poses keep going forward where the truth
    reverses (a log whose odometry lost its sign). No ODOM lines: the odometry is the FLASER
    lines' odometry poses."""
    grid = load_map(map_yaml)
    sensor = LikelihoodFieldSensor(fov_deg=180.0, n_beams=n_beams, max_range_m=8.0,
                                   range_noise_m=0.0)
    th = 0.3
    s = np.concatenate([np.arange(0.0, 3.0, 0.1), np.arange(3.0, 0.0, -0.1)])
    along = np.concatenate([[0.0], np.cumsum(np.abs(np.diff(s)))]) if signless else s
    lines = ["# synthetic", "PARAM robot_frontlaser_offset 0.0 nohost 0"]
    rng = np.random.default_rng(1)
    for k in range(len(s)):
        x, y = 1.0 + s[k] * math.cos(th), 1.6 + s[k] * math.sin(th) * 0.2
        scan = sensor.simulate(grid, np.zeros(0, dtype=np.int64), np.array([x, y, th]), rng)
        r = np.where(np.isfinite(scan.ranges), scan.ranges, 81.83)
        # the odometry frame is yawed: its heading is 45 deg, where nav2's per-axis trigger
        # fires a scan later than the distance rule
        ox, oy = along[k] * math.cos(math.pi / 4), along[k] * math.sin(math.pi / 4)
        lines.append(f"FLASER {n_beams} " + " ".join(f"{v:.3f}" for v in r)
                     + f" {x:.4f} {y:.4f} {th:.4f} {ox:.4f} {oy:.4f} {math.pi / 4:.4f}"
                       f" {k + 0.5:.1f} h {k + 0.5:.1f}")
    path.write_text("\n".join(lines) + "\n")
    return path


def _spec(tmp_path, tiny_map, localization="", env="", signless=False):
    (tmp_path / "data").mkdir(exist_ok=True)
    _write_log(tmp_path / "data" / "rooms.log", tiny_map, signless=signless)
    path = tmp_path / "real.toml"
    path.write_text(textwrap.dedent("""
        name = "real-amcl"
        seed = 5
        [[environments]]
        log = "data/rooms.log"
        name = "rooms-log"
        resolution_m = 0.1
        map_range_m = 8.0
        max_range_m = 6.0
        modes = ["tracking"]
        simulate = false
        tracking_particles = 60
    """) + textwrap.dedent(env) + textwrap.dedent("""
        [sensor]
        n_beams = 21
        [placement]
        placers = ["none"]
        counts = [2]
        [localization]
        particles = 60
    """) + textwrap.dedent(localization) + textwrap.dedent("""
        [executor]
        plugin = "serial"
    """))
    return path


def _nav2_file(tmp_path, d=0.15, a=0.3):
    path = tmp_path / "amcl.yaml"
    path.write_text(textwrap.dedent(f"""
        amcl:
          ros__parameters:
            laser_model_type: likelihood_field_prob
            max_beams: 11
            min_particles: 40
            max_particles: 80
            update_min_d: {d}
            update_min_a: {a}
    """))
    return path


def test_amcl_preset_log_trials_use_nav2s_trigger(tmp_path, tiny_map):
    spec = load_spec(_spec(tmp_path, tiny_map, 'preset = "amcl"\n',
                           env="update_min_m = 0.25\nupdate_min_deg = 60.0\n"))
    (task,) = expand_log_trials(spec, _layouts(spec, tmp_path), tmp_path / "out")
    assert task.update_rule == "nav2"
    log = read_log(task.log_path)
    want = nav2_update_indices(log.odometry, 0.25, math.radians(60.0),
                               float(log.odom_poses[0, 2]))
    distance = update_indices(log.odometry, 0.25, 60.0)
    assert len(want) != len(distance)  # the rules differ on this log
    rows = task.run_trial()["rows"]
    assert len(rows) == len(want)
    # recorded in spec.json: a folder run under the distance rule does not resume
    assert spec.to_dict()["environments"][0]["update_rule"] == {"tracking": "nav2"}
    plain = load_spec(_spec(tmp_path, tiny_map))
    assert "update_rule" not in plain.to_dict()["environments"][0]
    (ptask,) = expand_log_trials(plain, _layouts(plain, tmp_path), tmp_path / "out2")
    assert ptask.update_rule == "distance"


def test_amcl_params_reach_log_trials(tmp_path, tiny_map):
    amcl = _nav2_file(tmp_path)
    spec = load_spec(_spec(tmp_path, tiny_map, f'amcl_params = "{amcl.name}"\n'))
    env = spec.environments[0]
    # the file's thresholds where the environment sets none; tracking_particles is set
    assert env.update_min_m == pytest.approx(0.15)
    assert env.update_min_deg == pytest.approx(math.degrees(0.3))
    assert env.tracking_particles == 60
    (task,) = expand_log_trials(spec, _layouts(spec, tmp_path), tmp_path / "out")
    opts = task.localizer_options
    assert opts["combination"] == "amcl-prob" and opts["beam_rule"] == "nav2-prob"
    assert opts["max_beams"] == 11 and opts["kld"]["max_particles"] == 80
    assert task.update_rule == "nav2"
    # the environment's own keys win over the file's
    own = load_spec(_spec(tmp_path, tiny_map, f'amcl_params = "{amcl.name}"\n',
                          env='update_min_m = 0.4\ntracking_options = {max_beams = 7}\n'))
    (otask,) = expand_log_trials(own, _layouts(own, tmp_path), tmp_path / "out3")
    assert own.environments[0].update_min_m == 0.4
    assert otask.localizer_options["max_beams"] == 7


def _layouts(spec, out):
    from lmplace.study.runner import compute_layouts

    return compute_layouts(spec, out / "layouts-tmp")


def test_sign_correction_key(tmp_path, tiny_map):
    signless = _spec(tmp_path, tiny_map, signless=True,
                     env="odometry_sign_from_truth = true\n")
    spec = load_spec(signless)
    env = spec.environments[0]
    assert env.odometry_sign_from_truth
    assert spec.to_dict()["environments"][0]["odometry_sign_from_truth"] is True
    (task,) = expand_log_trials(spec, _layouts(spec, tmp_path), tmp_path / "out")
    assert task.sign_from_truth
    raw = read_carmen_log(env.log)
    fixed = read_log(task.log_path, None, True)
    assert fixed.info["odometry_sign_from_truth"] > 20  # the reversing half
    np.testing.assert_array_equal(fixed.odometry, odometry_sign_from_truth(raw).odometry)
    assert np.any(fixed.odometry[:, 0] < -0.05) and not np.any(raw.odometry[:, 0] < -0.05)
    # the corrected trial differs from the one as shipped
    rows = task.run_trial()["rows"]
    from dataclasses import replace

    shipped = replace(task, sign_from_truth=False).run_trial()["rows"]
    assert [r["error_m"] for r in rows] != [r["error_m"] for r in shipped]
    # resume notices a change of the key
    out = tmp_path / "study"
    run_study(spec, out)
    shipped_spec = load_spec(_spec(tmp_path, tiny_map, signless=True))
    assert "odometry_sign_from_truth" not in shipped_spec.to_dict()["environments"][0]
    with pytest.raises(InputError, match="different spec"):
        check_study_folder(shipped_spec, out)


def test_sign_correction_key_is_validated(tmp_path, tiny_map):
    with pytest.raises(InputError, match=r"environments\[0\]\.odometry_sign_from_truth.*true "
                                         r"or false"):
        load_spec(_spec(tmp_path, tiny_map, env='odometry_sign_from_truth = "yes"\n'))


def _tracking_rows(placer, errors_per_run, layout=None):
    rows = []
    for run, errors in enumerate(errors_per_run):
        for step, e in enumerate(errors, start=1):
            rows.append({"environment": "log", "source": "real", "placer": placer,
                         "count": 0 if placer == "none" else 2, "trajectory": 0, "run": run,
                         "step": step, "error_m": e, "mode": "tracking",
                         "layout": layout or f"{placer}-2"})
    return rows


def test_report_counts_lost_runs():
    """A run is lost when its error exceeds 1 m after the fifth update (an early spike is the
    initial spread, not a loss); the table gives the lost count and the RMSE of the others."""
    from lmplace.study.report_real import tables

    good = [0.1] * 10
    early = [2.0, 1.5] + [0.1] * 8          # above 1 m only in the first 5 updates
    lost = [0.1] * 6 + [1.5] * 4             # above 1 m at update 7
    rows = _tracking_rows("greedy", [good, early, lost, good]) + _tracking_rows(
        "none", [lost, lost, good, early])
    out = {t["placer"]: t for t in tables(rows, report_steps={2})["tracking"]}
    g, n = out["greedy"], out["none"]
    assert (g["runs_lost"], g["trials"], g["share_lost"]) == (1, 4, 0.25)
    assert (n["runs_lost"], n["trials"], n["share_lost"]) == (2, 4, 0.5)
    rmse = lambda e: float(np.sqrt(np.mean(np.square(e))))  # noqa: E731
    assert g["rmse_not_lost_m"] == pytest.approx(np.median([rmse(good), rmse(early),
                                                            rmse(good)]))
    assert n["rmse_not_lost_m"] == pytest.approx(np.median([rmse(good), rmse(early)]))
    every_lost = {t["placer"]: t for t in tables(_tracking_rows("greedy", [lost, lost]),
                                                 report_steps={2})["tracking"]}
    assert every_lost["greedy"]["runs_lost"] == 2
    assert math.isnan(every_lost["greedy"]["rmse_not_lost_m"])


def test_a_signless_logs_odometry_warning_is_said_once_per_study(tmp_path, tiny_map):
    from lmplace.maps.carmen import OdometryWarning

    path = _spec(tmp_path, tiny_map, signless=True, env="odometry_sign_from_truth = true\n")
    with pytest.warns(OdometryWarning) as record:  # "always": every warn call is recorded
        spec = load_spec(path)  # reads the log to check it has truth poses: silent
        run_study(spec, tmp_path / "study")  # the map, the trials: one line for the log
    lines = [str(w.message) for w in record if "odometry never goes backward" in str(w.message)]
    assert len(lines) == 1 and "rooms.log" in lines[0]


def test_a_study_reads_its_log_once_per_process(tmp_path, tiny_map, monkeypatch):
    """The spec's truth check and the trials share one read of the log file."""
    import lmplace.maps.logs as logs

    parsed = []
    parse = logs.read_carmen_log
    monkeypatch.setattr(logs, "read_carmen_log",
                        lambda path, **kw: parsed.append(path) or parse(path, **kw))
    spec = load_spec(_spec(tmp_path, tiny_map, signless=True,
                           env="odometry_sign_from_truth = true\n"))
    env = spec.environments[0]
    assert read_log(env.log, None, True).info["odometry_sign_from_truth"] > 20
    assert read_log(env.log, (0, 10)).ranges.shape[0] == 10
    assert len(parsed) == 1
