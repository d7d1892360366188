"""Checks of command-line and option values: one InputError line naming the option.

Typer turns ``--count 10000...`` (400 digits) into a Python int and ``--radius -1`` into a
float without complaint; numpy then overflows or the result is meaningless. Commands call these
checks right after parsing (docs/reliability.md).
"""

from __future__ import annotations

import math

from lmplace.errors import InputError

__all__ = ["MAX_SEED", "MAX_WHOLE", "check_at_most", "check_common_options", "check_number",
           "check_seed", "check_whole", "requires"]

#: Largest seed: numpy's SeedSequence takes any non-negative int, but a seed is stored as int64.
MAX_SEED = 2**63 - 1
#: Largest whole-number option (counts, particles, beams, headings).
MAX_WHOLE = 10**9


def _show(value) -> str:
    text = str(value)
    return text if len(text) <= 40 else f"{text[:20]}...({len(text)} digits)"


def check_whole(value, field: str, *, minimum: int = 1, maximum: int = MAX_WHOLE,
                optional: bool = True) -> int | None:
    """``value`` as an int in ``minimum..maximum`` (``None`` passes when ``optional``)."""
    if value is None and optional:
        return None
    if isinstance(value, bool) or not isinstance(value, int) or not minimum <= value <= maximum:
        raise InputError(f"expected a whole number in {minimum:,}..{maximum:,}, got "
                         f"{_show(value)}", field=field)
    return int(value)


def check_seed(value, field: str = "--seed") -> int:
    """A seed: a whole number in ``0..2**63-1``."""
    return check_whole(value, field, minimum=0, maximum=MAX_SEED, optional=False)


def check_number(value, field: str, *, minimum: float | None = None, positive: bool = False,
                 maximum: float | None = None, optional: bool = True) -> float | None:
    """A finite float, ``> 0`` if ``positive``, ``>= minimum`` / ``<= maximum`` if given."""
    if value is None and optional:
        return None
    try:
        x = float(value)
    except (TypeError, ValueError, OverflowError):
        x = math.nan
    bad = not math.isfinite(x) or (positive and x <= 0) or (minimum is not None and x < minimum) \
        or (maximum is not None and x > maximum)
    if bad:
        want = "a finite number"
        if positive:
            want += " > 0"
        if minimum is not None:
            want += f" >= {minimum:g}"
        if maximum is not None:
            want += f" <= {maximum:g}"
        raise InputError(f"expected {want}, got {_show(value)}", field=field)
    return x


def requires(given: dict[str, object], needed: str, present: bool) -> None:
    """Refuse options in ``given`` (name -> value, ``None`` = not given) that only make sense
    with option ``needed`` when it is absent."""
    if present:
        return
    names = [name for name, value in given.items() if value is not None]
    if names:
        raise InputError(f"only applies with {needed}", field=", ".join(names))


def check_common_options(*, headings=None, beams=None) -> None:
    """Sizes the map and sensor options share that must not be absurd before anything is
    allocated (the libraries check signs, ranges and finiteness of ``--resolution``,
    ``--fov-deg``, ``--max-range`` and the rest, naming their fields)."""
    for option, value, maximum in (("--headings", headings, 100_000),
                                   ("--beams", beams, 1_000_000)):
        if isinstance(value, int) and value > maximum:
            check_whole(value, option, maximum=maximum)


def check_at_most(value, field: str, bound, bound_field: str) -> None:
    """Refuse ``value > bound`` when both are given (``--count 5 --max-count 2``)."""
    if value is not None and bound is not None and value > bound:
        raise InputError(f"{_show(value)} is more than {bound_field} {_show(bound)}",
                         field=field)
