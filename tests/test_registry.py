"""Plugin discovery through the bipedbench.engines entry points, with patched metadata."""

from __future__ import annotations

import os
import threading
from types import SimpleNamespace

import pytest

from bipedbench.app.cli import main
from bipedbench.core.errors import EngineUnavailable, UnknownEngine
from bipedbench.engines import registry


def fake_ep(name: str, value: str, dist: str):
    return SimpleNamespace(name=name, value=value, dist=SimpleNamespace(name=dist))


@pytest.fixture
def plugins(monkeypatch):
    """Install fake entry points: returns a function that sets them."""
    def install(*eps):
        monkeypatch.setattr(registry.metadata, "entry_points",
                            lambda group: list(eps) if group == registry.ENTRY_POINT_GROUP else [])
    monkeypatch.delenv("BIPEDBENCH_DISABLE_PLUGIN_AUTOLOAD", raising=False)
    return install


def test_plugin_is_listed_and_loaded_lazily(plugins):
    plugins(fake_ep("faulty-nan", "tests.faulty_engines:NaNEngine", "bipedbench-faulty"))
    entry = registry.entries()["faulty-nan"]
    assert entry.source == "bipedbench-faulty"
    info = registry.describe("faulty-nan")
    assert info["available"] and info["source"] == "bipedbench-faulty"
    assert registry.get_engine("faulty-nan").name == "faulty-nan"


def test_broken_plugin_is_unavailable_and_builtins_still_work(plugins, capsys):
    plugins(fake_ep("broken", "no_such_module_xyz:Engine", "bipedbench-broken"))
    info = registry.describe("broken")
    assert not info["available"] and "ModuleNotFoundError" in info["reason"]
    with pytest.raises(EngineUnavailable):
        registry.get_engine("broken")
    assert registry.describe("reference")["available"]
    assert main(["engines"]) == 0
    assert "broken" in capsys.readouterr().out


def test_two_plugins_with_one_name_name_both_distributions(plugins):
    plugins(fake_ep("twin", "tests.faulty_engines:NaNEngine", "dist-one"),
            fake_ep("twin", "tests.faulty_engines:HangEngine", "dist-two"))
    info = registry.describe("twin")
    assert not info["available"]
    assert "dist-one" in info["reason"] and "dist-two" in info["reason"]
    assert registry.describe("mujoco")["name"] == "mujoco"


def test_plugin_cannot_shadow_a_builtin(plugins):
    plugins(fake_ep("mujoco", "tests.faulty_engines:NaNEngine", "evil-dist"))
    assert registry.get_engine("mujoco").__name__ == "MujocoEngine"
    clash = [e for e in registry.entries().values() if e.source == "evil-dist"]
    assert clash and "reuses the built-in name" in clash[0].conflict


def test_autoload_can_be_disabled(plugins, monkeypatch):
    plugins(fake_ep("faulty-nan", "tests.faulty_engines:NaNEngine", "bipedbench-faulty"))
    monkeypatch.setenv("BIPEDBENCH_DISABLE_PLUGIN_AUTOLOAD", "1")
    assert "faulty-nan" not in registry.entries()
    assert set(registry.BUILTIN) <= set(registry.entries())


def test_unknown_engine_suggests(plugins):
    plugins()
    with pytest.raises(UnknownEngine, match="did you mean 'pybullet'"):
        registry.get_entry("pybulet")


def test_direct_module_class_reference():
    assert registry.get_engine("tests.faulty_engines:NaNEngine").name == "faulty-nan"


def test_plugin_is_probed_once_per_process_and_builtins_never(plugins, monkeypatch):
    plugins(fake_ep("faulty-nan", "tests.faulty_engines:NaNEngine", "bipedbench-faulty"))
    calls = []
    monkeypatch.setattr(registry, "_PROBED", {})
    monkeypatch.setattr(registry, "_run_probe", lambda target, timeout: calls.append(target)
                        or (None, False))
    for _ in range(3):
        registry.get_engine("faulty-nan")
        registry.get_engine("reference")
    assert calls == ["tests.faulty_engines:NaNEngine"]


@pytest.fixture
def plugin_package(tmp_path, monkeypatch):
    """An importable plugin package ``plugpkg`` (the NaN engine) and its file."""
    (tmp_path / "plugpkg").mkdir()
    init = tmp_path / "plugpkg" / "__init__.py"
    init.write_text("from tests.faulty_engines import NaNEngine\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    return init


def _counted_probes(monkeypatch, result=(None, False)):
    calls = []
    monkeypatch.setattr(registry, "_run_probe", lambda target, timeout: calls.append(target)
                        or result)
    return calls


def test_a_plugin_that_loaded_is_not_probed_again_until_its_files_change(plugin_package,
                                                                          monkeypatch):
    calls = _counted_probes(monkeypatch)
    for _ in range(2):  # two processes: each starts with nothing probed
        monkeypatch.setattr(registry, "_PROBED", {})
        assert registry.probe("plugpkg:NaNEngine") == (None, False)
    assert calls == ["plugpkg:NaNEngine"]
    info = plugin_package.stat()
    os.utime(plugin_package, ns=(info.st_atime_ns, info.st_mtime_ns + 1_000_000))
    monkeypatch.setattr(registry, "_PROBED", {})
    registry.probe("plugpkg:NaNEngine")
    assert calls == ["plugpkg:NaNEngine"] * 2


def test_a_plugin_that_failed_to_load_is_probed_again(plugin_package, monkeypatch):
    calls = _counted_probes(monkeypatch, ("import crashed: signal 11 (SIGSEGV)", False))
    for _ in range(2):
        monkeypatch.setattr(registry, "_PROBED", {})
        assert registry.probe("plugpkg:NaNEngine")[0].startswith("import crashed")
    assert len(calls) == 2


def test_plugins_are_probed_side_by_side(monkeypatch):
    started, release = [], threading.Barrier(2, timeout=10)

    def probe(target, timeout):
        started.append(target)
        release.wait()  # both probes must be running at once to pass
        return None, False

    monkeypatch.setattr(registry, "_PROBED", {})
    monkeypatch.setattr(registry, "_run_probe", probe)
    registry.probe_all(["a:A", "b:B", "a:A"])
    assert sorted(started) == ["a:A", "b:B"]
