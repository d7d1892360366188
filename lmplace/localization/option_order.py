"""Where each sensor and filter option comes from: one order for every command and study.

An option's value is taken from the first of these that sets it (docs/localization.md, "Your
AMCL parameters"):

1. ``explicit`` — a flag given on the command line, or a key the study spec sets itself
   (``[sensor]``, ``[localization.options]``, ``particles``);
2. ``amcl`` — the user's AMCL parameter file (``--amcl-params``, ``amcl_params = ...``);
3. ``preset`` — the named filter settings (``--preset``, ``preset = ...``);
4. ``default`` — the flag's or the plugin's default.

The same order holds for the laser's range: ``--max-range`` (or ``[sensor] max_range_m``) wins
over AMCL's ``laser_max_range``, which wins over the default. The range ``lmplace place`` and
``lmplace uniqueness`` *plan* with is not AMCL's (that is how far the filter trusts a reading,
100 m in nav2's stock file): their AMCL layer leaves ``max_range_m`` out
(``amcl_layers(..., planning=True)``), so it is ``--max-range``, 10 m by default.

``lmplace place``, ``uniqueness`` and ``localize`` (``lmplace.cli``) and study specs
(:mod:`lmplace.study.spec`) all resolve their options with :func:`resolve_options`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

__all__ = ["SOURCES", "AmclLayers", "ResolvedOptions", "amcl_layers", "resolve_options"]

#: The sources of an option, the one that wins first.
SOURCES = ("explicit", "amcl", "preset", "default")


@dataclass(frozen=True)
class ResolvedOptions:
    """Options with where each one came from.

    Attributes
    ----------
    values : dict
        ``option -> value``.
    sources : dict
        ``option -> source`` (one of :data:`SOURCES`).
    """

    values: dict[str, Any] = field(default_factory=dict)
    sources: dict[str, str] = field(default_factory=dict)

    def from_(self, *sources: str) -> dict[str, Any]:
        """The values whose source is one of ``sources`` (e.g. ``"explicit", "amcl"``: what
        was asked for, without the defaults)."""
        return {k: v for k, v in self.values.items() if self.sources[k] in sources}


def resolve_options(*, explicit: Mapping[str, Any] | None = None,
                    amcl: Mapping[str, Any] | None = None,
                    preset: Mapping[str, Any] | None = None,
                    default: Mapping[str, Any] | None = None) -> ResolvedOptions:
    """Each option from the first layer that sets it: explicit > amcl > preset > default.

    Parameters
    ----------
    explicit, amcl, preset, default : mapping, optional
        ``option -> value`` of each layer; a value of ``None`` means "not set" (a flag not
        given), so a lower layer's value stays.

    Returns
    -------
    ResolvedOptions
        The merged values and the source of each.
    """
    layers = dict(zip(SOURCES, (explicit, amcl, preset, default), strict=True))
    values: dict[str, Any] = {}
    sources: dict[str, str] = {}
    for source in reversed(SOURCES):
        for key, value in (layers[source] or {}).items():
            if value is not None:
                values[key] = value
                sources[key] = source
    return ResolvedOptions(values, sources)


@dataclass(frozen=True)
class AmclLayers:
    """What an AMCL parameter file contributes, by option group (the ``amcl`` layer of each).

    Attributes
    ----------
    sensor : dict
        Options of the ``likelihood-field`` sensor (``sigma_range_m``, ``sigma_landmark_m``,
        ``max_dist_m`` and, unless planning, ``max_range_m``).
    filter : dict
        Options of the ``mcl`` localizer
        (:meth:`~lmplace.localization.amcl.AmclParams.filter_options`).
    run : dict
        ``n_particles`` (AMCL starts with ``max_particles``), ``update_min_m`` and
        ``update_min_deg`` (a log scan is integrated after this much motion).
    """

    sensor: dict[str, Any]
    filter: dict[str, Any]
    run: dict[str, Any]


def amcl_layers(params, *, planning: bool = False) -> AmclLayers:
    """The ``amcl`` layers of an AMCL file read by
    :func:`~lmplace.localization.amcl.read_amcl_params`.

    ``planning=True`` (``place``, ``uniqueness``) leaves AMCL's ``laser_max_range`` out of the
    sensor layer: the planning range is ``--max-range`` (module docstring).
    """
    sensor = params.sensor_options()
    if planning:
        sensor.pop("max_range_m", None)
    update_min_m, update_min_deg = params.update_thresholds()
    return AmclLayers(sensor=sensor, filter=params.filter_options(),
                      run={"n_particles": params.max_particles, "update_min_m": update_min_m,
                           "update_min_deg": update_min_deg})
