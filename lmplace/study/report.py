"""Study report: tables, paired tests and the paper's figures from a study's output folder.

Figures (PNG and SVG, in ``OUT/report/``):

- ``fig2-<env>``: normalized average uniqueness against the number of landmarks (greedy curve),
  with the gradient rule's stop point (paper Fig. 2);
- ``fig3-<env>``: uniqueness before and after the greedy layout, landmarks numbered (Fig. 3);
- ``fig4-<env>``: fraction of particles within the radius against time, mean and 95 %
  bootstrap interval per placer (Fig. 4);
- ``fig5-<env>``: fraction at t = 2, 3, 10 against the number of landmarks (Fig. 5; studies with
  several counts).

Log environments (paper VI-C, :mod:`lmplace.study.real`) get instead:

- ``fig6-<env>``: uniqueness before and after the greedy layout on the map built from the log;
- ``fig7-<env>``: global localization from the log's parts: fraction within the radius against
  time per placer, real scans (solid) and simulated scans (dashed, *sim*);
- ``fig8-<env>``: position-tracking error of the mean pose against time, with and without
  landmarks;

with ``real_summary.csv``, ``real_tests.csv`` (paired tests, greedy against each other placer,
per source) and ``real_tracking.csv`` (RMSE and maximum error per placer, paired tests on
per-run RMSE).

Tables: ``summary.csv`` (per environment, placer, count and step: mean over the trajectories
with a cluster-bootstrap interval, the share of converged runs, the number of trajectories and
of runs per trajectory) and ``tests.csv`` (greedy against each other placer at each reported
step: Wilcoxon signed-rank, t and sign-flip tests of the trajectory means of the paired
differences, Holm-adjusted over each environment; :mod:`lmplace.study.comparisons`), put
together with the figures in ``report.md``. Trials are paired by (trajectory, run): the same
path, odometry and filter seed for every layout; the trajectory is the unit of every test and
interval (the runs of a trajectory share its path and scans). A random baseline placed from
several seeds (``baseline_seeds``) is first averaged over its seeds per trajectory and run.

Older study folders are read as they are: extra "seeds" of a deterministic placer (``space``
was placed three times before it was known to ignore its seed) are copies of its first layout
and are left out, and a deterministic layout equal to an earlier one (``min-u`` = ``greedy``)
is shown once and not tested (:func:`layout_duplicates`); ``report.md`` says which.
"""

from __future__ import annotations

import csv
import json
import math
import re
import warnings
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from lmplace._io import atomic_write, save_figure
from lmplace.errors import InputError, LmplaceWarning  # noqa: E402
from lmplace.study.comparisons import (  # noqa: E402, F401 - re-exported
    REFERENCE,
    paired_comparisons,
    paired_values,
    summarize,
)
from lmplace.study.runner import is_deterministic, label  # noqa: E402
from lmplace.study.statistics import (  # noqa: E402
    ALPHA,
    CONVERGED_FRACTION,
)
from lmplace.study.store import JOURNAL, TABLE, rebuild_table  # noqa: E402

COLORS = {"greedy": "#d62728", "contour": "#1f77b4", "space": "#2ca02c", "random": "#9467bd",
          "min-u": "#ff7f0e", "none": "#7f7f7f"}

_SEED_SUFFIX = re.compile(r"-s(\d+)$")


@dataclass
class Report:
    """What :func:`make_report` wrote."""

    folder: Path
    markdown: Path
    summary: list[dict]
    #: Paired tests of greedy against each other placer (``tests.csv``).
    tests: list[dict]
    figures: list[Path]
    #: Log environments (paper VI-C): paired tests per source (``real_tests.csv``).
    real_tests: list[dict] = field(default_factory=list)
    #: One line per environment: greedy's fraction at the last reported step and the tests.
    headlines: list[str] = field(default_factory=list)
    #: How much of the spec the report rests on (:func:`completeness`; first line: the total).
    completeness: list[str] = field(default_factory=list)


def _read_rows(out: Path) -> list[dict]:
    """Rows of ``results.csv``; a corrupt table is rebuilt from the journal (the source of
    truth, :mod:`lmplace.study.store`) with a warning."""
    path = out / TABLE
    if not path.exists() and not (out / JOURNAL).exists():
        raise InputError("no results here (run `lmplace study run` first)", source=path)
    try:
        return _parse_rows(path)
    except (OSError, ValueError, KeyError, TypeError, csv.Error):
        if not (out / JOURNAL).exists():
            raise InputError("unreadable, and no journal (trials.jsonl) to rebuild it from",
                             source=path) from None
    rebuild_table(out)
    warnings.warn(f"{path}: unreadable or corrupt; rebuilt from {JOURNAL}", LmplaceWarning,
                  stacklevel=2)
    return _parse_rows(path)


def _parse_rows(path: Path) -> list[dict]:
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
        seed = _SEED_SUFFIX.search(r.get("layout") or "")
        r["seed_index"] = int(seed.group(1)) if seed else 0
    return rows


def layout_duplicates(layouts: list[dict]) -> dict[tuple, str]:
    """``(environment, placer, count) -> layout`` it repeats, for deterministic layouts that
    equal an earlier deterministic layout (``same_as`` in ``layouts.json``; folders written
    before that field are checked by their site ids)."""
    first: dict[tuple, str] = {}
    same: dict[tuple, str] = {}
    for lay in layouts:
        placer, count = lay["placer"], lay["count"]
        if placer == "none" or lay.get("seed_index", 0) or not is_deterministic(placer):
            continue
        name = f"{placer}-{count}"
        if lay.get("same_as"):
            same[(lay["environment"], placer, count)] = lay["same_as"]
            continue
        if "site_ids" not in lay:
            continue
        key = (lay["environment"], count, tuple(sorted(lay["site_ids"])))
        if key in first:
            same[(lay["environment"], placer, count)] = first[key]
        else:
            first[key] = name
    return same


def _migrate(rows: list[dict], layouts: list[dict]) -> tuple[list[dict], list[str]]:
    """Rows the report uses, and notes on what older folders had and is left out."""
    notes = []
    extra = defaultdict(set)
    for r in rows:
        if r["seed_index"] and is_deterministic(r["placer"]):
            extra[(r["environment"], r["placer"])].add(r["layout"])
    for (env, placer), names in sorted(extra.items()):
        notes.append(f"{env}: {placer} is deterministic; its further 'seeds' "
                     f"({', '.join(sorted(names))}) repeat its first layout and are left out "
                     "(an older study placed it once per baseline seed).")
    same = layout_duplicates(layouts)
    for (env, placer, count), other in sorted(same.items()):
        notes.append(f"{env}: {placer} places the same {count} landmarks as {other}: one "
                     f"layout, shown as {other} (its trials would be identical); not tested.")
    kept = [r for r in rows
            if not (r["seed_index"] and is_deterministic(r["placer"]))
            and (r["environment"], r["placer"], r["count"]) not in same]
    return kept, notes


#: A log environment's keys at the spec's defaults (:func:`lmplace.study.spec.load_spec`), for
#: ``spec.json`` files written before a key existed.
_LOG_DEFAULTS = {"parts": 5, "modes": ["global", "tracking"], "simulate": True,
                 "simulate_tracking": False, "tracking_runs": 1, "tracking_particles": 5000,
                 "odometry_sign_from_truth": False}


def _log_env(env: dict) -> dict:
    return {**_LOG_DEFAULTS, **{k: v for k, v in env.items() if v is not None}}


def expected_trials(spec: dict, layouts: list[dict]) -> dict[tuple, int]:
    """``(environment, layout, mode, source) -> trials`` the spec runs for each layout of
    ``layouts.json`` (what :func:`lmplace.study.runner.expand_trials` and
    :func:`lmplace.study.real.expand_log_trials` expand; simulated environments have mode and
    source ``""``). Layouts the report leaves out (a deterministic placer's extra seeds of an
    older folder, a layout equal to an earlier one) expect none."""
    from lmplace.study.runner import layout_name

    envs = {e["name"]: e for e in spec["environments"]}
    same = layout_duplicates(layouts)
    out: dict[tuple, int] = {}
    for lay in layouts:
        env = envs.get(lay["environment"])
        placer, count, seed = lay["placer"], lay["count"], lay.get("seed_index", 0)
        if env is None or (seed and is_deterministic(placer)) \
                or (lay["environment"], placer, count) in same:
            continue
        name = layout_name(placer, count, seed)
        if not env.get("log"):
            out[(env["name"], name, "", "")] = spec["trajectories"] * spec["runs"]
            continue
        e = _log_env(env)
        for mode in e["modes"]:
            for source in ("real", "sim") if e["simulate"] else ("real",):
                if mode == "tracking" and source == "sim" and not e["simulate_tracking"]:
                    continue
                out[(e["name"], name, mode, source)] = (
                    e["parts"] * spec["runs"] if mode == "global" else e["tracking_runs"])
    return out


def finished_trials(rows: list[dict]) -> dict[tuple, int]:
    """``(environment, layout, mode, source) -> trials`` with rows in ``results.csv`` (a trial
    is one (trajectory or part, run) of a layout; its rows are written together)."""
    seen: dict[tuple, set] = defaultdict(set)
    for r in rows:
        seen[(r["environment"], r.get("layout") or f"{r['placer']}-{r['count']}",
              r["mode"], r.get("source") or "")].add((r["trajectory"], r["run"]))
    return {k: len(v) for k, v in seen.items()}


def completeness(spec: dict, layouts: list[dict], rows: list[dict]) -> list[str]:
    """Lines for ``report.md`` saying how much of the spec the rows are: ``"all N trials of
    the spec"``, or, for a partial study, the finished and expected trials in total and of
    every incomplete group (so partial numbers are never read as the whole spec). Without
    ``layouts.json`` (no layouts placed yet) the expected trials are unknown and said so."""
    done = finished_trials(rows)
    if not layouts:
        return [f"{sum(done.values())} trials finished; the folder has no layouts.json, so "
                "how many the spec runs is unknown: **treat the numbers as partial**."]
    want = expected_trials(spec, layouts)
    total, have = sum(want.values()), sum(min(done.get(k, 0), n) for k, n in want.items())
    if have == total:
        return [f"All {total:,} trials of the spec finished."]
    lines = [f"**Incomplete study: {have:,} of the spec's {total:,} trials finished.** Every "
             "number below rests on the finished trials only (each row says its n); the "
             "groups not finished (environment, layout, mode, source: finished of expected):",
             ""]
    for (env, name, mode, source), n in sorted(want.items()):
        got = done.get((env, name, mode, source), 0)
        if got < n:
            what = " ".join(p for p in (env, name, mode, source) if p)
            lines.append(f"- {what}: {got} of {n}")
    return lines + ["", "Run `lmplace study run` again with the same spec and folder to "
                    "finish it (finished trials are kept)."]


def headlines(tests: list[dict], radius_m: float) -> list[str]:
    """Per environment, at its last reported step: greedy's mean fraction within the radius
    and, per other placer, its mean and the Holm-adjusted Wilcoxon p."""
    lines = []
    for env in sorted({t["environment"] for t in tests}):
        mine = [t for t in tests if t["environment"] == env]
        last = max(t["step"] for t in mine)
        at = sorted((t for t in mine if t["step"] == last), key=lambda t: t["versus_mean"],
                    reverse=True)
        better = sum(t["better"] for t in at)
        others = "; ".join(
            f"{t['versus']} {t['versus_mean']:.2f} (p = {t['p_w_holm']:.2g}"
            f"{', greedy better' if t['better'] else ', worse' if t['worse'] else ''})"
            for t in at)
        lines.append(f"{env}, step {last}: greedy {at[0]['mean']:.2f} of the particle weight "
                     f"within {radius_m:g} m (unit: {at[0]['unit']}, n = {at[0]['units']}, "
                     f"{at[0]['runs_per_unit']} run{'s' if at[0]['runs_per_unit'] > 1 else ''}"
                     f" each); better than {better} of {len(at)} placers (Wilcoxon on the "
                     f"{at[0]['unit']} means, Holm over {at[0]['family']} tests, p < {ALPHA}): "
                     f"{others}")
    return lines


def _save(fig, folder: Path, stem: str) -> list[Path]:
    paths = [folder / f"{stem}.png", folder / f"{stem}.svg"]
    for p in paths:
        save_figure(fig, p, dpi=130, bbox_inches="tight")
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
    from lmplace.study.loading import load_map_cached
    from lmplace.types import StateSpace
    from lmplace.uniqueness.figures import draw_uniqueness

    data = np.load(path)
    envs = {e["name"]: e for e in spec["environments"]}
    e = envs[env]
    map_path = e["map"] or str(out / "maps" / env / "map.yaml")
    map_ = load_map_cached(map_path, e["kind"], spec["resolution_m"], e["options"])
    states = StateSpace(xy=data["xy"], theta=data["theta"], cell_ids=data["cell_ids"],
                        heading_index=data["heading_index"], n_theta=int(data["n_theta"]))
    layouts = [k[len("u_n:"):] for k in data.files if k.startswith("u_n:")]
    shown = [k for k in layouts if k.startswith("greedy-")] or layouts[:1]
    if "none-0" not in layouts or not shown:
        return []
    panels = ["none-0", *shown]
    from lmplace.uniqueness.figures import figure_size, uniqueness_colorbar

    fig, axes = plt.subplots(len(panels), 1, figsize=figure_size(map_.bounds, len(panels)),
                             layout="constrained")
    axes = list(np.atleast_1d(axes))
    for ax, name in zip(axes, panels, strict=True):
        u = data[f"u_n:{name}"]
        xy = data[f"xy:{name}"] if f"xy:{name}" in data.files else None
        shown_image = draw_uniqueness(ax, map_, states, u, xy, vmax=1.0,
                                      title=f"{env}, {name}: average U_n {u.mean():.3f} "
                                            "(cells: mean over headings)")
    uniqueness_colorbar(fig, shown_image, axes)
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
        yerr = _ci_err(rs)
        seeds = rs[0].get("seeds", 1)
        ax.errorbar(steps, mean, yerr=yerr, capsize=2, marker="o", ms=3, lw=1.5,
                    elinewidth=0.8, color=COLORS.get(placer), alpha=0.9,
                    label=placer + (f" ({seeds} seeds)" if seeds > 1 else ""))
    ax.set_xlabel("time step (measurement updates)")
    ax.set_ylabel("fraction of particles within radius")
    ax.set_ylim(-0.02, 1.02)
    ax.set_title(f"{env}: {count} landmarks (mean, 95 % bootstrap interval)", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, folder, f"fig4-{env}-{count}")


def _ci_err(rs: list[dict]) -> np.ndarray:
    """``errorbar`` offsets ``(2, n)`` of the bootstrap intervals (0 where undefined)."""
    mean = np.array([r["mean"] for r in rs])
    lo = np.array([r["ci_low"] for r in rs], dtype=float)
    hi = np.array([r["ci_high"] for r in rs], dtype=float)
    return np.nan_to_num(np.vstack([mean - lo, hi - mean]), nan=0.0).clip(min=0.0)


def _fig5(summary: list[dict], folder: Path, env: str) -> list[Path]:
    rows = [r for r in summary if r["environment"] == env and r["step"] in (2, 3, 10)]
    counts = sorted({r["count"] for r in rows if r["placer"] != "none"})
    if len(counts) < 2:
        return []
    fig, ax = plt.subplots(figsize=(6.5, 4))
    for step, marker in ((2, "o"), (3, "s"), (10, "^")):
        rs = sorted((r for r in rows if r["step"] == step and r["placer"] == REFERENCE),
                    key=lambda r: r["count"])
        if rs:
            ax.errorbar([r["count"] for r in rs], [r["mean"] for r in rs],
                        yerr=_ci_err(rs), marker=marker, capsize=3, label=f"t = {step}")
    ax.set_xlabel("number of landmarks (greedy)")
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
    layouts_path = out / "layouts.json"
    layouts = json.loads(layouts_path.read_text()) if layouts_path.exists() else []
    all_rows, notes = _migrate(_read_rows(out), layouts)
    rows = [r for r in all_rows if not r["mode"]]
    log_rows = [r for r in all_rows if r["mode"]]
    folder = out / "report"
    folder.mkdir(exist_ok=True)
    seed = int(spec.get("seed", 0))
    summary = summarize(rows, seed)
    tests = paired_comparisons(rows, set(spec["report_steps"]), seed)
    for name, table in (("summary.csv", summary), ("tests.csv", tests)):
        if rows:
            _write_csv(folder / name, table)
        else:  # a study of logs only has no simulated trials to tabulate: no empty tables
            (folder / name).unlink(missing_ok=True)
    figures: list[Path] = []
    envs = [e["name"] for e in spec["environments"]]
    log_envs = {e["name"] for e in spec["environments"] if e.get("log")}
    real = None
    if log_rows:
        from lmplace.study import report_real

        real = report_real.tables(log_rows, set(spec["report_steps"]), seed)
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
    heads = headlines(tests, spec["radius_m"]) if tests else []
    status = completeness(spec, layouts, all_rows)
    text = _markdown(spec, summary, tests, heads, figures, folder, layouts, notes, status)
    if real is not None:
        text += report_real.markdown(spec, real)
    if rows and "scan_false" in rows[0]:  # a localizer that reports fixes (reflector)
        from lmplace.study.reflector import fix_markdown, fix_tables

        fixes = fix_tables(rows, seed)
        for name, table in fixes.items():
            _write_csv(folder / f"fix_{name}.csv", table)
        text += fix_markdown(fixes)
    markdown.write_text(text)
    return Report(folder, markdown, summary, tests, figures,
                  real["tests"] if real is not None else [], heads, status)


def _write_csv(path: Path, rows: list[dict]) -> None:
    with atomic_write(path, "w", newline="") as fh:
        if not rows:
            fh.write("")
            return
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)


def _fmt_ci(r: dict) -> str:
    if not math.isfinite(r["ci_low"]):
        return f"{r['mean']:.3f}"
    return f"{r['mean']:.3f} [{r['ci_low']:.2f}, {r['ci_high']:.2f}]"


def _design_lines(spec: dict) -> list[str]:
    """What the spec runs: the simulated design, and per log environment its parts, runs and
    tracking runs (and the odometry correction, when the environment applies it)."""
    seeds = spec.get("baseline_seeds", 1)
    runs = spec["runs"]
    lines = []
    simulated = [e["name"] for e in spec["environments"] if not e.get("log")]
    if simulated:
        lines.append(f"Seed {spec['seed']}; {', '.join(simulated)}: {spec['trajectories']} "
                     f"trajectories x {runs} run{'s' if runs > 1 else ''}, "
                     f"{spec['particles']} particles, {spec['steps']} steps; radius "
                     f"{spec['radius_m']} m; working resolution {spec['resolution_m']} m, "
                     f"{spec['n_theta']} headings; random baselines from {seeds} seed"
                     f"{'s' if seeds > 1 else ''} each.")
    else:
        lines.append(f"Seed {spec['seed']}; working resolution {spec['resolution_m']} m, "
                     f"{spec['n_theta']} headings; random baselines from {seeds} seed"
                     f"{'s' if seeds > 1 else ''} each.")
    for e in spec["environments"]:
        if not e.get("log"):
            continue
        e = _log_env(e)
        sources = "real and sim scans" if e["simulate"] else "real scans"
        what = []
        if "global" in e["modes"]:
            what.append(f"global localization from {e['parts']} parts x {runs} "
                        f"run{'s' if runs > 1 else ''} ({sources}, {spec['particles']} "
                        f"particles, {spec['steps']} steps, radius {spec['radius_m']} m)")
        if "tracking" in e["modes"]:
            what.append(f"position tracking over the whole log, {e['tracking_runs']} "
                        f"run{'s' if e['tracking_runs'] > 1 else ''} "
                        f"({e['tracking_particles']} particles)")
        lines.append(f"Log {e['name']}: " + "; ".join(what) + ".")
        if e.get("odometry_sign_from_truth"):
            lines.append(f"**{e['name']}: the odometry's translation sign is restored from the "
                         "truth poses (`odometry_sign_from_truth`), a correction of the log: "
                         "these runs say what the filter does with an odometry that has a "
                         "sign, not with the log as shipped.**")
    return lines


def _markdown(spec, summary, tests, heads, figures, folder: Path, layouts: list[dict],
              notes: list[str], status: list[str] = ()) -> str:
    steps = spec["report_steps"]
    lines = [f"# Study report: {spec['name']}", ""]
    for line in _design_lines(spec):
        lines += [line, ""]
    if status:
        lines += list(status) + [""]
    if summary:
        lines += ["**Unit: the trajectory.** The runs of one trajectory share its path, odometry "
                  "and scans (only the filter seed differs), so they are not independent: every "
                  "test and interval below has the trajectory as its unit (the runs' paired "
                  "differences averaged per trajectory; the cluster bootstrap resamples "
                  "trajectories), and each row says how many trajectories it rests on.", ""]
    if heads:
        lines += ["## Headline", ""] + [f"- {h}" for h in heads] + [""]
    if notes:
        lines += ["## Layouts shown once", ""] + [f"- {n}" for n in notes] + [""]
    if layouts:
        same = layout_duplicates(layouts)
        lines += ["## Layouts", "", "| environment | placer | landmarks | seeds | avg U_n |",
                  "|---|---|---:|---:|---:|"]
        grouped: dict[tuple, list] = defaultdict(list)
        for lay in layouts:
            if lay.get("seed_index", 0) and is_deterministic(lay["placer"]):
                continue
            grouped[(lay["environment"], lay["placer"], lay["count"])].append(lay["avg_u_n"])
        for (env, placer, count), values in grouped.items():
            vals = [v for v in values if v is not None]
            obj = "" if not vals else f"{np.mean(vals):.4f}" + (
                f" ({min(vals):.4f}-{max(vals):.4f})" if len(vals) > 1 else "")
            if (env, placer, count) in same:
                obj += f" (same layout as {same[(env, placer, count)]})"
            kind = "deterministic" if is_deterministic(placer) else str(len(values))
            lines.append(f"| {env} | {label(placer)} | {count} | {kind} | {obj} |")
        lines.append("")
    if not summary:  # a study of logs only: its tables follow (report_real.markdown)
        return "\n".join(lines + _figure_lines(figures, folder)) + "\n"
    lines += ["## Fraction of particles within the radius", "",
              "Mean over the trajectories (each the mean of its runs; a random baseline first "
              "averaged over its seeds) and its 95 % cluster-bootstrap interval; below, the "
              f"share of runs converged (at least {CONVERGED_FRACTION:g} of the particle "
              "weight within the radius; per run, averaged over seeds, runs, trajectories: the "
              "same definition as the tests' converged columns).", ""]
    for env in sorted({r["environment"] for r in summary}):
        keys = sorted({(r["placer"], r["count"]) for r in summary if r["environment"] == env})
        for what in ("fraction", "converged"):
            lines += [f"### {env}: {'mean fraction' if what == 'fraction' else 'runs converged'}",
                      "", "| placer | landmarks | " + " | ".join(f"t={s}" for s in steps)
                      + " |", "|---|---:|" + "---:|" * len(steps)]
            for placer, count in keys:
                cells = []
                for s in steps:
                    match = [r for r in summary if r["environment"] == env
                             and r["placer"] == placer and r["count"] == count
                             and r["step"] == s]
                    if not match:
                        cells.append("")
                    elif what == "fraction":
                        cells.append(_fmt_ci(match[0]))
                    else:
                        cells.append(f"{100 * match[0]['converged']:.0f} %")
                lines.append(f"| {placer} | {count} | " + " | ".join(cells) + " |")
            lines.append("")
    families = sorted({(t["environment"], t["family"]) for t in tests})
    lines += ["## Paired tests: greedy against each other placer", "",
              "Pairs are runs on the same trajectory with the same filter seed; the paired "
              "differences are averaged per trajectory and the **trajectory means** are tested "
              "(n = trajectories): Wilcoxon signed-rank test, t-test and sign-flip permutation "
              "test, two-sided, p adjusted with Holm's method over each environment's "
              "comparisons (" + ", ".join(f"{e}: {m}" for e, m in families) + " tests); "
              f"'better' / 'worse': the adjusted Wilcoxon p < {ALPHA} and greedy's mean is "
              "higher / lower. The interval is a cluster bootstrap over trajectories; ICC is "
              "the intra-trajectory correlation of the paired differences. A large p means "
              "these trials did not show a difference, not that the placers are equal.", "",
              "| environment | landmarks | step | versus | trajectories x runs | ICC | greedy | "
              "other | difference [95 % CI] | p (t, Holm) | p (sign-flip, Holm) | "
              "p (Wilcoxon, Holm) | verdict |",
              "|---|---:|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---|"]
    for t in tests:
        verdict = "better" if t["better"] else "worse" if t["worse"] else "not shown"
        icc = "" if not math.isfinite(t["icc"]) else f"{t['icc']:.2f}"
        lines.append(f"| {t['environment']} | {t['count']} | {t['step']} | {t['versus']} | "
                     f"{t['units']} x {t['runs_per_unit']} | {icc} | {t['mean']:.3f} | "
                     f"{t['versus_mean']:.3f} | "
                     f"{t['difference']:+.3f} [{t['difference_ci_low']:+.2f}, "
                     f"{t['difference_ci_high']:+.2f}] | {t['p_t_holm']:.3g} | "
                     f"{t['p_signflip_holm']:.3g} | {t['p_w_holm']:.3g} | {verdict} |")
    lines.append("")
    return "\n".join(lines + _figure_lines(figures, folder)) + "\n"


def _figure_lines(figures: list[Path], folder: Path) -> list[str]:
    return ["## Figures", ""] + [f"![{f.stem}]({f.relative_to(folder)})" for f in figures
                                 if f.suffix == ".png"]
