"""Monte Carlo localization (MCL) with the landmark likelihood field (paper sec. III, eq. 7-8).

One :meth:`MonteCarloLocalizer.step` is the textbook particle filter update:

1. **predict**: every particle is moved by a sample of the odometry motion model
   (:func:`lmplace.localization.motion.sample_motion_model_odometry`, alphas ``a1..a4``);
2. **correct**: log-weights gain ``log p(z | x, m) / temperature`` from the sensor's weighting
   function (:meth:`lmplace.interfaces.SensorModel.evaluator`, built once per map and landmark
   set at full fidelity, with the filter's ``z_hit``, ``z_rand``, ``max_range_m``,
   ``temperature`` and ``combination``). For the likelihood-field sensor that is the compiled
   gather kernel over the map's native distance rasters, or point queries on maps without
   rasters; the filter does not know which;
3. **resample** (compiled systematic by default, :mod:`lmplace.localization.resample`; filterpy's
   loops are the references) -- after every correction, every ``resample_interval``-th one, or
   only when the effective sample size ``N_eff = 1 / sum(w²)`` falls below
   ``resample_neff_ratio · N``; with ``kld`` the particle count adapts (AMCL's KLD sampling,
   :mod:`lmplace.localization.amcl`).

Every draw comes from the localizer's own Generator (docs/design.md, section 7), so a run is
reproducible by its seed; the compiled resamplers take the draws filterpy would make, so runs
equal those made with filterpy bit for bit. The step is compiled where numpy's overhead showed
(motion model, ``logsumexp``, the resampler's uniforms, the weights computed once per change);
each part performs the plain numpy step's operations, so :class:`ReferenceMonteCarloLocalizer`
(that plain step) gives the same particles and weights bit for bit (docs/localization.md,
"Speed").

Robustness options for real data (the defaults keep the plain model of the paper, for simulation
studies):

``beam_step``
    Use every n-th beam of a scan (1: all). Beams of a real scan are correlated, and fewer beams
    make the likelihood less overconfident and the update cheaper.
``max_beams``
    Keep at most this many of the usable beams, evenly spaced (as AMCL's ``laser_max_beams``).
``max_range_m``
    Beams longer than this are dropped as no-return (default: the sensor's ``max_range_m``).
``temperature``
    Divide the scan log-likelihood by this (>= 1 flattens it, as if beams were fewer or more
    independent); 1 is the plain model.
``z_hit``, ``z_rand``
    Per-beam mixture ``z_hit·N(d; 0, sigma) + z_rand/max_range`` (Thrun table 6.3) so that one
    unexplained beam (a person, glass, a map error) cannot kill a particle. ``z_hit=1, z_rand=0``
    is the plain model.
``combination``
    How the sensor combines beams: ``product`` (the model's likelihood) or ``amcl`` (AMCL's
    ``1 + Σ p³``); passed to the sensor's evaluator.
``min_range_m``
    Beams shorter than this are dropped (AMCL's ``laser_min_range``; default none).
``resample_neff_ratio``
    ``None``: resample after every correction (plain MCL). A ratio in (0, 1]: resample only
    when ``N_eff < ratio·N`` (weights carry over otherwise).
``resample_interval``
    Resample only every n-th correction (AMCL's ``resample_interval``; 1: every one).
``kld``
    ``{"min_particles", "max_particles", "pf_err", "pf_z"}``: KLD-adaptive resampling as AMCL
    does it -- draw up to ``max_particles`` samples i.i.d. from the weights and stop once their
    count exceeds Fox's bound for the occupied 0.5 m × 0.5 m × 10° bins
    (:func:`lmplace.localization.amcl.kld_resample_count`). ``None``: a fixed count.
``random_particle_ratio``
    Replace this fraction of particles by uniform samples from free space at each resampling
    (a crude recovery from a wrong convergence in global localization); 0 by default.

nav2_amcl's semantics (what ``--amcl-params`` and ``--preset amcl`` select,
:func:`lmplace.localization.amcl.nav2_filter_semantics`; the defaults keep lmplace's own):

``motion_model``
    ``thrun`` (default, table 5.6), ``nav2-differential`` (nav2's
    ``DifferentialMotionModel``: rotation noise from ``min(|rot|, |rot − π|)``, no first
    rotation below 1 cm; :func:`lmplace.localization.motion.sample_nav2_differential`) or
    ``nav2-omni`` (``OmniMotionModel``, with ``alpha5`` for the strafe noise); ``ros1-diff`` /
    ``ros1-omni``: ROS 1 amcl's uncorrected ``diff`` / ``omni`` (variance expressions used as
    standard deviations; :func:`lmplace.localization.motion.sample_ros1_diff`).
``beam_rule``
    ``spread`` (default: at most ``max_beams`` of the usable beams, evenly spaced), ``nav2``
    (every ``⌊(n−1)/(max_beams−1)⌋``-th beam of the scan, then the ones without a valid return
    skipped: nav2's ``likelihood_field``) or ``nav2-prob`` (every ``⌈n/max_beams⌉``-th:
    ``likelihood_field_prob``). The nav2 rules take readings in ``(min_range_m, max_range_m)``.
``estimate``
    ``mean`` (default: weighted mean of all particles) or ``cluster`` (nav2: the mean of the
    heaviest particle cluster, :func:`lmplace.localization.amcl.cluster_estimate`).
``recovery_alpha_slow``, ``recovery_alpha_fast``
    nav2's recovery (Thrun table 8.3, ``pf.c``): running averages of the mean particle weight
    ``w_slow``, ``w_fast``; each resampled particle is a uniform free-space pose with
    probability ``max(0, 1 − w_fast/w_slow)``. 0 and 0 (nav2's defaults): never.

References
----------
F. Dellaert, D. Fox, W. Burgard, S. Thrun, "Monte Carlo localization for mobile robots",
ICRA 1999. S. Thrun, W. Burgard, D. Fox, *Probabilistic Robotics* (2005), tables 5.6, 6.3, 8.2.
D. Meyer-Delius et al., ICRA 2011, eq. 7-8.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from lmplace.errors import InputError
from lmplace.interfaces import Localizer, MapModel, SensorModel
from lmplace.localization.amcl import cluster_estimate, kld_resample_count
from lmplace.localization.motion import (
    DEFAULT_ALPHAS,
    MOTION_MODELS,
    nav2_differential_parts,
    ros1_diff_parts,
    sample_motion_model_odometry,
    sample_motion_model_odometry_numpy,
    sample_nav2_differential,
    sample_nav2_omni,
    sample_ros1_diff,
    sample_ros1_omni,
    validate_alphas,
    wrap_angle,
)
from lmplace.localization.resample import RESAMPLERS, reference_resample_indices
from lmplace.types import Scan

_KLD_KEYS = ("min_particles", "max_particles", "pf_err", "pf_z")
#: Beam selection rules (``beam_rule``) and pose estimates (``estimate``).
BEAM_RULES = ("spread", "nav2", "nav2-prob")
ESTIMATES = ("mean", "cluster")


def logsumexp(a: np.ndarray) -> float:
    """``log(sum(exp(a)))`` of a 1-D float64 array, exactly as ``scipy.special.logsumexp``
    (scipy 1.17, the version the filter was written against) computes it for such an array --
    the largest terms are counted apart and the rest summed shifted, ``log1p(s / m) + log(m) +
    max`` -- without its array-API overhead (about 4x faster at 10,000 particles; tested equal
    to scipy's, bit for bit, with ties, ``-inf``, ``inf`` and NaN in
    ``tests/localization/test_compiled_step.py``).

    References
    ----------
    P. Blanchard, D. J. Higham, N. J. Higham, "Accurately computing the log-sum-exp and softmax
    functions", IMA J. Numer. Anal. 41(4), 2021.
    """
    a_max = a.max()
    at_max = a == a_max
    m = float(np.count_nonzero(at_max))
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        shifted = a - a_max
        shifted[at_max] = -np.inf
        s = np.sum(np.exp(shifted))
        if s != 0:
            s = s / m
        out = np.log1p(s) + np.log(m) + a_max
        if not np.isfinite(out):  # scipy's fallback: the direct sum
            out = np.log(np.sum(np.exp(a)))
    return float(out)


def sample_free_poses(map: MapModel, n: int, rng: np.random.Generator, *,
                      max_rounds: int = 1000) -> np.ndarray:
    """``n`` poses uniform over the map's free space (full fidelity) with uniform heading.

    Rejection sampling: uniform points in the map's bounds, kept where ``map.is_free``.

    Raises
    ------
    InputError
        If the map has (almost) no free space.
    """
    xmin, ymin, xmax, ymax = map.bounds
    out = np.empty((0, 2))
    batch = max(1024, 2 * n)
    for _ in range(max_rounds):
        pts = np.column_stack([rng.uniform(xmin, xmax, batch), rng.uniform(ymin, ymax, batch)])
        out = np.concatenate([out, pts[np.asarray(map.is_free(pts), dtype=bool)]])
        if len(out) >= n:
            break
    else:
        raise InputError(f"could not sample {n} free positions: the map has (almost) no free "
                         "space")
    theta = rng.uniform(-np.pi, np.pi, n)
    return np.column_stack([out[:n], theta])


def _check_count(n_particles) -> int:
    if isinstance(n_particles, bool) or not float(n_particles).is_integer() or n_particles < 1:
        raise InputError(f"expected an integer >= 1, got {n_particles!r}", field="particles")
    return int(n_particles)


class MonteCarloLocalizer(Localizer):
    """Particle filter over continuous poses (registered localizer ``"mcl"``).

    Parameters
    ----------
    map : MapModel
        The environment (full fidelity).
    sensor : SensorModel
        Scores scans through ``sensor.evaluator(map, landmark_ids, working=False, ...)``.
    landmark_ids : sequence of int
        Installed landmark site ids of ``map``.
    alphas : 4 floats
        Odometry noise ``a1..a4`` (:mod:`lmplace.localization.motion`; default
        :data:`~lmplace.localization.motion.DEFAULT_ALPHAS`).
    resampler : str
        A name of :data:`lmplace.localization.resample.RESAMPLERS` (``systematic``, compiled,
        by default; ``filterpy-systematic`` ... are filterpy's loops).
    resample_neff_ratio, resample_interval, kld, beam_step, max_beams, min_range_m, \
max_range_m, temperature, z_hit, z_rand, combination, random_particle_ratio
        Real-data options (module docstring); the defaults are the plain model. Named sets of
        them: :data:`lmplace.localization.presets.PRESETS`.
    """

    name = "mcl"

    def __init__(self, map: MapModel, sensor: SensorModel, landmark_ids: Sequence[int] = (), *,
                 alphas=DEFAULT_ALPHAS, resampler: str = "systematic",
                 resample_neff_ratio: float | None = None, beam_step: int = 1,
                 max_beams: int | None = None, max_range_m: float | None = None,
                 temperature: float = 1.0, z_hit: float = 1.0, z_rand: float = 0.0,
                 combination: str = "product", random_particle_ratio: float = 0.0,
                 min_range_m: float | None = None, resample_interval: int = 1,
                 kld: dict | None = None, motion_model: str = "thrun", alpha5: float = 0.2,
                 beam_rule: str = "spread", estimate: str = "mean",
                 recovery_alpha_slow: float = 0.0, recovery_alpha_fast: float = 0.0):
        self.map = map
        self.sensor = sensor
        self.alphas = validate_alphas(alphas)
        for value, known, name in ((motion_model, MOTION_MODELS, "motion_model"),
                                   (beam_rule, BEAM_RULES, "beam_rule"),
                                   (estimate, ESTIMATES, "estimate")):
            if value not in known:
                raise InputError(f"expected one of {', '.join(known)}, got {value!r}",
                                 field=name)
        self.motion_model, self.beam_rule, self.estimate_kind = motion_model, beam_rule, estimate
        if not (math.isfinite(alpha5) and alpha5 >= 0):
            raise InputError(f"expected a number >= 0, got {alpha5!r}", field="alpha5")
        self.alpha5 = float(alpha5)
        for name, a in (("recovery_alpha_slow", recovery_alpha_slow),
                        ("recovery_alpha_fast", recovery_alpha_fast)):
            if not (0.0 <= a <= 1.0):
                raise InputError(f"expected a number in [0, 1], got {a!r}", field=name)
        self.recovery_alphas = (float(recovery_alpha_slow), float(recovery_alpha_fast))
        #: log of nav2's running averages w_slow, w_fast of the mean weight (None: unset).
        self._log_w_slow: float | None = None
        self._log_w_fast: float | None = None
        if resampler not in RESAMPLERS:
            raise InputError(f"unknown resampler {resampler!r} (known: {', '.join(RESAMPLERS)})",
                             field="resampler")
        self.resampler = resampler
        if resample_neff_ratio is not None and not (0.0 < resample_neff_ratio <= 1.0):
            raise InputError(f"expected a ratio in (0, 1] or None, got {resample_neff_ratio}",
                             field="resample_neff_ratio")
        self.resample_neff_ratio = resample_neff_ratio
        if isinstance(resample_interval, bool) or int(resample_interval) != resample_interval \
                or resample_interval < 1:
            raise InputError(f"expected an integer >= 1, got {resample_interval!r}",
                             field="resample_interval")
        self.resample_interval = int(resample_interval)
        self.kld = self._check_kld(kld)
        self.min_range_m = 0.0 if min_range_m is None else float(min_range_m)
        if not (math.isfinite(self.min_range_m) and self.min_range_m >= 0):
            raise InputError(f"expected a number >= 0, got {min_range_m!r}", field="min_range_m")
        if int(beam_step) != beam_step or beam_step < 1:
            raise InputError(f"expected an integer >= 1, got {beam_step!r}", field="beam_step")
        self.beam_step = int(beam_step)
        if max_beams is not None and (int(max_beams) != max_beams or max_beams < 1):
            raise InputError(f"expected an integer >= 1 or None, got {max_beams!r}",
                             field="max_beams")
        self.max_beams = None if max_beams is None else int(max_beams)
        if beam_rule != "spread" and (self.beam_step != 1 or (
                beam_rule == "nav2" and self.max_beams is not None and self.max_beams < 2)):
            raise InputError(f"beam_rule {beam_rule!r} takes max_beams >= 2 (or None: every "
                             "beam) and beam_step 1", field="beam_rule")
        self.max_range_m = float(sensor.max_range_m if max_range_m is None else max_range_m)
        if not self.max_range_m > 0:
            raise InputError(f"expected > 0, got {max_range_m}", field="max_range_m")
        if not (0.0 <= random_particle_ratio < 1.0):
            raise InputError(f"expected a ratio in [0, 1), got {random_particle_ratio}",
                             field="random_particle_ratio")
        self.random_particle_ratio = float(random_particle_ratio)
        self.landmark_ids = self._check_landmarks(landmark_ids)
        #: The sensor's weighting function (mixture, combination and temperature included).
        self.evaluator = sensor.evaluator(map, self.landmark_ids, working=False, z_hit=z_hit,
                                          z_rand=z_rand, max_range_m=self.max_range_m,
                                          temperature=temperature, combination=combination)
        self.temperature = self.evaluator.temperature
        self.z_hit, self.z_rand = self.evaluator.z_hit, self.evaluator.z_rand
        self._particles = np.zeros((0, 3))
        self._log_w = np.zeros(0)
        self._w: np.ndarray | None = None  # exp(self._log_w), computed once per change
        self._rng: np.random.Generator | None = None
        self.n_updates = 0
        self.n_resamples = 0
        self._since_resample = 0
        self.last_beams = 0
        #: N_eff after the last correction, before resampling.
        self.last_n_eff = math.nan

    # -- setup -------------------------------------------------------------------------------
    @staticmethod
    def _check_kld(kld) -> dict | None:
        if kld is None:
            return None
        if not isinstance(kld, dict) or set(kld) != set(_KLD_KEYS):
            raise InputError(f"expected a table with {', '.join(_KLD_KEYS)}, got {kld!r}",
                             field="kld")
        lo, hi = kld["min_particles"], kld["max_particles"]
        if any(isinstance(v, bool) or int(v) != v or v < 1 for v in (lo, hi)) or lo > hi:
            raise InputError(f"expected 1 <= min_particles <= max_particles, got {lo}, {hi}",
                             field="kld")
        if not (0 < float(kld["pf_err"]) <= 1 and math.isfinite(float(kld["pf_z"]))):
            raise InputError("expected 0 < pf_err <= 1 and a finite pf_z", field="kld")
        return {"min_particles": int(lo), "max_particles": int(hi),
                "pf_err": float(kld["pf_err"]), "pf_z": float(kld["pf_z"])}

    def _check_landmarks(self, landmark_ids) -> np.ndarray:
        ids = np.asarray(list(landmark_ids), dtype=np.int64).ravel()
        if len(ids):
            known = np.asarray(self.map.candidates().ids, dtype=np.int64)
            bad = ids[~np.isin(ids, known)]
            if len(bad):
                raise InputError(f"landmark id {int(bad[0])} is not a site of the map "
                                 f"({len(bad)} of {len(ids)} unknown)", field="landmark_ids")
        return np.unique(ids)

    # -- initialization ---------------------------------------------------------------------
    def init_global(self, n_particles: int, rng: np.random.Generator) -> None:
        """``n_particles`` poses uniform over free space, uniform heading, equal weights."""
        n = _check_count(n_particles)
        self._rng = rng
        self._set(sample_free_poses(self.map, n, rng))

    def init_tracking(self, pose, std, n_particles: int, rng: np.random.Generator) -> None:
        """``n_particles`` Gaussian poses around ``pose`` ``(3,)`` with std ``(3,)``."""
        n = _check_count(n_particles)
        pose = np.asarray(pose, dtype=np.float64)
        std = np.asarray(std, dtype=np.float64)
        if pose.shape != (3,) or std.shape != (3,) or np.any(std < 0) or not (
                np.all(np.isfinite(pose)) and np.all(np.isfinite(std))):
            raise InputError("expected pose and std of three finite numbers (std >= 0)",
                             field="init_tracking")
        self._rng = rng
        p = pose + std * rng.standard_normal((n, 3))
        p[:, 2] = wrap_angle(p[:, 2])
        self._set(p)

    def init_particles(self, particles: np.ndarray, rng: np.random.Generator,
                       weights: np.ndarray | None = None) -> None:
        """Start from given particles ``(P, 3)`` (and optional weights ``(P,)``)."""
        p = np.array(particles, dtype=np.float64)
        if p.ndim != 2 or p.shape[1] != 3 or len(p) < 1:
            raise InputError("expected particles of shape (P, 3), P >= 1", field="particles")
        self._rng = rng
        self._set(p)
        if weights is not None:
            w = np.asarray(weights, dtype=np.float64)
            with np.errstate(divide="ignore"):
                self._set_log_weights(np.log(w / w.sum()))

    def _set(self, particles: np.ndarray) -> None:
        self._particles = particles
        self._set_log_weights(np.full(len(particles), -math.log(len(particles))))
        self.n_updates = 0
        self.n_resamples = 0
        self._since_resample = 0
        self._log_w_slow = self._log_w_fast = None

    # -- filter ------------------------------------------------------------------------------
    def _require_init(self) -> None:
        if self._rng is None:
            raise RuntimeError("call init_global or init_tracking first")

    # The compiled parts of a step; ReferenceMonteCarloLocalizer swaps in the plain numpy ones.
    _sample_motion = staticmethod(sample_motion_model_odometry)
    _logsumexp = staticmethod(logsumexp)

    def _resample_indices(self, w: np.ndarray) -> np.ndarray:
        return RESAMPLERS[self.resampler](w, self._rng)

    def predict(self, odometry: np.ndarray) -> None:
        """Move every particle by a motion-model sample given ``odometry`` ``(3,)``."""
        self._require_init()
        if self.motion_model == "thrun":
            self._particles = self._sample_motion(self._particles, odometry, self._rng,
                                                  self.alphas)
        elif self.motion_model == "nav2-differential":
            self._particles = sample_nav2_differential(self._particles, odometry, self._rng,
                                                       self.alphas)
        elif self.motion_model == "nav2-omni":
            self._particles = sample_nav2_omni(self._particles, odometry, self._rng,
                                               self.alphas, self.alpha5)
        elif self.motion_model == "ros1-diff":
            self._particles = sample_ros1_diff(self._particles, odometry, self._rng,
                                               self.alphas)
        else:
            self._particles = sample_ros1_omni(self._particles, odometry, self._rng,
                                               self.alphas, self.alpha5)

    def select_beams(self, scan: Scan) -> np.ndarray:
        """Indices of the beams used. ``beam_rule="spread"``: finite, within
        ``[min_range_m, max_range_m]``, every ``beam_step``-th, at most ``max_beams`` evenly
        spaced. ``"nav2"`` / ``"nav2-prob"``: every ``⌊(n−1)/(max_beams−1)⌋``-th /
        ``⌈n/max_beams⌉``-th beam of the ``n`` (at least every one), then those without a
        reading in ``(min_range_m, max_range_m)`` skipped (nav2's ``sensorFunction``s, which
        map readings at or below the minimum to the maximum and ignore those)."""
        r = np.asarray(scan.ranges, dtype=np.float64)
        if self.beam_rule != "spread":
            n, mb = len(r), self.max_beams
            if mb is None:
                step = 1
            elif self.beam_rule == "nav2":
                step = max((n - 1) // (mb - 1), 1)
            else:
                step = max(math.ceil(n / mb), 1)
            idx = np.arange(0, n, step)
            with np.errstate(invalid="ignore"):
                ok = (r[idx] < self.max_range_m) & (r[idx] > self.min_range_m)
            return idx[ok]
        idx = np.arange(0, len(r), self.beam_step)
        idx = idx[np.isfinite(r[idx]) & (r[idx] <= self.max_range_m) & (r[idx] > 0)
                  & (r[idx] >= self.min_range_m)]
        if self.max_beams is not None and len(idx) > self.max_beams:
            pick = np.round(np.linspace(0, len(idx) - 1, self.max_beams)).astype(np.int64)
            idx = idx[np.unique(pick)]
        return idx

    def scan_log_likelihood(self, scan: Scan, poses: np.ndarray | None = None) -> np.ndarray:
        """``log p(z | x, m)`` ``(P,)`` of the selected beams (before the temperature)."""
        poses = self._particles if poses is None else np.asarray(poses, dtype=np.float64)
        idx = self.select_beams(scan)
        self.last_beams = len(idx)
        if len(idx) == 0:
            return np.zeros(len(poses))
        return self.evaluator.log_likelihood(self._selected(scan, idx), poses)

    @staticmethod
    def _selected(scan: Scan, idx: np.ndarray) -> Scan:
        return Scan(np.asarray(scan.ranges, dtype=np.float64)[idx],
                    np.asarray(scan.landmark, dtype=bool)[idx],
                    np.asarray(scan.bearings_rad, dtype=np.float64)[idx],
                    None if scan.hit_ids is None else np.asarray(scan.hit_ids)[idx])

    def correct(self, scan: Scan) -> None:
        """Weight the particles by the scan (log space), then resample per the policy."""
        self._require_init()
        self._weigh(self.scan_log_likelihood(scan))

    def _weigh(self, ll: np.ndarray) -> None:
        """The correction given the scan log-likelihoods ``ll`` ``(P,)`` of the particles."""
        if self.temperature != 1.0:
            ll = ll / self.temperature  # what self.evaluator(...) returns, without a 2nd pass
        log_w = self._log_w + ll
        total = self._logsumexp(log_w)
        if not np.isfinite(total):  # every particle impossible: keep the prior weights
            log_w = self._log_w
            total = self._logsumexp(log_w)
        elif self.recovery_alphas != (0.0, 0.0):
            self._track_mean_weight(total - math.log(len(log_w)))
        self._set_log_weights(log_w - total)
        self.n_updates += 1
        self.last_n_eff = self.n_eff
        self._since_resample += 1
        if self._since_resample < self.resample_interval:
            return
        if self.resample_neff_ratio is None or self.last_n_eff < self.resample_neff_ratio * len(
                self._log_w):
            self.resample()

    def _track_mean_weight(self, log_w_avg: float) -> None:
        """nav2's ``pf_update_sensor``: ``w ← w + alpha·(w_avg − w)`` for ``w_slow`` and
        ``w_fast`` (set to ``w_avg`` when unset), in log space so that the product model's
        tiny likelihoods do not underflow. ``w_avg`` is the mean over the particles of prior
        weight × likelihood (nav2 sums the updated unnormalized weights and divides by N)."""
        out = []
        for log_w, alpha in zip((self._log_w_slow, self._log_w_fast), self.recovery_alphas,
                                strict=True):
            if log_w is None:
                out.append(log_w_avg)
            elif alpha == 0.0:
                out.append(log_w)
            elif alpha == 1.0:
                out.append(log_w_avg)
            else:
                out.append(float(np.logaddexp(math.log1p(-alpha) + log_w,
                                              math.log(alpha) + log_w_avg)))
        self._log_w_slow, self._log_w_fast = out

    @property
    def recovery_probability(self) -> float:
        """``max(0, 1 − w_fast / w_slow)``: the chance that a resampled particle is a uniform
        free-space pose (nav2's ``w_diff``; 0 without recovery)."""
        if self._log_w_slow is None or self._log_w_fast is None:
            return 0.0
        return max(0.0, 1.0 - math.exp(self._log_w_fast - self._log_w_slow))

    def resample(self) -> None:
        """Draw a new equally weighted particle set: the chosen resampler, or KLD sampling."""
        self._require_init()
        w = self.weights
        w = w / w.sum()
        w_diff = self.recovery_probability
        if w_diff > 0.0:
            self._resample_with_recovery(w, w_diff)
            return
        if self.kld is None:
            idx = self._resample_indices(w)
        else:  # AMCL: i.i.d. draws until their count exceeds the KLD bound of their bins
            k = self.kld
            cumulative = np.cumsum(w)
            draws = np.searchsorted(cumulative, self._rng.random(k["max_particles"])
                                    * cumulative[-1], side="right")
            order = np.minimum(draws, len(w) - 1)
            idx = order[:kld_resample_count(self._particles, order, k["pf_err"], k["pf_z"],
                                            k["min_particles"], k["max_particles"])]
        self._finish_resample(np.take(self._particles, idx, axis=0))

    def _resample_with_recovery(self, w: np.ndarray, w_diff: float) -> None:
        """nav2's ``pf_update_resample`` with recovery: each new particle is a uniform
        free-space pose with probability ``w_diff``, else a draw from the weights (the chosen
        resampler, or with ``kld`` i.i.d. draws until their count exceeds the KLD bound of the
        bins of all new particles, random ones included); afterwards ``w_slow`` and ``w_fast``
        are reset, as nav2 does."""
        n_max = len(w) if self.kld is None else self.kld["max_particles"]
        is_random = self._rng.random(n_max) < w_diff
        if self.kld is None:
            new = np.take(self._particles, self._resample_indices(w), axis=0)
        else:
            cumulative = np.cumsum(w)
            draws = np.searchsorted(cumulative, self._rng.random(n_max) * cumulative[-1],
                                    side="right")
            new = np.take(self._particles, np.minimum(draws, len(w) - 1), axis=0)
        n_rand = int(np.count_nonzero(is_random))
        if n_rand:
            new[is_random] = sample_free_poses(self.map, n_rand, self._rng)
        if self.kld is not None:
            k = self.kld
            new = new[:kld_resample_count(new, np.arange(len(new)), k["pf_err"], k["pf_z"],
                                          k["min_particles"], k["max_particles"])]
        self._log_w_slow = self._log_w_fast = None
        self._finish_resample(new)

    def _finish_resample(self, new: np.ndarray) -> None:
        n = len(new)
        n_rand = int(round(self.random_particle_ratio * n))
        if n_rand:
            slots = self._rng.choice(n, n_rand, replace=False)
            new[slots] = sample_free_poses(self.map, n_rand, self._rng)
        self._particles = new
        self._set_log_weights(np.full(n, -math.log(n)))
        self.n_resamples += 1
        self._since_resample = 0

    def step(self, odometry: np.ndarray | None, scan: Scan | None) -> None:
        """Predict with ``odometry`` (if given), then correct with ``scan`` (if given)."""
        self._require_init()
        if odometry is not None and scan is not None and self._fused_step():
            idx = self.select_beams(scan)
            self.last_beams = len(idx)
            if len(idx):
                self._predict_and_correct(odometry, scan, idx)
                return
        if odometry is not None:
            self.predict(odometry)
        if scan is not None:
            self.correct(scan)

    #: Whether :meth:`step` may take the fused compiled path (:mod:`lmplace.localization._step`);
    #: the reference turns it off.
    _fuse = True
    _FUSED_PARTS = {"thrun": None, "nav2-differential": nav2_differential_parts,
                    "ros1-diff": ros1_diff_parts}

    def _fused_step(self) -> bool:
        """The fused step applies: a differential motion model, the likelihood-field sensor on
        rasters, and ``predict``/``correct``/scoring not overridden by a subclass (their
        result is then what the fused step computes, bit for bit)."""
        ok = getattr(self, "_fused_ok", None)
        if ok is None:
            from lmplace.sensing.likelihood_field import LikelihoodFieldEvaluator

            cls, base = type(self), MonteCarloLocalizer
            ok = (self._fuse and self.motion_model in self._FUSED_PARTS
                  and type(self.evaluator) is LikelihoodFieldEvaluator
                  and self.evaluator.method == "tables"
                  and all(getattr(cls, name) is getattr(base, name)
                          for name in ("predict", "correct", "scan_log_likelihood",
                                       "_selected", "select_beams"))
                  and cls._sample_motion is base._sample_motion)
            if ok:
                from lmplace.localization import _step

                self._step_module = _step
                self._buffers = _step.StepBuffers()
                raster = self.evaluator.raster
                yaw = float(raster.yaw_rad)
                c, s = (float(np.cos(yaw)), float(np.sin(yaw))) if yaw != 0.0 else (1.0, 0.0)
                self._frame = (float(raster.origin_x_m), float(raster.origin_y_m), yaw, c, s,
                               yaw != 0.0, float(raster.resolution_m))
            self._fused_ok = ok
        return ok

    def _predict_and_correct(self, odometry: np.ndarray, scan: Scan, idx: np.ndarray) -> None:
        """``predict(odometry)`` then ``correct(scan)`` through one compiled call for the motion
        and the beam sums (:func:`lmplace.localization._step.predict_and_score`), the scan's
        beams ``idx`` already selected; with the compiled correction, the normalization in
        the same call (:func:`~lmplace.localization._step.predict_and_weigh`)."""
        step = self._step_module
        parts_of = self._FUSED_PARTS[self.motion_model]
        poses = np.ascontiguousarray(self._particles, dtype=np.float64)
        if poses.ndim != 2 or poses.shape[1] != 3:
            raise ValueError(f"poses must have shape (P, 3), got {poses.shape}")
        parts = (step.thrun_parts(odometry, self.alphas) if parts_of is None
                 else parts_of(odometry, self.alphas))
        ev = self.evaluator
        beams = step.scan_beams(scan, idx, self._frame[6], ev.table)
        if self._compiled_correction():
            # the step resamples whatever its N_eff: its moved particles and weights may live
            # in the buffers (the resampled particles and uniform weights are fresh arrays)
            reuse = (self.resample_neff_ratio is None
                     and self._since_resample + 1 >= self.resample_interval)
            prior = np.ascontiguousarray(self._log_w, dtype=np.float64)
            new, log_w, w, n_eff, ok = step.predict_and_weigh(
                self._rng, poses, parts, self._frame, beams, ev.table, self._buffers, prior,
                ev.combination == "amcl", float(self.temperature), reuse)
            self._particles = new
            if ok:
                self._finish_compiled(log_w, w, n_eff)
                return
            sums = self._buffers.sums
        else:
            self._particles, sums = step.predict_and_score(self._rng, poses, parts,
                                                           self._frame, beams, ev.table,
                                                           self._buffers)
        from lmplace.sensing._kernels import combine

        self._weigh(combine(sums, ev.combination))

    def _compiled_correction(self) -> bool:
        """The correction and the resampling may be compiled too
        (:func:`lmplace.localization._step.weigh`,
        :func:`~lmplace.localization._step.systematic_take`): the systematic resampler,
        no KLD sampling, no recovery, and the methods involved not overridden."""
        ok = getattr(self, "_compiled_ok", None)
        if ok is None:
            cls, base = type(self), MonteCarloLocalizer
            ok = (self.resampler == "systematic" and self.kld is None
                  and self.recovery_alphas == (0.0, 0.0)
                  and all(getattr(cls, name) is getattr(base, name)
                          for name in ("_weigh", "resample", "_resample_indices", "_logsumexp",
                                       "_finish_resample", "weights", "n_eff")))
            self._compiled_ok = ok
        return ok

    def _finish_compiled(self, log_w: np.ndarray, w: np.ndarray, n_eff: float) -> None:
        """The bookkeeping of :meth:`_weigh` after the compiled normalization, then the
        systematic resampling if due (compiled, the resampler's draw from the filter's
        generator as ``resample._filterpy_draws`` makes it)."""
        w.flags.writeable = False
        self._log_w, self._w = log_w, w
        self.n_updates += 1
        self.last_n_eff = n_eff = float(n_eff)
        self._since_resample += 1
        if self._since_resample < self.resample_interval:
            return
        if self.resample_neff_ratio is None or n_eff < self.resample_neff_ratio * len(log_w):
            self._finish_resample(self._step_module.systematic_take_seeded(
                self._particles, w, int(self._rng.integers(2**32)), self._buffers))

    # -- results -----------------------------------------------------------------------------
    def estimate(self) -> np.ndarray:
        """Weighted mean pose ``(3,)``, heading by circular mean: of all particles
        (``estimate="mean"``) or of the heaviest cluster (``"cluster"``, nav2's)."""
        self._require_init()
        w = self.weights
        if self.estimate_kind == "cluster":
            return cluster_estimate(self._particles, w)
        p = self._particles
        if getattr(self, "_step_module", None) is not None and len(w) == len(p):
            return self._step_module.mean_pose(p, w, self._buffers)  # the same bits, compiled
        th = math.atan2(_weighted_sum(w, np.sin(p[:, 2])), _weighted_sum(w, np.cos(p[:, 2])))
        return np.array([_weighted_sum(w, p[:, 0]), _weighted_sum(w, p[:, 1]), th])

    @property
    def particles(self) -> np.ndarray:
        return self._particles

    @property
    def weights(self) -> np.ndarray:
        """Normalized weights ``exp(log_weights)`` ``(P,)`` (read-only; computed once after
        each change of the weights, as the correction, the resampler, the estimate and the
        trial metrics all read them)."""
        if self._w is None:
            self._w = np.exp(self._log_w)
            self._w.flags.writeable = False
        return self._w

    def _set_log_weights(self, log_w: np.ndarray) -> None:
        self._log_w = log_w
        self._w = None

    def diagnostics(self) -> dict[str, float]:
        """``n_eff`` after the last correction (before resampling), beams used, resamplings and
        the particle count (it changes with ``kld``)."""
        return {"n_eff": self.last_n_eff, "beams": float(self.last_beams),
                "resamples": float(self.n_resamples),
                "n_particles": float(len(self._particles))}

    @property
    def log_weights(self) -> np.ndarray:
        """Normalized log-weights ``(P,)``."""
        return self._log_w

    @property
    def n_eff(self) -> float:
        """Effective sample size ``1 / sum(w²)``."""
        w = self.weights
        return float(1.0 / _weighted_sum(w, w))


class ReferenceMonteCarloLocalizer(MonteCarloLocalizer):
    """:class:`MonteCarloLocalizer` with the plain numpy step: the numpy motion model
    (:func:`~lmplace.localization.motion.sample_motion_model_odometry_numpy`), scipy's
    ``logsumexp``, the resamplers' uniforms from a fresh ``numpy.random.RandomState``
    (:func:`~lmplace.localization.resample.reference_resample_indices`) and the weights
    recomputed at every use. The reference the compiled step is tested against (bit for bit,
    ``tests/localization/test_compiled_step.py``) and the benchmark's "before"; same arguments.
    """

    _sample_motion = staticmethod(sample_motion_model_odometry_numpy)
    _fuse = False

    @staticmethod
    def _logsumexp(a: np.ndarray) -> float:
        from scipy.special import logsumexp as scipy_logsumexp

        return float(scipy_logsumexp(a))

    def _resample_indices(self, w: np.ndarray) -> np.ndarray:
        return reference_resample_indices(self.resampler, w, self._rng)

    @property
    def weights(self) -> np.ndarray:
        return np.exp(self._log_w)


def make_mcl(map: MapModel, sensor: SensorModel, landmark_ids: Sequence[int] = (),
             **options) -> MonteCarloLocalizer:
    """Factory of the ``"mcl"`` localizer plugin: ``(map, sensor, landmark_ids=(), **options)``."""
    return MonteCarloLocalizer(map, sensor, landmark_ids, **options)


def _weighted_sum(w: np.ndarray, x: np.ndarray) -> float:
    """``sum(w * x)`` in numpy's own (pairwise) order, not BLAS ``ddot``: OpenBLAS splits a long
    dot product across its threads, and dask's workers run it with one thread
    (``OPENBLAS_NUM_THREADS=1``), so ``w @ x`` differed by ~1e-13 between executors
    (docs/reliability.md, "Dask")."""
    return float(np.add.reduce(w * x))
