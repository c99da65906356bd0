"""Deliberately faulty adapters, registered only by the tests (as module:Class references)."""

from __future__ import annotations

import faulthandler
import os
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
