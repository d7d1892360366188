"""The greedy stop rule cannot end worst-one (its first pick never gains): the library refuses
it without a count, in one line naming how the caller spells the count."""

from __future__ import annotations

import pytest

from lmplace.errors import InputError
from lmplace.placement.place import NEEDS_COUNT, check_stop_rule


def test_worst_one_needs_a_count():
    assert "worst-one" in NEEDS_COUNT
    with pytest.raises(InputError) as info:
        check_stop_rule("worst-one", None)
    assert "objective worst-one needs count N" in str(info.value)
    with pytest.raises(InputError) as info:
        check_stop_rule("worst-one", None, labels={"objective": "--objective",
                                                   "count": "--count"})
    assert info.value.field == "--count" and "\n" not in str(info.value)
    check_stop_rule("worst-one", 2)
    check_stop_rule("avg", None)
