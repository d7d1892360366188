"""Memory budget: estimate a large allocation before making it, refuse it with the estimate.

Every step that allocates in proportion to the input (decoding a map image, the working grid,
the uniqueness state space and engines, the particle filter, a study's workers) calls
:func:`check_memory` with an estimate *before* the arrays exist, so a too-large request ends in
one :class:`lmplace.errors.ResourceError` line naming the estimate, the limit and how to shrink
the request, instead of numpy's ``_ArrayMemoryError`` or the kernel's out-of-memory killer
(docs/reliability.md).

The limit is, in order: :func:`set_memory_limit_mb` (the ``--memory-limit-mb`` option),
``$LMPLACE_MEMORY_LIMIT_MB``, or half the available RAM.
"""

from __future__ import annotations

import math
import os

from lmplace.errors import InputError, ResourceError

__all__ = ["MEMORY_ENV", "check_memory", "default_memory_limit_bytes", "format_bytes",
           "resolve_memory_limit", "set_memory_limit_mb"]

MEMORY_ENV = "LMPLACE_MEMORY_LIMIT_MB"

_override_bytes: int | None = None

#: How to shrink a uniqueness problem (the default advice of :func:`check_memory`).
UNIQUENESS_SHRINK = ("use a coarser working resolution (--resolution), fewer headings "
                     "(--headings), fewer beams (--beams) or a smaller max range (--max-range)")


def format_bytes(n: float) -> str:
    """``1.2 GB``-style size."""
    try:
        n = float(n)
    except OverflowError:
        n = math.inf
    if not math.isfinite(n):
        return "an unbounded amount"
    for unit, scale in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if n >= scale:
            return f"{n / scale:.1f} {unit}"
    return f"{int(n)} B"


def _megabytes(value, field: str) -> int:
    try:
        mb = float(value)
    except (TypeError, ValueError, OverflowError):
        mb = math.nan
    if not (math.isfinite(mb) and mb > 0):
        raise InputError(f"expected megabytes > 0, got {value!r}", field=field)
    return int(mb * 1e6)


def set_memory_limit_mb(memory_limit_mb: float | None) -> None:
    """Set (or with ``None`` clear) the process-wide limit that every estimate is checked
    against; the CLI's ``--memory-limit-mb`` calls this before loading anything."""
    global _override_bytes
    _override_bytes = None if memory_limit_mb is None else _megabytes(memory_limit_mb,
                                                                      "memory_limit_mb")


def _cgroup_room_bytes() -> int | None:
    """What the memory cgroup (a container's limit) still allows, if it sets a limit."""
    for limit_file, usage_file in (("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory.current"),
                                   ("/sys/fs/cgroup/memory/memory.limit_in_bytes",
                                    "/sys/fs/cgroup/memory/memory.usage_in_bytes")):
        try:
            with open(limit_file) as fh:
                text = fh.read().strip()
            if text == "max" or int(text) >= 2**60:
                continue
            with open(usage_file) as fh:
                used = int(fh.read().strip())
            return max(int(text) - used, 0)
        except (OSError, ValueError):
            continue
    return None


def available_bytes() -> int:
    """Available RAM: ``MemAvailable`` (Linux; at most what a container's memory cgroup still
    allows, since the kernel's out-of-memory killer enforces that), else the free pages, else
    8 GiB."""
    avail = None
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    avail = int(line.split()[1]) * 1024
                    break
    except OSError:
        pass
    if avail is None:
        try:
            avail = os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
        except (ValueError, OSError, AttributeError):
            avail = 8 * 1024**3
    room = _cgroup_room_bytes()
    return avail if room is None else min(avail, room)


def default_memory_limit_bytes() -> int:
    """The limit: :func:`set_memory_limit_mb`, ``$LMPLACE_MEMORY_LIMIT_MB`` or half the
    available RAM."""
    if _override_bytes is not None:
        return _override_bytes
    env = os.environ.get(MEMORY_ENV, "").strip()
    if env:
        return _megabytes(env, MEMORY_ENV)
    return int(available_bytes() // 2)


def resolve_memory_limit(memory_limit_mb: float | None) -> int:
    """Bytes from an explicit ``memory_limit_mb`` (validated) or the default."""
    if memory_limit_mb is None:
        return default_memory_limit_bytes()
    return _megabytes(memory_limit_mb, "memory_limit_mb")


def check_memory(estimate_bytes: float, limit_bytes: int | None, what: str,
                 shrink: str = UNIQUENESS_SHRINK) -> None:
    """Raise :class:`ResourceError` when ``estimate_bytes`` exceeds the limit.

    Parameters
    ----------
    estimate_bytes : float
        What the step would allocate at its peak.
    limit_bytes : int or None
        The budget (``None``: :func:`default_memory_limit_bytes`).
    what : str
        The step, e.g. ``"the state space (1,000 states x 61 beams)"``.
    shrink : str
        How the user makes the request smaller.
    """
    limit = default_memory_limit_bytes() if limit_bytes is None else limit_bytes
    try:
        estimate_bytes = float(estimate_bytes)
    except OverflowError:  # a product of absurd sizes
        estimate_bytes = math.inf
    if not estimate_bytes <= limit:  # also refuses a NaN or infinite estimate
        raise ResourceError(
            f"{what} needs about {format_bytes(estimate_bytes)}, more than the memory limit "
            f"{format_bytes(limit)} (--memory-limit-mb or {MEMORY_ENV} change it); {shrink}")


#: Peak bytes per particle of one filter step (poses, weights, motion samples, resampling
#: indices and the likelihood kernel's per-particle sums; measured on the MCL filter: about
#: 30 float64 arrays of the particle count).
PARTICLE_BYTES = 512


def check_filter_memory(n_particles: int, *, workers: int = 1, limit_bytes: int | None = None,
                        what: str | None = None) -> None:
    """Refuse (ResourceError) particle filters that would not fit: ``workers`` filters of
    ``n_particles`` each."""
    what = what or (f"{workers} filter(s) of {n_particles:,} particles" if workers > 1
                    else f"a filter of {n_particles:,} particles")
    check_memory(float(n_particles) * PARTICLE_BYTES * workers, limit_bytes, what,
                 shrink="use fewer particles" + (" or fewer workers" if workers > 1 else ""))
