"""Study report: tables, Welch t-tests and the paper's figures from a study's output folder.

Figures (PNG and SVG, in ``OUT/report/``):

- ``fig2-<env>``: normalized average uniqueness against the number of landmarks (greedy curve),
  with the gradient rule's stop point (paper Fig. 2);
- ``fig3-<env>``: uniqueness before and after the avg-u layout, landmarks highlighted (Fig. 3);
- ``fig4-<env>``: fraction of particles within the radius against time, mean ± std per placer
  (Fig. 4);
- ``fig5-<env>``: fraction at t = 2, 3, 10 against the number of landmarks (Fig. 5; studies with
  several counts).

Log environments (paper VI-C, :mod:`lmplace.study.real`) get instead:

- ``fig6-<env>``: uniqueness before and after the avg-u layout on the map built from the log;
- ``fig7-<env>``: global localization from the log's parts: fraction within the radius against
  time per placer, real scans (solid) and simulated scans (dashed, *sim*);
- ``fig8-<env>``: position-tracking error of the mean pose against time, with and without
  landmarks;

with ``real_summary.csv``, ``real_ttests.csv`` (Welch, avg-u against each other placer, per
source) and ``real_tracking.csv`` (RMSE and maximum error per placer, Welch on per-run RMSE).

Tables: ``summary.csv`` (mean, std, n per environment, placer, count and step) and
``ttests.csv`` (Welch's unequal-variance t-test of avg-u against each other placer at each
reported step, alpha = 0.05), put together with the figures in ``report.md``.
"""

from __future__ import annotations

import csv
import json
import math
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from scipy import stats  # noqa: E402

from lmplace.errors import InputError  # noqa: E402
from lmplace.study.runner import label  # noqa: E402
from lmplace.study.store import TABLE  # noqa: E402

ALPHA = 0.05
REFERENCE = "greedy"
COLORS = {"greedy": "#d62728", "contour": "#1f77b4", "space": "#2ca02c", "random": "#9467bd",
          "min-u": "#ff7f0e", "none": "#7f7f7f"}


@dataclass
class Report:
    """What :func:`make_report` wrote."""

    folder: Path
    markdown: Path
    summary: list[dict]
    ttests: list[dict]
    figures: list[Path]
    #: Log environments (paper VI-C): Welch tests of avg-u per source (``real_ttests.csv``).
    real_ttests: list[dict] = field(default_factory=list)


def _read_rows(out: Path) -> list[dict]:
    path = out / TABLE
    if not path.exists():
        raise InputError("no results here (run `lmplace study run` first)", source=path)
    with path.open() as fh:
        rows = list(csv.DictReader(fh))
    for r in rows:
        for k in ("count", "trajectory", "run", "step", "n_landmarks", "particles"):
            r[k] = int(r[k])
        for k in ("fraction_within", "error_m", "heading_error_deg"):
            r[k] = float(r[k])
        r["mode"] = r.get("mode") or ""  # log trials only (lmplace.study.real)
        for k in ("part", "landmark_beams"):
            if r.get(k):
                r[k] = int(r[k])
        if r.get("time_s"):
            r["time_s"] = float(r["time_s"])
    return rows


def _groups(rows: list[dict]) -> dict[tuple, np.ndarray]:
    """(env, placer, count, step) -> fractions over trajectories and runs."""
    groups: dict[tuple, list[float]] = defaultdict(list)
    for r in rows:
        groups[(r["environment"], r["placer"], r["count"], r["step"])].append(
            r["fraction_within"])
    return {k: np.asarray(v) for k, v in groups.items()}


def summarize(rows: list[dict]) -> list[dict]:
    out = []
    for (env, placer, count, step), v in sorted(_groups(rows).items()):
        out.append({"environment": env, "placer": label(placer), "count": count, "step": step,
                    "mean": float(v.mean()), "std": float(v.std(ddof=1)) if len(v) > 1 else 0.0,
                    "n": len(v)})
    return out


def welch_tests(rows: list[dict], report_steps) -> list[dict]:
    """avg-u against every other placer at each reported step (same environment and count;
    the no-landmark layout is compared at its count 0)."""
    groups = _groups(rows)
    out = []
    for (env, placer, count, step), ref in sorted(groups.items()):
        if placer != REFERENCE or step not in report_steps:
            continue
        for (env2, other, count2, step2), v in sorted(groups.items()):
            if env2 != env or step2 != step or other == REFERENCE:
                continue
            if count2 != count and not (other == "none" and count2 == 0):
                continue
            if len(ref) > 1 and len(v) > 1 and (ref.std() > 0 or v.std() > 0):
                t, p = stats.ttest_ind(ref, v, equal_var=False)
            else:
                t, p = math.nan, math.nan
            diff = float(ref.mean() - v.mean())
            out.append({"environment": env, "count": count, "step": step, "versus": label(other),
                        "avg_u_mean": float(ref.mean()), "other_mean": float(v.mean()),
                        "difference": diff, "t": float(t), "p": float(p),
                        "avg_u_better": bool(diff > 0 and p < ALPHA)})
    return out


def _save(fig, folder: Path, stem: str) -> list[Path]:
    paths = [folder / f"{stem}.png", folder / f"{stem}.svg"]
    for p in paths:
        fig.savefig(p, dpi=130, bbox_inches="tight")
    plt.close(fig)
    return paths


def _fig2(out: Path, folder: Path, env: str) -> list[Path]:
    path = out / "layouts" / env / "curve.json"
    if not path.exists():
        return []
    curve = json.loads(path.read_text())
    trace = np.asarray(curve["objective"])
    n = max(curve["n_candidates"], 1)
    stop = curve["stop_count"]
    fig, ax = plt.subplots(figsize=(6, 3.8))
    ax.plot(100 * np.arange(len(trace)) / n, trace, color="black")
    if stop < len(trace):
        ax.plot([100 * stop / n], [trace[stop]], "s", color="black",
                label=f"gradient rule: {stop} ({100 * stop / n:.1f} %)")
    best = int(np.argmax(trace))
    ax.plot([100 * best / n], [trace[best]], "o", color="black",
            label=f"maximum: {best} ({100 * best / n:.1f} %)")
    ax.set_xlabel("landmarks [% of candidates]")
    ax.set_ylabel("normalized average uniqueness")
    ax.set_title(f"{env}: N = {n} candidates", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    return _save(fig, folder, f"fig2-{env}")


def _fig3(out: Path, folder: Path, env: str, spec: dict, stem: str = "fig3") -> list[Path]:
    path = out / "layouts" / env / "uniqueness.npz"
    if not path.exists():
        return []
    from lmplace.study.runner import _load
    from lmplace.types import StateSpace
    from lmplace.uniqueness.figures import draw_uniqueness

    data = np.load(path)
    envs = {e["name"]: e for e in spec["environments"]}
    e = envs[env]
    map_path = e["map"] or str(out / "maps" / env / "map.yaml")
    map_ = _load(map_path, e["kind"], spec["resolution_m"], json.dumps(e["options"],
                                                                       sort_keys=True))
    states = StateSpace(xy=data["xy"], theta=data["theta"], cell_ids=data["cell_ids"],
                        heading_index=data["heading_index"], n_theta=int(data["n_theta"]))
    layouts = [k[len("u_n:"):] for k in data.files if k.startswith("u_n:")]
    shown = [k for k in layouts if k.startswith("greedy-")] or layouts[:1]
    if "none-0" not in layouts or not shown:
        return []
    panels = ["none-0", *shown]
    xmin, ymin, xmax, ymax = map_.bounds
    aspect = (ymax - ymin) / max(xmax - xmin, 1e-9)
    fig, axes = plt.subplots(len(panels), 1, figsize=(9, len(panels) * (9 * aspect + 0.9)))
    for ax, name in zip(np.atleast_1d(axes), panels, strict=True):
        u = data[f"u_n:{name}"]
        xy = data[f"xy:{name}"] if f"xy:{name}" in data.files else None
        draw_uniqueness(ax, map_, states, u, xy, vmax=1.0,
                        title=f"{env}, {name.replace('greedy', 'avg-u')}: avg U_n "
                              f"{u.mean():.3f}")
    return _save(fig, folder, f"{stem}-{env}")


def _fig4(summary: list[dict], folder: Path, env: str, count: int) -> list[Path]:
    fig, ax = plt.subplots(figsize=(6.5, 4))
    by_placer = defaultdict(list)
    for r in summary:
        if r["environment"] == env and (r["count"] == count or r["placer"] == "none"):
            by_placer[r["placer"]].append(r)
    n = max(len(by_placer), 1)
    for i, (placer, rs) in enumerate(sorted(by_placer.items())):
        # Placers side by side around each step, so the std bars stay readable.
        steps = np.array([r["step"] for r in rs]) + 0.5 * (i - (n - 1) / 2) / n
        mean = np.array([r["mean"] for r in rs])
        std = np.array([r["std"] for r in rs])
        key = "greedy" if placer == "avg-u" else placer
        ax.errorbar(steps, mean, yerr=std, capsize=2, marker="o", ms=3, lw=1.5,
                    elinewidth=0.8, color=COLORS.get(key), label=placer, alpha=0.9)
    ax.set_xlabel("time step (measurement updates)")
    ax.set_ylabel("fraction of particles within radius")
    ax.set_ylim(-0.02, 1.02)
    ax.set_title(f"{env}: {count} landmarks", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, folder, f"fig4-{env}-{count}")


def _fig5(summary: list[dict], folder: Path, env: str) -> list[Path]:
    rows = [r for r in summary if r["environment"] == env and r["step"] in (2, 3, 10)]
    counts = sorted({r["count"] for r in rows if r["placer"] != "none"})
    if len(counts) < 2:
        return []
    fig, ax = plt.subplots(figsize=(6.5, 4))
    for step, marker in ((2, "o"), (3, "s"), (10, "^")):
        rs = sorted((r for r in rows if r["step"] == step and r["placer"] == "avg-u"),
                    key=lambda r: r["count"])
        if rs:
            ax.errorbar([r["count"] for r in rs], [r["mean"] for r in rs],
                        yerr=[r["std"] for r in rs], marker=marker, capsize=3,
                        label=f"t = {step}")
    ax.set_xlabel("number of landmarks (avg-u)")
    ax.set_ylabel("fraction of particles within radius")
    ax.set_ylim(-0.02, 1.02)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(env, fontsize=10)
    return _save(fig, folder, f"fig5-{env}")


def make_report(out: Path | str) -> Report:
    """Write tables, figures and ``report.md`` into ``out/report``."""
    out = Path(out)
    spec_path = out / "spec.json"
    if not spec_path.exists():
        raise InputError("not a study folder (no spec.json)", source=out)
    spec = json.loads(spec_path.read_text())
    all_rows = _read_rows(out)
    rows = [r for r in all_rows if not r["mode"]]
    log_rows = [r for r in all_rows if r["mode"]]
    folder = out / "report"
    folder.mkdir(exist_ok=True)
    summary = summarize(rows)
    ttests = welch_tests(rows, set(spec["report_steps"]))
    _write_csv(folder / "summary.csv", summary)
    _write_csv(folder / "ttests.csv", ttests)
    figures: list[Path] = []
    envs = [e["name"] for e in spec["environments"]]
    log_envs = {e["name"] for e in spec["environments"] if e.get("log")}
    real = None
    if log_rows:
        from lmplace.study import report_real

        real = report_real.tables(log_rows, set(spec["report_steps"]))
        for name, table in real.items():
            _write_csv(folder / f"real_{name}.csv", table)
    for env in envs:
        if env in log_envs:
            figures += _fig2(out, folder, env)
            figures += _fig3(out, folder, env, spec, stem="fig6")
            if log_rows:
                figures += report_real.fig7(log_rows, folder, env, _save, COLORS)
                figures += report_real.fig8(log_rows, folder, env, _save, COLORS)
            continue
        figures += _fig2(out, folder, env)
        figures += _fig3(out, folder, env, spec)
        for count in sorted({r["count"] for r in summary
                             if r["environment"] == env and r["placer"] != "none"}):
            figures += _fig4(summary, folder, env, count)
        figures += _fig5(summary, folder, env)
    markdown = folder / "report.md"
    text = _markdown(spec, summary, ttests, figures, folder, out)
    if real is not None:
        text += report_real.markdown(spec, real)
    markdown.write_text(text)
    return Report(folder, markdown, summary, ttests, figures,
                  real["ttests"] if real is not None else [])


def _write_csv(path: Path, rows: list[dict]) -> None:
    with path.open("w", newline="") as fh:
        if not rows:
            fh.write("")
            return
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)


def _markdown(spec, summary, ttests, figures, folder: Path, out: Path) -> str:
    steps = spec["report_steps"]
    lines = [f"# Study report: {spec['name']}", "",
             f"Seed {spec['seed']}; {spec['trajectories']} trajectories x {spec['runs']} runs, "
             f"{spec['particles']} particles, {spec['steps']} steps; radius "
             f"{spec['radius_m']} m; working resolution {spec['resolution_m']} m, "
             f"{spec['n_theta']} headings.", ""]
    layouts_path = out / "layouts.json"
    if layouts_path.exists():
        lines += ["## Layouts", "", "| environment | placer | landmarks | avg U_n |",
                  "|---|---|---:|---:|"]
        for lay in json.loads(layouts_path.read_text()):
            obj = "" if lay["avg_u_n"] is None else f"{lay['avg_u_n']:.4f}"
            lines.append(f"| {lay['environment']} | {label(lay['placer'])} | {lay['count']} | "
                         f"{obj} |")
        lines.append("")
    lines += ["## Fraction of particles within the radius (mean ± std)", ""]
    for env in sorted({r["environment"] for r in summary}):
        lines += [f"### {env}", "", "| placer | landmarks | " +
                  " | ".join(f"t={s}" for s in steps) + " |",
                  "|---|---:|" + "---:|" * len(steps)]
        keys = sorted({(r["placer"], r["count"]) for r in summary if r["environment"] == env})
        for placer, count in keys:
            cells = []
            for s in steps:
                match = [r for r in summary if r["environment"] == env and r["placer"] == placer
                         and r["count"] == count and r["step"] == s]
                cells.append(f"{match[0]['mean']:.3f} ± {match[0]['std']:.3f}" if match else "")
            lines.append(f"| {placer} | {count} | " + " | ".join(cells) + " |")
        lines.append("")
    lines += ["## Welch t-tests: avg-u against each other placer", "",
              f"Two-sided, alpha = {ALPHA}; 'better' means avg-u's mean is higher and p < alpha.",
              "", "| environment | landmarks | step | versus | avg-u | other | p | better |",
              "|---|---:|---:|---|---:|---:|---:|---|"]
    for t in ttests:
        lines.append(f"| {t['environment']} | {t['count']} | {t['step']} | {t['versus']} | "
                     f"{t['avg_u_mean']:.3f} | {t['other_mean']:.3f} | {t['p']:.3g} | "
                     f"{'yes' if t['avg_u_better'] else 'no'} |")
    lines += ["", "## Figures", ""]
    for f in figures:
        if f.suffix == ".png":
            lines.append(f"![{f.stem}]({f.relative_to(folder)})")
    return "\n".join(lines) + "\n"
