"""Report of log trials (paper VI-C): tables, paired tests and Fig. 7 / Fig. 8.

Used by :func:`lmplace.study.report.make_report` for studies with log environments. Every layout
is localized on the same parts of the log with the same filter seeds and detection draws, so
placers are compared with paired tests (:mod:`lmplace.study.statistics`), Holm-adjusted over
each (environment, source) family.

Units: in global localization the runs of one part share its scans and odometry, so the **part
of the log** is the unit (the runs' paired differences averaged per part; with ``parts`` = 5
no two-sided test can reach p < 0.05, which is why ``examples/paper-real.toml`` cuts the logs
into more parts). Tracking runs the whole log once per filter seed: its unit is the filter run,
and its tests speak of this one log only (they say nothing about other logs of the building).
"""

from __future__ import annotations

import math
from collections import defaultdict

import numpy as np

from lmplace.study.runner import label
from lmplace.study.statistics import ALPHA, clustered_paired_test, holm

REFERENCE = "greedy"
#: The unit of the global-localization tests on a log, and of the tracking tests.
GLOBAL_UNIT = "part of the log"
TRACKING_UNIT = "filter run (one log)"
#: A tracking run is *lost* when its error exceeds this after the first updates (as
#: ``benchmarks/nav2_tracking.py`` defines it).
LOST_M = 1.0
LOST_AFTER_UPDATES = 5


def lost_runs(rows: list[dict]) -> dict[tuple, dict[tuple, bool]]:
    """``(environment, source, placer, count) -> {(trajectory, run, layout): lost}`` of the
    tracking rows:
    a run is lost when its error exceeds :data:`LOST_M` at any update after the first
    :data:`LOST_AFTER_UPDATES` (steps are counted from 1). Each layout's run is its own trial
    (a placer with several baseline seeds has one per layout)."""
    out: dict[tuple, dict[tuple, bool]] = defaultdict(dict)
    for r in rows:
        if r["mode"] != "tracking":
            continue
        key = (r["environment"], r["source"], r["placer"], r["count"])
        run = (r["trajectory"], r["run"], r.get("layout", ""))
        late = int(r["step"]) > LOST_AFTER_UPDATES and float(r["error_m"]) > LOST_M
        out[key][run] = out[key].get(run, False) or late
    return out


def _global_groups(rows, source=None):
    groups = defaultdict(list)
    for r in rows:
        if r["mode"] == "global" and (source is None or r["source"] == source):
            groups[(r["environment"], r["source"], r["placer"], r["count"], r["step"])].append(
                r["fraction_within"])
    return {k: np.asarray(v) for k, v in groups.items()}


def tables(rows: list[dict], report_steps, seed: int = 0) -> dict[str, list[dict]]:
    """``summary`` (global: fraction per env, source, placer, step), ``tests`` (greedy against
    each other placer per source and reported step, paired) and ``tracking`` (RMSE / max error,
    greedy's per-run RMSE paired with each other placer's)."""
    from lmplace.study.comparisons import paired_comparisons, paired_values, summarize

    global_rows = [r for r in rows if r["mode"] == "global"]
    summary = []
    tests = []
    for src in sorted({r["source"] for r in global_rows}):
        sub = [r for r in global_rows if r["source"] == src]
        summary += [{"source": src, **row} for row in summarize(sub, seed)]
        tests += [{"source": src, **t}
                  for t in paired_comparisons(sub, report_steps, seed, unit=GLOBAL_UNIT)]
    per_run = paired_values([r for r in rows if r["mode"] == "tracking"], "error_m",
                            keys=("environment", "source", "placer", "count"))
    stats_by = {}
    for key, runs in per_run.items():
        stats_by[key] = {run: (float(np.sqrt(np.mean(np.square(e)))), float(np.max(e)),
                               float(np.mean(np.asarray(e) > 1.0)), len(e))
                         for run, e in runs.items()}
    lost_by = lost_runs(rows)
    tracking = []
    for (env, src, pl, c), runs in sorted(stats_by.items()):
        lost = lost_by.get((env, src, pl, c), {})
        gone = {run[:2] for run, flag in lost.items() if flag}
        kept = [k for k in runs if k not in gone]
        rmse = np.array([x[0] for x in runs.values()])
        ref_key = next((k for k in stats_by if k[:3] == (env, src, REFERENCE)), None)
        ref = stats_by.get(ref_key, {})
        common = sorted(set(ref) & set(runs))
        test = clustered_paired_test([[ref[k][0] - runs[k][0]] for k in common],
                                     unit=TRACKING_UNIT) \
            if pl != REFERENCE and common else None
        first = next(iter(runs.values()))
        tracking.append({
            "environment": env, "source": src, "placer": label(pl), "count": c,
            "runs": len(runs), "updates": first[3],
            "rmse_m": float(rmse.mean()), "rmse_std_m": float(rmse.std(ddof=1))
            if len(rmse) > 1 else 0.0,
            "max_error_m": float(max(x[1] for x in runs.values())),
            "mean_max_error_m": float(np.mean([x[1] for x in runs.values()])),
            "fraction_over_1m": float(np.mean([x[2] for x in runs.values()])),
            "runs_lost": int(sum(lost.values())), "trials": len(lost),
            "share_lost": float(np.mean(list(lost.values()))) if lost else math.nan,
            "rmse_not_lost_m": float(np.median([runs[k][0] for k in kept]))
            if kept else math.nan,
            "greedy_rmse_m": float(np.mean([x[0] for x in ref.values()])) if ref else math.nan,
            "unit": TRACKING_UNIT, "pairs": len(common) if test else 0,
            "p_t": test.p_t if test else math.nan, "p_w": test.p_w if test else math.nan,
        })
    for env, src in {(t["environment"], t["source"]) for t in tracking}:
        family = [t for t in tracking if (t["environment"], t["source"]) == (env, src)]
        for key in ("p_t", "p_w"):
            for t, adj in zip(family, holm([t[key] for t in family]), strict=True):
                t[f"{key}_holm"] = float(adj)
    for t in tracking:
        # lower RMSE is better for greedy
        t["better"] = bool(t["p_w_holm"] < ALPHA and t["greedy_rmse_m"] < t["rmse_m"])
        t["worse"] = bool(t["p_w_holm"] < ALPHA and t["greedy_rmse_m"] > t["rmse_m"])
    return {"summary": summary, "tests": tests, "tracking": tracking}


def fig7(rows, folder, env, save, colors) -> list:
    import matplotlib.pyplot as plt

    groups = _global_groups([r for r in rows if r["environment"] == env])
    if not groups:
        return []
    fig, ax = plt.subplots(figsize=(7, 4.2))
    keys = sorted({(src, pl, c) for (_, src, pl, c, _) in groups})
    for src, pl, c in keys:
        steps = sorted(s for (e, s2, p2, c2, s) in groups if (s2, p2, c2) == (src, pl, c))
        mean = np.array([groups[(env, src, pl, c, s)].mean() for s in steps])
        std = np.array([groups[(env, src, pl, c, s)].std() for s in steps])
        style = "-" if src == "real" else "--"
        name = label(pl) + ("" if src == "real" else " (sim)")
        ax.plot(steps, mean, style, marker="o" if src == "real" else None, ms=3,
                color=colors.get(pl), label=name, lw=2 if pl in ("greedy", "none") else 1)
        if src == "real" and pl in ("greedy", "none"):
            ax.fill_between(steps, mean - std, mean + std, color=colors.get(pl), alpha=0.12)
    ax.set_xlabel("time step (measurement updates)")
    ax.set_ylabel("fraction of particles within 1.5 m")
    ax.set_ylim(-0.02, 1.02)
    ax.set_title(f"{env}: global localization from the log's parts (solid: real scans, "
                 "dashed: sim)", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    return save(fig, folder, f"fig7-{env}")


def fig8(rows, folder, env, save, colors) -> list:
    import matplotlib.pyplot as plt

    series = defaultdict(lambda: defaultdict(list))
    for r in rows:
        if r["environment"] == env and r["mode"] == "tracking" and r["source"] == "real":
            series[r["placer"]][r["step"]].append(r["error_m"])
    if not series:
        return []
    fig, ax = plt.subplots(figsize=(9, 3.8))
    for pl in sorted(series, key=lambda p: (p in ("greedy", "none"), p)):
        steps = np.array(sorted(series[pl]))
        mean = np.array([np.mean(series[pl][s]) for s in steps])
        main = pl in ("greedy", "none")
        ax.plot(steps, mean, color=colors.get(pl), lw=1.6 if main else 0.7,
                alpha=1.0 if main else 0.6,
                label=f"{label(pl)} (RMSE {math.sqrt(np.mean(mean ** 2)):.2f} m)")
    ax.set_xlabel("time step (measurement updates along the log)")
    ax.set_ylabel("error of the mean pose [m]")
    ax.set_title(f"{env}: position tracking with and without landmarks", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    return save(fig, folder, f"fig8-{env}")


def markdown(spec: dict, real: dict) -> str:
    steps = [s for s in spec["report_steps"]]
    lines = ["", "## Real data (paper VI-C)", "",
             "Global localization from uniform particles at the start of each part of the log "
             "(real scans with simulated landmark detections, and *sim*: scans simulated at the "
             "same true poses); position tracking over the whole log.", ""]
    envs = sorted({r["environment"] for r in real["summary"]} |
                  {r["environment"] for r in real["tracking"]})
    for env in envs:
        if not any(r["environment"] == env for r in real["summary"]):
            lines += _tracking_lines(real, env)  # tracking only: no empty global tables
            continue
        lines += [f"### {env}: fraction within {spec['radius_m']} m (mean over parts [95 % "
                  "cluster-bootstrap interval])", "",
                  f"Unit: the {GLOBAL_UNIT}; 'parts x runs' is what each row rests on.", "",
                  "| source | placer | landmarks | parts x runs | "
                  + " | ".join(f"t={s}" for s in steps) + " |",
                  "|---|---|---:|---:|" + "---:|" * len(steps)]
        keys = sorted({(r["source"], r["placer"], r["count"]) for r in real["summary"]
                       if r["environment"] == env})
        for src, pl, c in keys:
            cells, sizes = [], set()
            for s in steps:
                m = [r for r in real["summary"] if r["environment"] == env and
                     (r["source"], r["placer"], r["count"], r["step"]) == (src, pl, c, s)]
                cells.append(f"{m[0]['mean']:.3f} [{m[0]['ci_low']:.2f}, "
                             f"{m[0]['ci_high']:.2f}]" if m else "")
                sizes |= {f"{m[0]['n']} x {m[0]['runs_per_unit']}"} if m else set()
            lines.append(f"| {src} | {pl} | {c} | {', '.join(sorted(sizes))} | "
                         + " | ".join(cells) + " |")
        mine = [t for t in real["tests"] if t["environment"] == env]
        family = max((t["family"] for t in mine), default=0)
        lines += ["", "Paired tests, greedy against each other placer (same parts and seeds). "
                  f"**Unit: the {GLOBAL_UNIT}** (its runs share scans and odometry): the runs' "
                  "paired differences are averaged per part and the part means tested, Wilcoxon "
                  f"signed-rank, Holm over each source ({family} tests), alpha = {ALPHA}; "
                  "'not shown' is not equality:", "",
                  "| source | step | versus | parts x runs | greedy | other | p (t, Holm) | "
                  "p (sign-flip, Holm) | p (Wilcoxon, Holm) | verdict |",
                  "|---|---:|---|---:|---:|---:|---:|---:|---:|---|"]
        for t in mine:
            verdict = "better" if t["better"] else "worse" if t["worse"] else "not shown"
            lines.append(f"| {t['source']} | {t['step']} | {t['versus']} | {t['units']} x "
                         f"{t['runs_per_unit']} | {t['mean']:.3f} | {t['versus_mean']:.3f} | "
                         f"{t['p_t_holm']:.3g} | {t['p_signflip_holm']:.3g} | "
                         f"{t['p_w_holm']:.3g} | {verdict} |")
        lines += _tracking_lines(real, env)
    return "\n".join(lines) + "\n"


def _tracking_lines(real: dict, env: str) -> list[str]:
    """The tracking table of ``env`` (no lines without tracking rows)."""
    track = [r for r in real["tracking"] if r["environment"] == env]
    if not track:
        return [""]
    lines = ["", f"### {env}: position tracking", "",
             f"Unit: the {TRACKING_UNIT}: each run tracks the whole log with its own "
             "filter seed, so the tests compare the placers on this log only.", "",
             f"A run is lost when its error exceeds {LOST_M:g} m at any update after "
             f"the {LOST_AFTER_UPDATES}th.", "",
             "| source | placer | landmarks | runs | updates | lost | RMSE of the runs "
             "not lost (median) m | RMSE m | max error m | updates > 1 m | p (greedy's RMSE "
             "vs this, paired Wilcoxon, Holm; pairs = runs both have) |",
             "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in track:
        verdict = ", greedy better" if r["better"] else ", greedy worse" if r["worse"] else ""
        p = ("–" if r["placer"] == REFERENCE or not r["pairs"]
             else f"{r['p_w_holm']:.3g} ({r['pairs']} pairs{verdict})")
        lines.append(f"| {r['source']} | {r['placer']} | {r['count']} | {r['runs']} | "
                     f"{r['updates']} | {r['runs_lost']} of {r['trials']} | "
                     f"{r['rmse_not_lost_m']:.3f} | "
                     f"{r['rmse_m']:.3f} ± {r['rmse_std_m']:.3f} | "
                     f"{r['max_error_m']:.2f} | {100 * r['fraction_over_1m']:.1f} % | {p} |")
    return lines + [""]
