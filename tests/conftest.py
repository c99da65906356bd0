"""Shared fixtures: the registered engines, each as a parameter (gz-physics' common suite style)."""

from __future__ import annotations

import pytest

from bipedbench.engines.registry import describe, entries


def engine_params() -> list:
    """Every registered engine; one that does not import here is a visible skip, never dropped."""
    params = []
    for name in entries():
        info = describe(name)
        marks = [] if info["available"] else [pytest.mark.skip(reason=info["reason"])]
        params.append(pytest.param(name, id=name, marks=marks))
    return params
