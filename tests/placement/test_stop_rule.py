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


def test_a_study_spec_with_worst_one_needs_a_list_of_counts():
    from lmplace.study.spec import parse_spec

    doc = {"environments": [{"synthetic": "office"}], "placement": {"objective": "worst-one"}}
    with pytest.raises(InputError) as info:
        parse_spec(doc, source="study.toml")
    message = str(info.value)
    assert message.startswith("study.toml: placement.counts: ") and "\n" not in message
    assert "placement.objective worst-one needs placement.counts N" in message
    assert parse_spec({**doc, "placement": {"objective": "worst-one", "counts": [2]}},
                      source="study.toml").counts == (2,)
