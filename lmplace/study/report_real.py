"""Report of log trials (paper VI-C): tables, Welch t-tests and Fig. 7 / Fig. 8.

Used by :func:`lmplace.study.report.make_report` for studies with log environments.
"""

from __future__ import annotations

import math
from collections import defaultdict

import numpy as np
from scipy import stats

from lmplace.study.runner import label

ALPHA = 0.05
REFERENCE = "greedy"


def _global_groups(rows, source=None):
    groups = defaultdict(list)
    for r in rows:
        if r["mode"] == "global" and (source is None or r["source"] == source):
            groups[(r["environment"], r["source"], r["placer"], r["count"], r["step"])].append(
                r["fraction_within"])
    return {k: np.asarray(v) for k, v in groups.items()}


def _welch(a, b) -> tuple[float, float]:
    if len(a) > 1 and len(b) > 1 and (np.std(a) > 0 or np.std(b) > 0):
        t, p = stats.ttest_ind(a, b, equal_var=False)
        return float(t), float(p)
    return math.nan, math.nan


def tables(rows: list[dict], report_steps) -> dict[str, list[dict]]:
    """``summary`` (global: fraction per env, source, placer, step), ``ttests`` (avg-u against
    each other placer per source and reported step) and ``tracking`` (RMSE / max error)."""
    from lmplace.study.report import welch_tests

    groups = _global_groups(rows)
    summary = [{"environment": env, "source": src, "placer": label(pl), "count": c, "step": s,
                "mean": float(v.mean()), "std": float(v.std(ddof=1)) if len(v) > 1 else 0.0,
                "n": len(v)}
               for (env, src, pl, c, s), v in sorted(groups.items())]
    ttests = []
    for src in sorted({r["source"] for r in rows if r["mode"] == "global"}):
        sub = [r for r in rows if r["mode"] == "global" and r["source"] == src]
        for t in welch_tests(sub, report_steps):
            ttests.append({"source": src, **t})
    per_run = defaultdict(list)
    for r in rows:
        if r["mode"] == "tracking":
            per_run[(r["environment"], r["source"], r["placer"], r["count"], r["run"])].append(
                r["error_m"])
    stats_by = defaultdict(list)
    for (env, src, pl, c, _run), errs in per_run.items():
        e = np.asarray(errs)
        stats_by[(env, src, pl, c)].append((float(np.sqrt(np.mean(e * e))), float(e.max()),
                                            float(np.mean(e > 1.0)), len(e)))
    tracking = []
    for (env, src, pl, c), runs in sorted(stats_by.items()):
        rmse = np.array([x[0] for x in runs])
        ref = stats_by.get(next((k for k in stats_by if k[:3] == (env, src, REFERENCE)),
                                None), [])
        ref_rmse = np.array([x[0] for x in ref])
        t, p = _welch(ref_rmse, rmse) if pl != REFERENCE and len(ref) else (math.nan, math.nan)
        tracking.append({
            "environment": env, "source": src, "placer": label(pl), "count": c,
            "runs": len(runs), "updates": runs[0][3],
            "rmse_m": float(rmse.mean()), "rmse_std_m": float(rmse.std(ddof=1))
            if len(rmse) > 1 else 0.0,
            "max_error_m": float(max(x[1] for x in runs)),
            "mean_max_error_m": float(np.mean([x[1] for x in runs])),
            "fraction_over_1m": float(np.mean([x[2] for x in runs])),
            "avg_u_rmse_m": float(ref_rmse.mean()) if len(ref_rmse) else math.nan,
            "t": t, "p": p,
            "avg_u_better": bool(len(ref_rmse) and ref_rmse.mean() < rmse.mean() and p < ALPHA)
            if pl != REFERENCE else False,
        })
    return {"summary": summary, "ttests": ttests, "tracking": tracking}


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
        lines += [f"### {env}: fraction within {spec['radius_m']} m (mean ± std)", "",
                  "| source | placer | landmarks | " + " | ".join(f"t={s}" for s in steps)
                  + " |", "|---|---|---:|" + "---:|" * len(steps)]
        keys = sorted({(r["source"], r["placer"], r["count"]) for r in real["summary"]
                       if r["environment"] == env})
        for src, pl, c in keys:
            cells = []
            for s in steps:
                m = [r for r in real["summary"] if r["environment"] == env and
                     (r["source"], r["placer"], r["count"], r["step"]) == (src, pl, c, s)]
                cells.append(f"{m[0]['mean']:.3f} ± {m[0]['std']:.3f}" if m else "")
            lines.append(f"| {src} | {pl} | {c} | " + " | ".join(cells) + " |")
        lines += ["", f"Welch t-tests, avg-u against each other placer (alpha = {ALPHA}):", "",
                  "| source | step | versus | avg-u | other | p | better |",
                  "|---|---:|---|---:|---:|---:|---|"]
        for t in real["ttests"]:
            if t["environment"] == env:
                lines.append(f"| {t['source']} | {t['step']} | {t['versus']} | "
                             f"{t['avg_u_mean']:.3f} | {t['other_mean']:.3f} | {t['p']:.3g} | "
                             f"{'yes' if t['avg_u_better'] else 'no'} |")
        track = [r for r in real["tracking"] if r["environment"] == env]
        if track:
            lines += ["", f"### {env}: position tracking", "",
                      "| source | placer | landmarks | runs | updates | RMSE m | max error m | "
                      "updates > 1 m | p (avg-u RMSE vs this) |",
                      "|---|---|---:|---:|---:|---:|---:|---:|---:|"]
            for r in track:
                lines.append(f"| {r['source']} | {r['placer']} | {r['count']} | {r['runs']} | "
                             f"{r['updates']} | {r['rmse_m']:.3f} ± {r['rmse_std_m']:.3f} | "
                             f"{r['max_error_m']:.2f} | {100 * r['fraction_over_1m']:.1f} % | "
                             f"{r['p']:.3g} |")
        lines.append("")
    return "\n".join(lines) + "\n"
