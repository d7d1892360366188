"""``lmplace place --objective coverage``: the coverage-first placement of
:mod:`lmplace.placement.coverage` behind the ``place`` command (docs/reflectors.md)."""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

from lmplace.cli._common import given_flags  # noqa: F401 - re-exported (tests, localize)
from lmplace.errors import InputError

#: ``place`` flags that mean nothing to the coverage greedy, with their defaults.
_NOT_FOR_COVERAGE = {"miss_rate": ("--miss-rate", None), "miss_samples": ("--miss-samples", None),
                     "tolerance": ("--tolerance", False), "epsilon": ("--epsilon", None),
                     "extend_to": ("--extend-to", None), "radius": ("--radius", None),
                     "region": ("--region", None), "resume": ("--resume", False),
                     "executor": ("--executor", None), "address": ("--address", None),
                     "workers": ("--workers", None), "amcl_params": ("--amcl-params", None),
                     "occupied_thresh": ("--occupied-thresh", None),
                     "free_thresh": ("--free-thresh", None)}


def place_for_coverage(*, map_paths: list[Path], out: Path, objective: str, placer: str,
                       min_visible: int | None, max_gdop: float | None, count, max_count,
                       sensor: str, fov_deg, beams, max_range, map_kind, resolution, headings,
                       engine: str, existing, mask_forbidden, mask_mountable, allow_clutter,
                       traffic, map_transform, traffic_kernel, mount_height, stripe_hits,
                       detection_range, laser_resolution_deg, stripe_height,
                       incidence_limit_deg=None, min_separation_deg=None, tie_sensor=None,
                       tie_share=None, swap_rounds=None, swap_shortlist=None,
                       swap_pairs=None, **others) -> None:
    """Check the flags, run :func:`lmplace.placement.coverage.run_coverage_job` and print the
    coverage share and the worst places."""
    from lmplace.cli._common import (
        SENSOR_FLAGS,
        check_plugin_options,
        console,
        reflector_options,
    )
    from lmplace.cli._groups import MountFlags
    from lmplace.placement.coverage import run_coverage_job
    from lmplace.validation import (
        check_at_most,
        check_common_options,
        check_number,
        check_whole,
    )

    if objective != "coverage":
        flag = next(f for f, v in (("--min-visible", min_visible), ("--max-gdop", max_gdop),
                                   ("--tie-sensor", tie_sensor), ("--tie-share", tie_share),
                                   ("--swap-rounds", swap_rounds),
                                   ("--swap-shortlist", swap_shortlist),
                                   ("--swap-pairs", swap_pairs))
                    if v is not None)
        raise InputError(f"--min-visible, --max-gdop, --tie-sensor, --tie-share, "
                         f"--swap-rounds, --swap-shortlist and --swap-pairs apply only to "
                         f"--objective coverage (got --objective {objective})", field=flag)
    if placer != "greedy":
        raise InputError(f"--objective coverage places with its own greedy (got --placer "
                         f"{placer})", field="--placer")
    for key, (flag, default) in _NOT_FOR_COVERAGE.items():
        if others.get(key, default) != default:
            raise InputError(f"{flag} does not apply to --objective coverage", field=flag)
    if len(map_paths) != 1:
        raise InputError("--objective coverage places one map at a time", field="MAP")
    check_common_options(headings=headings, beams=beams)
    k = 3 if min_visible is None else check_whole(min_visible, "--min-visible", minimum=1)
    check_number(max_gdop, "--max-gdop", positive=True)
    for option, value in (("--count", count), ("--max-count", max_count)):
        check_whole(value, option, minimum=0)
    check_at_most(count, "--count", max_count, "--max-count")
    tie_options = _tie_and_swap_options(sensor, tie_sensor, tie_share, swap_rounds,
                                        swap_shortlist, swap_pairs)
    # only the sensor flags given on the command line: place's defaults are the laser's
    # (180°, 61 beams, 10 m), not every sensor's
    given = given_flags()
    sensor_options = {key: v for key, flag, v in (("fov_deg", "fov_deg", fov_deg),
                                                  ("n_beams", "beams", beams),
                                                  ("max_range_m", "max_range", max_range))
                      if flag in given or sensor == "likelihood-field"}
    sensor_options.update(reflector_options(sensor, incidence_limit_deg, min_separation_deg))
    check_plugin_options("sensor", sensor, sensor_options, SENSOR_FLAGS)
    result, report = _run_with_progress(
        run_coverage_job, tie_options["swap_rounds"], str(map_paths[0]), out, sensor=sensor,
        sensor_options=sensor_options,
        map_kind=map_kind, resolution_m=resolution, n_theta=headings, min_visible=k,
        max_gdop=max_gdop, traffic=None if traffic is None else str(traffic),
        map_transform=map_transform, traffic_kernel_m=traffic_kernel,
        existing=None if existing is None else str(existing),
        mask_forbidden=None if mask_forbidden is None else str(mask_forbidden),
        mask_mountable=None if mask_mountable is None else str(mask_mountable),
        allow_clutter=allow_clutter, count=count, max_count=max_count, engine=engine,
        **tie_options,
        mounting=asdict(MountFlags(mount_height, stripe_hits, detection_range,
                                   laser_resolution_deg, stripe_height).options()))
    console.print(f"placed {len(result.landmark_ids)} landmarks ({len(result.existing_ids)} "
                  f"kept) for coverage with sensor {sensor}: stop: {result.stop_reason}; "
                  f"coverable {100 * result.coverable_share:.2f} %; ties by "
                  f"{result.info.get('tie_break')}")
    for line in report.lines():
        console.print(line)
    swaps = result.info.get("swaps")
    if swaps is not None:
        console.print(_swaps_line(swaps))
    console.print(f"wrote {out}/landmarks.yaml, landmarks.csv, coverage.csv, coverage.png"
                  + (", swaps.csv" if swaps is not None else ""))


def _swaps_line(swaps) -> str:
    """What a :class:`~lmplace.placement.coverage_swap.SwapResult` did, in one line."""
    pairs = len(swaps.info.get("pair_moves", ()))
    return (f"swaps: {len(swaps.swaps)} in {swaps.rounds} round{'s' * (swaps.rounds != 1)} "
            f"({2 * pairs} of them in {pairs} pair moves; stop: {swaps.stop_reason}); average "
            f"uniqueness {swaps.value_before:.4f} -> {swaps.value_after:.4f}; coverage "
            f"{100 * swaps.share_before:.2f} % -> {100 * swaps.share_after:.2f} %")


#: ``--swap-rounds`` when a reflector (landmark-only) layout gets the laser's uniqueness by
#: default (docs/reflectors.md, "Swaps after coverage").
DEFAULT_SWAP_ROUNDS = 12
#: ``--swap-pairs`` by default: no pair moves. They move past the single swaps' optimum but a
#: round of them costs minutes of CPU on a floor (docs/reflectors.md; ``--swap-pairs 4``,
#: :data:`~lmplace.placement.coverage_swap.PAIR_NEAR`, is the measured setting).
DEFAULT_SWAP_PAIRS = 0


def _tie_and_swap_options(sensor: str, tie_sensor, tie_share, swap_rounds,
                          swap_shortlist, swap_pairs=None) -> dict:
    """The checked ``--tie-*`` and ``--swap-*`` options as keywords of
    :func:`lmplace.placement.coverage.run_coverage_job`.

    Defaults: a landmark-only sensor (the reflector) takes the laser's uniqueness
    (``--tie-sensor likelihood-field``) for ties and, with a tie sensor,
    :data:`DEFAULT_SWAP_ROUNDS` rounds of single swaps; ``--tie-sensor none`` gives
    ties by the lowest site id and no swaps, ``--swap-rounds 0`` no swaps."""
    from lmplace.cli._common import landmark_only
    from lmplace.validation import check_number, check_whole

    share = 0.0 if tie_share is None else check_number(tie_share, "--tie-share", minimum=0.0)
    if share >= 1.0:
        raise InputError(f"expected a share >= 0 and < 1, got {tie_share:g}", field="--tie-share")
    reflector = landmark_only(sensor)
    if tie_sensor is None and reflector:
        tie_sensor = "likelihood-field"
    elif tie_sensor == "none":
        tie_sensor = None
    rounds = DEFAULT_SWAP_ROUNDS if reflector and tie_sensor is not None and \
        not landmark_only(tie_sensor) else 0
    tie_options = {"tie_share": share,
                   "swap_rounds": rounds if swap_rounds is None else
                   check_whole(swap_rounds, "--swap-rounds", minimum=0),
                   "swap_shortlist": None if swap_shortlist is None else
                   check_whole(swap_shortlist, "--swap-shortlist", minimum=1),
                   "swap_pairs": DEFAULT_SWAP_PAIRS if swap_pairs is None else
                   check_whole(swap_pairs, "--swap-pairs", minimum=0)}
    for flag, value in (("--swap-shortlist", swap_shortlist), ("--swap-pairs", swap_pairs)):
        if value is not None and not tie_options["swap_rounds"]:
            raise InputError(f"{flag} sizes the swaps: give --swap-rounds N (N >= 1) too",
                             field=flag)
    if tie_sensor is not None:
        from lmplace.registry import get_registry

        get_registry().get("sensor", tie_sensor)  # an unknown name is one line
        tie_options["tie_sensor"] = tie_sensor
    if tie_options["swap_rounds"] and tie_sensor is None and sensor != "likelihood-field":
        raise InputError(f"swaps raise a likelihood-field sensor's uniqueness: give "
                         f"--tie-sensor likelihood-field with --sensor {sensor}",
                         field="--swap-rounds")
    return tie_options


def _run_with_progress(run, n_rounds: int, *args, **kwargs):
    """``run(*args, **kwargs)`` with a bar over the swap rounds' landmarks when there are
    swaps."""
    if not n_rounds:
        return run(*args, **kwargs)
    from lmplace.cli._common import progress_bar

    with progress_bar("swaps (landmarks tried)") as advance:
        state = {"round": 1, "last": 0}

        def progress(done: int, total: int, n_swaps: int, value: float) -> None:
            if done < state["last"]:
                state["round"] += 1
            state["last"] = done
            advance(done, total, status=f"round {state['round']} of at most {n_rounds}, "
                                        f"{n_swaps} swaps, avg U_n {value:.4f}")

        return run(*args, swap_progress=progress, **kwargs)


