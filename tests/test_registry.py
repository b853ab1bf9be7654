"""Registry: duplicates, unknown names with suggestions, lazy entry-point plugins."""

from __future__ import annotations

import sys
import textwrap

import pytest

from bench import registry
from bench.registry import DuplicateNameError, PluginLoadError, Registry, UnknownNameError


def test_duplicate_name_raises_and_same_object_is_idempotent():
    reg = Registry("controller", "auv_bench.test-none")

    @reg.register("a")
    class A:
        pass

    reg.register("a", A)  # the same object again: no error
    with pytest.raises(DuplicateNameError, match="controller 'a' is already registered"):
        reg.register("a", object())


def test_unknown_name_is_a_lookup_error_with_a_suggestion():
    with pytest.raises(LookupError, match=r"unknown controller 'smx'; did you mean 'smc'\?"):
        registry.controllers.get("smx")
    with pytest.raises(UnknownNameError, match=r"did you mean 'offset-line'\?"):
        registry.cases.get("ofset-line")
    with pytest.raises(UnknownNameError, match="expected one of"):
        registry.disturbances.get("zzzzzz")


def test_project_plugins_come_through_entry_points():
    """The built-ins are declared in pyproject's entry-point groups, like any plugin."""
    from importlib import metadata

    for group, name in [("auv_bench.controllers", "smc"), ("auv_bench.plants", "remus-3dof"),
                        ("auv_bench.cases", "builtin"), ("auv_bench.disturbances", "builtin")]:
        eps = {ep.name: ep for ep in metadata.entry_points(group=group)}
        assert name in eps, f"{group} lacks {name}"
    assert {"line", "offset-line", "circle"} <= set(registry.cases.names())
    assert {"none", "constant", "sinusoidal", "pulse"} <= set(registry.disturbances.names())
    assert "remus-3dof" in registry.plants.names()


@pytest.fixture
def fake_distribution(tmp_path, monkeypatch):
    """A distribution 'fake-auv-plugin' on sys.path declaring a controller and a broken one."""
    (tmp_path / "fake_auv_plugin.py").write_text(textwrap.dedent("""
        from bench.controllers.smc import PaperSMC

        class FakeController(PaperSMC):
            name = "fake"
            description = "A third-party test controller"
    """))
    dist = tmp_path / "fake_auv_plugin-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: fake-auv-plugin\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text(textwrap.dedent("""
        [auv_bench.test_controllers]
        fake = fake_auv_plugin:FakeController

        [auv_bench.test_broken]
        broken = fake_auv_plugin_missing_module:Nothing
    """))
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.delitem(sys.modules, "fake_auv_plugin", raising=False)
    return tmp_path


def test_entry_point_plugin_is_found_and_loaded_lazily(fake_distribution):
    reg = Registry("controller", "auv_bench.test_controllers")
    assert "fake_auv_plugin" not in sys.modules  # nothing imported by creating the registry
    cls = reg.get("fake")
    assert "fake_auv_plugin" in sys.modules
    assert cls.__name__ == "FakeController" and cls.description.startswith("A third-party")
    assert reg.names() == ["fake"]
    assert reg.describe() == [("fake", "A third-party test controller")]


def test_a_broken_plugin_is_reported_with_its_distribution(fake_distribution):
    """Listed as broken (distribution and reason) without stopping the others; only asking for it raises."""
    reg = Registry("controller", "auv_bench.test_broken")
    assert reg.names() == []  # a listing still works
    [broken] = reg.broken
    assert (broken.name, broken.distribution) == ("broken", "fake-auv-plugin")
    assert broken.reason.startswith("ModuleNotFoundError: No module named 'fake_auv_plugin_missing_module'")
    with pytest.raises(PluginLoadError, match="'broken'.*distribution 'fake-auv-plugin'") as info:
        reg.get("broken")
    assert len(str(info.value).splitlines()) == 1 and isinstance(info.value, ValueError)  # an input error: exit 2


def test_resolve_accepts_a_name_or_an_object():
    from bench.controllers.smc import PaperSMC

    assert registry.controllers.resolve("smc") is PaperSMC
    assert registry.controllers.resolve(PaperSMC) is PaperSMC
