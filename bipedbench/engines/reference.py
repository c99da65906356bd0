"""The engine-free reference solver: the walker's equations of motion
(:mod:`bipedbench.engines.reference_dynamics`) integrated to high accuracy across the contact
switches.

The contact force is piecewise smooth: each foot is either free or in contact, and the
switches (touchdown δ = 0, lift-off k·δ − c·v_n = 0, or for Hunt–Crossley k·δ·(1 + d·δ̇) = 0)
are located as events of an adaptive 8th-order Runge–Kutta (DOP853), which restarts on the new
branch, so the solution is accurate to the tolerance across the kinks.

Units: lengths m, angles rad, time s, forces N in the world frame; the integrated state is
y = (x, z, φ0, φ1, ẋ, ż, φ̇0, φ̇1).

This module, scipy's ``solve_ivp`` on a Python right-hand side, is the readable definition.
:mod:`bipedbench.engines.reference_kernel` is the same solver compiled with numba (right-hand
side, :mod:`~bipedbench.engines.reference_rhs`; step control and dense output,
:mod:`~bipedbench.engines.reference_dop853`; event location,
:mod:`~bipedbench.engines.reference_events`; in the same floating-point order), so the two agree
to rounding. :meth:`ReferenceEngine.integrate` uses the compiled one for the gait
programs that export their parameters (``kernel_params`` of
:class:`bipedbench.scenarios.gait.JointProgram` and
:class:`bipedbench.scenarios.control.SteppedProgram`) and this module's for any other slide
program, such as the Hermite slides of :meth:`ReferenceEngine.step`; ``compiled = False``
(class attribute or constructor argument) selects the readable one for every program.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

import bipedbench
from bipedbench.core.contact import ARMED, DISARMED, IN_CONTACT, released
from bipedbench.core.state import ANKLE0, KNEE0, NQ, PHI0, X, Z
from bipedbench.engines.base import AdapterBase, Capability, NativeMapping, SimSetup
from bipedbench.engines.reference_dynamics import Slides, WalkerDynamics

RTOL = 1e-10
ATOL = 1e-12
#: s, largest integrator step: small enough that a brief touch-and-go of a foot (a few ms)
#: cannot open and close between two steps, where the sign-change event test would miss it
MAX_STEP = 5e-4
PEAK_WINDOW_S = 2e-3  #: s, searched for the normal force's peak after a touchdown
PEAK_POINTS = 201  #: points of that search (10 µs apart)


class ReferenceEngine(AdapterBase):
    """High-accuracy solver of the shared-contact walker (no engine)."""

    name: ClassVar[str] = "reference"
    capabilities: ClassVar[frozenset[str]] = frozenset({
        Capability.SHARED_CONTACT, Capability.NO_CONTACT, Capability.FIXED_HIP,
        Capability.JOINT_FORCES, Capability.CONTINUOUS, Capability.DETERMINISTIC,
        Capability.NATIVE_2D,
    })
    native_mapping: ClassVar[tuple[NativeMapping, ...]] = ()
    #: integrate programs with exported parameters (JointProgram, SteppedProgram) with the
    #: compiled solver, :mod:`bipedbench.engines.reference_kernel`; False: always the readable one
    compiled: ClassVar[bool] = True

    def __init__(self, setup: SimSetup, rtol: float = RTOL, atol: float = ATOL,
                 compiled: bool | None = None):
        """``compiled`` overrides the class's choice of solver (None keeps it)."""
        if setup.mode == "native":
            raise ValueError("the reference solver has only the shared contact law")
        self.setup = setup
        self.rtol, self.atol = rtol, atol
        self._compiled = type(self).compiled if compiled is None else compiled
        self._physics: np.ndarray | None = None  # the compiled solver's parameter array
        self.dynamics = WalkerDynamics(setup)
        self.contact_on = setup.mode == "shared"
        self.gated = setup.contact.touchdown in ("ahead", "release")
        self.release = setup.contact.touchdown == "release"
        self._modes: list[int] | None = None  # per foot: DISARMED, ARMED or IN_CONTACT
        self.t = 0.0
        self.y = np.zeros(8)  # x, z, phi0, phi1 and their rates
        self.slides_pos = np.zeros(4)
        self.slides_vel = np.zeros(4)
        self._last_grf = np.zeros((2, 2))
        self._last_jf = np.zeros(4)
        #: (t s, foot, kind, (F_x, F_z) N) of every contact switch ("on": the force just after
        #: a touchdown, "off": a lift-off) and of the force's peak just after each touchdown
        self._switches: list[tuple[float, int, str, tuple[float, float]]] = []
        self._touched: list[int] = []  # feet that touched down at the start of the next segment

    @classmethod
    def engine_version(cls) -> str:
        import scipy

        return f"bipedbench {bipedbench.__version__} (scipy {scipy.__version__} DOP853)"

    # --- state -------------------------------------------------------------------------
    def set_state(self, q: np.ndarray, qd: np.ndarray) -> None:
        self._modes = None  # re-derived from the new state at the next integration
        self.y = np.array([q[X], q[Z], q[PHI0], q[PHI0 + 1], qd[X], qd[Z], qd[PHI0], qd[PHI0 + 1]])
        self.slides_pos = np.array([q[KNEE0], q[KNEE0 + 1], q[ANKLE0], q[ANKLE0 + 1]], dtype=float)
        self.slides_vel = np.array([qd[KNEE0], qd[KNEE0 + 1], qd[ANKLE0], qd[ANKLE0 + 1]], dtype=float)

    def get_state(self) -> tuple[np.ndarray, np.ndarray]:
        return self._pack(self.y, self.slides_pos, self.slides_vel)

    @staticmethod
    def _pack(y, sp, sv) -> tuple[np.ndarray, np.ndarray]:
        q = np.empty(NQ)
        qd = np.empty(NQ)
        q[:4], qd[:4] = y[:4], y[4:]
        q[4:], qd[4:] = sp, sv
        return q, qd

    def foot_state(self) -> tuple[np.ndarray, np.ndarray]:
        from bipedbench.core.state import foot_kinematics

        q, qd = self.get_state()
        return foot_kinematics(q, qd, self.dynamics.s0)

    def foot_grf(self) -> np.ndarray:
        return self._last_grf.copy()

    def joint_forces(self) -> np.ndarray:
        return self._last_jf.copy()

    def _guards(self, slides: Slides, modes):
        """One event function per foot, by its state (see :class:`bipedbench.core.contact.ContactLaw`).

        In contact: min(δ, F) down through 0 (lift-off), F the normal law's argument (Hunt–Crossley:
        k·δ·(1 + d·δ̇), zero at δ = 0 or at 1 + d·δ̇ = 0); armed: the same up through 0
        (touchdown); disarmed: its lead over the other foot along the ground up through 0.
        """
        foot = self.dynamics.foot
        events = []
        for i in (0, 1):
            if modes[i] == DISARMED:
                def guard(t, y, i=i):
                    return foot(i, t, y, slides)[2] - foot(1 - i, t, y, slides)[2]
            else:
                def guard(t, y, i=i):
                    delta, fn, _ = foot(i, t, y, slides)
                    return min(delta, fn)
            guard.terminal = True
            guard.direction = -1.0 if modes[i] == IN_CONTACT else 1.0
            events.append(guard)
        return events

    def _initial_modes(self, t: float, y, slides: Slides) -> list[int]:
        if not self.contact_on:
            return [ARMED, ARMED]
        feet = [self.dynamics.foot(i, t, y, slides) for i in (0, 1)]
        modes = []
        for i in (0, 1):
            delta, fn, along = feet[i]
            if delta > 0 and fn > 0:
                modes.append(IN_CONTACT)
            else:
                ahead = not self.gated or along >= feet[1 - i][2]
                modes.append(ARMED if ahead else DISARMED)
        return released(modes, feet[0][2], feet[1][2]) if self.release else modes

    def _release(self, before: list[int], modes: list[int], slides: Slides) -> None:
        """The ``release`` rule after this instant's switches (``before``: the modes before
        them): a foot behind the one that just touched down leaves the ground, logged."""
        along = [self.dynamics.foot(i, self.t, self.y, slides)[2] for i in (0, 1)]
        for i, mode in enumerate(released(modes, along[0], along[1], before)):
            if mode != modes[i]:
                was_on = modes[i] == IN_CONTACT
                modes[i] = mode
                self._log_switch(i, was_on, modes, slides)

    def _crossed(self, i: int, modes: list[int], slides: Slides, t_prev: float, y_prev) -> bool:
        """Whether foot i's guard went from its near side at ``t_prev`` (the last step's start) to
        zero or beyond now: a switch in the same instant as the other foot's (a symmetric drop),
        which the solver, stopping at the first terminal event, does not report."""
        guard = self._guards(slides, modes)[i]
        return (guard(t_prev, y_prev) * guard.direction < 0.0
                and guard(self.t, self.y) * guard.direction >= 0.0)

    def _switch(self, i: int, modes: list[int], slides: Slides) -> None:
        """Foot i's state after its event at the current time."""
        delta, fn, along = self.dynamics.foot(i, self.t, self.y, slides)
        if modes[i] == IN_CONTACT:
            other = self.dynamics.foot(1 - i, self.t, self.y, slides)[2]
            modes[i] = ARMED if (not self.gated or along >= other) else DISARMED
        elif modes[i] == ARMED:
            modes[i] = IN_CONTACT
        else:
            modes[i] = IN_CONTACT if min(delta, fn) > 0 else ARMED

    def _log_switch(self, i: int, was_on: bool, modes: list[int], slides: Slides) -> None:
        on = modes[i] == IN_CONTACT
        if on == was_on:
            return
        force = self.dynamics.foot_force(i, self.t, self.y, slides) if on else (0.0, 0.0)
        self._switches.append((self.t, i, "on" if on else "off", force))
        if on:
            self._touched.append(i)

    def _log_peaks(self, sol, t0: float, t1: float, slides: Slides) -> None:
        """The largest normal and vertical forces within ``PEAK_WINDOW_S`` after each touchdown
        at ``t0``, from the dense solution on a fine grid (a Kelvin–Voigt touchdown force peaks within
        a fraction of a millisecond, between any samples)."""
        ts = np.linspace(t0, min(t0 + PEAK_WINDOW_S, t1), PEAK_POINTS)
        ys = sol.sol(ts).T
        for i in self._touched:
            forces = [self.dynamics.foot_force(i, t, y, slides) for t, y in zip(ts, ys, strict=True)]
            fn = [fx * self.dynamics.nx + fz * self.dynamics.nz for fx, fz in forces]
            for k in {int(np.argmax(fn)), int(np.argmax([fz for _, fz in forces]))}:
                self._switches.append((float(ts[k]), i, "peak", forces[k]))
        self._touched = []

    def contact_switches(self) -> list[tuple[float, int, str, tuple[float, float]]]:
        """Every foot's contact switches so far and the force peaks after touchdowns:
        (t s, foot, "on" | "off" | "peak", (F_x, F_z) N)."""
        return list(self._switches)

    def integrate(
        self, slides: Slides, t_samples: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Integrate from the current time to ``t_samples[-1]``; values at each sample.

        Returns q, qd (n, NQ), grf (n, 2, 2) and joint forces (n, 4) at the sample times. A
        program with exported parameters goes to the compiled solver (same answers), unless
        ``compiled`` is off; below is the readable definition.
        """
        t_samples = np.asarray(t_samples, dtype=float)
        params = self._kernel_params(slides)
        if params is not None:
            return self._integrate_compiled(slides, params, t_samples)
        from scipy.integrate import solve_ivp  # here: importing scipy.integrate takes ~1 s

        n = len(t_samples)
        ys = np.empty((n, 8))
        modes_at = np.empty((n, 2), dtype=bool)
        t_end = float(t_samples[-1])
        idx = 0
        if self._modes is None:
            self._modes = self._initial_modes(self.t, self.y, slides)
        modes = self._modes
        while idx < n and t_samples[idx] <= self.t + 1e-15:
            ys[idx], modes_at[idx] = self.y, [m == IN_CONTACT for m in modes]
            idx += 1
        max_step = MAX_STEP
        while self.t < t_end - 1e-15:
            sol = solve_ivp(
                self.dynamics.rhs(slides, modes), (self.t, t_end), self.y, method="DOP853",
                rtol=self.rtol, atol=self.atol, dense_output=True,
                events=self._guards(slides, modes) if self.contact_on else None,
                max_step=max_step,
            )
            if sol.status < 0:
                raise RuntimeError(f"reference integration failed at t={self.t:.6f}: {sol.message}")
            t_stop = float(sol.t[-1])
            if self._touched:
                self._log_peaks(sol, self.t, t_stop, slides)
            j = idx
            while j < n and t_samples[j] <= t_stop:
                j += 1
            if j > idx:
                ys[idx:j] = sol.sol(t_samples[idx:j]).T
                modes_at[idx:j] = [m == IN_CONTACT for m in modes]
            idx = j
            self.y = sol.y[:, -1].copy()
            self.t = t_stop
            if sol.status == 1:  # a contact switch: move that foot to its next state
                before = list(modes)
                for i in (0, 1):
                    if len(sol.t_events[i]) or self._crossed(i, modes, slides, sol.t[-2],
                                                             sol.y[:, -2]):
                        was_on = modes[i] == IN_CONTACT
                        self._switch(i, modes, slides)
                        self._log_switch(i, was_on, modes, slides)
                if self.release:
                    self._release(before, modes, slides)
            if not np.all(np.isfinite(self.y)):
                ys[idx:] = np.nan
                break
        else:  # samples within rounding after the last stop (an event at t_end): its state
            ys[idx:], modes_at[idx:] = self.y, [m == IN_CONTACT for m in modes]
        return self.dynamics.outputs(slides, t_samples, ys, modes_at)

    # --- the compiled solver ---------------------------------------------------------------
    def _kernel_params(self, slides) -> np.ndarray | None:
        """The program's parameters if the compiled solver is on and evaluates it, else None."""
        if not self._compiled:
            return None
        kind = type(slides)
        if getattr(kind, "kernel_evaluates", None) is not kind.__call__:
            return None  # the kernel evaluates only the program whose call it was written for
        return slides.kernel_params()

    def _integrate_compiled(self, slides, params: np.ndarray, t_samples: np.ndarray):
        """:meth:`integrate` by :func:`bipedbench.engines.reference_kernel.integrate`."""
        from bipedbench.engines.reference_dop853 import (
            EPS,
            EVENT_NO_CONVERGENCE,
            EVENT_SIGN,
            STEP_TOO_SMALL,
        )
        from bipedbench.engines.reference_events import BRENT_MAXITER
        from bipedbench.engines.reference_kernel import integrate
        from bipedbench.engines.reference_rhs import outputs, physics

        if self._physics is None:
            self._physics = physics(self.dynamics)
        if self._modes is None:
            self._modes = self._initial_modes(self.t, self.y, slides)
        if self.t < t_samples[-1] - 1e-15 and not np.all(np.isfinite(self.y)):
            raise ValueError("All components of the initial state `y0` must be finite.")
        modes = np.array(self._modes, dtype=np.int64)
        peaks = np.array([i in self._touched for i in (0, 1)], dtype=np.int64)
        y = self.y.copy()
        status, t, ys, on_at, recs = integrate(
            self.t, y, modes, peaks, t_samples, params, self._physics, self.contact_on,
            2 if self.release else int(self.gated),
            self.setup.fixed_hip, max(self.rtol, 100 * EPS), self.atol, MAX_STEP)
        self.t, self.y = float(t), y
        self._modes = [int(m) for m in modes]
        self._touched = [i for i in (0, 1) if peaks[i]]
        self._switches.extend(_switch_entries(recs))
        if status == STEP_TOO_SMALL:
            raise RuntimeError(f"reference integration failed at t={self.t:.6f}: Required step "
                               "size is less than spacing between numbers.")
        if status == EVENT_SIGN:
            raise ValueError("f(a) and f(b) must have different signs")
        if status == EVENT_NO_CONVERGENCE:
            raise RuntimeError(f"Failed to converge after {BRENT_MAXITER} iterations")
        return outputs(t_samples, ys, on_at, params, self._physics, self.setup.fixed_hip)

    # --- the two ways the driver advances an engine --------------------------------------
    def advance(self, program, t_samples: np.ndarray):
        """Integrate the gait ``program`` (a JointProgram) to the sample times."""
        out = self.integrate(program, t_samples)
        self.slides_pos, self.slides_vel, _ = program(self.t)
        self._last_grf, self._last_jf = out[2][-1], out[3][-1]
        return out

    def step(self, target_pos, target_vel, foot_forces) -> None:
        """Advance one dt with the slides on a cubic Hermite to the targets.

        The shared law acts continuously inside the step; ``foot_forces`` is not used.
        """
        dt = self.setup.dt
        t0 = self.t
        p0, v0 = self.slides_pos.copy(), self.slides_vel.copy()
        p1, v1 = np.asarray(target_pos, float), np.asarray(target_vel, float)

        def hermite(t: float):
            s = (t - t0) / dt
            h00, h10, h01, h11 = 2*s**3 - 3*s**2 + 1, s**3 - 2*s**2 + s, -2*s**3 + 3*s**2, s**3 - s**2
            d00, d10, d01, d11 = 6*s**2 - 6*s, 3*s**2 - 4*s + 1, -6*s**2 + 6*s, 3*s**2 - 2*s
            a00, a10, a01, a11 = 12*s - 6, 6*s - 4, -12*s + 6, 6*s - 2
            pos = h00 * p0 + h10 * dt * v0 + h01 * p1 + h11 * dt * v1
            vel = (d00 * p0 + d10 * dt * v0 + d01 * p1 + d11 * dt * v1) / dt
            acc = (a00 * p0 + a10 * dt * v0 + a01 * p1 + a11 * dt * v1) / dt**2
            return pos, vel, acc

        _, _, grf, jf = self.integrate(hermite, np.array([t0, t0 + dt]))
        self.slides_pos, self.slides_vel = p1.copy(), v1.copy()
        self._last_grf, self._last_jf = grf[0], jf[0]


def _switch_entries(recs: np.ndarray) -> list[tuple[float, int, str, tuple[float, float]]]:
    """The compiled solver's switch records as :meth:`ReferenceEngine.contact_switches` entries,
    each touchdown's two peaks (normal, vertical force) in the readable solver's order."""
    from bipedbench.engines import reference_kernel as rk

    out = []
    for r, row in enumerate(recs):
        t, foot, kind = float(row[0]), int(row[1]), int(row[2])
        if kind in (rk.ON, rk.OFF):
            out.append((t, foot, "on" if kind == rk.ON else "off", (float(row[3]), float(row[4]))))
        elif kind == rk.PEAK_Z:
            by_n = recs[r - 1]
            for k in {int(by_n[5]), int(row[5])}:
                src = by_n if k == int(by_n[5]) else row
                out.append((float(src[0]), foot, "peak", (float(src[3]), float(src[4]))))
    return out
