"""The engine registry: built-ins by static name, plugins by the ``bipedbench.engines`` entry points.

Entries are ``"package.module:Class"`` strings imported only when an engine is selected
(Gymnasium style). Set ``BIPEDBENCH_DISABLE_PLUGIN_AUTOLOAD=1`` to skip plugin discovery.

A plugin is first loaded in a subprocess (once per process, at most
``BIPEDBENCH_PLUGIN_IMPORT_TIMEOUT`` s, default 60; not again while its installation is
unchanged since it loaded, see :mod:`~bipedbench.engines.probe_memory`): one that hangs or
crashes while it loads is listed as unavailable with the reason and never imported here.
Every loaded adapter must declare its capabilities as a set of names and report a version
string.
"""

from __future__ import annotations

import contextlib
import difflib
import functools
import importlib
import os
import signal
import subprocess
import sys
import tempfile
from collections.abc import Callable, Iterable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from importlib import metadata
from typing import Any

from bipedbench.core.errors import EngineUnavailable, UnknownEngine
from bipedbench.engines import probe_memory

ENTRY_POINT_GROUP = "bipedbench.engines"
PROBE_TIMEOUT_ENV = "BIPEDBENCH_PLUGIN_IMPORT_TIMEOUT"
PROBE_TIMEOUT_S = 60.0  #: default limit of a plugin's trial import
_PROBE = ("import importlib, sys; from bipedbench.runner.parallel import die_with_parent; die_with_parent(); "
          "m, _, a = sys.argv[1].partition(':'); getattr(importlib.import_module(m), a)")
_PROBED: dict[str, tuple[str | None, bool]] = {}  #: target -> (why it cannot load, is it an import error)
_CHECKED: set[Any] = set()  #: adapter classes that passed :func:`_checked`
_GAIT_PACKAGES: dict[str, str | None] = {}  #: engine name -> :func:`gait_package`

#: name -> (entry point, pip requirement that makes it importable)
BUILTIN: dict[str, tuple[str, str | None]] = {
    "reference": ("bipedbench.engines.reference:ReferenceEngine", None),
    "mujoco": ("bipedbench.engines.mujoco:MujocoEngine", "bipedbench[mujoco]"),
    "pybullet": ("bipedbench.engines.pybullet:PybulletEngine", "bipedbench[pybullet]"),
    "dart": ("bipedbench.engines.dart:DartEngine", "bipedbench[dart]"),
    "pymunk": ("bipedbench.engines.pymunk:PymunkEngine", "bipedbench[pymunk]"),
}


@dataclass(frozen=True)
class EngineEntry:
    """One registered engine, not yet imported."""

    name: str
    target: str  #: "package.module:Class"
    source: str  #: "builtin" or the plugin's distribution name
    install: str | None = None  #: how to make it importable
    conflict: str | None = None  #: why this registration cannot be used (a name clash)

    def load(self) -> type:
        """Import, check and return the adapter class (raises EngineUnavailable)."""
        if self.conflict:
            raise EngineUnavailable(f"engine '{self.name}' is unavailable: {self.conflict}")
        hint = f"; install with: pip install '{self.install}'" if self.install else ""
        if self.source not in ("builtin", "direct"):
            why, import_error = probe(self.target)
            if why:
                raise EngineUnavailable(f"engine '{self.name}' is unavailable: {why}"
                                        + (hint if import_error else ""))
        module_name, _, attr = self.target.partition(":")
        try:
            with _stdout_to_stderr():
                module = importlib.import_module(module_name)
            cls = getattr(module, attr)
        except (Exception, SystemExit) as err:  # noqa: BLE001 - a broken plugin must not break the rest
            raise EngineUnavailable(
                f"engine '{self.name}' is unavailable: {type(err).__name__}: {err}{hint}"
            ) from err
        return _checked(self.name, cls)


def _checked(name: str, cls: Any) -> type:
    """``cls`` if it is a class that declares a set of capability names and reports a version."""
    if not isinstance(cls, type):
        raise EngineUnavailable(f"engine '{name}' is unavailable: {cls!r} is not a class")
    if cls in _CHECKED:
        return cls
    caps = getattr(cls, "capabilities", None)
    if not isinstance(caps, (set, frozenset)) or not all(isinstance(c, str) for c in caps):
        raise EngineUnavailable(f"engine '{name}' is unavailable: its capabilities are {caps!r}, "
                                "not a set of names")
    try:
        version = cls.engine_version()
    except (Exception, SystemExit) as err:  # noqa: BLE001 - reported as the reason
        raise EngineUnavailable(f"engine '{name}' is unavailable: engine_version() raised "
                                f"{type(err).__name__}: {err}") from err
    if not isinstance(version, str):
        raise EngineUnavailable(f"engine '{name}' is unavailable: engine_version() returned "
                                f"{version!r}, not a string")
    _CHECKED.add(cls)
    return cls


def _probe_timeout() -> float:
    try:
        value = float(os.environ.get(PROBE_TIMEOUT_ENV, PROBE_TIMEOUT_S))
    except ValueError:
        return PROBE_TIMEOUT_S
    return value if value > 0 else PROBE_TIMEOUT_S


def probe(target: str) -> tuple[str | None, bool]:
    """Why ``target`` ("module:Class") cannot be loaded, found by loading it in a subprocess.

    Returns (None, False) when it loads; else the one-line reason and whether it is an ordinary
    import error (rather than a hang or a crash). Cached per process.
    """
    if target not in _PROBED:
        _PROBED[target] = _probe_unless_remembered(target, _probe_timeout())
    return _PROBED[target]


def probe_all(targets: Iterable[str]) -> None:
    """Probe every target not probed yet in this process, all at once (one subprocess each)."""
    todo = [t for t in dict.fromkeys(targets) if t not in _PROBED]
    if not todo:
        return
    timeout = _probe_timeout()
    with ThreadPoolExecutor(len(todo)) as pool:
        for target, result in zip(todo, pool.map(lambda t: _probe_unless_remembered(t, timeout),
                                                  todo), strict=True):
            _PROBED[target] = result


def _probe_unless_remembered(target: str, timeout: float) -> tuple[str | None, bool]:
    """:func:`_run_probe`, skipped for a plugin that loaded before as installed now
    (:mod:`~bipedbench.engines.probe_memory`)."""
    key = probe_memory.fingerprint(target)
    if key is not None and probe_memory.loaded_before(key):
        return None, False
    result = _run_probe(target, timeout)
    if result[0] is None and key is not None:
        probe_memory.remember(key)
    return result


def _run_probe(target: str, timeout: float) -> tuple[str | None, bool]:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(p or os.getcwd() for p in sys.path)}
    with tempfile.TemporaryFile() as err:
        try:
            proc = subprocess.Popen([sys.executable, "-c", _PROBE, target], stdin=subprocess.DEVNULL,
                                    stdout=subprocess.DEVNULL, stderr=err, env=env)
            code = proc.wait(timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
            return f"import timed out after {timeout:g} s", False
        except OSError as exc:
            return f"import could not be tried: {exc}", False
        err.seek(0)
        lines = err.read().decode(errors="replace").strip().splitlines()
    if code < 0:
        try:
            name = f" ({signal.Signals(-code).name})"
        except ValueError:
            name = ""
        return f"import crashed: signal {-code}{name}", False
    if code:
        return f"import failed: {lines[-1] if lines else f'exit status {code}'}", True
    return None, False


@contextlib.contextmanager
def _stdout_to_stderr():
    """Send what native code prints at import (pybullet's banner) to stderr, keeping stdout clean."""
    try:
        sys.stdout.flush()
        saved = os.dup(1)
    except (OSError, ValueError, AttributeError):
        yield
        return
    try:
        os.dup2(2, 1)
        yield
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)


def _plugin_entries() -> tuple[EngineEntry, ...]:
    if os.environ.get("BIPEDBENCH_DISABLE_PLUGIN_AUTOLOAD"):
        return ()
    return _entries_of(metadata.entry_points)


@functools.lru_cache(maxsize=4)
def _entries_of(find: Callable[..., Any]) -> tuple[EngineEntry, ...]:
    """The plugins that ``find`` (``importlib.metadata.entry_points``) lists: read once per
    process (the installed distributions do not change under a running harness)."""
    found: dict[str, EngineEntry] = {}
    for ep in find(group=ENTRY_POINT_GROUP):
        dist = ep.dist.name if ep.dist is not None else "unknown"
        if ep.name in found:
            first = found[ep.name]
            both = f"{first.source.split(' and ')[0]} and {dist}"
            found[ep.name] = EngineEntry(
                ep.name, first.target, both, None,
                conflict=f"registered twice, by the distributions {both}: uninstall one",
            )
            continue
        found[ep.name] = EngineEntry(ep.name, ep.value, dist, dist)
    return tuple(found.values())


def entries() -> dict[str, EngineEntry]:
    """All registered engines by name, built-ins first.

    A plugin that reuses a built-in's name or another plugin's name is listed as
    unavailable with the clash as its reason; it never replaces or breaks the others.
    """
    out = {name: EngineEntry(name, target, "builtin", inst)
           for name, (target, inst) in BUILTIN.items()}
    for entry in _plugin_entries():
        if entry.name in out:
            key = f"{entry.name}@{entry.source}"
            out[key] = EngineEntry(key, entry.target, entry.source, None,
                                   conflict=f"plugin {entry.source} reuses the built-in name "
                                            f"'{entry.name}'")
            continue
        out[entry.name] = entry
    return out


def get_entry(name: str) -> EngineEntry:
    """The registered engine ``name``, or an UnknownEngine with a did-you-mean."""
    known = entries()
    if ":" in name:  # a direct "module:Class" reference (check-engine)
        return EngineEntry(name.rpartition(":")[2], name, "direct")
    if name not in known:
        close = difflib.get_close_matches(name, list(known), n=1)
        hint = f"; did you mean '{close[0]}'?" if close else ""
        raise UnknownEngine(f"unknown engine '{name}' (known: {', '.join(known)}){hint}")
    return known[name]


def get_engine(name: str) -> type:
    """The adapter class for ``name`` (imported now)."""
    return get_entry(name).load()


def has_capability(name: str, capability: str) -> bool:
    """Whether engine ``name``'s adapter declares ``capability`` (a
    :class:`~bipedbench.engines.base.Capability` string)."""
    return capability in get_engine(name).capabilities


def describe(name: str) -> dict[str, Any]:
    """Availability, version, capabilities and native-contact mapping of one engine."""
    entry = get_entry(name)
    info: dict[str, Any] = {"name": entry.name, "source": entry.source, "target": entry.target}
    try:
        cls = entry.load()
        info.update(
            available=True,
            version=cls.engine_version(),
            capabilities=sorted(cls.capabilities),
            native_contact=[m.__dict__ for m in getattr(cls, "native_mapping", ())],
            reason=None,
        )
    except EngineUnavailable as err:
        info.update(available=False, version=None, capabilities=[], native_contact=[],
                    reason=str(err))
    except Exception as err:  # noqa: BLE001 - a broken adapter is reported, not raised
        info.update(available=False, version=None, capabilities=[], native_contact=[],
                    reason=f"{type(err).__name__}: {err}")
    return info


def describe_all(names: Iterable[str]) -> dict[str, dict[str, Any]]:
    """:func:`describe` of each engine, the plugins' trial imports run side by side."""
    names = list(names)
    known = entries()
    probe_all(known[n].target for n in names
              if n in known and known[n].source not in ("builtin", "direct"))
    return {n: describe(n) for n in names}


def gait_package(name: str) -> str | None:
    """The importable package whose folder holds engine ``name``'s tuned gait files: its
    adapter's ``gait_package`` class attribute (a plugin ships its gaits as package data);
    None for the core package's folder (every built-in, a plugin that declares none, an
    engine that cannot load). Cached per process."""
    if name not in _GAIT_PACKAGES:
        package = None
        if name not in BUILTIN:
            try:
                package = getattr(get_engine(name), "gait_package", None)
            except (EngineUnavailable, UnknownEngine):
                package = None
        _GAIT_PACKAGES[name] = package
    return _GAIT_PACKAGES[name]


def available() -> list[str]:
    """Names of the engines that import here."""
    return [n for n in entries() if describe(n)["available"]]
