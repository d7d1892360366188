"""Check a reflector layout against the integrator's rules: ``lmplace check`` (docs/reflectors.md).

For a layout file (``landmarks.yaml``/``.csv`` of lmplace, or a hand-written list with ``x``,
``y`` and optionally a normal and a mounting height) on a map: the coverage rule (every place
sees at least ``min_visible`` reflectors, GDOP within ``max_gdop``), and *ambiguous places*:
the places where a single scan's constellation match (:class:`~lmplace.localization.reflector.
ConstellationMatcher`, the reflector localizer's global fix) returns another pose about as
likely as the true one (within the ambiguity margin), or a wrong pose first (a false fix).
Each such place is reported with the pose it is confused with: the pairs of places whose
constellations look alike.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lmplace.errors import InputError

__all__ = ["AmbiguousPlace", "LayoutCheck", "check_layout", "layout_reflectors"]


@dataclass(frozen=True)
class AmbiguousPlace:
    """A place whose single-scan fix is ambiguous or wrong: ``place`` ``(x, y)``, the pose
    ``other`` ``(x, y, θ)`` it is confused with, the log-likelihood ``margin`` of the true pose
    over it (negative: the wrong pose is likelier, a false fix) and the reflectors seen."""

    place: np.ndarray
    other: np.ndarray
    margin: float
    seen: int


@dataclass(frozen=True)
class LayoutCheck:
    """What ``lmplace check`` reports."""

    n_reflectors: int
    coverage: object  # lmplace.placement.coverage.CoverageReport
    ambiguous: list[AmbiguousPlace]
    n_checked: int
    heights_m: np.ndarray
    #: The layout's reflectors (points and normals) as checked.
    reflectors: object = None

    @property
    def false_fixes(self) -> int:
        return sum(1 for a in self.ambiguous if a.margin < 0)

    def lines(self, n_worst: int = 5) -> list[str]:
        out = [f"{self.n_reflectors} reflectors"
               + (f", mounted {np.nanmin(self.heights_m):.2f}-{np.nanmax(self.heights_m):.2f} m "
                  "high" if np.isfinite(self.heights_m).any() else "")]
        out += self.coverage.lines(n_worst)
        share = len(self.ambiguous) / max(self.n_checked, 1)
        out.append(f"ambiguous places: {len(self.ambiguous)} of {self.n_checked} "
                   f"({100 * share:.2f} %), of them {self.false_fixes} with a wrong pose first "
                   "(a false fix)")
        for a in sorted(self.ambiguous, key=lambda a: a.margin)[:n_worst]:
            out.append(f"  ({a.place[0]:.2f}, {a.place[1]:.2f}) looks like ({a.other[0]:.2f}, "
                       f"{a.other[1]:.2f}, {math.degrees(a.other[2]):.0f}°): margin "
                       f"{a.margin:.2f} (log), {a.seen} reflectors seen")
        return out


def _raw_entries(path: Path) -> list[dict]:
    if path.suffix.lower() == ".csv":
        with path.open(newline="") as fh:
            return list(csv.DictReader(fh))
    from lmplace._io import read_yaml

    doc = read_yaml(path, what="landmark file")
    entries = doc.get("landmarks") if isinstance(doc, dict) else doc
    return [e if isinstance(e, dict) else {} for e in (entries or [])]


def _normal_of(entry: dict, path: Path, where: str):
    n = entry.get("normal")
    if n is None and entry.get("normal_x") not in (None, ""):
        n = (entry.get("normal_x"), entry.get("normal_y"))
    if n is None:
        return None
    try:
        nx, ny = (float(v) for v in n)
    except (TypeError, ValueError):
        raise InputError(f"expected a normal [nx, ny], got {n!r}", source=path,
                         field=f"{where}.normal") from None
    if not (math.isfinite(nx) and math.isfinite(ny) and math.hypot(nx, ny) > 0):
        raise InputError(f"expected a finite non-zero normal, got {n!r}", source=path,
                         field=f"{where}.normal")
    return nx, ny


def layout_reflectors(path, map):
    """``(Reflectors, heights_m)`` of a layout file on ``map``: each record's mount point and
    normal when it has them (an lmplace layout's ``mount``, or ``normal``/``normal_x,normal_y``
    at its ``x, y``), else the site's own reflector geometry."""
    from lmplace.placement.landmarks import matched_layout
    from lmplace.sensing.reflector import Reflectors, site_reflectors

    path = Path(path)
    layout = matched_layout(path, map)
    if not layout.records:
        raise InputError("the layout has no landmarks", source=path, field="landmarks")
    raw = _raw_entries(path)
    ids = np.array([r.id for r in layout.records], dtype=np.int64)
    base = site_reflectors(map, ids)
    xy, normals, heights = base.xy.copy(), base.normals.copy(), np.full(len(ids), np.nan)
    for i, r in enumerate(layout.records):
        where = f"landmarks[{i}]" if path.suffix.lower() != ".csv" else f"line {i + 2}"
        if r.mount is not None:
            xy[i] = (r.mount.x_m, r.mount.y_m)
            normals[i] = (r.mount.normal_x, r.mount.normal_y)
            heights[i] = r.mount.height_m
            continue
        entry = raw[i] if i < len(raw) else {}
        n = _normal_of(entry, path, where)
        if n is not None:
            xy[i] = (r.x, r.y)
            normals[i] = n
        h = entry.get("height_m")
        if h not in (None, ""):
            try:
                heights[i] = float(h)
            except (TypeError, ValueError):
                raise InputError(f"expected metres, got {h!r}", source=path,
                                 field=f"{where}.height_m") from None
    _, first = np.unique(ids, return_index=True)
    keep = np.sort(first)  # two records on one site: the first one counts
    return Reflectors(ids[keep], xy[keep], normals[keep]), heights[keep]


def check_layout(map, sensor, layout_path, *, min_visible: int = 3,
                 max_gdop: float | None = None, n_theta: int = 4,
                 ambiguity_log_ratio: float = math.log(100.0)) -> LayoutCheck:
    """Coverage, GDOP and ambiguous places of a layout (module docstring)."""
    from lmplace.localization.reflector import ConstellationMatcher
    from lmplace.placement.coverage import coverage_report
    from lmplace.sensing.reflector import set_reflector_geometry
    from lmplace.uniqueness import build_problem
    from lmplace.uniqueness.coverage import landmark_visibility

    if not hasattr(sensor, "reflectors"):
        raise InputError(f"lmplace check needs a reflector sensor, got {sensor.label}",
                         field="--sensor")
    refl, heights = layout_reflectors(layout_path, map)
    set_reflector_geometry(map, refl)
    problem = build_problem(map, sensor, n_theta=n_theta)
    vis = landmark_visibility(problem, refl.ids)
    cols = vis.columns(refl.ids)
    report = coverage_report(vis, refl.ids, min_visible=min_visible, max_gdop=max_gdop)
    ev = sensor.evaluator(map, refl)
    matcher = ConstellationMatcher(refl.xy, max_range_m=sensor.max_range_m,
                                   range_noise_m=sensor.range_noise_m,
                                   bearing_noise_deg=sensor.bearing_noise_deg,
                                   ambiguity_log_ratio=ambiguity_log_ratio, evaluator=ev)
    places = np.column_stack([vis.place_xy, np.zeros(len(vis.place_xy))]) if not vis.per_state \
        else problem.states.poses
    ambiguous, checked = [], 0
    for k, pose in enumerate(places):
        seen = vis.visible[k, cols]
        if seen.sum() < matcher.min_inliers:
            continue
        checked += 1
        r = vis_range(vis, k, cols, seen, refl, pose)
        fix = matcher.match(*r)
        true_score = float(ev.score(*r, ev.expected(pose[None, :]))[0])
        for h in fix.hypotheses:
            far = np.hypot(*(h.pose[:2] - pose[:2])) > 0.5 or abs(
                math.remainder(h.pose[2] - pose[2], 2 * math.pi)) > math.radians(5)
            if far and true_score - h.score < ambiguity_log_ratio:
                ambiguous.append(AmbiguousPlace(pose[:2].copy(), h.pose.copy(),
                                                true_score - h.score, int(seen.sum())))
                break
    return LayoutCheck(len(refl), report, ambiguous, checked, heights, refl)


def vis_range(vis, k, cols, seen, refl, pose):
    """The noise-free detections ``(ranges, bearings)`` of place ``k``."""
    d = refl.xy[seen] - pose[:2]
    return np.hypot(d[:, 0], d[:, 1]), np.arctan2(d[:, 1], d[:, 0]) - pose[2]
