"""Pose uniqueness (paper section IV, eq. 5) and the engines that compute it.

``build_problem(map, sensor)`` makes the state space, ideal scans and candidate sites;
``make_engine(name, problem, **options)`` (or ``ENGINES[name](problem, **options)``) builds an
engine of the ``engine`` plugin kind, which computes uniqueness (``evaluate``) and runs
incremental sessions for greedy placement (``session``). ``reference`` is eq. 5 done literally;
``fast`` screens pairs and updates incrementally (docs/design.md, section 4).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping
from typing import TYPE_CHECKING, Any

from lmplace._lazy import lazy_exports
from lmplace.errors import InputError, UnknownPluginError

if TYPE_CHECKING:
    from lmplace.uniqueness.fast import FastEngine, FastSession, pruning_bound
    from lmplace.uniqueness.problem import NORMALIZATIONS, UniquenessProblem, build_problem
    from lmplace.uniqueness.reference import ReferenceEngine, ReferenceSession
    from lmplace.uniqueness.result import Session, UniquenessResult, argmax_lowest_id

# Imported on first access: the plugin loader imports this package at every start-up, and the
# engines import numba and scipy.
__getattr__, __dir__ = lazy_exports(__name__, {
    "lmplace.uniqueness.fast": ["FastEngine", "FastSession", "pruning_bound"],
    "lmplace.uniqueness.problem": ["NORMALIZATIONS", "UniquenessProblem", "build_problem"],
    "lmplace.uniqueness.reference": ["ReferenceEngine", "ReferenceSession"],
    "lmplace.uniqueness.result": ["Session", "UniquenessResult", "argmax_lowest_id"],
}, globals())


class EngineTable(Mapping):
    """Engine factories by name, read from the plugin registry on every access (so engines of
    installed plugins appear): ``ENGINES[name](problem, **options)``."""

    def __getitem__(self, name: str) -> Callable[..., Any]:
        from lmplace.registry import get_registry

        try:
            return get_registry().get("engine", name).factory
        except UnknownPluginError:
            raise KeyError(name) from None

    def __iter__(self) -> Iterator[str]:
        from lmplace.registry import get_registry

        return iter(get_registry().names("engine"))

    def __len__(self) -> int:
        from lmplace.registry import get_registry

        return len(get_registry().names("engine"))


#: Engines by name: ``ENGINES[name](problem, **options)`` (the registry's ``engine`` kind).
ENGINES = EngineTable()


def make_engine(name: str, problem: UniquenessProblem, /, *, source=None,
                labels: dict[str, str] | None = None, **options: Any):
    """The engine plugin ``name`` over ``problem``, its options validated first.

    Raises
    ------
    InputError
        One line for an unknown engine (with the known ones), an option the engine does not
        take or a value of the wrong type (:meth:`lmplace.registry.Registry.check_options`).
    """
    from lmplace.registry import get_registry

    registry = get_registry()
    try:
        entry = registry.get("engine", name)
    except UnknownPluginError as exc:
        raise InputError(str(exc), source=source, field="engine") from None
    registry.check_options("engine", name, options, source=source, labels=labels)
    return entry.factory(problem, **options)

__all__ = [
    "ENGINES",
    "EngineTable",
    "NORMALIZATIONS",
    "FastEngine",
    "FastSession",
    "ReferenceEngine",
    "ReferenceSession",
    "Session",
    "UniquenessProblem",
    "UniquenessResult",
    "argmax_lowest_id",
    "build_problem",
    "make_engine",
    "pruning_bound",
]
