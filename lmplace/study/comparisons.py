"""Paired comparisons of a study's placers: the tables ``study report`` writes.

Trials are paired: every layout of an environment is tested on the same trajectories with the
same seeds (:mod:`lmplace.study.runner`), so greedy is compared with each other placer run by
run (``(trajectory, run)``, each run averaged over a baseline's seeds first). The runs of one
trajectory share its path, odometry and scans, so the **trajectory is the unit**: the paired
differences of its runs are averaged and the trajectory means are tested
(:func:`lmplace.study.statistics.clustered_paired_test`), intervals resample trajectories
(:func:`lmplace.study.statistics.cluster_bootstrap_ci`), and Holm's correction runs over each
environment. On a log the unit is the part of the log (its rows carry the part in
``trajectory``). Used by the simulated report (:mod:`lmplace.study.report`) and the log tables
(:mod:`lmplace.study.report_real`).

Converged: a run has converged at a step when its fraction within the radius is at least
:data:`~lmplace.study.statistics.CONVERGED_FRACTION`; the share converged is that 0/1
indicator averaged over a baseline's seeds, then over a unit's runs, then over units — the one
definition of both ``summary.csv`` and ``tests.csv``.
"""

from __future__ import annotations

import json
import zlib
from collections import defaultdict

import numpy as np

from lmplace.study.runner import label
from lmplace.study.statistics import (
    ALPHA,
    CONVERGED_FRACTION,
    cluster_bootstrap_ci,
    clustered_paired_test,
    holm,
    unit_means,
)

__all__ = ["REFERENCE", "UNIT", "paired_comparisons", "paired_values", "summarize",
           "by_unit", "converged_by_unit"]

#: The placer every other one is compared with.
REFERENCE = "greedy"
#: What the independent unit of a simulated study is.
UNIT = "trajectory"


def paired_values(rows: list[dict], value: str = "fraction_within",
                  keys=("environment", "placer", "count", "step")) -> dict[tuple, dict]:
    """``group -> {(trajectory, run): [value per baseline seed]}`` (groups by ``keys``)."""
    groups: dict[tuple, dict] = defaultdict(lambda: defaultdict(list))
    for r in rows:
        groups[tuple(r[k] for k in keys)][(r["trajectory"], r["run"])].append(r[value])
    return groups


def by_unit(pairs: dict, keys=None, transform=None) -> dict[int, list[float]]:
    """``{trajectory: [per-run value, averaged over seeds]}`` of ``pairs`` (optionally only the
    ``keys`` given, and ``transform`` applied to each seed's value before averaging)."""
    units: dict[int, list[float]] = defaultdict(list)
    for key in (sorted(pairs) if keys is None else keys):
        v = np.asarray(pairs[key], dtype=np.float64)
        units[key[0]].append(float(np.mean(v if transform is None else transform(v))))
    return dict(sorted(units.items()))


def _converged(v: np.ndarray) -> np.ndarray:
    return (v >= CONVERGED_FRACTION).astype(np.float64)


def converged_by_unit(pairs: dict, keys=None) -> dict[int, list[float]]:
    """Per unit, the share of each run's seeds converged (see the module docstring)."""
    return by_unit(pairs, keys, _converged)


def _seeded(*words) -> int:
    """A bootstrap seed from the study seed and the group's name (reproducible)."""
    return zlib.crc32(json.dumps([str(w) for w in words]).encode())


def _describe(pairs: dict, seed: int) -> dict:
    """Mean of the unit means, cluster-bootstrap interval, converged share, n."""
    units = by_unit(pairs)
    conv = converged_by_unit(pairs)
    means = unit_means(list(units.values()))
    runs = [len(v) for v in units.values()]
    lo, hi = cluster_bootstrap_ci(list(units.values()), seed=seed)
    clo, chi = cluster_bootstrap_ci(list(conv.values()), seed=seed + 1)
    return {"unit": UNIT, "n": len(means), "runs_per_unit": max(runs),
            "seeds": max(len(v) for v in pairs.values()),
            "mean": float(means.mean()),
            "std": float(means.std(ddof=1)) if len(means) > 1 else 0.0,
            "ci_low": lo, "ci_high": hi,
            "converged": float(unit_means(list(conv.values())).mean()),
            "converged_ci_low": clo, "converged_ci_high": chi}


def summarize(rows: list[dict], seed: int = 0) -> list[dict]:
    """Per (environment, placer, count, step): the mean over trajectories (each the mean of its
    runs, a baseline's seeds averaged first) with a 95 % cluster-bootstrap interval, the share
    of runs converged (module docstring) with its interval, the number of trajectories ``n``,
    the runs per trajectory and the baseline seeds. ``std`` is the standard deviation of the
    trajectory means."""
    out = []
    for (env, placer, count, step), pairs in sorted(paired_values(rows).items()):
        out.append({"environment": env, "placer": label(placer), "count": count, "step": step,
                    **_describe(pairs, _seeded(seed, env, placer, count, step))})
    return out


def paired_comparisons(rows: list[dict], report_steps, seed: int = 0,
                       unit: str = UNIT) -> list[dict]:
    """Greedy against every other placer at each reported step (same environment and count;
    the no-landmark layout is compared at its count 0), on the (trajectory, run) pairs both
    have, with the trajectory as the unit (module docstring). Holm's correction runs over each
    environment's comparisons; the verdict uses the Wilcoxon signed-rank test of the
    trajectory means."""
    groups = paired_values(rows)
    out = []
    for (env, placer, count, step), ref in sorted(groups.items()):
        if placer != REFERENCE or step not in report_steps:
            continue
        for (env2, other, count2, step2), pairs in sorted(groups.items()):
            if env2 != env or step2 != step or other == REFERENCE:
                continue
            if count2 != count and not (other == "none" and count2 == 0):
                continue
            keys = sorted(set(ref) & set(pairs))
            a, b = by_unit(ref, keys), by_unit(pairs, keys)
            diffs = [np.subtract(a[u], b[u]) for u in a]
            test_seed = _seeded(seed, env, other, count, step)
            test = clustered_paired_test(diffs, seed=test_seed, unit=unit)
            lo, hi = cluster_bootstrap_ci(diffs, seed=test_seed)
            ca, cb = converged_by_unit(ref, keys), converged_by_unit(pairs, keys)
            out.append({"environment": env, "count": count, "step": step,
                        "placer": label(REFERENCE), "versus": label(other),
                        "unit": unit, "units": test.units, "runs_per_unit": test.runs_max,
                        "pairs": test.pairs,
                        "mean": float(unit_means(list(a.values())).mean()),
                        "versus_mean": float(unit_means(list(b.values())).mean()),
                        "difference": test.mean_difference, "difference_ci_low": lo,
                        "difference_ci_high": hi,
                        "converged": float(unit_means(list(ca.values())).mean()),
                        "versus_converged": float(unit_means(list(cb.values())).mean()),
                        "icc": test.icc, "t": test.t, "p_t": test.p_t, "w": test.w,
                        "p_w": test.p_w, "p_signflip": test.p_signflip})
    for env in {t["environment"] for t in out}:
        family = [t for t in out if t["environment"] == env]
        for key in ("p_t", "p_w", "p_signflip"):
            for t, adj in zip(family, holm([t[key] for t in family]), strict=True):
                t[f"{key}_holm"] = float(adj)
        for t in family:
            t["family"] = len(family)
    for t in out:
        significant = t["p_w_holm"] < ALPHA
        t["better"] = bool(significant and t["difference"] > 0)
        t["worse"] = bool(significant and t["difference"] < 0)
    return out
