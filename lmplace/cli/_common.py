"""Options and helpers shared by command groups (map loading, plugin choices, progress, quiet).

CLI conventions (docs/design.md, section 7): ``-h`` is ``--help`` and ``-o`` is ``--out`` on
every command; ``--quiet``/``-q`` (on the root or on any command) silences progress and
summaries; progress goes to stderr, as a rich bar on a terminal and otherwise as one plain line
every :data:`PLAIN_INTERVAL_S` seconds (logs, CI).
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any

import typer
from rich.console import Console

from lmplace.cli._help import hide_flag_types
from lmplace.errors import InputError

if TYPE_CHECKING:
    from rich.progress import Progress

#: Summaries (stdout); silent under ``--quiet``.
console = Console(stderr=False)

#: Seconds between plain-text progress lines when stderr is not a terminal.
PLAIN_INTERVAL_S = 5.0

#: Help panels of ``-h`` (typer's ``rich_help_panel``): options grouped by what they are about.
MAP_PANEL = "Map"
SENSOR_PANEL = "Sensor"
PLACEMENT_PANEL = "Placement"
INSTALLER_PANEL = "Installer"
EXECUTION_PANEL = "Execution"
#: ``localize`` only: the particle filter, and the options of a recorded log.
FILTER_PANEL = "Filter"
LOG_PANEL = "Recorded log"

MapArgument = typer.Argument(..., help="Map file (ROS map YAML, or a file of a plugin map kind).")
hide_flag_types()  # lmplace.cli._help: flags without a <bool> type

MapKindOption = typer.Option(None, "--map-kind", help="Map plugin (default: by file type).",
                             rich_help_panel=MAP_PANEL)
ResolutionOption = typer.Option(0.5, "--resolution", help="Working resolution, metres.",
                                rich_help_panel=MAP_PANEL)
HeadingsOption = typer.Option(4, "--headings", help="Headings per cell (n_theta).",
                              rich_help_panel=MAP_PANEL)
FovOption = typer.Option(180.0, "--fov-deg", help="Laser field of view, degrees.",
                         rich_help_panel=SENSOR_PANEL)
BeamsOption = typer.Option(61, "--beams", help="Beams per scan.", rich_help_panel=SENSOR_PANEL)
MaxRangeOption = typer.Option(10.0, "--max-range", help="Laser range limit, metres.",
                              rich_help_panel=SENSOR_PANEL)
SensorOption = typer.Option("likelihood-field", "--sensor",
                            help="Sensor plugin (`lmplace plugins --kind sensor`).",
                            rich_help_panel=SENSOR_PANEL)
EngineOption = typer.Option("fast", "--engine",
                            help="Uniqueness engine plugin: fast, reference (eq. 5 over all "
                                 "pairs; slow), streaming (uniqueness maps only: fast's values "
                                 "without storing the pairs, for fine grids; checkpointed) or "
                                 "an installed one (`lmplace plugins --kind engine`).",
                            rich_help_panel=EXECUTION_PANEL)
NormalizationOption = typer.Option(
    "self", "--normalization", help="self (posterior of the true state) or bound (the "
    "paper's).", rich_help_panel=PLACEMENT_PANEL)
CandidatesOption = typer.Option(
    "visible", "--candidates", help="Candidate sites: visible (hit by an ideal beam; N of the "
    "stop rule) or occupied (every occupied cell, the paper's set).",
    rich_help_panel=PLACEMENT_PANEL)
CellValueOption = typer.Option(
    "mean", "--cell-value", help="What a cell of the figure shows: mean (default) or min of "
    "U_n over its headings.", rich_help_panel=PLACEMENT_PANEL)

IncidenceOption = typer.Option(
    None, "--incidence-limit-deg", help="Reflector sensor: largest angle between the beam and "
    "a mount's normal at which the reflector still returns, degrees in (0, 90] (default: the "
    "sensor's, 60).", rich_help_panel=SENSOR_PANEL)
SeparationOption = typer.Option(
    None, "--min-separation-deg", help="Reflector sensor: two reflectors closer than this in "
    "bearing are not resolved, degrees in [0, 180) (default: the sensor's, 1).",
    rich_help_panel=SENSOR_PANEL)

#: CLI flags of the reflector scanner's own options (docs/reflectors.md).
REFLECTOR_FLAGS = {"incidence_limit_deg": "--incidence-limit-deg",
                   "min_separation_deg": "--min-separation-deg"}
#: CLI flags of sensor options, for messages naming what the user typed.
SENSOR_FLAGS = {"fov_deg": "--fov-deg", "n_beams": "--beams", "max_range_m": "--max-range",
                "range_noise_m": "--range-noise", "false_negative_rate": "--fn-rate",
                "false_positive_rate": "--fp-rate", **REFLECTOR_FLAGS}


def reflector_options(sensor: str, incidence_limit_deg: float | None,
                      min_separation_deg: float | None) -> dict[str, float]:
    """The options of ``--incidence-limit-deg`` / ``--min-separation-deg`` (only those given)
    for the sensor plugin ``sensor``: refused in one line naming the flag when the sensor does
    not take it or the value is out of range."""
    given = {k: v for k, v in (("incidence_limit_deg", incidence_limit_deg),
                               ("min_separation_deg", min_separation_deg)) if v is not None}
    if not given:
        return {}
    check_plugin_options("sensor", sensor, given, SENSOR_FLAGS)
    from lmplace.validation import check_number

    out = {}
    if incidence_limit_deg is not None:
        out["incidence_limit_deg"] = check_number(incidence_limit_deg, "--incidence-limit-deg",
                                                  positive=True, maximum=90.0)
    if min_separation_deg is not None:
        sep = check_number(min_separation_deg, "--min-separation-deg", minimum=0.0)
        if sep >= 180.0:
            raise InputError(f"expected a number >= 0 and < 180 (degrees), got "
                             f"{min_separation_deg:g}", field="--min-separation-deg")
        out["min_separation_deg"] = sep
    return out


def landmark_only(sensor: str) -> bool:
    """Whether the sensor plugin ``sensor`` observes landmarks only (the reflector scanner):
    then the planning commands pass it only the sensor flags typed, as ``localize`` does (the
    flags' defaults are the laser's: 180°, 61 beams, 10 m)."""
    from lmplace.registry import get_registry

    try:
        factory = get_registry().get("sensor", sensor).factory
    except Exception:  # an unknown sensor is refused with its own line later
        return False
    return getattr(factory, "observes", "beams") == "landmarks"

_quiet = {"root": False, "command": False}


def set_quiet(*, root: bool | None = None, command: bool | None = None) -> None:
    """Record ``--quiet`` given on the root (``lmplace -q ...``) or on the command."""
    if root is not None:
        _quiet["root"] = bool(root)
    if command is not None:
        _quiet["command"] = bool(command)
    console.quiet = is_quiet()
    import logging

    # -q also silences the libraries' loggers routed through "lmplace" (dask's: executors.py)
    logging.getLogger("lmplace").setLevel(logging.CRITICAL + 1 if is_quiet() else logging.NOTSET)


def is_quiet() -> bool:
    """Whether ``--quiet`` was given for this invocation."""
    return _quiet["root"] or _quiet["command"]


def say(message: str) -> None:
    """Print a summary line (stdout), unless ``--quiet``; plain text, no rich markup."""
    if not is_quiet():
        typer.echo(message)


OccupiedThreshOption = typer.Option(
    None, "--occupied-thresh", help="Override the map YAML's occupied_thresh (0..1): pixels "
    "darker than this are walls; lower it for a map scanned with grey walls.",
    rich_help_panel=MAP_PANEL)
FreeThreshOption = typer.Option(
    None, "--free-thresh", help="Override the map YAML's free_thresh (0..1, below "
    "--occupied-thresh): pixels lighter than this are free.", rich_help_panel=MAP_PANEL)


def map_options(occupied_thresh: float | None, free_thresh: float | None) -> dict[str, float]:
    """The map plugin options of ``--occupied-thresh`` / ``--free-thresh`` (only those given),
    validated: ``0 <= free < occupied <= 1`` (one-line InputError naming the flag)."""
    from lmplace.maps.ros import check_threshold_overrides

    check_threshold_overrides(occupied_thresh, free_thresh)
    return {k: float(v) for k, v in (("occupied_thresh", occupied_thresh),
                                     ("free_thresh", free_thresh)) if v is not None}


def load_map(path: Path, kind: str | None, resolution_m: float, **options):
    """The map at ``path`` (``options``: e.g. :func:`map_options`)."""
    from lmplace.maps import load_map as _load

    return _load(path, kind=kind, working_resolution_m=resolution_m, **options)


def check_plugin_options(kind: str, name: str, options: dict[str, Any],
                         labels: dict[str, str] | None = None) -> dict[str, Any]:
    """Options given on the command line for the plugin ``name`` of ``kind``, validated:
    an option the plugin does not take is refused in one line naming the flag."""
    from lmplace.registry import get_registry

    registry = get_registry()
    shown = None
    if labels is not None:
        taken = registry.options(kind, name).names
        # list only the flags this plugin takes (not the programmatic options)
        shown = {k: v for k, v in labels.items() if k in options or k in taken}
    return registry.check_options(kind, name, options, labels=shown)


def make_sensor(fov_deg: float, n_beams: int, max_range_m: float, *,
                sensor: str = "likelihood-field", **extra):
    """The sensor plugin ``sensor`` with the CLI's sensor flags (checked against its options)."""
    from lmplace.registry import get_registry

    options = {"fov_deg": fov_deg, "n_beams": n_beams, "max_range_m": max_range_m, **extra}
    check_plugin_options("sensor", sensor, options, SENSOR_FLAGS)
    return get_registry().create("sensor", sensor, **options)


AmclParamsOption = typer.Option(None, "--amcl-params", help="Your AMCL parameters (nav2 params "
                                "YAML or ROS 1 amcl YAML): the sensor model's sigma_hit and "
                                "laser_likelihood_max_dist (docs/localization.md).",
                                rich_help_panel=SENSOR_PANEL)


#: The sensor option of each sensor flag -> the command's parameter name (``given_flags``).
SENSOR_PARAMETERS = {"fov_deg": "fov_deg", "n_beams": "beams", "max_range_m": "max_range",
                     "range_noise_m": "range_noise", "false_negative_rate": "fn_rate",
                     "false_positive_rate": "fp_rate"}


def given_flags() -> set[str]:
    """Parameter names given on the command line of the running command (all the sensor flags
    when called outside a command)."""
    try:  # newer typer bundles its own click
        from typer._click.core import ParameterSource
        from typer._click.globals import get_current_context
    except ImportError:  # pragma: no cover - typer on the click package
        from click import get_current_context
        from click.core import ParameterSource
    ctx = get_current_context(silent=True)
    if ctx is None:
        return set(SENSOR_PARAMETERS.values())
    return {name for name in ctx.params
            if ctx.get_parameter_source(name) not in (ParameterSource.DEFAULT, None)}


def read_amcl(path, *, planning: bool):
    """The ``amcl`` layers of an AMCL parameter file
    (:func:`lmplace.localization.option_order.amcl_layers`), printing what is used: for the
    planning commands (``planning=True``) the sensor model in one line, for ``localize`` the
    whole summary and a warning line with the keys lmplace does not use."""
    from lmplace.localization.amcl import read_amcl_params
    from lmplace.localization.option_order import amcl_layers

    params = read_amcl_params(path)
    if planning:
        # only what this command uses: the sensor model (particle counts, motion noise and
        # the filter's other keys are for `lmplace localize`)
        v = params.values
        say("amcl (sensor model): " + ", ".join(
            f"{k}={v[k]}" for k in ("sigma_hit", "laser_likelihood_max_dist",
                                    "laser_max_range")))
    else:
        say(params.summary())
        if params.unused_line():
            typer.echo(f"warning: {params.unused_line()}", err=True)
    return amcl_layers(params, planning=planning)


def resolve_sensor_options(flags: dict[str, Any], amcl=None):
    """The sensor options of the sensor ``flags`` (``option -> the flag's value``, defaults
    included) and an AMCL file's sensor layer (:func:`read_amcl`), in the one order of
    :mod:`lmplace.localization.option_order`: a flag given > AMCL > the flag's default."""
    from lmplace.localization.option_order import resolve_options

    given = given_flags()
    explicit = {k: v for k, v in flags.items() if SENSOR_PARAMETERS.get(k, k) in given}
    return resolve_options(explicit=explicit, amcl=None if amcl is None else amcl.sensor,
                           default=flags)


def planning_sensor_options(fov_deg: float, n_beams: int, max_range_m: float,
                            amcl_params=None) -> dict:
    """The sensor options of ``place`` and ``uniqueness``: the sensor flags and, with
    ``--amcl-params``, AMCL's sensor model (``sigma_hit`` -> ``sigma_range_m`` and
    ``sigma_landmark_m``, ``laser_likelihood_max_dist`` -> ``max_dist_m``); the planning
    range is ``--max-range`` (AMCL's ``laser_max_range`` is the filter's)."""
    amcl = read_amcl(amcl_params, planning=True) if amcl_params else None
    return resolve_sensor_options({"fov_deg": fov_deg, "n_beams": n_beams,
                                   "max_range_m": max_range_m}, amcl).values


def planning_sensor_flags(sensor: str, fov_deg: float, n_beams: int, max_range_m: float,
                          amcl_params=None, incidence_limit_deg: float | None = None,
                          min_separation_deg: float | None = None) -> dict:
    """The sensor options of ``place`` and ``uniqueness`` for the sensor plugin ``sensor``:
    :func:`planning_sensor_options` and the reflector flags (:func:`reflector_options`); a
    landmark-only sensor gets only the flags typed (the flags' defaults are the laser's) and
    no AMCL file (its keys are the laser likelihood field's)."""
    refl = reflector_options(sensor, incidence_limit_deg, min_separation_deg)
    if not landmark_only(sensor):
        return {**planning_sensor_options(fov_deg, n_beams, max_range_m, amcl_params), **refl}
    if amcl_params is not None:
        raise InputError(f"AMCL parameters are the laser likelihood field's; sensor {sensor} "
                         f"takes its own flags", field="--amcl-params")
    given = given_flags()
    typed = {key: v for key, flag, v in (("fov_deg", "fov_deg", fov_deg),
                                         ("n_beams", "beams", n_beams),
                                         ("max_range_m", "max_range", max_range_m))
             if flag in given}
    return {**typed, **refl}


class ProgressReporter:
    """``advance(done, total=None)`` and ``describe(text)`` for a long step.

    On a terminal: a rich bar with the count, elapsed and remaining time (totals are shown as
    soon as they are known). Otherwise: a plain line on stderr every ``interval_s`` seconds,
    e.g. ``trials: 120/360 (33 %), 41 s elapsed, ~82 s left``, and a last one at the end if
    any was written (a step shorter than ``interval_s`` stays silent). Under ``--quiet``:
    nothing.
    """

    def __init__(self, description: str, total: int | None = None, *,
                 interval_s: float = PLAIN_INTERVAL_S, stream=None, terminal: bool | None = None):
        self.description = description
        self.total = total
        self.done = 0
        self.interval_s = float(interval_s)
        self.stream = stream if stream is not None else sys.stderr
        self.quiet = is_quiet()
        if terminal is None:
            terminal = bool(getattr(self.stream, "isatty", lambda: False)())
        self.terminal = terminal
        self._start = time.monotonic()
        self._last = self._start
        self._bar: Progress | None = None
        self._task = None
        self._last_line = ""
        self.status = ""
        #: ``(time, done)`` when the first units finished: the remaining time is estimated
        #: from the units after them (the first ones include compiling the kernels, once).
        self._first: tuple[float, int] | None = None

    # -- lifecycle --------------------------------------------------------------------------
    def __enter__(self) -> ProgressReporter:
        if not self.quiet and self.terminal:
            # imported by the first bar, not at start-up (``lmplace -h``)
            from rich.progress import (
                BarColumn,
                MofNCompleteColumn,
                Progress,
                TextColumn,
                TimeElapsedColumn,
                TimeRemainingColumn,
            )

            self._bar = Progress(TextColumn("[bold]{task.description}"), BarColumn(),
                                 MofNCompleteColumn(), TimeElapsedColumn(), TextColumn("left"),
                                 TimeRemainingColumn(),
                                 console=Console(file=self.stream, force_terminal=True),
                                 transient=True)
            self._bar.__enter__()
            self._task = self._bar.add_task(self.description, total=self.total)
        return self

    def __exit__(self, *exc) -> None:
        if self._bar is not None:
            self._bar.__exit__(*exc)
        elif not self.quiet and exc[0] is None and self._last_line:
            self._line(force=True)

    # -- updates ----------------------------------------------------------------------------
    def advance(self, done: int, total: int | None = None, status: str | None = None) -> None:
        """Set the count of finished units (and the total, once known); ``status`` is text
        shown after the description (where an open-ended loop is)."""
        self.done = int(done)
        if self._first is None and self.done > 0:
            self._first = (time.monotonic(), self.done)
        if total:
            self.total = int(total)
        if status is not None:
            self.status = status
        if self._bar is not None:
            label = f"{self.description} · {self.status}" if self.status else self.description
            self._bar.update(self._task, completed=self.done, total=self.total,
                             description=label)
        elif not self.quiet:
            self._line()

    def describe(self, description: str) -> None:
        """Change what the bar says (a new phase)."""
        self.description = description
        if self._bar is not None:
            self._bar.update(self._task, description=description)
        elif not self.quiet:
            self._line()

    __call__ = advance

    def text(self) -> str:
        """The plain progress line."""
        elapsed = time.monotonic() - self._start
        parts = [f"{self.description}: {self.done}"]
        if self.total:
            parts[0] += f"/{self.total} ({100 * self.done / self.total:.0f} %)"
        parts.append(f"{elapsed:.0f} s elapsed")
        left = self.seconds_left()
        if left is not None:
            parts.append(f"~{left:.0f} s left")
        if self.status:
            parts.append(self.status)
        return ", ".join(parts)

    def seconds_left(self) -> float | None:
        """Estimated seconds to the total from the rate of the units finished after the first
        ones (which include one-off compilation), or None before two updates."""
        if not self.total or self._first is None or not 0 < self.done < self.total:
            return None
        t1, d1 = self._first
        if self.done <= d1:
            return None
        rate = (time.monotonic() - t1) / (self.done - d1)
        return rate * (self.total - self.done)

    def _line(self, force: bool = False) -> None:
        now = time.monotonic()
        if not force and now - self._last < self.interval_s:
            return
        line = self.text()
        if line == self._last_line:
            return
        self._last, self._last_line = now, line
        print(line, file=self.stream, flush=True)


@contextmanager
def progress_bar(description: str, total: int | None = None) -> Iterator[Callable[..., None]]:
    """A :class:`ProgressReporter` as a context; yields
    ``advance(done, total=None, status=None)``."""
    with ProgressReporter(description, total) as reporter:
        yield reporter


# -- recorded logs (CARMEN files and ROS bags) ------------------------------------------------
ScanTopicOption = typer.Option(None, "--scan-topic", help="ROS bag: sensor_msgs/LaserScan "
                               "topic (default: the only one).", rich_help_panel=LOG_PANEL)
OdomTopicOption = typer.Option(None, "--odom-topic", help="ROS bag: nav_msgs/Odometry topic "
                               "(default: the only one, else /tf odom -> --base-frame).",
                               rich_help_panel=LOG_PANEL)
TruthTopicOption = typer.Option(None, "--truth-topic", help="ROS bag: ground-truth pose topic "
                                "(default: /ground_truth-like topics, else /tf map -> "
                                "--base-frame, else the odometry).", rich_help_panel=LOG_PANEL)
BaseFrameOption = typer.Option("base_link", "--base-frame", help="ROS bag: the robot's frame "
                               "in /tf.", rich_help_panel=LOG_PANEL)


def read_recorded_log(path, *, scan_topic=None, odom_topic=None, truth_topic=None,
                      base_frame: str = "base_link", skip_malformed: bool = False):
    """A CARMEN log or a ROS bag (:func:`lmplace.maps.logs.read_log`) with the bag options."""
    from lmplace.maps.bags import BagTopics
    from lmplace.maps.logs import read_log

    return read_log(path, skip_malformed=skip_malformed,
                    topics=BagTopics(scan_topic=scan_topic, odom_topic=odom_topic,
                                     truth_topic=truth_topic, base_frame=base_frame))

