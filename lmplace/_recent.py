"""A bounded cache of the values derived for the last few keys (landmark sets).

Maps keep landmark distance fields and engines keep evaluators per landmark set: a placement
session scores one set per candidate and comes back to the sets it just used, so the last few
are worth keeping, and a fixed capacity keeps memory flat over thousands of candidates.
"""

from __future__ import annotations

from collections.abc import Callable, Hashable
from typing import Generic, TypeVar

V = TypeVar("V")


class RecentValues(Generic[V]):
    """The values of the last ``capacity`` keys, the oldest dropped first.

    Parameters
    ----------
    capacity : int
        How many keys to keep (>= 1).
    """

    def __init__(self, capacity: int):
        if int(capacity) != capacity or capacity < 1:
            raise ValueError(f"capacity must be a whole number >= 1, got {capacity!r}")
        self.capacity = int(capacity)
        self._values: dict[Hashable, V] = {}

    def get(self, key: Hashable, make: Callable[[], V]) -> V:
        """The value of ``key``, made with ``make()`` (and kept) when it is not kept."""
        if key in self._values:
            return self._values[key]
        value = make()
        if len(self._values) >= self.capacity:
            self._values.pop(next(iter(self._values)))
        self._values[key] = value
        return value

    def __len__(self) -> int:
        return len(self._values)

    def __contains__(self, key: Hashable) -> bool:
        return key in self._values
