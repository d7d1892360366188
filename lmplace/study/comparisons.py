"""Paired comparisons of a study's placers: the tables ``study report`` writes.

Trials are paired: every layout of an environment is tested on the same trajectories with the
same seeds (:mod:`lmplace.study.runner`), so greedy is compared with each other placer pair by
pair (``(trajectory, run)``, each pair averaged over a baseline's seeds first), with paired
tests and Holm's correction (:mod:`lmplace.study.statistics`). Used by the simulated report
(:mod:`lmplace.study.report`) and the log tables (:mod:`lmplace.study.report_real`).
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
    bootstrap_ci,
    holm,
    paired_test,
)

__all__ = ["REFERENCE", "paired_comparisons", "paired_values", "summarize"]

#: The placer every other one is compared with.
REFERENCE = "greedy"


def paired_values(rows: list[dict], value: str = "fraction_within",
                  keys=("environment", "placer", "count", "step")) -> dict[tuple, dict]:
    """``group -> {(trajectory, run): [value per baseline seed]}`` (groups by ``keys``)."""
    groups: dict[tuple, dict] = defaultdict(lambda: defaultdict(list))
    for r in rows:
        groups[tuple(r[k] for k in keys)][(r["trajectory"], r["run"])].append(r[value])
    return groups


def _seeded(*words) -> int:
    """A bootstrap seed from the study seed and the group's name (reproducible)."""
    return zlib.crc32(json.dumps([str(w) for w in words]).encode())


def _describe(pairs: dict, seed: int) -> dict:
    """Mean over pairs (each pair averaged over seeds), bootstrap interval, converged share."""
    values = np.array([np.mean(v) for v in pairs.values()])
    conv = np.array([np.mean(np.asarray(v) >= CONVERGED_FRACTION) for v in pairs.values()])
    lo, hi = bootstrap_ci(values, seed=seed)
    clo, chi = bootstrap_ci(conv, seed=seed + 1)
    return {"n": len(values), "seeds": max(len(v) for v in pairs.values()),
            "mean": float(values.mean()),
            "std": float(values.std(ddof=1)) if len(values) > 1 else 0.0,
            "ci_low": lo, "ci_high": hi, "converged": float(conv.mean()),
            "converged_ci_low": clo, "converged_ci_high": chi}


def summarize(rows: list[dict], seed: int = 0) -> list[dict]:
    """Per (environment, placer, count, step): mean of the pairs with a 95 % bootstrap
    interval, the share of runs converged (fraction >= :data:`CONVERGED_FRACTION`) with its
    interval, the number of pairs ``n`` and of baseline seeds."""
    out = []
    for (env, placer, count, step), pairs in sorted(paired_values(rows).items()):
        out.append({"environment": env, "placer": label(placer), "count": count, "step": step,
                    **_describe(pairs, _seeded(seed, env, placer, count, step))})
    return out


def paired_comparisons(rows: list[dict], report_steps, seed: int = 0) -> list[dict]:
    """Greedy against every other placer at each reported step (same environment and count;
    the no-landmark layout is compared at its count 0), on the (trajectory, run) pairs both
    have. Holm's correction runs over each environment's comparisons."""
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
            a = np.array([np.mean(ref[k]) for k in keys])
            b = np.array([np.mean(pairs[k]) for k in keys])
            test = paired_test(a, b)
            lo, hi = bootstrap_ci(a - b, seed=_seeded(seed, env, other, count, step))
            out.append({"environment": env, "count": count, "step": step,
                        "placer": label(REFERENCE), "versus": label(other), "pairs": len(keys),
                        "mean": float(a.mean()), "versus_mean": float(b.mean()),
                        "difference": test.mean_difference, "difference_ci_low": lo,
                        "difference_ci_high": hi,
                        "converged": float(np.mean(a >= CONVERGED_FRACTION)),
                        "versus_converged": float(np.mean(b >= CONVERGED_FRACTION)),
                        "t": test.t, "p_t": test.p_t, "w": test.w, "p_w": test.p_w})
    for env in {t["environment"] for t in out}:
        family = [t for t in out if t["environment"] == env]
        for key in ("p_t", "p_w"):
            for t, adj in zip(family, holm([t[key] for t in family]), strict=True):
                t[f"{key}_holm"] = float(adj)
    for t in out:
        significant = t["p_w_holm"] < ALPHA
        t["better"] = bool(significant and t["difference"] > 0)
        t["worse"] = bool(significant and t["difference"] < 0)
    return out
