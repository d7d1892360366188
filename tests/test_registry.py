"""Plugin registry: discovery through entry points, runtime plugins, duplicates, disabling."""

from __future__ import annotations

import sys
import textwrap

import pytest

import lmplace
from lmplace.errors import DuplicatePluginError, UnknownPluginError
from lmplace.registry import DISABLE_ENV, Registry, make_plugin_manager


def _fake_distribution(tmp_path, monkeypatch, *, dist="lmplace-fake", module="lmplace_fake",
                       placer="fake-placer"):
    """Install a throwaway third-party distribution on sys.path (dist-info + module)."""
    (tmp_path / f"{module}.py").write_text(textwrap.dedent(f"""
        import lmplace

        class FakePlacer:
            name = {placer!r}

        @lmplace.hookimpl
        def lmplace_register_placers(register):
            register({placer!r}, FakePlacer, summary="a placer from another distribution")
    """))
    info = tmp_path / f"{dist.replace('-', '_')}-1.2.3.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {dist}\nVersion: 1.2.3\n")
    (info / "entry_points.txt").write_text(f"[lmplace]\nfake = {module}\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.delitem(sys.modules, module, raising=False)


def test_builtins_are_found_through_entry_points():
    registry = Registry(make_plugin_manager())
    avg = registry.get("objective", "avg")
    assert avg.distribution == "lmplace"
    assert avg.version == lmplace.__version__
    assert avg.plugin == "objectives"  # the entry-point name in pyproject.toml
    assert "min" in registry.names("objective")


def test_third_party_distribution_is_discovered(tmp_path, monkeypatch):
    _fake_distribution(tmp_path, monkeypatch)
    registry = Registry(make_plugin_manager())
    entry = registry.get("placer", "fake-placer")
    assert (entry.distribution, entry.version) == ("lmplace-fake", "1.2.3")
    assert entry.summary == "a placer from another distribution"
    assert registry.create("placer", "fake-placer").name == "fake-placer"


def test_runtime_plugin_is_registered_and_removed(lmplace_registry):
    class RuntimePlugin:
        @lmplace.hookimpl
        def lmplace_register_objectives(self, register):
            register("runtime-objective", lambda: "made", summary="registered by a test")

    lmplace_registry.add_plugin(RuntimePlugin(), name="runtime-test")
    entry = lmplace_registry.get("objective", "runtime-objective")
    assert entry.factory() == "made"
    assert entry.plugin == "runtime-test"
    lmplace_registry.remove_plugin("runtime-test")
    with pytest.raises(UnknownPluginError, match="runtime-objective"):
        lmplace_registry.get("objective", "runtime-objective")


def test_hookimpl_may_take_fewer_arguments(lmplace_registry):
    class NoArgs:
        @lmplace.hookimpl
        def lmplace_register_placers(self):
            self.called = True

    plugin = NoArgs()
    lmplace_registry.add_plugin(plugin, name="no-args")
    lmplace_registry.names("placer")
    assert plugin.called


def test_duplicate_name_names_both_distributions(tmp_path, monkeypatch):
    _fake_distribution(tmp_path, monkeypatch, placer="dup")
    registry = Registry(make_plugin_manager())

    class Again:
        @lmplace.hookimpl
        def lmplace_register_placers(self, register):
            register("dup", object)

    registry.add_plugin(Again(), name="again")
    with pytest.raises(DuplicatePluginError) as info:
        registry.names("placer")
    message = str(info.value)
    assert "'dup'" in message and "lmplace-fake" in message and "registered at runtime" in message


def test_disable_env_blocks_entry_point(monkeypatch):
    monkeypatch.setenv(DISABLE_ENV, " objectives , other")
    registry = Registry(make_plugin_manager())
    assert registry.names("objective") == []
    with pytest.raises(UnknownPluginError, match=r"unknown objective 'avg' \(known: none"):
        registry.get("objective", "avg")


def test_unknown_kind_and_name_list_known():
    registry = Registry(make_plugin_manager())
    with pytest.raises(UnknownPluginError, match="known: avg, coverage, min"):
        registry.get("objective", "median")
    with pytest.raises(UnknownPluginError, match="unknown plugin kind 'gadget'"):
        registry.entries("gadget")


def test_get_registry_is_built_lazily_once():
    lmplace.reset_registry()
    first = lmplace.get_registry()
    assert lmplace.get_registry() is first
