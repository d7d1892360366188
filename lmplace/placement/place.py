"""``place()`` and the runs behind ``lmplace place``: one map into a folder, or several maps.

:func:`place` places landmarks on a loaded map and returns the result. :func:`run_place_job`
does a whole ``lmplace place`` run of one map file into one output folder (layout, trace,
figures), checkpointing the picks (:mod:`lmplace.placement.checkpoint`) so an interrupted run
resumes. :func:`place_maps` runs several such jobs on an executor plugin, one folder per map.
"""

from __future__ import annotations

import csv
import inspect
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from lmplace._io import atomic_write
from lmplace.errors import InputError
from lmplace.interfaces import MapModel, Placer, SensorModel
from lmplace.placement.checkpoint import (
    CHECKPOINT,
    Checkpoint,
    CheckpointWriter,
    changed_outputs,
    check_picks,
    check_resumable,
    map_sha256,
    optional_raster_sha256,
    optional_sha256,
    read_checkpoint,
    write_checkpoint,
)
from lmplace.placement.masks import allowed_sites
from lmplace.placement.problem import PlacementProblem, build_placement_problem
from lmplace.types import Placement

#: Files of a finished single-map run (besides the checkpoint).
OUTPUT_FILES = ("landmarks.yaml", "landmarks.csv", "placement.png", "trace.csv", "trace.png")


@dataclass
class PlacementResult:
    """A placement with the uniqueness before and after it."""

    problem: PlacementProblem
    placement: Placement
    before: Any  # UniquenessResult with the existing landmarks only
    after: Any  # UniquenessResult with the selected landmarks
    seconds: float

    @property
    def selected_ids(self) -> tuple[int, ...]:
        return self.placement.selected_ids


@dataclass(frozen=True)
class PickProgress:
    """Where a greedy placement is, after one pick (passed to ``progress`` callbacks).

    Attributes
    ----------
    picks : int
        Picks made so far.
    site_id : int
        The last pick.
    objective : float
        Objective value after it.
    gain_times_n : float
        Its gain times the number of candidates ``N``: the normalized gradient Algorithm 1's
        stopping rule compares with ``epsilon`` (paper section VI-B).
    epsilon : float or None
        The placer's stop threshold (None when it has none).
    count : int or None
        The number of picks asked for (``count``), if any; otherwise the gradient rule stops.
    mean_u_n : float
        Average normalized uniqueness over the states.
    n_candidates : int
    """

    picks: int
    site_id: int
    objective: float
    gain_times_n: float
    epsilon: float | None
    count: int | None
    mean_u_n: float
    n_candidates: int


#: Objectives the greedy stop rule cannot stop on its own, with why: they need a count.
NEEDS_COUNT = {"worst-one": "its first pick never gains (losing the only landmark leaves "
                            "none), so the stop rule would place nothing"}


def check_stop_rule(objective: str, count: int | None, *,
                    labels: dict[str, str] | None = None, source=None) -> None:
    """Refuse an objective the stop rule cannot end (:data:`NEEDS_COUNT`) without a count.

    Parameters
    ----------
    objective : str
        The objective plugin's name.
    count : int or None
        The number of landmarks to place (None: the stop rule decides).
    labels : dict, optional
        How the caller spells ``objective`` and ``count`` (the CLI: ``--objective``,
        ``--count``; a study spec: ``placement.objective``, ``placement.counts``), for the
        message and the error's field.
    source : str or path, optional
        The file the options come from (the error's ``source``).

    Raises
    ------
    InputError
        One line naming the count's label.
    """
    if objective in NEEDS_COUNT and count is None:
        labels = {"objective": "objective", "count": "count", **(labels or {})}
        raise InputError(f"{labels['objective']} {objective} needs {labels['count']} N: "
                         f"{NEEDS_COUNT[objective]}", field=labels["count"], source=source)


def place(map: MapModel, *, placer: str | Placer = "greedy", objective: str = "avg",
          sensor: SensorModel | None = None, engine: str = "fast", n_theta: int = 4,
          normalization: str = "self", forbidden=None, mountable=None, existing_ids=(),
          weights=None, seed: int | None = 0, placer_options: dict[str, Any] | None = None,
          registry=None, allow_clutter: bool = False, candidates: str = "visible",
          initial_picks: Sequence[tuple[int, float]] = (),
          on_pick: Callable[..., None] | None = None,
          progress: Callable[[PickProgress], None] | None = None,
          objective_options: dict[str, Any] | None = None,
          initial_picks_source: str | None = None,
          mount_options=None) -> PlacementResult:
    """Place landmarks on ``map``.

    Parameters
    ----------
    map : MapModel
    placer : str or Placer
        A registered placer name (built with ``placer_options``) or a placer object.
    objective : str
        A registered objective name (built with ``objective_options``, e.g.
        ``{"miss_rate": 0.1}`` for ``robust-avg``).
    sensor : SensorModel, optional
        Default: ``likelihood-field`` with its defaults.
    engine : {"fast", "reference"}
    forbidden, mountable : OccupancyGrid, optional
        Masks read with :func:`lmplace.placement.masks.read_mask`.
    existing_ids : sequence of int
        Installed landmarks (site ids) to keep and add to.
    weights : ndarray or callable, optional
        Per-state weights ``(M,)`` or ``weights(states)`` (:mod:`lmplace.placement.traffic`).
    allow_clutter : bool
        Keep clutter sites as candidates (:func:`lmplace.placement.mounts.wall_site_mask`).
    seed : int
        Seeds the placer's random choices (baselines).
    placer_options : dict
        Passed to the placer's factory (``epsilon``, ``count``, ``max_count``, ...).
    candidates : {"visible", "occupied"}
        The candidate set (:data:`lmplace.uniqueness.problem.CANDIDATE_SETS`).
    initial_picks : sequence of (site_id, objective_value)
        Picks of an interrupted run with the same inputs, to continue from (placers whose
        ``place`` takes ``initial_picks``, e.g. greedy; see :mod:`lmplace.placement.checkpoint`).
    on_pick : callable, optional
        ``on_pick(pick_index, site_id, objective_value, gain, session)`` after each pick of a
        placer with an ``on_pick`` hook (greedy), e.g. a
        :class:`~lmplace.placement.checkpoint.CheckpointWriter`.
    progress : callable, optional
        ``progress(PickProgress)`` after each pick of such a placer.
    initial_picks_source : str, optional
        The checkpoint ``initial_picks`` came from, named when a pick is not a candidate.
    mount_options : MountOptions, optional
        How stripes are sized: the clutter test wants a straight face of the stripe plus a
        margin (:func:`lmplace.placement.mounts.wall_site_mask`).
    """
    from lmplace.registry import get_registry

    registry = registry or get_registry()
    start_time = time.perf_counter()
    sensor = sensor or registry.create("sensor", "likelihood-field")
    objective_obj = registry.create("objective", objective, **(objective_options or {}))
    placer_obj = placer if isinstance(placer, Placer) else registry.create(
        "placer", placer, **(placer_options or {}))
    resumable = "initial_picks" in inspect.signature(placer_obj.place).parameters
    if initial_picks and not resumable:
        raise InputError(f"placer {placer_obj.name!r} cannot continue from earlier picks",
                         field="initial_picks")
    allowed = None
    if forbidden is not None or mountable is not None:
        allowed = allowed_sites(map, forbidden=forbidden, mountable=mountable)
    problem = build_placement_problem(map, sensor, objective=objective_obj, engine=engine,
                                      n_theta=n_theta, normalization=normalization,
                                      allowed_site_ids=allowed, existing_ids=existing_ids,
                                      weights=weights, allow_clutter=allow_clutter,
                                      candidates=candidates, mount_options=mount_options)
    if initial_picks:  # an edited or foreign checkpoint: refuse rather than a wrong layout
        check_picks(initial_picks, problem.candidates.ids, initial_picks_source)
    hook = _pick_hook(placer_obj, problem.n_candidates, on_pick, progress)
    had_hook = hasattr(placer_obj, "on_pick")
    old_hook = getattr(placer_obj, "on_pick", None)
    if hook is not None and had_hook:
        placer_obj.on_pick = hook
    try:
        rng = np.random.default_rng(seed)
        placement = (placer_obj.place(problem, rng, initial_picks=tuple(initial_picks)) if resumable
                     else placer_obj.place(problem, rng))
    finally:
        if hook is not None and had_hook:
            placer_obj.on_pick = old_hook
    before = problem.engine.evaluate(np.asarray(problem.existing_ids, dtype=np.int64))
    after = problem.engine.evaluate(np.asarray(placement.selected_ids, dtype=np.int64))
    return PlacementResult(problem, placement, before, after, time.perf_counter() - start_time)


def _pick_hook(placer_obj, n_candidates: int, on_pick, progress):
    """One ``on_pick`` calling the raw hook and the progress callback (or None)."""
    if on_pick is None and progress is None:
        return None
    epsilon = getattr(placer_obj, "epsilon", None)
    count = getattr(placer_obj, "count", None)

    def hook(pick_index, site_id, objective_value, gain, session):
        if on_pick is not None:
            on_pick(pick_index, site_id, objective_value, gain, session)
        if progress is not None:
            progress(PickProgress(int(pick_index), int(site_id), float(objective_value),
                                  float(gain) * n_candidates, epsilon, count,
                                  float(np.mean(session.u_n)), n_candidates))

    return hook


# -- one map into one folder ------------------------------------------------------------------
#: Mount options that change the candidate set (the clutter test's straight-face length).
CANDIDATE_MOUNT_KEYS = ("k_hits", "detection_range_m", "angular_resolution_deg",
                        "min_wall_px", "wall_margin_m")


@dataclass(frozen=True)
class PlaceJob:
    """One ``lmplace place`` run: a map file into an output folder (plain values, cheap to
    send to executor workers).

    Attributes
    ----------
    map_path, out : str
        The map file and the output folder.
    placer, objective, engine, normalization : str
        Plugin names and engine options (see :func:`place`).
    placer_options : dict
        The placer factory's keyword arguments.
    sensor_options : dict
        Keyword arguments of the sensor plugin ``sensor``.
    sensor : str
        The sensor plugin (default ``likelihood-field``).
    map_kind : str, optional
        Map plugin; default by file type.
    map_options : dict
        Options of the map plugin (``occupied_thresh`` / ``free_thresh`` overriding a ROS
        map's YAML).
    resolution_m : float
        Working resolution.
    n_theta : int
        Headings per cell.
    mask_forbidden, mask_mountable, existing : str, optional
        Mask and installed-landmark files.
    seed : int
        Seeds the placer's random choices.
    allow_clutter : bool
        Keep clutter sites as candidates (:func:`lmplace.placement.mounts.wall_site_mask`).
    traffic, map_transform : str, optional
        Weight states by robot traffic from a log or raster
        (:func:`lmplace.placement.traffic.traffic_weights`; ``map_transform`` ``"x,y,yaw_deg"``
        from a log's frame to the map's).
    traffic_kernel_m : float
        Std of the traffic kernel around each logged pose, metres.
    candidates : {"visible", "occupied"}
        The candidate set (:data:`lmplace.uniqueness.problem.CANDIDATE_SETS`).
    cell_value : {"mean", "min"}
        What a cell of ``placement.png`` shows: U_n over its headings.
    mounting : dict
        Keyword arguments of :class:`lmplace.placement.mounts.MountOptions` (how the mount
        points written with the layout are sized).
    resume : bool
        Continue from the folder's checkpoint (a finished folder is not redone).
    checkpoint_every_s : float
        Rewrite the checkpoint at most this often (0: after every pick).
    """

    map_path: str
    out: str
    placer: str = "greedy"
    placer_options: dict[str, Any] = field(default_factory=dict)
    objective: str = "avg"
    objective_options: dict[str, Any] = field(default_factory=dict)
    sensor_options: dict[str, Any] = field(default_factory=dict)
    sensor: str = "likelihood-field"
    map_kind: str | None = None
    map_options: dict[str, Any] = field(default_factory=dict)
    resolution_m: float = 0.5
    n_theta: int = 4
    engine: str = "fast"
    normalization: str = "self"
    mask_forbidden: str | None = None
    mask_mountable: str | None = None
    existing: str | None = None
    seed: int = 0
    allow_clutter: bool = False
    traffic: str | None = None
    map_transform: str | None = None
    traffic_kernel_m: float = 0.5
    candidates: str = "visible"
    cell_value: str = "mean"
    mounting: dict[str, Any] = field(default_factory=dict)
    resume: bool = False
    checkpoint_every_s: float = 1.0
    #: Compute each landmark's tolerance along its wall (:mod:`lmplace.placement.tolerance`).
    tolerance: bool = False

    def inputs(self) -> dict[str, Any]:
        """What a checkpoint must match: input file hashes and the options that shape the
        result (not the output folder, ``resume`` or the checkpoint interval)."""
        options = {"placer": self.placer, **{k: self.placer_options[k]
                                             for k in sorted(self.placer_options)},
                   "objective": self.objective,
                   **{f"objective.{k}": self.objective_options[k]
                      for k in sorted(self.objective_options)},
                   "engine": self.engine,
                   "normalization": self.normalization, "map_kind": self.map_kind,
                   **{f"map.{k}": self.map_options[k] for k in sorted(self.map_options)},
                   "resolution_m": self.resolution_m, "n_theta": self.n_theta,
                   "sensor": self.sensor,
                   **{f"sensor.{k}": self.sensor_options[k] for k in sorted(self.sensor_options)},
                   "seed": self.seed, "allow_clutter": self.allow_clutter,
                   "candidates": self.candidates}
        if not self.allow_clutter:
            # the stripe decides which sites hold one (the clutter test)
            options.update({f"mount.{k}": self.mounting[k] for k in sorted(self.mounting)
                            if k in CANDIDATE_MOUNT_KEYS})
        if self.traffic is not None:
            options.update(traffic_transform=self.map_transform,
                           traffic_kernel_m=self.traffic_kernel_m)
        # every file's content, ROS rasters with the image their YAML names (masks, traffic)
        traffic = (None if self.traffic is None else
                   optional_raster_sha256(self.traffic, "--traffic raster")
                   if Path(self.traffic).suffix.lower() in (".yaml", ".yml")
                   else optional_sha256(self.traffic, "--traffic log"))
        return {"map": {"file": Path(self.map_path).name, "sha256": map_sha256(self.map_path)},
                "mask_forbidden": {"sha256": optional_raster_sha256(self.mask_forbidden,
                                                                    "--mask-forbidden")},
                "mask_mountable": {"sha256": optional_raster_sha256(self.mask_mountable,
                                                                    "--mask-mountable")},
                "existing": {"sha256": optional_sha256(self.existing, "--existing")},
                **({"traffic": {"sha256": traffic}} if self.traffic is not None else {}),
                "options": options,
                # what shapes the written files but not the picks: a finished folder with
                # other values is redone from its picks (finished_summary)
                "outputs": {"mounting": {k: self.mounting[k] for k in sorted(self.mounting)},
                            "tolerance": self.tolerance, "cell_value": self.cell_value}}


@dataclass(frozen=True)
class PlaceSummary:
    """What one run placed (the summary line, a row of the several-maps table)."""

    map: str
    out: str
    placer: str
    landmarks: int
    n_candidates: int
    n_existing: int
    avg_u_n_before: float
    avg_u_n_after: float
    min_u_n_before: float
    min_u_n_after: float
    seconds: float
    resumed_picks: int = 0
    #: True when ``--resume`` found the folder finished and did nothing.
    already_done: bool = False
    #: Why nothing was placed and what to try (:func:`nothing_placed_reason`), or "".
    note: str = ""
    #: Visible sites left out as clutter (``lmplace uniqueness`` counts them as candidates).
    n_clutter: int = 0

    @property
    def percent_of_candidates(self) -> float:
        return 100 * self.landmarks / max(self.n_candidates, 1)

    def line(self) -> str:
        """The one-line summary ``lmplace place`` prints."""
        existing = f", {self.n_existing} existing kept" if self.n_existing else ""
        if self.n_clutter:
            existing += f"; {self.n_clutter} clutter sites left out"
        return (f"{self.placer}: {self.landmarks} landmarks ({self.percent_of_candidates:.1f} "
                f"% of {self.n_candidates} candidates{existing}), avg U_n "
                f"{self.avg_u_n_before:.4f} -> {self.avg_u_n_after:.4f}, min U_n "
                f"{self.min_u_n_before:.3g} -> {self.min_u_n_after:.3g}, {self.seconds:.1f} s;"
                f" wrote {self.out}/landmarks.yaml"
                + (f"\nnothing placed: {self.note}" if self.note else ""))


def nothing_placed_reason(result: PlacementResult, job: PlaceJob | None = None) -> str:
    """One line: why a placement placed no landmark, and what to try.

    In order: no site any ideal beam sees (walls read as unknown or free), every candidate
    clutter (with the thresholds' problem, if any, in brackets), thresholds that do not fit the
    image's histogram (a ROS map;
    :func:`lmplace.maps.ros.threshold_problem`), or the first pick's gain below the stop rule.
    """
    problem = result.problem
    info = problem.uniqueness.info
    n_clutter = int(info.get("n_clutter", 0))
    n_candidates = int(problem.n_candidates)
    thresholds = None
    map_ = problem.map
    source = getattr(map_, "source", None)
    if getattr(map_, "grid", None) is not None and source and \
            str(source).lower().endswith((".yaml", ".yml")):
        from lmplace.maps.ros import diagnose_thresholds

        try:
            thresholds = diagnose_thresholds(source, **getattr(map_, "thresholds", {}))
        except (InputError, OSError):
            thresholds = None
    if n_candidates + n_clutter == 0:
        reason = ("no wall faces seen (no ideal beam hits an occupied cell); "
                  + (thresholds if thresholds else
                     "check that the walls read as occupied (lmplace maps show), or lower "
                     "--occupied-thresh"))
    elif n_candidates == 0:
        reason = (f"all {n_clutter} candidates are clutter (specks, or no straight wall face "
                  "as long as the stripe plus margin); try --allow-clutter, the real laser's "
                  "--laser-resolution-deg (a shorter stripe) or --occupied-thresh"
                  + (f" ({thresholds})" if thresholds else ""))
    elif thresholds:
        reason = thresholds
    else:
        reason = (f"the first pick's gain does not pass the stop rule ({n_candidates} "
                  "candidates); try --count N for a budget or a smaller --epsilon")
    return reason


def finished_summary(job: PlaceJob) -> PlaceSummary | None:
    """With ``job.resume``: the summary of the job's finished folder, else None.

    A finished folder whose output options (mounts, ``--tolerance``, ``--cell-value``) differ
    is not finished for this job: it is redone from its checkpointed picks, with a warning.

    Raises
    ------
    InputError
        The folder's checkpoint was made from other inputs, or an input is a device or pipe.
    """
    path = Path(job.out) / CHECKPOINT
    if not job.resume or not path.exists():
        return None
    checkpoint = read_checkpoint(path)
    try:
        inputs = job.inputs()
    except InputError:
        return None  # a missing or unreadable input file: running the job reports it
    check_resumable(checkpoint, inputs, path)
    if checkpoint.done and checkpoint.summary is not None \
            and all((Path(job.out) / name).exists() for name in OUTPUT_FILES):
        changed = changed_outputs(checkpoint, inputs)
        if changed:
            import warnings

            from lmplace.errors import LmplaceWarning

            warnings.warn(f"{job.out}: finished earlier with other output options "
                          f"({'; '.join(changed)}); rewriting its layout and figures from the "
                          "checkpointed picks", LmplaceWarning, stacklevel=2)
            return None
        try:
            return replace(PlaceSummary(**checkpoint.summary), already_done=True)
        except TypeError:
            raise InputError("the finished checkpoint's summary is not one lmplace wrote "
                             "(run without --resume to start over)", source=path,
                             field="summary") from None
    return None


def run_place_job(job: PlaceJob,
                  progress: Callable[[PickProgress], None] | None = None) -> PlaceSummary:
    """Run one map's placement into ``job.out``: layout, trace, figures and checkpoint.

    Writes ``landmarks.yaml``/``.csv``, ``trace.csv``, ``placement.png``, ``trace.png`` and
    ``checkpoint.json`` (the picks as they are made; marked done last). With ``job.resume``
    the run continues from the checkpoint, or returns at once if the folder is finished.
    The folder is locked (``OUT/.lock``, as a study folder) for the whole run: a second run
    into it is refused in one line.
    """
    from lmplace._io import FolderLock

    Path(job.out).mkdir(parents=True, exist_ok=True)
    with FolderLock(job.out, kind="placement", command="lmplace place"):
        return _run_place_job_locked(job, progress)


def _run_place_job_locked(job: PlaceJob, progress) -> PlaceSummary:
    from lmplace.maps import load_map
    from lmplace.placement.landmarks import read_landmarks
    from lmplace.placement.masks import read_mask
    from lmplace.placement.mounts import MountOptions
    from lmplace.registry import get_registry

    done = finished_summary(job)
    if done is not None:
        return done
    registry = get_registry()
    out = Path(job.out)
    map_ = load_map(job.map_path, kind=job.map_kind, working_resolution_m=job.resolution_m,
                    **job.map_options)
    sensor = registry.create("sensor", job.sensor, **job.sensor_options)
    forbidden = read_mask(job.mask_forbidden, map_) if job.mask_forbidden else None
    mountable = read_mask(job.mask_mountable, map_) if job.mask_mountable else None
    existing_ids = read_landmarks(job.existing, map_) if job.existing else ()
    placer_obj = registry.create("placer", job.placer, **job.placer_options)
    weights = None
    if job.traffic is not None:
        from lmplace.maps.carmen import MapTransform
        from lmplace.placement.traffic import traffic_weights

        weights = traffic_weights(job.traffic, kernel_m=job.traffic_kernel_m, map_transform=(
            MapTransform.parse(job.map_transform) if job.map_transform else None))
    inputs = job.inputs()  # after the readers checked every file (no hashing of a device)
    path = out / CHECKPOINT
    start: list[tuple[int, float]] = []
    if job.resume:
        old = read_checkpoint(path)
        if old is not None:
            check_resumable(old, inputs, path)
            start = old.picks
    writer = CheckpointWriter(path, Checkpoint(inputs, list(start)), job.checkpoint_every_s)
    writer.flush()
    try:
        result = place(map_, placer=placer_obj, objective=job.objective, sensor=sensor,
                       engine=job.engine, n_theta=job.n_theta, normalization=job.normalization,
                       forbidden=forbidden, mountable=mountable, existing_ids=existing_ids,
                       seed=job.seed, weights=weights, allow_clutter=job.allow_clutter,
                       candidates=job.candidates,
                       initial_picks=start, on_pick=writer, progress=progress,
                       objective_options=job.objective_options,
                       initial_picks_source=str(path),
                       mount_options=MountOptions(**job.mounting))
    finally:
        writer.flush()  # also on Ctrl-C: keep every pick made
    write_outputs(result, out, map_path=job.map_path, resolution_m=job.resolution_m,
                  placer=job.placer, objective=job.objective, traffic=job.traffic,
                  mounting=job.mounting, cell_value=job.cell_value, tolerance=job.tolerance)
    placement = result.placement
    summary = PlaceSummary(
        map=str(job.map_path), out=str(out), placer=job.placer,
        landmarks=len(placement.selected_ids) - len(placement.existing_ids),
        n_candidates=placement.n_candidates, n_existing=len(placement.existing_ids),
        avg_u_n_before=float(result.before.average), avg_u_n_after=float(result.after.average),
        min_u_n_before=float(result.before.minimum), min_u_n_after=float(result.after.minimum),
        seconds=result.seconds, resumed_picks=len(start),
        n_clutter=int(result.problem.uniqueness.info.get("n_clutter", 0)))
    if summary.landmarks == 0 and not job.placer_options.get("count") == 0:
        summary = replace(summary, note=nothing_placed_reason(result, job))
    writer.checkpoint.done = True
    writer.checkpoint.summary = asdict(summary)
    write_checkpoint(path, writer.checkpoint)
    return summary


def write_outputs(result: PlacementResult, out: Path | str, *, map_path, resolution_m: float,
                  placer: str, objective: str, traffic: str | None = None,
                  mounting: dict[str, Any] | None = None, cell_value: str = "mean",
                  tolerance: bool = False) -> None:
    """Write a placement's layout (``landmarks.yaml``/``.csv`` with mount points, and with
    ``tolerance`` each landmark's ``tolerance_m`` along its wall), ``trace.csv``,
    ``placement.png`` and ``trace.png`` into ``out``."""
    from lmplace.placement.figures import placement_figure, trace_figure
    from lmplace.placement.landmarks import layout_records, write_landmarks
    from lmplace.placement.mounts import MountOptions, mount_points

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    placement = result.placement
    kept = placement.landmark_ids[: placement.stop_count]
    ids = (*placement.existing_ids, *kept)
    records = layout_records(kept, result.problem.positions(ids),
                             existing_ids=placement.existing_ids,
                             gains=placement.gains[: placement.stop_count],
                             mounts=mount_points(result.problem.uniqueness, ids,
                                                 MountOptions(**(mounting or {})), strict=False))
    meta_tolerance = {}
    if tolerance:
        from lmplace.placement.tolerance import TOLERANCE_DROP, with_tolerances

        records = with_tolerances(records, result.problem)
        meta_tolerance = {"tolerance_drop": TOLERANCE_DROP}
    write_landmarks(records, out, meta={
        "map": str(map_path), "working_resolution_m": resolution_m, "placer": placer,
        **({"traffic": str(traffic)} if traffic is not None else {}),
        "objective": placement.info.get("objective", objective),
        "objective_before": _objective_of(result, result.before),
        "objective_after": _objective_of(result, result.after), **meta_tolerance})
    write_trace(placement, out / "trace.csv")
    placement_figure(result, out / "placement.png", reduce=cell_value)
    trace_figure(placement, out / "trace.png",
                 objective_label="minimum U_n" if placement.info.get("objective") == "min"
                 else "average U_n")


def _objective_of(result: PlacementResult, uniqueness) -> float:
    """The placement's objective for one :class:`UniquenessResult` (before / after)."""
    from lmplace.interfaces import objective_value

    problem = result.problem
    return float(objective_value(problem.objective, uniqueness.u_n, problem.weights,
                                 engine=problem.engine, landmark_ids=uniqueness.landmark_ids))


def write_trace(placement: Placement, path: Path | str) -> None:
    """``trace.csv``: the objective after 0, 1, 2, ... picks (paper Fig. 2)."""
    n = max(placement.n_candidates, 1)
    with atomic_write(path, "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(["landmarks", "percent_of_candidates", "objective", "gain",
                         "site_id", "kept"])
        for k, value in enumerate(placement.objective_trace):
            site = placement.landmark_ids[k - 1] if k > 0 else ""
            gain = placement.gains[k - 1] if k > 0 else np.nan
            writer.writerow([k, f"{100 * k / n:.4f}", f"{value:.9g}",
                             "" if k == 0 else f"{gain:.9g}", site,
                             int(k <= placement.stop_count)])


# -- several maps -----------------------------------------------------------------------------
def map_folder_names(map_paths: Sequence[Path | str]) -> list[str]:
    """One output subfolder name per map: the file stem reduced to a safe file name
    (:func:`lmplace._io.safe_file_name`: never ``.``/``..``, never outside ``--out``); stems
    shared by several maps get their parent folder's name in front, then ``-2``, ``-3`` ... in
    argument order. Different stems that reduce to the same name, or a name of the folder's
    own outputs (``summary.csv``), are refused (InputError)."""
    from lmplace._io import safe_file_name, unique_file_names

    paths = [Path(p) for p in map_paths]
    stems = [p.stem for p in paths]
    names = [safe_file_name(f"{p.parent.name}-{p.stem}" if stems.count(p.stem) > 1
                            and p.parent.name else p.stem) for p in paths]
    taken: set[str] = set()
    out = []
    for name, stem in zip(names, stems, strict=True):
        unique, k = name, 1
        while unique in taken and stems.count(stem) > 1:
            k += 1
            unique = f"{name}-{k}"
        taken.add(unique)
        out.append(unique)
    unique_file_names(out, [str(p) for p in paths], field="MAP", reserved=("summary.csv",))
    return out


def map_seed(seed: int, map_index: int) -> int:
    """Seed of map ``map_index`` of a several-maps run: from (seed, index) only, so it does not
    depend on the executor or on which maps are already done."""
    return int(np.random.SeedSequence([int(seed), int(map_index)]).generate_state(1)[0])


def map_jobs(map_paths: Sequence[Path | str], out: Path | str, **options) -> list[PlaceJob]:
    """Jobs of a several-maps run: map ``i`` into ``out/<name>``
    (:func:`map_folder_names`) with seed :func:`map_seed` ``(seed, i)``."""
    seed = int(options.pop("seed", 0))
    return [PlaceJob(map_path=str(path), out=str(Path(out) / name),
                     seed=map_seed(seed, i), **options)
            for i, (path, name) in enumerate(zip(map_paths, map_folder_names(map_paths),
                                                 strict=True))]


def place_maps(jobs: Sequence[PlaceJob], executor,
               on_done: Callable[[int, int], None] | None = None) -> list[PlaceSummary]:
    """Run independent :class:`PlaceJob` s on an executor plugin; summaries in job order.

    Finished folders of resumed jobs are not sent to the executor. ``on_done(done, total)``
    after each finished map.
    """
    summaries: list[PlaceSummary | None] = [finished_summary(job) for job in jobs]
    todo = [i for i, s in enumerate(summaries) if s is None]
    done = len(jobs) - len(todo)
    if on_done is not None:
        on_done(done, len(jobs))
    for k, summary in executor.map_unordered(run_place_job, [jobs[i] for i in todo]):
        summaries[todo[k]] = summary
        done += 1
        if on_done is not None:
            on_done(done, len(jobs))
    return [s for s in summaries if s is not None]


SUMMARY_COLUMNS = ("map", "folder", "placer", "landmarks", "percent_of_candidates",
                   "n_candidates", "n_existing", "avg_u_n_before", "avg_u_n_after",
                   "min_u_n_before", "min_u_n_after", "seconds")


def summary_rows(summaries: Sequence[PlaceSummary]) -> list[dict[str, Any]]:
    """One row per map for ``summary.csv`` and the printed table."""
    rows = []
    for s in summaries:
        row = {k: getattr(s, k) for k in SUMMARY_COLUMNS if hasattr(s, k)}
        row["folder"] = Path(s.out).name
        row["percent_of_candidates"] = round(s.percent_of_candidates, 4)
        rows.append({k: row[k] for k in SUMMARY_COLUMNS})
    return rows


def write_summary(summaries: Sequence[PlaceSummary], path: Path | str) -> None:
    """``summary.csv`` of a several-maps run."""
    with atomic_write(path, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=SUMMARY_COLUMNS)
        writer.writeheader()
        for row in summary_rows(summaries):
            writer.writerow({k: (f"{v:.6g}" if isinstance(v, float) and math.isfinite(v)
                                 else v) for k, v in row.items()})
