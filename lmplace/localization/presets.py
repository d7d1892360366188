"""Named filter settings shared by ``lmplace localize --preset`` and study specs
(``[localization] preset = ...``).

A preset gives the :class:`~lmplace.localization.mcl.MonteCarloLocalizer` options for each kind
of trial: ``simulated`` (global localization along random paths), and ``global`` / ``tracking``
on recorded logs. Options given explicitly (CLI flags, ``[localization.options]``, a log
environment's ``global_options`` / ``tracking_options``) override the preset's.

``paper``
    What the studies of docs/results.md ran: simulated trials with the tempered likelihood
    (``temperature = 10``, ``z_hit = 0.9``, ``z_rand = 0.1``); on logs 60 beams (tracking) or 30
    beams with ``temperature = 2`` (global), both with the 10 % uniform component.
``plain``
    The plain model: every beam, ``z_hit = 1``, no temperature. Degenerates on global
    localization with many particles (docs/studies.md, "Filter settings").
``amcl``
    nav2_amcl as nav2 ships it. nav2's parts: the likelihood field per beam ``p = z_hit·
    exp(-d²/2σ²) + z_rand / max_range`` with ``z_hit = z_rand = 0.5``, combined as
    ``1 + Σ p³`` (``combination = "amcl"``); nav2's beam rule (every ``⌊(n−1)/59⌋``-th beam,
    then the invalid ones skipped; ``beam_rule = "nav2"``, ``max_beams = 60``); nav2's
    differential motion model with ``alpha1..4 = 0.2`` (``motion_model =
    "nav2-differential"``); the mean of the heaviest particle cluster as the estimate
    (``estimate = "cluster"``); on logs nav2's update trigger (|Δx| or |Δy| on the odometry
    axes, or |Δθ|). lmplace's parts: a fixed particle count (``--particles``; nav2's KLD
    bounds come with ``--amcl-params``), the update thresholds of ``--update-min-m/-deg``,
    no recovery particles (nav2's default ``recovery_alpha_* = 0``). AMCL's ``sigma_hit``
    (0.2 m) and ``laser_likelihood_max_dist`` (2 m) are the sensor's ``sigma_range_m`` /
    ``max_dist_m``.

References
----------
nav2_amcl, ``LikelihoodFieldModel::sensorFunction`` and the defaults of ``nav2_params.yaml``
(``z_hit 0.5``, ``z_rand 0.5``, ``sigma_hit 0.2``, ``max_beams 60``, ``alpha1..4 0.2``).
"""

from __future__ import annotations

from typing import Any

from lmplace.errors import InputError
from lmplace.localization.amcl import nav2_filter_semantics

__all__ = ["DEFAULT_PRESET", "LOG_PRESETS", "PRESETS", "TRIAL_KINDS", "preset_options"]

#: Kinds of trial a preset gives options for.
TRIAL_KINDS = ("simulated", "global", "tracking")

_MIXTURE = dict(z_hit=0.9, z_rand=0.1)
_AMCL = dict(z_hit=0.5, z_rand=0.5, max_beams=60, alphas=(0.2, 0.2, 0.2, 0.2),
             **nav2_filter_semantics("likelihood_field", "nav2_amcl::DifferentialMotionModel"))

#: Options per preset and trial kind.
PRESETS: dict[str, dict[str, dict[str, Any]]] = {
    "paper": {
        "simulated": dict(temperature=10.0, **_MIXTURE),
        "global": dict(max_beams=30, temperature=2.0, **_MIXTURE),
        "tracking": dict(max_beams=60, temperature=1.0, **_MIXTURE),
    },
    "plain": {kind: {} for kind in TRIAL_KINDS},
    "amcl": {kind: dict(_AMCL) for kind in TRIAL_KINDS},
}

#: The preset ``lmplace localize`` and studies use unless told otherwise.
DEFAULT_PRESET = "paper"

#: The ``paper`` preset on logs by mode (the name earlier code imported).
LOG_PRESETS = {mode: PRESETS["paper"][mode] for mode in ("tracking", "global")}


def preset_options(preset: str, kind: str, **given: Any) -> dict[str, Any]:
    """The options of ``preset`` for a trial ``kind``, updated with the ``given`` ones.

    Raises
    ------
    InputError
        For an unknown preset (``field="preset"``) or trial kind.
    """
    if preset not in PRESETS:
        raise InputError(f"unknown preset {preset!r} (known: {', '.join(PRESETS)})",
                         field="preset")
    if kind not in TRIAL_KINDS:
        raise InputError(f"expected one of {', '.join(TRIAL_KINDS)}, got {kind!r}", field="mode")
    return {**PRESETS[preset][kind], **given}
