"""Every registered plugin (built-in or installed) passes the contract check of its kind."""

from __future__ import annotations

import pytest

from lmplace.registry import get_registry
from lmplace.testing import CHECKED_KINDS, PluginCheck, parametrize_with_checks, plugin_checks


@parametrize_with_checks()
def test_every_registered_plugin_meets_its_contract(plugin_check):
    plugin_check()


def test_every_builtin_of_every_checked_kind_is_parametrized():
    ids = {c.id for c in plugin_checks()}
    registry = get_registry()
    for kind in CHECKED_KINDS:
        assert registry.names(kind), f"no {kind} registered"
        assert {f"{kind}:{n}" for n in registry.names(kind)} <= ids
    assert {"engine:fast", "engine:reference", "executor:serial", "map:occupancy-grid",
            "sensor:likelihood-field", "localizer:mcl", "objective:avg", "placer:greedy"} <= ids


def test_a_broken_plugin_fails_its_check(lmplace_registry):
    import lmplace
    from lmplace.uniqueness.objectives import AverageUniqueness

    class HalfAverage(AverageUniqueness):
        name = "half"

        def __call__(self, u_n, weights=None, *, context=None):
            return 0.5 * super().__call__(u_n, weights)  # declares "mean" but is not the mean

    class Plugin:
        @staticmethod
        @lmplace.hookimpl
        def lmplace_register_objectives(register):
            register("half", HalfAverage)

    lmplace_registry.add_plugin(Plugin(), name="half-plugin")
    (check,) = plugin_checks(("objective",), names=("half",))
    with pytest.raises(AssertionError, match="mean reduction"):
        check()


def test_required_options_without_values_are_reported(lmplace_registry):
    import lmplace

    class Plugin:
        @staticmethod
        @lmplace.hookimpl
        def lmplace_register_placers(register):
            def needs(*, spacing_m: float):
                raise AssertionError("not reached")

            register("needs-spacing", needs)

    lmplace_registry.add_plugin(Plugin(), name="needs-plugin")
    with pytest.raises(AssertionError, match=r"needs options \['spacing_m'\]"):
        PluginCheck("placer", "needs-spacing")()
