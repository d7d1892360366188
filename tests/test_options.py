"""Typed registration: declared options, derived from signatures, and their validation."""

from __future__ import annotations

from pathlib import Path
from typing import Literal

import pytest

import lmplace
from lmplace.options import REQUIRED, Option, OptionError, OptionSet, describe_type, options_from


class Widget:
    """A toy placer.

    Parameters
    ----------
    spacing_m : float
        Distance between picks, metres. Longer text that is not kept.
    count : int, optional
        How many.
    mode, style : str
        Two names on one line share the help.
    """

    def __init__(self, *, spacing_m: float = 1.0, count: int | None = None,
                 mode: Literal["a", "b"] = "a", style: str = "x",
                 steps: tuple[float, float] = (0.5, 1.0), **_ignored):
        pass


def test_options_from_a_signature_types_defaults_help():
    opts = options_from(Widget)
    assert opts.names == ("spacing_m", "count", "mode", "style", "steps")
    assert not opts.open, "**_ignored absorbs host extras; it does not open the options"
    spacing = opts.get("spacing_m")
    assert spacing.type is float and spacing.default == 1.0
    assert spacing.help == "Distance between picks, metres."
    assert opts.get("mode").help == opts.get("style").help == "Two names on one line share " \
                                                               "the help."
    assert opts.get("count").help == "How many."


def test_host_arguments_are_skipped_and_kwargs_open():
    def factory(map, sensor, landmark_ids=(), *, n: int, **options):
        pass

    opts = options_from(factory, skip=3)
    assert opts.names == ("n",) and opts.open and opts.get("n").default is REQUIRED


@pytest.mark.parametrize("tp, good, bad, words", [
    (float, [1, 2.5], ["1", True, None], "a number"),
    (int, [3], [2.5, "3", False], "a whole number"),
    (bool, [True], [1, "yes"], "true or false"),
    (float | None, [None, 0.5], ["x"], "a number or none"),
    (Literal["a", "b"], ["a"], ["c", 1], "one of 'a', 'b'"),
    (tuple[float, float], [[1, 2], (0.5, 1.0)], [[1], [1, "x"], 3], "a list of 2 values"),
    (tuple[int, ...], [[1, 2, 3], []], [[1.5]], "a list of whole numbers"),
    (dict, [{"a": 1}], [[1]], "a table"),
])
def test_type_checks(tp, good, bad, words):
    opt = Option("x", tp)
    assert all(opt.matches(v) for v in good)
    assert not any(opt.matches(v) for v in bad)
    assert describe_type(tp).startswith(words)


def test_check_unknown_key_names_key_plugin_suggestion_and_known_keys():
    opts = options_from(Widget)
    with pytest.raises(OptionError) as info:
        opts.check({"spacingm": 2.0}, owner="placer 'widget'", source="s.toml",
                   prefix="placement.options.widget.")
    assert str(info.value) == (
        "s.toml: placement.options.widget.spacingm: placer 'widget' takes no option "
        "'spacingm'; did you mean 'spacing_m'? (known: spacing_m, count, mode, style, steps)")


def test_check_wrong_type_names_key_and_expected_type():
    with pytest.raises(OptionError) as info:
        options_from(Widget).check({"count": "7"}, owner="placer 'widget'")
    assert str(info.value) == ("count: expected a whole number or none (option 'count' of "
                               "placer 'widget'), got '7'")


def test_open_options_accept_unknown_keys_but_still_check_declared_types():
    opts = OptionSet((Option("n", int, 1),), open=True)
    assert opts.check({"anything": 1, "n": 2}, owner="x") == {"anything": 1, "n": 2}
    with pytest.raises(OptionError):
        opts.check({"n": "two"}, owner="x")


def test_register_declares_options(lmplace_registry):
    def make(**options):
        return options

    class Plugin:
        @staticmethod
        @lmplace.hookimpl
        def lmplace_register_placers(register):
            register("declared", make, summary="explicit list",
                     options=[Option("radius_m", float, 1.0, "Exclusion radius."),
                              ("count", int | None, None)])
            register("derived", Widget)
            register("pointed", make, options="lmplace.placement.greedy:GreedyPlacer")

    lmplace_registry.add_plugin(Plugin(), name="options-plugin")
    declared = lmplace_registry.options("placer", "declared")
    assert declared.names == ("radius_m", "count")
    assert declared.get("radius_m").help == "Exclusion radius."
    assert lmplace_registry.options("placer", "derived").names == options_from(Widget).names
    assert lmplace_registry.options("placer", "pointed").names[:2] == ("epsilon", "count")
    assert lmplace_registry.check_options("placer", "declared", {"count": 2}) == {"count": 2}
    with pytest.raises(OptionError, match="placer 'declared' takes no option 'radius'; did you "
                                          "mean 'radius_m'"):
        lmplace_registry.check_options("placer", "declared", {"radius": 2.0})


def test_every_builtin_declares_its_options_closed():
    """Built-ins are not 'open': an unknown key is always refused."""
    registry = lmplace.get_registry()
    for entry in registry.entries():
        if entry.kind == "command" or entry.distribution != "lmplace":
            continue
        assert not entry.options.open, f"{entry.label} takes undeclared options"
    sensor = registry.options("sensor", "likelihood-field").names
    assert {"fov_deg", "n_beams", "max_range_m"} <= set(sensor)
    assert {"temperature", "z_hit", "z_rand"} <= set(registry.options("localizer", "mcl").names)
    assert "tau" in registry.options("engine", "fast")
    assert "region_m" not in registry.options("placer", "random")


def test_an_unresolvable_annotation_spoils_only_its_own_option():
    def factory(*, out: Path = Path("x"), missing: NotDefinedAnywhere = 3,  # noqa: F821
                n: int = 1):
        pass

    opts = options_from(factory)
    assert opts.get("out").type is Path and opts.get("n").type is int
    assert opts.get("missing").type is float, "falls back to the default's type (any number)"
    assert opts.get("out").matches("folder/file.png"), "a path option takes a string"


def test_bad_declarations_fail_clearly(lmplace_registry):
    from lmplace.errors import LmplaceError

    class Plugin:
        @staticmethod
        @lmplace.hookimpl
        def lmplace_register_placers(register):
            register("lost", Widget, options="lmplace_no_such_module:Thing")

    lmplace_registry.add_plugin(Plugin(), name="lost-plugin")
    with pytest.raises(LmplaceError, match="placer 'lost' .* cannot read its options from "
                                           "'lmplace_no_such_module:Thing'"):
        lmplace_registry.options("placer", "lost")
    with pytest.raises(TypeError, match="an option must be an Option"):
        from lmplace.options import declare

        declare([("count",), 3], Widget)
