"""AMCL's parameters and KLD-adaptive particle count, as ROS / nav2 users already have them.

:func:`read_amcl_params` reads the ``amcl`` node's parameters from a nav2 params file (ROS 2:
``amcl: ros__parameters: {...}``, as nav2_bringup's ``nav2_params.yaml``) or a ROS 1 amcl YAML
(the keys at the top level or under ``amcl:``) and maps them to lmplace's names
(:meth:`AmclParams.sensor_options`, :meth:`AmclParams.filter_options`):

============================== ==================================================
AMCL (nav2 name; ROS 1 name)   lmplace
============================== ==================================================
``laser_model_type``           ``likelihood_field`` → ``combination = "amcl"``
                               (1 + Σ p³) with ``beam_rule = "nav2"``;
                               ``likelihood_field_prob`` → ``"amcl-prob"`` (Σ log p
                               of the unnormalized mixtures) with ``"nav2-prob"``;
                               ``beam`` is refused
``robot_model_type``;          ``motion_model``: ``nav2-differential`` or
``odom_model_type``            ``nav2-omni`` (nav2's motion models; ROS 1's
                               ``diff-corrected`` / ``omni-corrected``);
                               ROS 1's ``diff`` / ``omni``: ``ros1-diff`` /
                               ``ros1-omni`` (its uncorrected models)
``sigma_hit``;                 ``sigma_range_m`` (and ``sigma_landmark_m``)
``laser_sigma_hit``
``z_hit``, ``z_rand``;         mixture weights of each beam
``laser_z_hit``, ``laser_z_rand``
``laser_likelihood_max_dist``  ``max_dist_m``
``laser_max_range``            ``max_range_m`` (``-1``: the scan's own maximum)
``laser_min_range``            ``min_range_m`` (``-1``: none)
``max_beams``;                 ``max_beams``
``laser_max_beams``
``alpha1`` … ``alpha5``;       ``alphas`` (``alpha5``: the omni model's strafe)
``odom_alpha1`` … ``5``
``min_particles``,             ``kld``: KLD-adaptive particle count
``max_particles``, ``pf_err``, (:func:`kld_sample_limit`); runs start with
``pf_z``; ``kld_err``,         ``max_particles``
``kld_z``
``update_min_d``,              a log scan is integrated after this much motion,
``update_min_a``               by nav2's rule (:func:`nav2_update_indices`)
``resample_interval``          resample every n-th update
``recovery_alpha_slow/fast``   random particles (``recovery_alpha_*``)
============================== ==================================================

A file that uses any of ROS 1's own names (``laser_z_hit``, ``odom_alpha1``, ``kld_err``,
...) is read as ROS 1 amcl's: the keys it lacks get ROS 1's defaults (:data:`ROS1_DEFAULTS`:
30 beams, z_hit 0.95, z_rand 0.05, 100–5000 particles, ``kld_err`` 0.01, ``update_min_d`` 0.2 m,
``update_min_a`` π/6, ``resample_interval`` 2, recovery 0.001 / 0.1, ``odom_model_type diff``);
otherwise nav2's. A file mixing ROS 1's and nav2's names for the same node is refused.
ROS 1's update trigger, beam rule, likelihood fields and cluster estimate are nav2's (nav2_amcl
is a port of them).

Besides these numbers, :func:`nav2_filter_semantics` gives the filter nav2's estimate (the
mean of the heaviest particle cluster, :func:`cluster_estimate`). Keys AMCL has that lmplace
does not use (frames, topics, ``beam_skip_*``, ``z_short``/``z_max`` of the beam model, ...)
are listed in :attr:`AmclParams.unused`; the CLI prints them in one warning line.

References
----------
D. Fox, "Adapting the sample size in particle filters through KLD-sampling", IJRR 22(12), 2003.
ROS ``amcl`` / nav2 ``nav2_amcl`` (``pf.c``: ``pf_resample_limit``, ``pf_update_sensor``,
``pf_update_resample``, ``pf_cluster_stats``; ``pf_kdtree.c``: bins of 0.5 m × 0.5 m × 10° and
their clusters; ``likelihood_field_model*.cpp``; ``amcl_node.cpp``: ``shouldUpdateFilter``,
``getMaxWeightHyp``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from lmplace.errors import InputError

__all__ = ["AmclParams", "KLD_BIN_SIZES", "NAV2_OMNI_MODELS", "SPARSE_LOG_FACTOR",
           "cluster_estimate", "kld_sample_limit", "kld_resample_count", "nav2_update_indices",
           "particle_clusters", "read_amcl_params", "sparse_log_message"]

#: AMCL's kd-tree bin sizes for KLD sampling: x, y (metres), heading (radians).
KLD_BIN_SIZES = (0.5, 0.5, math.radians(10.0))

#: nav2's defaults (nav2_amcl ``amcl_node.cpp``) for the keys lmplace uses.
NAV2_DEFAULTS: dict[str, Any] = {
    "laser_model_type": "likelihood_field", "sigma_hit": 0.2, "z_hit": 0.5, "z_rand": 0.5,
    "z_short": 0.05, "z_max": 0.05, "laser_likelihood_max_dist": 2.0,
    "laser_max_range": 100.0, "laser_min_range": -1.0, "max_beams": 60,
    "alpha1": 0.2, "alpha2": 0.2, "alpha3": 0.2, "alpha4": 0.2, "alpha5": 0.2,
    "min_particles": 500, "max_particles": 2000, "pf_err": 0.05, "pf_z": 0.99,
    "update_min_d": 0.25, "update_min_a": 0.2, "resample_interval": 1,
    "robot_model_type": "nav2_amcl::DifferentialMotionModel",
    "recovery_alpha_slow": 0.0, "recovery_alpha_fast": 0.0,
}
#: ROS 1 amcl's defaults (``amcl_node.cpp``'s ``private_nh_.param`` values, which are what
#: runs: the node ignores dynamic_reconfigure's first call, so AMCL.cfg's ``recovery_alpha_*``
#: of 0 do not apply), under nav2's names.
ROS1_DEFAULTS: dict[str, Any] = {
    "laser_model_type": "likelihood_field", "sigma_hit": 0.2, "z_hit": 0.95, "z_rand": 0.05,
    "z_short": 0.1, "z_max": 0.05, "laser_likelihood_max_dist": 2.0,
    "laser_max_range": -1.0, "laser_min_range": -1.0, "max_beams": 30,
    "alpha1": 0.2, "alpha2": 0.2, "alpha3": 0.2, "alpha4": 0.2, "alpha5": 0.2,
    "min_particles": 100, "max_particles": 5000, "pf_err": 0.01, "pf_z": 0.99,
    "update_min_d": 0.2, "update_min_a": math.pi / 6.0, "resample_interval": 2,
    "robot_model_type": "diff",
    "recovery_alpha_slow": 0.001, "recovery_alpha_fast": 0.1,
}
#: ROS 1 amcl's key names that differ from nav2's (ROS 1 name → nav2 name).
ROS1_KEYS: dict[str, str] = {
    "laser_z_hit": "z_hit", "laser_z_rand": "z_rand", "laser_z_short": "z_short",
    "laser_z_max": "z_max", "laser_sigma_hit": "sigma_hit", "laser_max_beams": "max_beams",
    **{f"odom_alpha{i}": f"alpha{i}" for i in range(1, 6)},
    "odom_model_type": "robot_model_type", "kld_err": "pf_err", "kld_z": "pf_z",
}
_NAV2_ONLY = frozenset(ROS1_KEYS.values())
_MODELS = {"likelihood_field": "amcl", "likelihood_field_prob": "amcl-prob"}
#: Motion model names → lmplace's ``motion_model``: nav2's plugin names (and Foxy's
#: ``differential`` / ``omnidirectional``), ROS 1's ``odom_model_type`` values (``diff`` and
#: ``omni`` are ROS 1's uncorrected models, the ``-corrected`` ones nav2's).
_MOTION_MODELS = {
    "nav2_amcl::DifferentialMotionModel": "nav2-differential", "differential":
    "nav2-differential", "diff-corrected": "nav2-differential",
    "nav2_amcl::OmniMotionModel": "nav2-omni", "omnidirectional": "nav2-omni",
    "omni-corrected": "nav2-omni", "diff": "ros1-diff", "omni": "ros1-omni",
}
_DIFF_MODELS = tuple(k for k, v in _MOTION_MODELS.items() if "omni" not in v)
#: Model names of the omni models (nav2's plugin name and ROS 1's ``odom_model_type`` values).
NAV2_OMNI_MODELS = tuple(k for k, v in _MOTION_MODELS.items() if "omni" in v)
#: AMCL keys that lmplace reads but that do not change what it computes.
_KNOWN_IGNORED = {"z_short", "z_max"}


@dataclass(frozen=True)
class AmclParams:
    """AMCL parameters (nav2 names and units), validated.

    ``values`` holds every key lmplace uses (nav2's default where the file has none);
    ``given`` the keys the file set; ``unused`` the file's keys lmplace does not use.
    """

    values: dict[str, Any]
    given: tuple[str, ...] = ()
    unused: tuple[str, ...] = ()
    source: str = ""
    #: ``"nav2"`` (ROS 2 names and defaults) or ``"ros1"`` (ROS 1 amcl's key names were used:
    #: ROS 1's defaults fill the keys the file lacks).
    dialect: str = "nav2"

    @property
    def weighting(self) -> str:
        """The evaluator's ``combination``: ``"amcl"`` (1 + Σ p³, ``likelihood_field``) or
        ``"amcl-prob"`` (Σ log p of the unnormalized mixtures, ``likelihood_field_prob``)."""
        return _MODELS[self.values["laser_model_type"]]

    def sensor_options(self) -> dict[str, Any]:
        """Options of the ``likelihood-field`` sensor."""
        v = self.values
        out = {"sigma_range_m": float(v["sigma_hit"]), "sigma_landmark_m": float(v["sigma_hit"]),
               "max_dist_m": float(v["laser_likelihood_max_dist"])}
        if float(v["laser_max_range"]) > 0:
            out["max_range_m"] = float(v["laser_max_range"])
        return out

    def filter_options(self) -> dict[str, Any]:
        """Options of the ``mcl`` localizer: AMCL's weighting (``combination``), mixture, beams,
        motion noise, resampling and KLD bounds; no temperature (AMCL has none)."""
        v = self.values
        out = {
            "combination": self.weighting, "z_hit": float(v["z_hit"]),
            "z_rand": float(v["z_rand"]), "max_beams": int(v["max_beams"]),
            "temperature": 1.0,
            "alphas": tuple(float(v[f"alpha{i}"]) for i in range(1, 5)),
            "resample_interval": int(v["resample_interval"]),
            "kld": {"min_particles": int(v["min_particles"]),
                    "max_particles": int(v["max_particles"]),
                    "pf_err": float(v["pf_err"]), "pf_z": float(v["pf_z"])},
        }
        if float(v["laser_min_range"]) > 0:
            out["min_range_m"] = float(v["laser_min_range"])
        out.update(nav2_filter_semantics(v["laser_model_type"], v["robot_model_type"]))
        out["alpha5"] = float(v["alpha5"])
        out["recovery_alpha_slow"] = float(v["recovery_alpha_slow"])
        out["recovery_alpha_fast"] = float(v["recovery_alpha_fast"])
        return out

    def update_thresholds(self) -> tuple[float, float]:
        """``(update_min_m, update_min_deg)``: a log scan is integrated after this much motion
        (AMCL's ``update_min_d`` and ``update_min_a``)."""
        return (float(self.values["update_min_d"]),
                math.degrees(float(self.values["update_min_a"])))

    @property
    def max_particles(self) -> int:
        """AMCL starts with this many particles (``pf_init``)."""
        return int(self.values["max_particles"])

    def unused_line(self) -> str | None:
        """One warning line listing the file's keys lmplace does not use (or None)."""
        if not self.unused:
            return None
        return (f"{self.source}: AMCL keys not used by lmplace: {', '.join(self.unused)}")

    def summary(self) -> str:
        """One line: what is used, in AMCL's names."""
        v = self.values
        keys = ["laser_model_type", "sigma_hit", "z_hit", "z_rand", "laser_likelihood_max_dist",
                "laser_max_range", "max_beams", "alpha1", "alpha2", "alpha3", "alpha4",
                "min_particles", "max_particles", "pf_err", "pf_z", "update_min_d",
                "update_min_a", "resample_interval", "robot_model_type", "alpha5",
                "recovery_alpha_slow", "recovery_alpha_fast"]
        head = "amcl (ROS 1 file, in nav2's names): " if self.dialect == "ros1" else "amcl: "
        return head + ", ".join(f"{k}={v[k]}" for k in keys)


def _amcl_section(doc: Any, path: Path) -> dict[str, Any]:
    """The amcl node's parameters: ``amcl: ros__parameters:`` (ROS 2), ``amcl:`` or the top
    level (ROS 1)."""
    if not isinstance(doc, dict):
        raise InputError("expected a YAML mapping of AMCL parameters", source=path)
    node = doc.get("amcl", doc)
    if isinstance(node, dict) and "ros__parameters" in node:
        node = node["ros__parameters"]
    if not isinstance(node, dict):
        raise InputError("expected 'amcl: ros__parameters:' (ROS 2) or amcl keys (ROS 1)",
                         source=path, field="amcl")
    return node


def _number(key: str, value: Any, path: Path, *, integer: bool = False, low: float | None = None,
            high: float | None = None, allow_negative_one: bool = False,
            names: dict[str, str] | None = None) -> float | int:
    key = (names or {}).get(key, key)  # the file's name of the key (ROS 1's or nav2's)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise InputError(f"expected a number, got {_excerpt(value)}", source=path,
                         field=f"amcl.{key}")
    try:
        number = float(value)
    except OverflowError:  # a whole number of hundreds of digits
        number = math.inf
    if allow_negative_one and number == -1:
        return -1 if integer else -1.0
    if not math.isfinite(number):
        raise InputError(f"expected a finite number, got {_excerpt(value)}", source=path,
                         field=f"amcl.{key}")
    if integer and (number != int(number) or abs(number) > MAX_AMCL_WHOLE):
        raise InputError(f"expected a whole number up to {MAX_AMCL_WHOLE}, got "
                         f"{_excerpt(value)}", source=path, field=f"amcl.{key}")
    if (low is not None and number < low) or (high is not None and number > high):
        bounds = f"in [{low}, {high}]" if high is not None else f">= {low}"
        raise InputError(f"expected a number {bounds}, got {_excerpt(value)}", source=path,
                         field=f"amcl.{key}")
    return int(number) if integer else number


#: Size bound of an AMCL parameter file (a whole nav2 stack's params file is some 20 kB).
MAX_AMCL_BYTES = 1_000_000
#: Largest whole number an AMCL count (beams, particles, interval) may have.
MAX_AMCL_WHOLE = 2**31 - 1


def _excerpt(value: Any) -> str:
    """A short repr of a YAML value for a message (never the expanded value of aliases)."""
    import reprlib

    short = reprlib.Repr()
    short.maxlevel, short.maxlist, short.maxdict, short.maxstring, short.maxother = 2, 4, 4, 40, 40
    short.maxlong = 40
    return short.repr(value)


def read_amcl_params(path) -> AmclParams:
    """Read and validate the AMCL parameters of a nav2 (ROS 2) or ROS 1 params YAML.

    Raises
    ------
    InputError
        Unreadable YAML, a value of the wrong type or out of range (naming the key),
        ``laser_model_type: beam`` (lmplace has no beam model), or a non-differential motion
        model.
    """
    from lmplace._io import load_yaml, read_text

    path = Path(path)
    # the project's bounded reader: no devices/FIFOs, a size bound, no tags, no duplicate
    # keys, at most 32 aliases (docs/reliability.md)
    doc = load_yaml(read_text(path, max_bytes=MAX_AMCL_BYTES, what="AMCL parameter file"),
                    source=path)
    section = _amcl_section(doc, path)
    ros2 = isinstance(doc, dict) and isinstance(doc.get("amcl", doc), dict) \
        and "ros__parameters" in doc.get("amcl", doc)
    ros1_keys = [str(k) for k in section if k in ROS1_KEYS]
    nav2_keys = [str(k) for k in section if k in _NAV2_ONLY]
    if ros1_keys and (nav2_keys or ros2):
        other = f"nav2's '{nav2_keys[0]}'" if nav2_keys else "'ros__parameters' (ROS 2)"
        raise InputError(f"mixes ROS 1 amcl's key names ('{ros1_keys[0]}') with {other}; use "
                         "one node's names", source=path, field=f"amcl.{ros1_keys[0]}")
    dialect = "ros1" if ros1_keys else "nav2"
    values = dict(ROS1_DEFAULTS if dialect == "ros1" else NAV2_DEFAULTS)
    # the file's name of each key, for the error messages
    names = {ROS1_KEYS.get(str(k), str(k)): str(k) for k in section}
    given, unused = [], []
    for key, value in section.items():
        name = ROS1_KEYS.get(key, key) if isinstance(key, str) else key
        if name in NAV2_DEFAULTS:
            values[name] = value
            given.append(name)
        else:
            unused.append(str(key))

    def num(key, value, path, **kw):
        return _number(key, value, path, names=names, **kw)

    def field(key):
        return f"amcl.{names.get(key, key)}"

    model = values["laser_model_type"]
    if not isinstance(model, str):
        raise InputError(f"expected a string (likelihood_field or likelihood_field_prob), got "
                         f"{_excerpt(model)}", source=path, field=field("laser_model_type"))
    if not isinstance(values["robot_model_type"], str):
        raise InputError(f"expected a string, got {_excerpt(values['robot_model_type'])}",
                         source=path, field=field("robot_model_type"))
    if model == "beam":
        raise InputError("laser_model_type 'beam' needs a beam (ray-cast) sensor model, which "
                         "is not installed; use likelihood_field or likelihood_field_prob",
                         source=path, field=field("laser_model_type"))
    if model not in _MODELS:
        raise InputError("expected likelihood_field or likelihood_field_prob, got "
                         f"{_excerpt(model)}",
                         source=path, field=field("laser_model_type"))
    if str(values["robot_model_type"]) not in _MOTION_MODELS:
        raise InputError("expected nav2_amcl::DifferentialMotionModel or "
                         "nav2_amcl::OmniMotionModel (nav2) or diff, omni, diff-corrected, "
                         f"omni-corrected (ROS 1), got {_excerpt(values['robot_model_type'])}",
                         source=path, field=field("robot_model_type"))
    for key in ("recovery_alpha_slow", "recovery_alpha_fast"):
        values[key] = num(key, values[key], path, low=0.0, high=1.0)
    for key in ("sigma_hit", "laser_likelihood_max_dist"):
        values[key] = num(key, values[key], path, low=1e-9)
    for key in ("z_hit", "z_rand", "z_short", "z_max"):
        values[key] = num(key, values[key], path, low=0.0, high=1.0)
    if values["z_hit"] + values["z_rand"] <= 0:
        raise InputError("z_hit + z_rand must be > 0", source=path, field=field("z_hit"))
    for key in ("laser_max_range", "laser_min_range"):
        values[key] = num(key, values[key], path, low=0.0, allow_negative_one=True)
    values["max_beams"] = num("max_beams", values["max_beams"], path, integer=True, low=2)
    for i in range(1, 6):
        values[f"alpha{i}"] = num(f"alpha{i}", values[f"alpha{i}"], path, low=0.0)
    values["min_particles"] = num("min_particles", values["min_particles"], path,
                                  integer=True, low=1)
    values["max_particles"] = num("max_particles", values["max_particles"], path,
                                  integer=True, low=1)
    if values["min_particles"] > values["max_particles"]:
        raise InputError(f"min_particles {values['min_particles']} exceeds max_particles "
                         f"{values['max_particles']}", source=path, field=field("min_particles"))
    values["pf_err"] = num("pf_err", values["pf_err"], path, low=1e-9, high=1.0)
    values["pf_z"] = num("pf_z", values["pf_z"], path, low=-10.0, high=10.0)
    values["update_min_d"] = num("update_min_d", values["update_min_d"], path, low=0.0)
    values["update_min_a"] = num("update_min_a", values["update_min_a"], path, low=0.0)
    values["resample_interval"] = num("resample_interval", values["resample_interval"],
                                      path, integer=True, low=1)
    return AmclParams(values, tuple(given), tuple(sorted(unused)), str(path), dialect)


def kld_sample_limit(k_bins, pf_err: float, pf_z: float, min_particles: int,
                     max_particles: int):
    """AMCL's particle limit for ``k_bins`` occupied histogram bins (Fox 2003, eq. 12).

    ``n = ceil((k - 1) / (2 ε) · (1 - 2/(9(k-1)) + sqrt(2/(9(k-1))) · z)³)`` clamped to
    ``[min_particles, max_particles]``; ``k <= 1`` gives ``max_particles`` (as ``pf.c``).
    ``pf_z`` is used as the normal quantile, as AMCL does (nav2's default 0.99 is the
    parameter's value, not a probability converted to a quantile).
    """
    k = np.asarray(k_bins, dtype=np.float64)
    km1 = np.maximum(k - 1.0, 1.0)
    b = 2.0 / (9.0 * km1)
    x = 1.0 - b + np.sqrt(b) * pf_z
    n = np.ceil(km1 / (2.0 * pf_err) * x * x * x)
    n = np.where(k <= 1, max_particles, np.clip(n, min_particles, max_particles))
    return n.astype(np.int64) if n.ndim else int(n)


def kld_resample_count(particles: np.ndarray, order: np.ndarray, pf_err: float, pf_z: float,
                       min_particles: int, max_particles: int,
                       bin_sizes=KLD_BIN_SIZES) -> int:
    """How many of the drawn samples AMCL keeps: the first ``j`` with ``j > limit(k_j)``.

    ``order`` are the indices of up to ``max_particles`` samples drawn i.i.d. from the weights
    (AMCL's ``pf_update_resample``), in draw order; ``k_j`` is the number of distinct bins
    among the first ``j`` drawn poses.
    """
    drawn = np.asarray(particles, dtype=np.float64)[np.asarray(order)[:max_particles]]
    keys = np.floor(drawn / np.asarray(bin_sizes, dtype=np.float64)).astype(np.int64)
    _, first = np.unique(keys, axis=0, return_index=True)
    new_bin = np.zeros(len(keys), dtype=np.int64)
    new_bin[first] = 1
    k = np.cumsum(new_bin)
    j = np.arange(1, len(keys) + 1)
    over = np.flatnonzero(j > kld_sample_limit(k, pf_err, pf_z, min_particles, max_particles))
    return int(j[over[0]]) if len(over) else len(keys)


# -- nav2's filter semantics: motion model, beams, update trigger, estimate --------------------
# Written from nav2_amcl (amcl_node.cpp, pf/pf.c, pf/pf_kdtree.c, sensors/laser/*.cpp): read,
# not copied.

def nav2_filter_semantics(laser_model_type: str = "likelihood_field",
                          robot_model_type: str = "nav2_amcl::DifferentialMotionModel"
                          ) -> dict[str, Any]:
    """The :class:`~lmplace.localization.mcl.MonteCarloLocalizer` options that make it compute
    what nav2_amcl computes (besides the numbers of the params file):

    - ``motion_model``: ``nav2-differential`` (rotation noise of a backward step folded onto
      the forward one, no first rotation below 1 cm) or ``nav2-omni``; ROS 1's ``diff`` and
      ``omni`` give ``ros1-diff`` / ``ros1-omni`` (its uncorrected models), ``diff-corrected``
      and ``omni-corrected`` nav2's;
    - ``beam_rule``: ``nav2`` (every ``⌊(n−1)/(max_beams−1)⌋``-th beam of the scan, then the
      invalid ones skipped; ``likelihood_field``) or ``nav2-prob`` (every ``⌈n/max_beams⌉``-th;
      ``likelihood_field_prob``);
    - ``combination``: ``amcl`` (``1 + Σ p³``) or ``amcl-prob`` (``Σ log p`` of the
      unnormalized mixtures);
    - ``estimate``: ``cluster`` (mean of the heaviest particle cluster, :func:`cluster_estimate`).
    """
    prob = laser_model_type == "likelihood_field_prob"
    return {"motion_model": _MOTION_MODELS.get(str(robot_model_type), "nav2-differential"),
            "beam_rule": "nav2-prob" if prob else "nav2",
            "combination": "amcl-prob" if prob else "amcl", "estimate": "cluster"}


#: A log whose scans are more than this many ``update_min_d`` apart (median over the steps
#: that move) is too sparse for nav2's motion noise: :func:`sparse_log_message`.
SPARSE_LOG_FACTOR = 2.0


def sparse_log_message(odometry: np.ndarray, update_min_m: float, alphas, *,
                       source: str = "log") -> str | None:
    """One warning line when a log's scans lie much further apart than nav2 integrates, else
    None.

    nav2's motion noise grows in proportion to the step (σ_trans ≈ √α3·t, σ_rot ≈ √α2·t), so
    its variance per metre grows with the spacing of the updates: on a log with a scan per
    metre (the corrected Intel log) nav2's own filter code with the stock α 0.2 loses the
    robot, on one with a scan per 0.11 m (Freiburg 079) it tracks (docs/localization.md,
    "nav2's own code on the same logs"). ``odometry`` ``(S, 3)``: the log's increments;
    steps under 5 cm (turns in place) are left out of the median.
    """
    t = np.hypot(np.asarray(odometry, float)[1:, 0], np.asarray(odometry, float)[1:, 1])
    moving = t[t > 0.05]
    if not len(moving) or not update_min_m > 0:
        return None
    step = float(np.median(moving))
    if step <= SPARSE_LOG_FACTOR * update_min_m:
        return None
    a = [float(v) for v in alphas]
    sig_t, sig_r = math.sqrt(a[2]) * step, math.sqrt(a[1]) * step
    return (f"{source}: the robot moves a median {step:.2f} m between scans, "
            f"{step / update_min_m:.1f}x update_min_d ({update_min_m:g} m): nav2's motion noise "
            f"grows with the step (alphas {a[1]:g}/{a[2]:g}: sigma {sig_t:.2f} m and "
            f"{math.degrees(sig_r):.0f} deg per scan), and nav2's own filter loses such logs "
            "with these alphas (docs/localization.md, nav2's own code on the same logs)")


def nav2_update_indices(odometry: np.ndarray, min_d_m: float, min_a_rad: float,
                        start_heading_rad: float = 0.0) -> np.ndarray:
    """Scans nav2's AMCL integrates (``AmclNode::shouldUpdateFilter``): 0, then each scan whose
    odometry pose differs from the one at the last integrated scan by more than ``min_d_m`` in
    x **or** in y (the odometry frame's axes) or by more than ``min_a_rad`` in heading.

    ``odometry`` are the log's increments ``(S, 3)`` (robot frame of the previous scan); they
    are chained into odometry-frame poses from heading ``start_heading_rad`` (the odometry
    frame's heading of the first scan: the trigger depends on the frame's orientation).
    """
    from lmplace.geometry import compose_pose, wrap_angle

    keep = [0]
    pose = np.array([0.0, 0.0, float(start_heading_rad)])
    last = pose
    for k in range(1, len(odometry)):
        pose = compose_pose(pose, np.asarray(odometry[k], dtype=np.float64))
        dth = float(wrap_angle(pose[2] - last[2]))
        if (abs(pose[0] - last[0]) > min_d_m or abs(pose[1] - last[1]) > min_d_m
                or abs(dth) > min_a_rad):
            keep.append(k)
            last = pose
    return np.asarray(keep, dtype=np.int64)


def particle_clusters(particles: np.ndarray, bin_sizes=KLD_BIN_SIZES, *,
                      cyclic_heading: bool = True) -> np.ndarray:
    """Cluster label ``(P,)`` of every particle, as nav2's ``pf_kdtree_cluster``: particles
    share a cluster when their 0.5 m × 0.5 m × 10° bins are connected through occupied bins
    that touch (the 26 neighbours of a bin).

    lmplace wraps headings to ``[-pi, pi)`` where nav2 lets them run on, so a cloud around
    ±pi would be cut in two; ``cyclic_heading`` (when the heading bins divide the circle) makes
    the first and last heading bins neighbours, which is what nav2's unwrapped headings give.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    p = np.asarray(particles, dtype=np.float64).reshape(-1, 3)
    sizes = np.asarray(bin_sizes, dtype=np.float64)
    keys = np.floor(p / sizes).astype(np.int64)
    n_heading = 2.0 * math.pi / sizes[2]
    cyclic = cyclic_heading and abs(n_heading - round(n_heading)) < 1e-9
    if cyclic:
        keys[:, 2] %= int(round(n_heading))
    bins, inverse = np.unique(keys, axis=0, return_inverse=True)
    inverse = np.asarray(inverse).ravel()
    lo = bins.min(axis=0) - 1
    span = bins.max(axis=0) - lo + 2
    if cyclic:
        lo[2], span[2] = 0, int(round(n_heading))

    def code(k):
        return ((k[:, 0] - lo[0]) * span[1] + (k[:, 1] - lo[1])) * span[2] + (k[:, 2] - lo[2])

    codes = code(bins)  # sorted: np.unique sorts the bins lexicographically
    rows, cols = [], []
    for off in np.array(np.meshgrid([-1, 0, 1], [-1, 0, 1], [-1, 0, 1])).reshape(3, -1).T:
        if not off.any():
            continue
        nb = bins + off
        if cyclic:
            nb[:, 2] %= span[2]
        at = np.searchsorted(codes, code(nb))
        hit = at < len(codes)
        hit[hit] = codes[at[hit]] == code(nb)[hit]
        rows.append(np.flatnonzero(hit))
        cols.append(at[hit])
    r, c = np.concatenate(rows), np.concatenate(cols)
    graph = coo_matrix((np.ones(len(r)), (r, c)), shape=(len(bins), len(bins)))
    _, labels = connected_components(graph, directed=False)
    return labels[inverse]


def cluster_estimate(particles: np.ndarray, weights: np.ndarray, bin_sizes=KLD_BIN_SIZES
                     ) -> np.ndarray:
    """nav2's pose estimate ``(3,)``: the weighted mean of the particles of the heaviest
    cluster (:func:`particle_clusters`; ``pf_cluster_stats`` and ``getMaxWeightHyp``), the
    heading by the circular mean."""
    p = np.asarray(particles, dtype=np.float64).reshape(-1, 3)
    w = np.asarray(weights, dtype=np.float64)
    labels = particle_clusters(p, bin_sizes)
    best = int(np.argmax(np.bincount(labels, weights=w)))
    m = labels == best
    wm, pm = w[m], p[m]
    total = wm.sum()
    return np.array([float(wm @ pm[:, 0]) / total, float(wm @ pm[:, 1]) / total,
                     math.atan2(float(wm @ np.sin(pm[:, 2])), float(wm @ np.cos(pm[:, 2])))])
