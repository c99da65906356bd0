"""Deliberately faulty adapters, registered only by the tests (as module:Class references)."""

from __future__ import annotations

import faulthandler
import os
import signal
import sys
import time

import numpy as np

from bipedbench.engines.base import Capability
from bipedbench.engines.reference import ReferenceEngine


class _Stepped(ReferenceEngine):
    """The reference, advanced one dt at a time through the plain step() contract."""

    capabilities = frozenset({Capability.SHARED_CONTACT, Capability.NO_CONTACT})
    steps = 0

    def step(self, target_pos, target_vel, foot_forces) -> None:
        self.steps += 1
        self.fault()
        super().step(target_pos, target_vel, foot_forces)

    def fault(self) -> None:  # overridden
        pass


class AbortEngine(_Stepped):
    """Kills its own process (SIGABRT), as a segfaulting C engine would."""

    name = "faulty-abort"

    def fault(self) -> None:
        if self.steps > 20:
            faulthandler.disable()  # pytest's crash dump would only be noise here
            os.abort()


class HangEngine(_Stepped):
    """Never returns from a step."""

    name = "faulty-hang"

    def fault(self) -> None:
        if self.steps > 5:
            time.sleep(3600)


class NaNEngine(_Stepped):
    """Produces a non-finite state."""

    name = "faulty-nan"

    def get_state(self):
        q, qd = super().get_state()
        if self.steps > 30:
            q[1] = np.nan
        return q, qd


class ExitEngine(_Stepped):
    """Calls sys.exit(0) in a step, as an adapter's own assertion helper might."""

    name = "faulty-exit"

    def fault(self) -> None:
        if self.steps > 5:
            sys.exit(0)


class MemoryEngine(_Stepped):
    """Runs out of memory (a transient fault: not to be cached)."""

    name = "faulty-memory"

    def fault(self) -> None:
        if self.steps > 5:
            raise MemoryError("cannot allocate 1 GiB")


class NoCapabilitiesEngine(ReferenceEngine):
    """Declares its capabilities as None."""

    name = "faulty-capabilities"
    capabilities = None  # type: ignore[assignment]


class VersionEngine(ReferenceEngine):
    """Cannot say its version."""

    name = "faulty-version"

    @classmethod
    def engine_version(cls) -> str:
        raise RuntimeError("no version file")


def __getattr__(name: str):
    """``HangAtImport`` and ``CrashAtImport``: a plugin that hangs or segfaults while it loads.

    Loading an entry point is importing its module and fetching the class: these two do their
    harm at that fetch, so that this module itself stays importable.
    """
    if name == "HangAtImport":
        time.sleep(3600)
    if name == "CrashAtImport":
        faulthandler.disable()
        os.kill(os.getpid(), signal.SIGSEGV)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
