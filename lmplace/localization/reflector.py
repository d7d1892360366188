"""Reflector localization as AGVs do it: a global fix by constellation matching, then an EKF.

**Global fix** (:class:`ConstellationMatcher`). The detections of one scan are points in the
robot frame; the reflectors of the map are points in the map frame, all alike. Two detections
``(i, j)`` at distance ``d_ij`` can only be two reflectors ``(a, b)`` whose distance is within
the gate of ``d_ij`` (range-bearing noise propagated to the distance, 3 σ plus a tolerance):
the map's pair distances are sorted once, so the candidates of a base pair are one binary
search away. Each candidate (both orders) fixes a pose by aligning the two points; a third
detection must land within the gate of a reflector (one batched k-d tree query for every
candidate at once), then every detection is matched to its nearest reflector one-to-one, and
the pose is refined by least squares over its inliers. Several base pairs are tried (among
the detections closest to each other first), so a false detection in one pair does not hide
the truth; missed detections only lower the inlier count. Poses within ``0.3 m`` / ``3°`` are
one hypothesis. *Every* hypothesis with at least ``min_inliers`` inliers is returned, scored
by the sensor's constellation likelihood when a map is given (which also counts reflectors
that should have been seen and were not), else by inliers. When the second best is within
``ambiguity_log_ratio`` of the best, the fix is *ambiguous* and is not taken: the caller sees
all hypotheses instead of a guess (Ronzoni et al. 2011 match in the same spirit).

**Tracking** (:class:`ReflectorLocalizer`). filterpy's ``ExtendedKalmanFilter`` over
``(x, y, θ)``: the odometry increment composes the pose (Jacobians of the composition; the
noise of Thrun's odometry model, table 5.6, linearized); each detection is associated to the
reflector with the smallest Mahalanobis distance of its range-bearing innovation, within the
χ² gate (2 degrees of freedom, ``gate_probability``), one-to-one, and the associated ones update
the filter one after the other. The *innovation test* fails when, with at least
``min_associated`` reflectors expected in view, fewer than that many associate, or fewer than
``min_associated_share`` of those expected (a wrong pose in a dense reflector field still
associates a few detections by chance; a right one nearly all but the missed): the filter is
then lost and the next scan is matched globally again (re-localization).

References
----------
M. Ronzoni, R. Olmi, C. Secchi, C. Fantuzzi, "AGV global localization using
indistinguishable artificial landmarks", ICRA 2011.
W. E. L. Grimson, *Object Recognition by Computer: The Role of Geometric Constraints*, 1990
(interpretation trees, pairwise distance constraints).
S. Thrun, W. Burgard, D. Fox, *Probabilistic Robotics*, 2005, sections 5.4, 7.4-7.5 (EKF
localization with unknown correspondences).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter
from scipy.spatial import cKDTree
from scipy.stats import chi2

from lmplace.geometry import compose_pose, wrap_angle
from lmplace.interfaces import Localizer
from lmplace.localization.motion import DEFAULT_ALPHAS, decompose, validate_alphas
from lmplace.types import Scan

__all__ = ["ConstellationMatcher", "GlobalFix", "Hypothesis", "ReflectorEKF",
           "ReflectorLocalizer", "measurement_jacobian", "motion_jacobians"]

_SEARCH_FACTOR = 3.0
#: Base pairs of detections about this share of the range apart are tried first.
BASE_PAIR_SHARE = 0.3
#: χ² gate (3 degrees of freedom, 0.999) of a constellation hypothesis around the prediction.
POSE_GATE = float(chi2.ppf(0.999, 3))
#: Scans with at most this many detections try every base pair and accept a candidate pose
#: when one of its check points lands (a scan of 5 may hold 3 reflectors and 2 false ones).
SMALL_SCAN = 6
#: A best hypothesis with at least this many inliers (and two thirds of the detections) lets
#: the search skip base pairs it explains.
SETTLED_INLIERS = 5


@dataclass(frozen=True)
class Hypothesis:
    """One pose consistent with a scan: ``pose`` ``(3,)``, ``inliers`` (detections matched to
    reflectors), ``matches`` ``(k, 2)`` (detection, reflector index), ``score`` (log-likelihood,
    or the inlier score without a map), ``rms_m`` (residual of the matched points)."""

    pose: np.ndarray
    inliers: int
    matches: np.ndarray
    score: float
    rms_m: float


@dataclass(frozen=True)
class GlobalFix:
    """Every consistent hypothesis of one scan, best first.

    Attributes
    ----------
    hypotheses : list of Hypothesis
    ambiguous : bool
        More than one hypothesis within the ambiguity margin of the best, or a best resting on
        fewer than ``robust_inliers`` inliers two of which fit another pose (``look_alikes``):
        no fix is taken.
    n_detections : int
    look_alikes : int
        Other poses seeing two of a thin fix's detections as reflectors (0 when not checked).
    """

    hypotheses: list[Hypothesis]
    ambiguous: bool
    n_detections: int
    look_alikes: int = 0

    @property
    def pose(self) -> np.ndarray | None:
        """The fix, when there is exactly one clear hypothesis (else None)."""
        if not self.hypotheses or self.ambiguous:
            return None
        return self.hypotheses[0].pose


def _align(p: np.ndarray, q: np.ndarray, w: np.ndarray | None = None) -> np.ndarray:
    """The pose ``(x, y, θ)`` mapping robot-frame points ``p`` ``(k, 2)`` onto map points
    ``q`` (least squares, Umeyama / Kabsch in 2-D)."""
    w = np.ones(len(p)) if w is None else w
    pc = (w[:, None] * p).sum(0) / w.sum()
    qc = (w[:, None] * q).sum(0) / w.sum()
    a, b = p - pc, q - qc
    s = np.sum(w * (a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]))
    c = np.sum(w * (a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1]))
    th = math.atan2(s, c)
    ct, st = math.cos(th), math.sin(th)
    t = qc - np.array([ct * pc[0] - st * pc[1], st * pc[0] + ct * pc[1]])
    return np.array([t[0], t[1], th])


def _to_map(pose, pts) -> np.ndarray:
    c, s = math.cos(pose[2]), math.sin(pose[2])
    return np.column_stack([pose[0] + c * pts[:, 0] - s * pts[:, 1],
                            pose[1] + s * pts[:, 0] + c * pts[:, 1]])


class ConstellationMatcher:
    """Global localization from one scan of indistinguishable reflectors (module docstring).

    Parameters
    ----------
    reflector_xy : array_like (N, 2)
        The map's reflectors, map frame.
    max_range_m : float
        Sensor range: only map pairs closer than twice it can be seen together.
    range_noise_m, bearing_noise_deg : float
        The sensor's noise (the gates follow from them).
    gate_m : float
        Added to every distance gate, metres (mount and map errors).
    min_inliers : int
        Detections a hypothesis must explain (3: two fix a pose, the third checks it).
    base_pairs : int
        Base pairs of detections tried.
    ambiguity_log_ratio : float
        A hypothesis within this log-likelihood of the best makes the fix ambiguous
        (``log 100``: the best must be a hundred times likelier than any other).
    evaluator : optional
        A :class:`~lmplace.sensing.reflector.ReflectorEvaluator` to score hypotheses with the
        full model (expected reflectors, misses, clutter); without it inliers score them.
    robust_inliers : int
        A best hypothesis with fewer inliers (default 4: three) is taken only when no other
        pose sees two of its detections as reflectors (:meth:`_look_alikes`; with the
        evaluator's map the pose must be free and see both, without a map any other fitting
        pair counts). ``min_inliers`` or less turns the check off.
    """

    def __init__(self, reflector_xy, *, max_range_m: float = 30.0, range_noise_m: float = 0.02,
                 bearing_noise_deg: float = 0.1, gate_m: float = 0.05, min_inliers: int = 3,
                 base_pairs: int = 8, ambiguity_log_ratio: float = math.log(100.0),
                 evaluator=None, robust_inliers: int = 4):
        xy = np.asarray(reflector_xy, dtype=np.float64).reshape(-1, 2)
        if not (max_range_m > 0 and range_noise_m > 0 and bearing_noise_deg > 0
                and gate_m >= 0):
            raise ValueError("max_range_m, range_noise_m, bearing_noise_deg must be > 0 and "
                             "gate_m >= 0")
        if int(min_inliers) < 2:
            raise ValueError(f"min_inliers must be >= 2, got {min_inliers!r}")
        self.xy = xy
        self.max_range_m = float(max_range_m)
        self.sigma_r = float(range_noise_m)
        self.sigma_b = math.radians(float(bearing_noise_deg))
        self.gate_m = float(gate_m)
        self.min_inliers = int(min_inliers)
        self.robust_inliers = int(robust_inliers)
        self.base_pairs = int(base_pairs)
        self.ambiguity_log_ratio = float(ambiguity_log_ratio)
        self.evaluator = evaluator
        self.tree = cKDTree(xy) if len(xy) else None
        if len(xy) >= 2:
            pairs = self.tree.query_pairs(2.0 * self.max_range_m, output_type="ndarray")
            d = np.hypot(*(xy[pairs[:, 0]] - xy[pairs[:, 1]]).T)
            order = np.argsort(d, kind="stable")
            self._pairs, self._dist = pairs[order], d[order]
        else:
            self._pairs, self._dist = np.zeros((0, 2), np.int64), np.zeros(0)

    def _point_sigma(self, r) -> np.ndarray:
        """Position std of a detection at range ``r`` (range and bearing noise)."""
        return np.hypot(self.sigma_r, np.asarray(r) * self.sigma_b)

    def match(self, ranges, bearings) -> GlobalFix:
        """Every consistent hypothesis for detections ``(D,)`` (robot frame)."""
        r = np.asarray(ranges, dtype=np.float64).reshape(-1)
        b = np.asarray(bearings, dtype=np.float64).reshape(-1)
        d = len(r)
        if d < self.min_inliers or len(self.xy) < 2:
            return GlobalFix([], False, d)
        pts = np.column_stack([r * np.cos(b), r * np.sin(b)])
        sig = self._point_sigma(r)
        found: list[Hypothesis] = []
        explained = np.zeros(d, bool)
        for i, j in self._base_pairs(pts):
            if explained[i] and explained[j]:
                continue  # would find again what a pair of the best's inliers found
            found += self._from_base(pts, sig, i, j)
            if found:
                best = max(found, key=lambda h: (h.inliers, -h.rms_m))
                explained[:] = False
                # only a best that explains most of a scan may stand for its pairs: a wrong
                # one built on two true detections and a false one would hide the truth
                if best.inliers >= SETTLED_INLIERS and 3 * best.inliers >= 2 * d:
                    explained[best.matches[:, 0]] = True
        hyps = self._distinct(found)
        hyps = self._scored(hyps, r, b)
        ambiguous = len(hyps) > 1 and (hyps[0].score - hyps[1].score) < self.ambiguity_log_ratio
        look_alikes = 0
        if hyps and not ambiguous and hyps[0].inliers < self.robust_inliers:
            look_alikes = self._look_alikes(pts, sig, hyps[0])
            ambiguous = look_alikes > 0
        return GlobalFix(hyps, bool(ambiguous), d, look_alikes)

    def _look_alikes(self, pts, sig, fix: Hypothesis) -> int:
        """Poses, other than ``fix``'s, at which two of its matched detections are two
        reflectors the map lets that pose see (in free space, in range, within the incidence
        limit, in line of sight): there the third detection would be a false one and a
        reflector missed. A fix resting on fewer than ``robust_inliers`` inliers has no other
        hypothesis to lose to (two detections are below ``min_inliers``), so it stands only
        when no such pose exists. Counts up to the first one found with a map (0: none)."""
        m = fix.matches
        own = {(int(m[k, 0]), int(m[k, 1])) for k in range(len(m))}
        count = 0
        for u in range(len(m)):
            for v in range(u + 1, len(m)):
                i, j = int(m[u, 0]), int(m[v, 0])
                mine = {int(m[u, 1]), int(m[v, 1])}
                for pose, a, b in self._pair_poses(pts, sig, i, j):
                    if (i, a) in own and (j, b) in own:
                        continue
                    if (np.hypot(*(pose[:2] - fix.pose[:2])) <= 0.3
                            and abs(wrap_angle(pose[2] - fix.pose[2])) <= math.radians(3.0)):
                        continue
                    if self.evaluator is None:
                        # without a map the fix's own pair seen the other way round cannot
                        # be judged (which side its mounts face): other pairs only
                        count += {a, b} != mine
                        continue
                    if self._sees_pair(pose, a, b):
                        return 1
        return count

    def _pairs_at_distance(self, pts, sig, i, j) -> tuple[np.ndarray, np.ndarray]:
        """Map reflectors ``(a, b)`` whose distance fits that of detections ``i, j`` within
        the search gate, in both orders (``i`` at ``a``, ``j`` at ``b``)."""
        dij = float(np.hypot(*(pts[i] - pts[j])))
        gate = _SEARCH_FACTOR * math.hypot(sig[i], sig[j]) + self.gate_m
        lo, hi = np.searchsorted(self._dist, [dij - gate, dij + gate])
        cand = self._pairs[lo:max(lo, hi)]
        return (np.concatenate([cand[:, 0], cand[:, 1]]),
                np.concatenate([cand[:, 1], cand[:, 0]]))

    def _pair_poses(self, pts, sig, i, j):
        """``(pose, a, b)`` for every map pair ``(a, b)`` whose distance fits that of detections
        ``i, j`` (both orders): ``i`` at ``a``, ``j`` at ``b``."""
        a, bb = self._pairs_at_distance(pts, sig, i, j)
        if not len(a):
            return []
        out = []
        for ka, kb in zip(a.tolist(), bb.tolist(), strict=True):
            pose = _align(pts[[i, j]], self.xy[[ka, kb]])
            pose[2] = wrap_angle(pose[2])
            out.append((pose, ka, kb))
        return out

    def _sees_pair(self, pose, a, b) -> bool:
        """Does ``pose`` stand in free space and detect reflectors ``a`` and ``b``?"""
        from lmplace.sensing.reflector import visibility

        ev = self.evaluator
        if not bool(np.asarray(ev.map.is_free(pose[None, :2]))[0]):
            return False
        s = ev.sensor
        vis = visibility(ev.map, pose[None, :], ev.reflectors.subset(np.array([a, b])),
                         max_range_m=ev.max_range_m, fov_deg=s.fov_deg,
                         incidence_limit_deg=s.incidence_limit_deg, working=False)
        return bool(vis.visible.all())

    def _base_pairs(self, pts) -> list[tuple[int, int]]:
        """Pairs of detections, those nearest :data:`BASE_PAIR_SHARE` of the range apart first
        (a short pair fixes the heading poorly, so its check points need wide gates; a long
        one has many map candidates), each detection in at most two."""
        d = len(pts)
        i, j = np.triu_indices(d, 1)
        dist = np.hypot(*(pts[i] - pts[j]).T)
        target = BASE_PAIR_SHARE * self.max_range_m
        order = np.argsort(np.where(dist >= 1.0, np.abs(dist - target), np.inf), kind="stable")
        small = d <= SMALL_SCAN  # every pair: two false detections may share a detection's pairs
        out, used = [], np.zeros(d, int)
        for k in order:
            if not np.isfinite(dist[k]) and out:
                break
            if not small and (used[i[k]] >= 2 or used[j[k]] >= 2):
                continue
            out.append((int(i[k]), int(j[k])))
            used[i[k]] += 1
            used[j[k]] += 1
            if len(out) >= self.base_pairs and not small:
                break
        return out

    def _from_base(self, pts, sig, i, j) -> list[Hypothesis]:
        a, bb = self._pairs_at_distance(pts, sig, i, j)
        if not len(a):
            return []
        dij = float(np.hypot(*(pts[i] - pts[j])))
        # pose from the pair: rotation from the direction, translation from the midpoint
        v_r = pts[j] - pts[i]
        v_m = self.xy[bb] - self.xy[a]
        th = np.arctan2(v_m[:, 1], v_m[:, 0]) - math.atan2(v_r[1], v_r[0])
        c, s = np.cos(th), np.sin(th)
        mid_r = 0.5 * (pts[i] + pts[j])
        mid_m = 0.5 * (self.xy[a] + self.xy[bb])
        tx = mid_m[:, 0] - (c * mid_r[0] - s * mid_r[1])
        ty = mid_m[:, 1] - (s * mid_r[0] + c * mid_r[1])
        # check points: up to three detections farthest from the base line must land on
        # reflectors, all but one of them when there are three (one may be a false detection
        # or its reflector missed); the gate grows with the lever arm of the base pair's
        # angle error
        others = np.setdiff1d(np.arange(len(pts)), [i, j])
        keep = np.ones(len(a), bool)
        if len(others):
            e = v_r / max(dij, 1e-9)
            rel = pts[others] - pts[i]
            lever = np.abs(rel[:, 0] * e[1] - rel[:, 1] * e[0])
            checks = others[np.argsort(-lever, kind="stable")[:3]]
            landed = np.zeros(len(a), np.int64)
            for kk in checks:
                px = tx + c * pts[kk, 0] - s * pts[kk, 1]
                py = ty + s * pts[kk, 0] + c * pts[kk, 1]
                dist, _ = self.tree.query(np.column_stack([px, py]), k=1)
                arm = 1.0 + 2.0 * float(np.hypot(*(pts[kk] - mid_r))) / max(dij, 1e-9)
                landed += dist <= _SEARCH_FACTOR * (sig[kk] + arm * math.hypot(sig[i], sig[j])) \
                    + self.gate_m
            # in a small scan two of the three check points may be false detections
            keep = landed >= (2 if len(checks) == 3 and len(pts) > SMALL_SCAN else 1)
        survivors = np.flatnonzero(keep)
        if len(survivors) == 0:
            return []
        # every detection of every surviving pose at once: enough within the gate?
        cs, ss = c[survivors, None], s[survivors, None]
        wx = tx[survivors, None] + cs * pts[None, :, 0] - ss * pts[None, :, 1]
        wy = ty[survivors, None] + ss * pts[None, :, 0] + cs * pts[None, :, 1]
        dist, _ = self.tree.query(np.column_stack([wx.ravel(), wy.ravel()]), k=1)
        near = (dist.reshape(wx.shape) <= 2.0 * _SEARCH_FACTOR * sig[None, :] + 2 * self.gate_m
                ).sum(1)
        out = []
        for h in survivors[near >= self.min_inliers]:
            hyp = self._verify(pts, sig, np.array([tx[h], ty[h], th[h]]))
            if hyp is not None:
                out.append(hyp)
        return out

    def _verify(self, pts, sig, pose) -> Hypothesis | None:
        """Match every detection to its nearest reflector (one-to-one, within the gate),
        refine the pose over the inliers twice; None below ``min_inliers``."""
        matches = np.zeros((0, 2), np.int64)
        for _ in range(2):
            world = _to_map(pose, pts)
            dist, idx = self.tree.query(world, k=1)
            gate = _SEARCH_FACTOR * sig + self.gate_m
            ok = np.flatnonzero(dist <= gate)
            order = ok[np.argsort(dist[ok], kind="stable")]
            _, first = np.unique(idx[order], return_index=True)
            chosen = order[np.sort(first)]
            if len(chosen) < self.min_inliers:
                return None
            matches = np.column_stack([chosen, idx[chosen]])
            pose = _align(pts[chosen], self.xy[idx[chosen]], 1.0 / sig[chosen] ** 2)
        res = _to_map(pose, pts[matches[:, 0]]) - self.xy[matches[:, 1]]
        rms = float(np.sqrt(np.mean(np.sum(res ** 2, 1))))
        pose[2] = wrap_angle(pose[2])
        return Hypothesis(pose, len(matches), matches, float(len(matches)), rms)

    @staticmethod
    def _distinct(hyps: list[Hypothesis]) -> list[Hypothesis]:
        """One hypothesis per pose (within 0.3 m and 3°): the one with most inliers."""
        hyps = sorted(hyps, key=lambda h: (-h.inliers, h.rms_m))
        out: list[Hypothesis] = []
        for h in hyps:
            if all(np.hypot(*(h.pose[:2] - o.pose[:2])) > 0.3
                   or abs(wrap_angle(h.pose[2] - o.pose[2])) > math.radians(3.0) for o in out):
                out.append(h)
        return out

    def _scored(self, hyps: list[Hypothesis], r, b) -> list[Hypothesis]:
        if not hyps:
            return hyps
        if self.evaluator is not None:
            poses = np.array([h.pose for h in hyps])
            ll = self.evaluator.score(r, b, self.evaluator.expected(poses))
        else:
            # without a map: each inlier is a hit, each other detection clutter
            hit = -math.log(2 * math.pi * self.sigma_r * self.sigma_b)
            clutter = -math.log(self.max_range_m * 2 * math.pi)
            ll = np.array([h.inliers * hit + (len(r) - h.inliers) * clutter for h in hyps])
        out = [Hypothesis(h.pose, h.inliers, h.matches, float(s), h.rms_m)
               for h, s in zip(hyps, ll, strict=True)]
        return sorted(out, key=lambda h: -h.score)


def motion_jacobians(pose, u) -> tuple[np.ndarray, np.ndarray]:
    """``(F, V)``: Jacobians of ``compose_pose(pose, u)`` with respect to the pose and to the
    increment ``u = (dx, dy, dθ)`` (robot frame)."""
    c, s = math.cos(pose[2]), math.sin(pose[2])
    dx, dy = float(u[0]), float(u[1])
    f = np.array([[1.0, 0.0, -s * dx - c * dy], [0.0, 1.0, c * dx - s * dy], [0.0, 0.0, 1.0]])
    v = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return f, v


def measurement_jacobian(pose, landmark) -> np.ndarray:
    """``H`` ``(2, 3)`` of ``(range, bearing)`` to ``landmark`` ``(2,)`` from ``pose``."""
    dx, dy = landmark[0] - pose[0], landmark[1] - pose[1]
    q = dx * dx + dy * dy
    r = math.sqrt(q)
    return np.array([[-dx / r, -dy / r, 0.0], [dy / q, -dx / q, -1.0]])


def _hx(x, landmark):
    dx, dy = landmark[0] - x[0, 0], landmark[1] - x[1, 0]
    return np.array([[math.hypot(dx, dy)], [wrap_angle(math.atan2(dy, dx) - x[2, 0])]])


def _residual(a, b):
    y = a - b
    y[1, 0] = wrap_angle(y[1, 0])
    return y


def _jac(x, landmark):
    return measurement_jacobian(x[:, 0], landmark)


class ReflectorEKF(ExtendedKalmanFilter):
    """filterpy's EKF with the odometry composition as its state transition."""

    def __init__(self, pose, cov):
        super().__init__(dim_x=3, dim_z=2)
        self.x = np.asarray(pose, dtype=np.float64).reshape(3, 1).copy()
        self.P = np.asarray(cov, dtype=np.float64).reshape(3, 3).copy()
        self._u = np.zeros(3)

    def predict_odometry(self, u, odom_cov) -> None:
        """``x ← x ⊕ u``, ``P ← F P Fᵀ + V Σ_u Vᵀ``."""
        f, v = motion_jacobians(self.x[:, 0], u)
        self.F = f
        self.Q = v @ np.asarray(odom_cov) @ v.T
        self._u = np.asarray(u, dtype=np.float64)
        self.predict()

    def predict_x(self, u=0):
        self.x = compose_pose(self.x[:, 0], self._u).reshape(3, 1)
        self.x[2, 0] = wrap_angle(self.x[2, 0])

    def update_landmark(self, z, landmark, r_cov) -> None:
        """One range-bearing update with a known reflector."""
        self.update(np.asarray(z, dtype=np.float64).reshape(2, 1), _jac, _hx, R=r_cov,
                    args=(landmark,), hx_args=(landmark,), residual=_residual)
        self.x[2, 0] = wrap_angle(self.x[2, 0])


class ReflectorLocalizer(Localizer):
    """Global fix by constellation matching, EKF tracking, re-localization (module docstring).

    Parameters
    ----------
    map : MapModel
    sensor : SensorModel
        A reflector sensor (its noise and range; a laser's landmark beams work too, merged per
        stripe).
    landmark_ids : sequence of int
        Installed reflectors (sites).
    alphas : tuple of 4 float
        Odometry noise of Thrun's model (linearized into the EKF's process noise).
    gate_probability : float
        χ² gate of the data association (2 degrees of freedom).
    min_associated : int
        Associated detections below which, with that many reflectors expected in view, the
        innovation test fails and the filter re-localizes.
    min_associated_share : float
        The innovation test also fails when fewer than this share of the reflectors expected
        in view associate (0 turns the test off).
    min_inliers, base_pairs, ambiguity_log_ratio, robust_inliers
        Of the :class:`ConstellationMatcher`.
    """

    name = "reflector"
    #: studies record its fixes, false fixes and refusals (lmplace.study.reflector)
    reports_fix = True

    def __init__(self, map, sensor, landmark_ids=(), *,
                 alphas: tuple[float, float, float, float] = DEFAULT_ALPHAS,
                 gate_probability: float = 0.99, min_associated: int = 2,
                 min_associated_share: float = 0.5,
                 min_inliers: int = 3, base_pairs: int = 8,
                 ambiguity_log_ratio: float = math.log(100.0), robust_inliers: int = 4):
        from lmplace.sensing.reflector import ReflectorSensor, site_reflectors

        self.map, self.sensor = map, sensor
        self.ids = np.asarray(landmark_ids, dtype=np.int64).reshape(-1)
        self.alphas = validate_alphas(alphas)
        if not 0.0 < float(gate_probability) < 1.0:
            raise ValueError(f"gate_probability must be in (0, 1), got {gate_probability!r}")
        self.gate = float(chi2.ppf(float(gate_probability), 2))
        self.min_associated = int(min_associated)
        if not 0.0 <= float(min_associated_share) <= 1.0:
            raise ValueError(f"min_associated_share must be in [0, 1], got "
                             f"{min_associated_share!r}")
        self.min_associated_share = float(min_associated_share)
        refl = sensor.reflectors(map, self.ids) if hasattr(sensor, "reflectors") else \
            site_reflectors(map, self.ids)
        self.reflectors = refl
        reflector_sensor = sensor if isinstance(sensor, ReflectorSensor) else None
        self.sigma_r = reflector_sensor.range_noise_m if reflector_sensor else \
            max(float(getattr(sensor, "range_noise_m", 0.05)), 0.05)
        self.sigma_b = math.radians(reflector_sensor.bearing_noise_deg) if reflector_sensor \
            else math.radians(1.0)
        self.max_range_m = float(sensor.max_range_m)
        evaluator = sensor.evaluator(map, refl) if reflector_sensor else None
        self.matcher = ConstellationMatcher(
            refl.xy, max_range_m=self.max_range_m, range_noise_m=self.sigma_r,
            bearing_noise_deg=math.degrees(self.sigma_b), min_inliers=min_inliers,
            base_pairs=base_pairs, ambiguity_log_ratio=ambiguity_log_ratio,
            evaluator=evaluator, robust_inliers=robust_inliers)
        self.ekf: ReflectorEKF | None = None
        self.fix: GlobalFix | None = None
        self._hyp = np.zeros((0, 3))
        self._hyp_w = np.zeros(0)
        self._particles = np.zeros((0, 3))
        self._weights = np.zeros(0)
        self._n = 0
        self._rng = np.random.default_rng(0)
        self._diag: dict[str, float] = {}
        self._scan_fix: GlobalFix | None = None

    # -- Localizer ------------------------------------------------------------------------
    def init_global(self, n_particles: int, rng: np.random.Generator) -> None:
        """Lost: the belief is uniform over free space (``n_particles`` samples of it) until a
        scan gives a clear fix."""
        self._n, self._rng = int(n_particles), rng
        self.ekf, self.fix = None, None
        self._hyp, self._hyp_w = np.zeros((0, 3)), np.zeros(0)
        self._sample()

    def init_tracking(self, pose: np.ndarray, std: np.ndarray, n_particles: int,
                      rng: np.random.Generator) -> None:
        self._n, self._rng = int(n_particles), rng
        self.ekf = ReflectorEKF(pose, np.diag(np.asarray(std, dtype=np.float64) ** 2))
        self.fix = None
        self._sample()

    def step(self, odometry: np.ndarray | None, scan: Scan | None) -> None:
        from lmplace.sensing.reflector import detections_from_scan

        self._diag = {"relocalized": 0.0}
        if odometry is not None:
            u = np.asarray(odometry, dtype=np.float64).reshape(3)
            if self.ekf is not None:
                self.ekf.predict_odometry(u, self._odometry_cov(u))
            elif len(self._hyp):
                self._hyp = np.array([compose_pose(h, u) for h in self._hyp])
        if scan is not None:
            r, b = detections_from_scan(scan)
            self._scan_fix = None
            self._diag["detections"] = float(len(r))
            if self.ekf is not None:
                if not self._track(r, b):
                    self.ekf = None  # innovation test failed: match this scan globally
                    self._diag["relocalized"] = 1.0
            if self.ekf is None:
                self._global(r, b)
        self._sample()

    def estimate(self) -> np.ndarray:
        if self.ekf is not None:
            return self.ekf.x[:, 0].copy()
        if len(self._hyp):
            return self._hyp[int(np.argmax(self._hyp_w))].copy()
        p, w = self._particles, self._weights
        th = math.atan2(np.dot(w, np.sin(p[:, 2])), np.dot(w, np.cos(p[:, 2])))
        return np.array([np.dot(w, p[:, 0]), np.dot(w, p[:, 1]), th])

    @property
    def particles(self) -> np.ndarray:
        return self._particles

    @property
    def weights(self) -> np.ndarray:
        return self._weights

    def diagnostics(self) -> dict[str, float]:
        d = dict(self._diag)
        d["tracking"] = float(self.ekf is not None)
        d["hypotheses"] = float(len(self._hyp)) if self.ekf is None else 1.0
        if self.fix is not None:
            d["ambiguous"] = float(self.fix.ambiguous)
        return d

    # -- internals ------------------------------------------------------------------------
    def _odometry_cov(self, u) -> np.ndarray:
        rot1, trans, rot2 = (float(v) for v in decompose(u))
        a1, a2, a3, a4 = self.alphas
        var_t = a3 * trans ** 2 + a4 * (rot1 ** 2 + rot2 ** 2) + 1e-6
        var_r = a1 * (rot1 ** 2 + rot2 ** 2) + 2 * a2 * trans ** 2 + 1e-6
        return np.diag([var_t, var_t, var_r])

    def _track(self, r, b) -> bool:
        """Associate by gating and update; False when the innovation test fails."""
        x = self.ekf.x[:, 0]
        near = np.flatnonzero(np.hypot(*(self.reflectors.xy - x[:2]).T) <= self.max_range_m)
        rc = np.diag([self.sigma_r ** 2, self.sigma_b ** 2])
        pairs = []
        for j in near:
            lm = self.reflectors.xy[j]
            h = measurement_jacobian(x, lm)
            s_inv = np.linalg.inv(h @ self.ekf.P @ h.T + rc)
            zhat = _hx(self.ekf.x, lm)[:, 0]
            for i in range(len(r)):
                y = np.array([r[i] - zhat[0], wrap_angle(b[i] - zhat[1])])
                m2 = float(y @ s_inv @ y)
                if m2 <= self.gate:
                    pairs.append((m2, i, int(j)))
        pairs.sort()
        used_i, used_j, chosen = set(), set(), []
        for m2, i, j in pairs:
            if i not in used_i and j not in used_j:
                used_i.add(i)
                used_j.add(j)
                chosen.append((i, j, m2))
        local = self._local_match(r, b) if self._wide() else None
        # a wide prediction gates wrong reflectors one by one; the scan's own constellation
        # inside the prediction's gate is jointly consistent, so it wins whenever it exists
        if local is not None:
            pose, matches = local
            self._pose_update(pose, matches, rc)
            self._diag.update(associated=float(len(matches)), expected=float(
                self._expected_count(self.ekf.x[:, 0])), nis=math.nan, pose_update=1.0)
            return self._consistent(r, b)
        expected = self._expected_count(x)
        self._diag.update(associated=float(len(chosen)), expected=float(expected),
                          nis=float(np.nansum([c[2] for c in chosen])))
        if expected >= self.min_associated and (
                len(chosen) < self.min_associated
                or len(chosen) < self.min_associated_share * expected):
            return False
        for i, j, _ in chosen:
            self.ekf.update_landmark([r[i], b[i]], self.reflectors.xy[j], rc)
        return self._consistent(r, b)

    def _consistent(self, r, b) -> bool:
        """After the update: is the tracked pose still one the map allows and the scan does
        not contradict? False (re-localize) when it left free space, or when the scan's own
        clear global fix lies outside the pose's gate and is more than
        ``ambiguity_log_ratio`` likelier than the tracked pose (a filter that drifted onto
        wrong reflectors still associates a few of them; the constellation does not)."""
        x = self.ekf.x[:, 0]
        if not bool(np.asarray(self.map.is_free(x[None, :2]))[0]):
            self._diag["left_free_space"] = 1.0
            return False
        ev = self.matcher.evaluator
        fix = self._match(r, b)
        if ev is None or fix.pose is None:
            return True
        dx = fix.pose - x
        dx[2] = wrap_angle(dx[2])
        if float(dx @ np.linalg.inv(self.ekf.P) @ dx) <= POSE_GATE:
            return True
        tracked = float(ev.score(r, b, ev.expected(x[None, :]))[0])
        if fix.hypotheses[0].score - tracked < self.matcher.ambiguity_log_ratio:
            return True
        self._diag["contradicted"] = 1.0
        return False

    def _match(self, r, b) -> GlobalFix:
        """The scan's global fix, matched once per scan (tracking and re-localization share
        it)."""
        if self._scan_fix is None:
            self._scan_fix = self.matcher.match(r, b)
        return self._scan_fix

    def _local_match(self, r, b) -> tuple[np.ndarray, np.ndarray] | None:
        """Association from the constellation: the best hypothesis of this scan inside the
        prediction's gate (χ² with 3 degrees of freedom at 0.999), whose matches explain more
        detections than gating one by one does when the prediction is wide (a long odometry
        step, a slip)."""
        if len(r) < self.matcher.min_inliers:
            return None
        x, p = self.ekf.x[:, 0], self.ekf.P
        p_inv = np.linalg.inv(p)
        best = None
        for h in self._match(r, b).hypotheses:
            dx = h.pose - x
            dx[2] = wrap_angle(dx[2])
            if float(dx @ p_inv @ dx) <= POSE_GATE and (best is None or h.score > best.score):
                best = h
        if best is None:
            return None
        return best.pose, best.matches

    def _wide(self) -> bool:
        """Is the prediction too wide to linearize the measurements at it (a long odometry
        step, a slip)? More than 0.1 m or 2° of standard deviation."""
        p = self.ekf.P
        return math.sqrt(p[0, 0] + p[1, 1]) > 0.1 or math.sqrt(p[2, 2]) > math.radians(2.0)

    def _pose_update(self, pose, matches, rc) -> None:
        """Update with the constellation's least-squares pose as one measurement of the state
        (``H = I``), its covariance the inverse of ``Σ Hᵢᵀ R⁻¹ Hᵢ`` of the matched reflectors
        at that pose: what iterating the linearization of the range-bearing updates converges
        to, without linearizing at a prediction that is far off."""
        info = np.zeros((3, 3))
        r_inv = np.linalg.inv(rc)
        for _, j in matches:
            h = measurement_jacobian(pose, self.reflectors.xy[int(j)])
            info += h.T @ r_inv @ h
        cov = np.linalg.inv(info + 1e-12 * np.eye(3))
        z = np.asarray(pose, dtype=np.float64).copy()
        z[2] = self.ekf.x[2, 0] + wrap_angle(z[2] - self.ekf.x[2, 0])
        self.ekf.update(z.reshape(3, 1), lambda x: np.eye(3), lambda x: x, R=cov)
        self.ekf.x[2, 0] = wrap_angle(self.ekf.x[2, 0])

    def _expected_count(self, pose) -> int:
        ev = self.matcher.evaluator
        if ev is None:
            return 0
        return int(ev.expected(pose[None, :]).visible.sum())

    def _global(self, r, b) -> None:
        fix = self._match(r, b)
        self.fix = fix
        self._diag["hypotheses_found"] = float(len(fix.hypotheses))
        self._diag["ambiguous"] = float(fix.ambiguous)
        if fix.pose is not None:
            cov = np.diag([0.05 ** 2, 0.05 ** 2, math.radians(2.0) ** 2])
            self.ekf = ReflectorEKF(fix.pose, cov)
            self._hyp, self._hyp_w = np.zeros((0, 3)), np.zeros(0)
            return
        if fix.hypotheses:
            s = np.array([h.score for h in fix.hypotheses])
            w = np.exp(s - s.max())
            self._hyp = np.array([h.pose for h in fix.hypotheses])
            self._hyp_w = w / w.sum()

    def _sample(self) -> None:
        """Particles for the interface: EKF samples, the hypotheses, or the uniform prior."""
        n = max(self._n, 1)
        rng = self._rng
        if self.ekf is not None:
            p = rng.multivariate_normal(self.ekf.x[:, 0], self.ekf.P, size=n,
                                        method="cholesky" if _pd(self.ekf.P) else "svd")
            p[:, 2] = wrap_angle(p[:, 2])
            self._particles, self._weights = p, np.full(n, 1.0 / n)
        elif len(self._hyp):
            self._particles, self._weights = self._hyp.copy(), self._hyp_w.copy()
        else:
            free = self.map.free_space()
            pos = np.asarray(free.positions, dtype=np.float64)
            res = float(self.map.working_resolution_m)
            pick = rng.integers(len(pos), size=n)
            xy = pos[pick] + rng.uniform(-0.5, 0.5, (n, 2)) * res
            ok = np.asarray(self.map.is_free(xy))
            xy[~ok] = pos[pick[~ok]]
            th = rng.uniform(-math.pi, math.pi, n)
            self._particles = np.column_stack([xy, th])
            self._weights = np.full(n, 1.0 / n)


def _pd(m) -> bool:
    try:
        np.linalg.cholesky(m)
        return True
    except np.linalg.LinAlgError:
        return False
