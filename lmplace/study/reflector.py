"""Studies with a localizer that reports a fix (the ``reflector`` localizer): fix, false-fix
and refusal rates, time to first fix, tracking RMSE and lost share (docs/reflectors.md).

A trial is a simulated path as in every study (same path, odometry and filter seeds as
:func:`lmplace.localization.trials.path_trial`, so layouts are paired); after every scan it
records, besides the usual columns:

``tracking``
    the localizer reports a fix (its EKF runs: ``diagnostics()["tracking"]``);
``fix_wrong``
    it does and the estimate is wrong: more than :data:`FALSE_FIX_M` or :data:`FALSE_FIX_DEG`
    from the truth (a *false fix*, the dangerous case: the vehicle drives on a wrong pose);
``scan_fix``, ``scan_false``, ``scan_refused``
    the *single-scan* global fix of this scan on its own, independent of the filter's history
    (the localizer's :class:`~lmplace.localization.reflector.ConstellationMatcher`): a fix
    at the truth, a fix that is wrong, or a refusal (ambiguous: two hypotheses within the
    matcher's ratio; no pose is taken); none of the three when the scan gives no hypothesis;
``detections``, ``relocalized``
    detections in the scan (false ones included) and whether the innovation test failed.

:func:`fix_tables` turns ``results.csv`` rows into one row per environment, placer and count
with the trajectory as the unit: every rate is first averaged over a trajectory's scans (and
runs), then over trajectories, with a cluster-bootstrap interval; the pooled counts (``k`` of
``N`` scans) are given beside it, since a rate of 0 of 300 bounds the true rate only to about
1 % (the rule of three). Paired tests compare ``coverage-uniqueness`` with each other placer
(Wilcoxon on the trajectory means, Holm over the environment's family).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from lmplace.study.loading import TrialTask, select_columns
from lmplace.study.statistics import ALPHA, bootstrap_ci, holm, paired_test
from lmplace.study.store import COLUMNS

__all__ = ["FALSE_FIX_DEG", "FALSE_FIX_M", "FIX_COLUMNS", "ReflectorTrialTask",
           "fix_markdown", "fix_outcome", "fix_tables", "reports_fix", "trajectory_metrics"]

#: A fix farther than this from the truth is a false fix (metres, degrees).
FALSE_FIX_M = 1.0
FALSE_FIX_DEG = 10.0
#: Columns added to ``results.csv`` by :class:`ReflectorTrialTask`.
FIX_COLUMNS = ["tracking", "fix_wrong", "scan_fix", "scan_false", "scan_refused",
               "detections", "relocalized"]
#: The placer the paired tests compare with every other one.
REFERENCE_PLACER = "coverage-uniqueness"


def reports_fix(localizer: str) -> bool:
    """Does the localizer plugin report a fix (``reports_fix = True`` on its class)?"""
    from lmplace.errors import UnknownPluginError
    from lmplace.registry import get_registry

    try:
        factory = get_registry().get("localizer", localizer).factory
    except UnknownPluginError:
        return False
    return getattr(factory, "reports_fix", False) is True


def is_wrong(estimate, truth) -> bool:
    """More than :data:`FALSE_FIX_M` or :data:`FALSE_FIX_DEG` from the truth."""
    from lmplace.localization.metrics import pose_error

    e, h = pose_error(np.asarray(estimate, dtype=np.float64), np.asarray(truth))
    return bool(e > FALSE_FIX_M or math.degrees(h) > FALSE_FIX_DEG)


def fix_outcome(fix, truth) -> str:
    """``"fix"`` (a pose at the truth), ``"false"`` (a pose taken, wrong), ``"refused"``
    (ambiguous: no pose taken) or ``"none"`` (no hypothesis) of a
    :class:`~lmplace.localization.reflector.GlobalFix`."""
    if fix.pose is not None:
        return "false" if is_wrong(fix.pose, truth) else "fix"
    return "refused" if fix.ambiguous else "none"


@dataclass(frozen=True)
class ReflectorTrialTask(TrialTask):
    """A simulated-path trial of a localizer that reports a fix (module docstring)."""

    def run_trial(self) -> dict[str, Any]:
        from lmplace.localization.metrics import fraction_within, pose_error
        from lmplace.localization.trajectories import random_trajectory
        from lmplace.localization.trials import path_steps, trial_rng
        from lmplace.sensing.reflector import detections_from_scan
        from lmplace.study.loading import create_sensor, load_map_cached, localizer_factory

        start = time.perf_counter()
        map_ = load_map_cached(self.map_path, self.map_kind, self.resolution_m,
                               self.map_options)
        sensor = create_sensor(self.sensor, self.sensor_options)
        ids = np.asarray(self.site_ids, dtype=np.int64)
        # the draws of path_trial: path and odometry first, then the filter's seed
        path = random_trajectory(map_, sensor, ids, self.steps,
                                 trial_rng(self.seed, self.env_index, self.trajectory),
                                 **self.trajectory_options)
        loc = localizer_factory(self.localizer)(map_, sensor, ids, **self.localizer_options)
        loc.init_global(self.particles,
                        trial_rng(self.seed, self.env_index, self.trajectory, 1 + self.run))
        rows = []
        for t, step in enumerate(path_steps(path)):
            loc.step(step.odometry, step.scan)
            est = np.asarray(loc.estimate(), dtype=np.float64)
            e, h = pose_error(est, step.truth)
            diag = loc.diagnostics()
            tracking = bool(diag.get("tracking", 0.0))
            r, b = detections_from_scan(step.scan)
            single = fix_outcome(loc.matcher.match(r, b), step.truth) if len(ids) else "none"
            rows.append({
                "environment": self.environment, "placer": self.placer, "count": self.count,
                "trajectory": self.trajectory, "run": self.run, "step": t + 1,
                "fraction_within": fraction_within(loc.particles, step.truth, self.radius_m,
                                                   loc.weights),
                "error_m": e, "heading_error_deg": math.degrees(h),
                "n_eff": math.nan, "n_landmarks": len(ids), "particles": self.particles,
                "tracking": int(tracking), "fix_wrong": int(tracking and is_wrong(est,
                                                                                  step.truth)),
                "scan_fix": int(single == "fix"), "scan_false": int(single == "false"),
                "scan_refused": int(single == "refused"), "detections": len(r),
                "relocalized": int(diag.get("relocalized", 0.0))})
        return {"key": self.key, "rows": [select_columns(r, COLUMNS + FIX_COLUMNS) for r in rows],
                "seconds": time.perf_counter() - start}


# -- tables ------------------------------------------------------------------------------------

def trajectory_metrics(rows: list[dict]) -> dict[str, float]:
    """The route metrics of one run (its rows in step order).

    ``first_fix``: scans until the first correct fix (NaN: never); ``first_wrong``: the first
    fix the localizer reported was wrong (0/1; NaN: it never reported one); ``route_false``:
    share of scans with a false fix; ``rmse_m``: position RMSE over the scans after the first
    correct fix at which it tracks correctly; ``lost``: share of the scans after the first
    correct fix without a correct fix (lost, refusing, or wrong); the single-scan rates.
    """
    rows = sorted(rows, key=lambda r: int(r["step"]))
    tracking = np.array([int(float(r["tracking"])) for r in rows], bool)
    wrong = np.array([int(float(r["fix_wrong"])) for r in rows], bool)
    err = np.array([float(r["error_m"]) for r in rows])
    good = tracking & ~wrong
    first = int(np.argmax(good)) if good.any() else None
    reported = np.flatnonzero(tracking)
    after = slice(first + 1, None) if first is not None else slice(0, 0)
    tail_good = good[after]
    out = {"first_fix": math.nan if first is None else float(first + 1),
           "first_wrong": float(wrong[reported[0]]) if len(reported) else math.nan,
           "route_false": float(wrong.mean()),
           "rmse_m": float(np.sqrt(np.mean(err[after][tail_good] ** 2)))
           if tail_good.any() else math.nan,
           "lost": float((~tail_good).mean()) if len(tail_good) else math.nan}
    for key in ("scan_fix", "scan_false", "scan_refused"):
        out[key] = float(np.mean([float(r[key]) for r in rows]))
    out["scans"] = float(len(rows))
    out["scan_false_n"] = float(sum(float(r["scan_false"]) for r in rows))
    return out


#: Rates averaged per trajectory, then over trajectories (with an interval).
RATE_KEYS = ("scan_fix", "scan_false", "scan_refused", "first_wrong", "route_false", "lost")


def _per_trajectory(rows: list[dict]) -> dict[tuple, dict[int, dict[str, float]]]:
    """``{(environment, placer, count): {trajectory: metrics averaged over runs and seeds}}``."""
    runs: dict[tuple, list[dict]] = {}
    for r in rows:
        key = (r["environment"], r["placer"], int(r["count"]), int(r["trajectory"]),
               int(r["run"]), r.get("layout", ""))
        runs.setdefault(key, []).append(r)
    per: dict[tuple, dict[int, list[dict]]] = {}
    for (env, placer, count, traj, _run, _lay), rs in runs.items():
        per.setdefault((env, placer, count), {}).setdefault(traj, []).append(
            trajectory_metrics(rs))
    out: dict[tuple, dict[int, dict[str, float]]] = {}
    for group, trajs in per.items():
        out[group] = {}
        for traj, ms in trajs.items():
            out[group][traj] = {k: float(np.nanmean([m[k] for m in ms]))
                                if any(np.isfinite(m[k]) for m in ms) else math.nan
                                for k in ms[0]}
    return out


def fix_tables(rows: list[dict], seed: int = 0) -> dict[str, list[dict]]:
    """``{"summary": [...], "tests": [...]}`` from ``results.csv`` rows (module docstring)."""
    per = _per_trajectory(rows)
    summary = []
    for (env, placer, count), trajs in sorted(per.items()):
        units = [trajs[t] for t in sorted(trajs)]
        row: dict[str, Any] = {"environment": env, "placer": placer, "count": count,
                               "unit": "trajectory", "n": len(units),
                               "scans": int(sum(u["scans"] for u in units))}
        for i, key in enumerate(RATE_KEYS):
            v = np.array([u[key] for u in units])
            v = v[np.isfinite(v)]
            row[key] = float(v.mean()) if len(v) else math.nan
            row[f"{key}_n"] = len(v)
            lo, hi = bootstrap_ci(v, seed=seed + 17 * i + count)
            row[f"{key}_low"], row[f"{key}_high"] = lo, hi
        row["scan_false_count"] = int(sum(u["scan_false_n"] for u in units))
        first = np.array([u["first_fix"] for u in units])
        row["fixed_share"] = float(np.isfinite(first).mean())
        row["first_fix_mean"] = float(np.nanmean(first)) if np.isfinite(first).any() \
            else math.nan
        rm = np.array([u["rmse_m"] for u in units])
        row["rmse_median_m"] = float(np.nanmedian(rm)) if np.isfinite(rm).any() else math.nan
        summary.append(row)
    tests = []
    for env in sorted({g[0] for g in per}):
        refs = [g for g in per if g[0] == env and g[1] == REFERENCE_PLACER]
        family = []
        for ref in refs:
            for other in sorted(g for g in per if g[0] == env and g[1] != REFERENCE_PLACER):
                common = sorted(set(per[ref]) & set(per[other]))
                for key in ("scan_false", "scan_fix"):
                    a = [per[ref][t][key] for t in common]
                    b = [per[other][t][key] for t in common]
                    test = paired_test(a, b)
                    family.append({"environment": env, "metric": key, "placer": ref[1],
                                   "count": ref[2], "versus": other[1],
                                   "versus_count": other[2], "unit": "trajectory",
                                   "units": test.n, "mean": float(np.mean(a)),
                                   "versus_mean": float(np.mean(b)),
                                   "difference": test.mean_difference, "p_w": test.p_w})
        adjusted = holm([f["p_w"] for f in family])
        for f, p in zip(family, adjusted, strict=True):
            f["p_w_holm"] = float(p)
            f["shown"] = bool(np.isfinite(p) and p < ALPHA)
        tests += family
    return {"summary": summary, "tests": tests}


def _pct(v: float) -> str:
    return "—" if not np.isfinite(v) else f"{100 * v:.1f}"


def fix_markdown(tables: dict[str, list[dict]]) -> str:
    """The fix table and the tests as a ``report.md`` section."""
    lines = ["", "## Fixes (localizer reports a fix)", "",
             f"Unit: the trajectory (rates averaged over its scans first; n trajectories per "
             f"row); a false fix is a fix more than {FALSE_FIX_M:g} m or {FALSE_FIX_DEG:g}° "
             "from the truth. Percentages with 95 % cluster-bootstrap intervals; single-scan "
             "rates are of every scan matched on its own.", "",
             "| environment | placer | count | n | scans | single-scan fix % | single-scan "
             "FALSE fix % (k of scans) | refused % | first fix wrong % | fixed by end % | "
             "scans to 1st fix | route false-fix % | lost % | tracking RMSE m (median) |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    def ci(r: dict, key: str) -> str:
        return (f"{_pct(r[key])} [{_pct(r[key + '_low'])}, {_pct(r[key + '_high'])}]"
                if np.isfinite(r[key + "_low"]) else _pct(r[key]))

    for r in tables["summary"]:
        lines.append(
            f"| {r['environment']} | {r['placer']} | {r['count']} | {r['n']} | {r['scans']} | "
            f"{ci(r, 'scan_fix')} | {ci(r, 'scan_false')} ({r['scan_false_count']} of "
            f"{r['scans']}) | {ci(r, 'scan_refused')} | {_pct(r['first_wrong'])} | "
            f"{_pct(r['fixed_share'])} | "
            + ("—" if not np.isfinite(r["first_fix_mean"]) else f"{r['first_fix_mean']:.2f}")
            + f" | {ci(r, 'route_false')} | {_pct(r['lost'])} | "
            + ("—" if not np.isfinite(r["rmse_median_m"]) else f"{r['rmse_median_m']:.3f}")
            + " |")
    if tables["tests"]:
        lines += ["", f"Paired tests of {REFERENCE_PLACER} against each placer (Wilcoxon on "
                  "the trajectory means, Holm over each environment's family):", "",
                  "| environment | metric | versus | units | mean | versus mean | p (Holm) | "
                  "shown |", "|---|---|---|---|---|---|---|---|"]
        for t in tables["tests"]:
            lines.append(f"| {t['environment']} | {t['metric']} | {t['versus']}-"
                         f"{t['versus_count']} | {t['units']} | {_pct(t['mean'])} % | "
                         f"{_pct(t['versus_mean'])} % | {t['p_w_holm']:.3g} | "
                         f"{'yes' if t['shown'] else 'no'} |")
    return "\n".join(lines) + "\n"
