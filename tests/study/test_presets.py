"""Filter presets: shared by ``lmplace localize --preset`` and the spec's ``[localization] preset``;
explicit options override them; the study's trials get the resolved options."""

from __future__ import annotations

from pathlib import Path

import pytest

from lmplace.errors import InputError
from lmplace.localization.presets import LOG_PRESETS, PRESETS, preset_options
from lmplace.study.runner import expand_trials
from lmplace.study.spec import parse_spec


def test_preset_options_and_overrides():
    assert preset_options("plain", "simulated") == {}
    assert preset_options("paper", "simulated") == dict(temperature=10.0, z_hit=0.9, z_rand=0.1)
    assert preset_options("paper", "global", temperature=3.0)["temperature"] == 3.0
    assert preset_options("amcl", "tracking")["combination"] == "amcl"
    assert LOG_PRESETS["tracking"] == PRESETS["paper"]["tracking"]
    with pytest.raises(InputError, match="preset"):
        preset_options("fastest", "simulated")


def test_spec_preset_reaches_the_trials(tmp_path, tiny_map):
    from lmplace.study.runner import Layout

    def spec(**loc):
        return parse_spec({"environments": [{"map": str(tiny_map)}],
                           "localization": {"trajectories": 1, **loc}}, source="s.toml")

    layout = [Layout(Path(tiny_map).stem, "none", 0, ())]
    assert spec().preset == "paper"
    paper = expand_trials(spec(), layout, tmp_path)[0]
    assert paper.localizer_options == PRESETS["paper"]["simulated"]
    plain = expand_trials(spec(preset="plain", options={"resampler": "residual"}), layout,
                          tmp_path)[0]
    assert plain.localizer_options == {"resampler": "residual"}
    with pytest.raises(InputError, match=r"localization\.preset"):
        spec(preset="fastest")
