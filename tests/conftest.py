"""Shared fixtures: the registered engines, each as a parameter (gz-physics' common suite style)."""

from __future__ import annotations

import os
import tempfile

import pytest

from bipedbench.engines.probe_memory import CACHE_DIR_ENV

#: the suite never reads or writes the user's record of plugins that loaded (collection included)
os.environ[CACHE_DIR_ENV] = tempfile.mkdtemp(prefix="bipedbench-probe-memory-")

from bipedbench.engines.registry import describe, entries  # noqa: E402 - after the setting above

#: engines whose per-engine checks run in their plugin's own tests, each in its own process,
#: and why: not in this process
OWN_PROCESS = {
    "mjx": "JAX's threads do not survive the harness's forked workers: plugins/mjx/tests runs "
           "its conformance suite (`bipedbench check-engine mjx`) in a process of its own",
}


#: engines whose per-engine checks are in the slow set (`pytest -m slow`, which CI runs), and why
SLOW_ENGINES = {
    "drake": "a Drake step costs ~10x the other engines' (its per-engine checks here: ~40 s)",
}


def engine_params() -> list:
    """Every registered engine; one that does not import here, or whose checks run in a
    process of their own, is a visible skip, never dropped; a slow engine's are in the slow set."""
    params = []
    for name in entries():
        info = describe(name)
        reason = info["reason"] if not info["available"] else OWN_PROCESS.get(name)
        marks = [pytest.mark.skip(reason=reason)] if reason else []
        if name in SLOW_ENGINES:
            marks.append(pytest.mark.slow)
        params.append(pytest.param(name, id=name, marks=marks))
    return params


@pytest.fixture(autouse=True)
def _fresh_probe_memory(tmp_path_factory, monkeypatch):
    """Each test starts with no plugin remembered from another test (probes run as written)."""
    monkeypatch.setenv(CACHE_DIR_ENV, str(tmp_path_factory.mktemp("probe-memory")))
