"""What the registry remembers across processes of plugins' trial imports: the ones that loaded.

A plugin whose trial import succeeded is recorded under a fingerprint of everything its import
could depend on here: the interpreter, the modification times of the import path's folders
(an install or uninstall changes them) and the size and modification time of every file of the
plugin's top-level package. An unchanged installation is then not probed again; any change
probes anew. Failures are never remembered. The record is ``plugin-probes.json`` in
``$BIPEDBENCH_CACHE_DIR``, else ``$XDG_CACHE_HOME/bipedbench``, else ``~/.cache/bipedbench``;
a folder that cannot be written only costs the probe.
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib.util
import json
import os
import sys
from pathlib import Path

from bipedbench.core.io import atomic_write

CACHE_DIR_ENV = "BIPEDBENCH_CACHE_DIR"
KEPT = 64  #: fingerprints kept (the newest)


def cache_file() -> Path:
    """Where the fingerprints of plugins that loaded are kept."""
    given = os.environ.get(CACHE_DIR_ENV)
    if given:
        return Path(given) / "plugin-probes.json"
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "bipedbench" / "plugin-probes.json"


def _files_of(top: str) -> list[Path] | None:
    """Every file of the top-level package or module ``top``, found without importing it."""
    try:
        spec = importlib.util.find_spec(top)
    except (ImportError, ValueError):
        return None
    if spec is None:
        return None
    if spec.submodule_search_locations:
        return sorted(f for loc in spec.submodule_search_locations for f in Path(loc).rglob("*")
                      if f.is_file() and "__pycache__" not in f.parts)
    return [Path(spec.origin)] if spec.origin and Path(spec.origin).is_file() else None


def fingerprint(target: str) -> str | None:
    """The fingerprint of ``target`` ("module:Class") as installed now; None if its files
    cannot be found without importing it."""
    files = _files_of(target.partition(":")[0].split(".")[0])
    if files is None:
        return None
    try:
        stats = [(str(f), f.stat().st_mtime_ns, f.stat().st_size) for f in files]
        path = [(p, os.stat(p).st_mtime_ns) for p in map(os.path.abspath, sys.path)
                if os.path.isdir(p)]
    except OSError:
        return None
    text = json.dumps([target, sys.executable, sys.version, path, stats])
    return hashlib.sha256(text.encode()).hexdigest()


def _read() -> list[str]:
    try:
        data = json.loads(cache_file().read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return []
    return [k for k in data if isinstance(k, str)] if isinstance(data, list) else []


def loaded_before(key: str) -> bool:
    """Whether a plugin with this fingerprint loaded in an earlier process."""
    return key in _read()


def remember(key: str) -> None:
    """Record that the plugin with this fingerprint loaded (kept: the newest :data:`KEPT`)."""
    kept = [k for k in _read() if k != key][-(KEPT - 1):] + [key]
    with contextlib.suppress(OSError):
        atomic_write(cache_file(), lambda p: p.write_text(json.dumps(kept), encoding="utf-8"))
