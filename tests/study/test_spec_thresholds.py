"""A study environment's ``options`` override its ROS map's thresholds, checked at load."""

from __future__ import annotations

import pytest

from lmplace.errors import InputError
from lmplace.study.loading import load_map_cached
from lmplace.study.spec import load_spec


def _with_options(tiny_spec, options: str):
    text = tiny_spec.read_text()
    tiny_spec.write_text(text.replace('name = "rooms"', f'name = "rooms"\noptions = {options}',
                                      1))
    return tiny_spec


def test_thresholds_in_a_spec_reach_the_map(tiny_spec):
    spec = load_spec(_with_options(tiny_spec, "{occupied_thresh = 0.9, free_thresh = 0.1}"))
    env = spec.environments[0]
    assert env.options == {"occupied_thresh": 0.9, "free_thresh": 0.1}
    m = load_map_cached(env.map, env.kind, 0.5, env.options)
    assert m.thresholds == {"occupied_thresh": 0.9, "free_thresh": 0.1}


@pytest.mark.parametrize("options, words", [
    ("{occupied_thresh = 1.5}", "environments[0].options.occupied_thresh: expected a number "
                                "in [0, 1], got 1.5"),
    ("{occupied_thresh = 0.2, free_thresh = 0.3}",
     "expected 0 <= free < occupied <= 1, got environments[0].options.free_thresh 0.3"),
])
def test_bad_thresholds_in_a_spec_are_one_line(tiny_spec, options, words):
    with pytest.raises(InputError) as info:
        load_spec(_with_options(tiny_spec, options))
    message = str(info.value)
    assert words in message and str(tiny_spec) in message and "\n" not in message
