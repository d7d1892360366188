"""The bounded cache of derived values (lmplace._recent)."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from lmplace._recent import RecentValues


def test_values_are_made_once_and_the_oldest_key_goes_first():
    made = []
    cache = RecentValues(2)
    for key in ("a", "b", "a", "c", "a", "b"):
        cache.get(key, lambda k=key: made.append(k) or k.upper())
    # "a" and "b" kept; "c" pushes out "a" (the oldest), then "a" pushes out "b"
    assert made == ["a", "b", "c", "a", "b"]
    assert len(cache) == 2 and "b" in cache and "a" in cache


@given(st.lists(st.integers(0, 6), max_size=40), st.integers(1, 4))
def test_at_most_capacity_keys_and_every_value_is_its_keys(keys, capacity):
    cache = RecentValues(capacity)
    for k in keys:
        assert cache.get(k, lambda k=k: k * 10) == k * 10
        assert len(cache) <= capacity


@pytest.mark.parametrize("capacity", [0, -1, 1.5])
def test_a_capacity_below_one_or_not_whole_is_refused(capacity):
    with pytest.raises(ValueError, match="capacity"):
        RecentValues(capacity)
