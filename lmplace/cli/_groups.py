"""Option groups declared once: a dataclass whose fields carry their typer options.

A command names a group as one parameter (``grid: MapFlags``) and :func:`with_groups` puts the
group's fields into the signature typer reads, in that parameter's place, each with its option
and help panel; the command receives one frozen instance. So the map, sensor and installer
flags of ``place``, ``uniqueness``, ``explore`` and ``sheet`` are written here once
(docs/design.md, "Conventions", CLI).
"""

from __future__ import annotations

import dataclasses
import functools
import inspect
import typing
from pathlib import Path
from typing import Any

import typer

from lmplace.cli._common import (
    INSTALLER_PANEL,
    AmclParamsOption,
    BeamsOption,
    FovOption,
    FreeThreshOption,
    HeadingsOption,
    IncidenceOption,
    MapKindOption,
    MaxRangeOption,
    OccupiedThreshOption,
    ResolutionOption,
    SensorOption,
    SeparationOption,
)


def flag(option) -> Any:
    """A group field declared by its typer ``option`` (which holds the default)."""
    return dataclasses.field(metadata={"option": option})


@dataclasses.dataclass(frozen=True)
class MapFlags:
    """``--map-kind``, ``--resolution``, ``--headings`` and the threshold overrides."""

    map_kind: str = flag(MapKindOption)
    resolution: float = flag(ResolutionOption)
    headings: int = flag(HeadingsOption)
    occupied_thresh: float = flag(OccupiedThreshOption)
    free_thresh: float = flag(FreeThreshOption)

    def thresholds(self) -> dict[str, float]:
        """The map plugin's threshold options given (validated; :func:`map_options`)."""
        from lmplace.cli._common import map_options

        return map_options(self.occupied_thresh, self.free_thresh)


@dataclasses.dataclass(frozen=True)
class SensorFlags:
    """The sensor plugin, the laser's flags, the reflector's and an AMCL file."""

    sensor: str = flag(SensorOption)
    fov_deg: float = flag(FovOption)
    beams: int = flag(BeamsOption)
    max_range: float = flag(MaxRangeOption)
    incidence_limit_deg: float = flag(IncidenceOption)
    min_separation_deg: float = flag(SeparationOption)
    amcl_params: Path = flag(AmclParamsOption)

    def planning_options(self) -> dict:
        """The sensor plugin's options for planning (:func:`planning_sensor_flags`)."""
        from lmplace.cli._common import planning_sensor_flags

        return planning_sensor_flags(self.sensor, self.fov_deg, self.beams, self.max_range,
                                     self.amcl_params, self.incidence_limit_deg,
                                     self.min_separation_deg)


@dataclasses.dataclass(frozen=True)
class MountFlags:
    """The installer's flags: where on the wall the stripe goes and how tall it is
    (docs/installing.md)."""

    mount_height: float = flag(typer.Option(
        0.3, "--mount-height", help="Height of the laser plane (stripe centre), metres.",
        rich_help_panel=INSTALLER_PANEL))
    stripe_hits: int = flag(typer.Option(
        3, "--stripe-hits", help="Beam hits the stripe must give at the detection range.",
        rich_help_panel=INSTALLER_PANEL))
    detection_range: float = flag(typer.Option(
        None, "--detection-range", help="Range for --stripe-hits, metres (default: max range).",
        rich_help_panel=INSTALLER_PANEL))
    laser_resolution_deg: float = flag(typer.Option(
        None, "--laser-resolution-deg", help="Angle between beams of the real laser, degrees; "
        "sizes the stripe (default 0.5, or a --traffic log's).", rich_help_panel=INSTALLER_PANEL))
    stripe_height: float = flag(typer.Option(
        0.1, "--stripe-height", help="Vertical extent of the stripe, metres.",
        rich_help_panel=INSTALLER_PANEL))

    def options(self, laser_resolution_deg: float | None = None):
        """:class:`~lmplace.placement.mounts.MountOptions` of the flags (the laser's beam
        spacing ``laser_resolution_deg`` when given, e.g. from a log, else the flag's)."""
        from lmplace.placement.mounts import MountOptions

        deg = self.laser_resolution_deg if laser_resolution_deg is None else laser_resolution_deg
        return MountOptions(height_m=self.mount_height, k_hits=self.stripe_hits,
                            detection_range_m=self.detection_range, angular_resolution_deg=deg,
                            stripe_height_m=self.stripe_height)


def _is_group(annotation) -> bool:
    return dataclasses.is_dataclass(annotation) and all(
        "option" in f.metadata for f in dataclasses.fields(annotation))


def with_groups(command):
    """``command`` with each parameter typed by an option group replaced, for typer, by the
    group's fields (same place, their options as defaults); calls ``command`` with one
    instance of the group built from them. A group parameter has no default, so it stands
    after a ``*`` (the commands take keywords only)."""
    hints = typing.get_type_hints(command)
    params, groups = [], {}
    keyword = inspect.Parameter.KEYWORD_ONLY  # typer calls with keywords only
    for p in inspect.signature(command).parameters.values():
        kind = hints.get(p.name, p.annotation)
        if not _is_group(kind):
            params.append(p.replace(annotation=kind, kind=keyword))
            continue
        field_hints = typing.get_type_hints(kind)
        groups[p.name] = kind
        params += [inspect.Parameter(f.name, keyword, default=f.metadata["option"],
                                     annotation=field_hints[f.name])
                   for f in dataclasses.fields(kind)]

    @functools.wraps(command)
    def parsed(**kwargs):
        for name, kind in groups.items():
            kwargs[name] = kind(**{f.name: kwargs.pop(f.name) for f in dataclasses.fields(kind)})
        return command(**kwargs)

    parsed.__signature__ = inspect.Signature(params, return_annotation=None)
    parsed.__annotations__ = {p.name: p.annotation for p in params}
    return parsed
