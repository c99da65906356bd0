"""One conformance suite, every registered engine (gz-physics common_test style)."""

import pytest

from bipedbench.app.conformance import CHECKS, run_check
from bipedbench.engines.registry import BUILTIN, describe, get_engine

from .conftest import engine_params

#: checks that take long in every engine, run in the slow set (CI runs both)
SLOW = {"pendulum"}  # ten periods (17 s) of swing per engine
CASES = [pytest.param(check, mode, id=f"{check}-{mode}",
                      marks=[pytest.mark.slow] if check in SLOW else [])
         for check, (_, modes, _) in CHECKS.items() for mode in modes]


@pytest.mark.parametrize("engine", engine_params())
@pytest.mark.parametrize(("check", "mode"), CASES)
def test_conformance(engine, check, mode):
    cls = get_engine(engine)
    results = run_check(cls, check, mode)
    bad = [r for r in results if r.status in ("fail", "error")]
    assert not bad, "; ".join(f"{r.check} [{r.contact}] {r.status}: measured {r.measured} "
                              f"tol {r.tolerance} {r.detail}" for r in bad)
    if all(r.status == "unsupported" for r in results):
        pytest.skip(f"{engine} lacks {results[0].detail}")


@pytest.mark.parametrize("engine", list(BUILTIN))
def test_every_builtin_engine_is_installed(engine):
    """CI installs all engines: a built-in that does not import is a failure, never a quiet skip."""
    info = describe(engine)
    assert info["available"], info["reason"]
