"""Step-to-step feedback: the gait's ankle program re-set once per step at the Poincaré section.

The section is the clock at t = k·T_step (mid-stance of the stance leg, see
:mod:`bipedbench.analysis.stepmap`), where the walker's section state is

    s = (h, φ0, φ1, ẋ, ż, φ̇0, φ̇1)

(hip distance from the ground line m, leg angles rad, hip velocity m/s, leg rates rad/s), legs
relabelled so that leg 0 is the stance leg. The inputs are changes u = (Δa_c, Δa_s) (m) of the
ankle program's cosine and sine coefficients: with a_c = A cos ψ, a_s = A sin ψ the program
a_i(t) = A cos(ω t + ψ + iπ) is a_c cos(ω t + iπ) − a_s sin(ω t + iπ), linear in u, so a
change of A and ψ together is one linear input. The input chosen at section k is blended in
over step k with the quintic smoothstep b(τ), τ = (t − kT)/T (b, b', b'' zero at τ = 0 and
b = 1, b' = b'' = 0 at τ = 1), from the previous step's: the slide program stays continuous
in position, velocity and acceleration. So one step depends on (s_k, u_{k−1}, u_k) and the
controller's state is x_k = (s_k − s*, u_{k−1}):

    u_k = −K x_k  (each component clipped to ±limit)

with K from a discrete LQR on the step map's Jacobian about the fixed point s* (see
:mod:`bipedbench.studies.tuning.control`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from bipedbench.core.config import num, positive
from bipedbench.core.errors import SpecError
from bipedbench.core.spec import BipedSpec, Terrain
from bipedbench.core.state import PHI0, PHI1, X, Z
from bipedbench.scenarios.gait import Gait, JointProgram

NS = 7  #: section state size
NU = 2  #: inputs (Δa_c, Δa_s)
NX = NS + NU  #: controller state (s − s*, u_prev)
CONTROL_KINDS = ("open-loop", "step-to-step")


@dataclass(frozen=True)
class Control:
    """The ``[control]`` table: open loop (the paper's), or step-to-step feedback.

    ``section`` is the fixed point s* (7,), ``gain`` the LQR gain K (2 × 9, row-major) on
    x = (s − s*, u_prev), ``jacobian`` the step map's Jacobian it was designed on,
    [∂P/∂s | ∂P/∂u_prev | ∂P/∂u] (7 × 11, row-major), kept so the closed loop can be checked.
    """

    kind: str = field(default="open-loop", metadata={
        "choices": CONTROL_KINDS, "doc": "open-loop (the paper's) or step-to-step feedback"})
    section: tuple[float, ...] = field(default=(), metadata={
        "length": NS, "doc": "fixed point s* = (h, phi0, phi1, xd, zd, phi0d, phi1d)"})
    gain: tuple[float, ...] = field(default=(), metadata={
        "length": NU * NX, "doc": "LQR gain K (2 x 9, row-major), m per unit of x"})
    jacobian: tuple[float, ...] = field(default=(), metadata={
        "length": NS * (NX + NU), "doc": "[dP/ds | dP/du_prev | dP/du] (7 x 11, row-major)"})
    limit: float = num(0.01, positive(0.05, "m"), "m, largest change of each ankle coefficient")

    def __post_init__(self) -> None:
        if self.kind == "step-to-step":
            for name in ("section", "gain"):
                if not getattr(self, name):
                    raise SpecError(name, [], "must be given for kind = step-to-step")

    @property
    def closed_loop(self) -> bool:
        return self.kind == "step-to-step"

    @property
    def K(self) -> np.ndarray:
        return np.array(self.gain).reshape(NU, NX)

    def multipliers(self) -> np.ndarray:
        """Closed-loop multipliers |eig(A − B K)| of the stored Jacobian, largest first."""
        if not self.jacobian:
            return np.array([])
        return closed_loop_multipliers(np.array(self.jacobian).reshape(NS, NX + NU), self.K)


def augmented(jacobian: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(A, B) of the controller state x = (s − s*, u_prev) from [∂P/∂s | ∂P/∂u_prev | ∂P/∂u]."""
    A = np.zeros((NX, NX))
    A[:NS, :NS] = jacobian[:, :NS]
    A[:NS, NS:] = jacobian[:, NS:NX]
    B = np.zeros((NX, NU))
    B[:NS] = jacobian[:, NX:]
    B[NS:] = np.eye(NU)
    return A, B


def closed_loop_multipliers(jacobian: np.ndarray, K: np.ndarray) -> np.ndarray:
    A, B = augmented(jacobian)
    return np.sort(np.abs(np.linalg.eigvals(A - B @ K)))[::-1]


def section_state(q: np.ndarray, qd: np.ndarray, ground: Terrain) -> np.ndarray:
    """Section state (7,) of (q, qd), without relabelling."""
    nx, nz = ground.normal
    return np.array([q[X] * nx + q[Z] * nz, q[PHI0], q[PHI1], qd[X], qd[Z], qd[PHI0], qd[PHI1]])


def swap(s: np.ndarray) -> np.ndarray:
    """Relabel the legs of a section state (leg 1 → stance)."""
    return np.asarray(s, float)[..., [0, 2, 1, 3, 4, 6, 5]]


def _blend(tau: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Quintic smoothstep b(τ) and its τ-derivatives."""
    t2 = tau * tau
    return (t2 * tau * (10 - 15 * tau + 6 * t2), 30 * t2 * (1 - 2 * tau + t2),
            60 * tau * (1 - 3 * tau + 2 * t2))


class SteppedProgram(JointProgram):
    """A joint program whose ankle coefficients change by u_k from section k on, blended over
    the step (see the module docstring). ``inputs[k]`` is u_k (m); steps without one keep 0."""

    def __init__(self, gait: Gait, spec: BipedSpec, ground: Terrain):
        super().__init__(gait, spec, ground)
        self.period = gait.T_step
        self.inputs: dict[int, np.ndarray] = {}

    def set_input(self, k: int, u: np.ndarray) -> None:
        self.inputs[k] = np.asarray(u, float)

    def _deltas(self, t: np.ndarray):
        k = np.floor(t / self.period + 1e-9).astype(int)
        tau = np.clip(t / self.period - k, 0.0, 1.0)
        zero = np.zeros(NU)
        u_now = np.array([self.inputs.get(int(j), zero) for j in k])
        u_prev = np.array([self.inputs.get(int(j) - 1, zero) for j in k])
        b, b1, b2 = _blend(tau)
        jump = u_now - u_prev
        T = self.period
        d = u_prev + jump * b[:, None]
        return d, jump * (b1 / T)[:, None], jump * (b2 / T**2)[:, None]

    def _ankle_delta(self, t: np.ndarray):
        """Position, velocity and acceleration changes (n, 2) of the two ankles at times t."""
        (dc, ds), (dc1, ds1), (dc2, ds2) = (x.T for x in self._deltas(t))
        w = self.omega
        ph = w * t[:, None] + np.array([0.0, math.pi])
        c, s = np.cos(ph), np.sin(ph)
        dc, ds, dc1, ds1, dc2, ds2 = (v[:, None] for v in (dc, ds, dc1, ds1, dc2, ds2))
        pos = dc * c - ds * s
        vel = dc1 * c - ds1 * s - w * (dc * s + ds * c)
        acc = dc2 * c - ds2 * s - 2 * w * (dc1 * s + ds1 * c) - w * w * (dc * c - ds * s)
        return pos, vel, acc

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        pos, vel, acc = super().__call__(t)
        if self.inputs:
            dp, dv, da = self._ankle_delta(np.array([float(t)]))
            pos[2:] += dp[0]
            vel[2:] += dv[0]
            acc[2:] += da[0]
        return pos, vel, acc

    def kernel_params(self) -> np.ndarray:
        """:meth:`JointProgram.kernel_params` with the period T (s) and the inputs: n steps from k0
        on, then u_k0, u_k0+1, … (m, 2 each; zero for a step without one)."""
        params = super().kernel_params()
        params[6] = self.period
        if not self.inputs:
            return params
        k0, k1 = min(self.inputs), max(self.inputs)
        table = np.zeros((k1 - k0 + 1, NU))
        for k, u in self.inputs.items():
            table[k - k0] = u
        params[7:] = len(table), k0
        return np.concatenate([params, table.ravel()])

    kernel_evaluates = __call__  #: see :attr:`JointProgram.kernel_evaluates`

    def arrays(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        pos, vel = super().arrays(t)
        if self.inputs:
            dp, dv, _ = self._ankle_delta(np.asarray(t, float))
            pos[:, 2:] += dp
            vel[:, 2:] += dv
        return pos, vel


class StepToStep(SteppedProgram):
    """A :class:`SteppedProgram` whose input at each section is u_k = −K (s_k − s*, u_{k−1}),
    clipped to ±``control.limit``. ``log`` holds (k, |s_k − s*|_max, u_k) per section."""

    def __init__(self, gait: Gait, spec: BipedSpec, ground: Terrain, control: Control):
        super().__init__(gait, spec, ground)
        self.control = control
        self.ground = ground
        self.s_star = np.array(control.section)
        self.K = control.K
        self.log: list[tuple[int, float, float, float]] = []

    def at_section(self, k: int, q: np.ndarray, qd: np.ndarray) -> None:
        """Choose step k's input from the state at t = k·T_step."""
        s = section_state(q, qd, self.ground)
        if k % 2:
            s = swap(s)
        u_prev = self.inputs.get(k - 1, np.zeros(NU))
        dev = s - self.s_star
        if not np.all(np.isfinite(dev)):
            return
        u = np.clip(-self.K @ np.concatenate([dev, u_prev]), -self.control.limit,
                    self.control.limit)
        self.set_input(k, u)
        self.log.append((k, float(np.max(np.abs(dev))), float(u[0]), float(u[1])))


def section_dt(period: float, dt: float, every: int, continuous: bool) -> float:
    """The engine step (s) of a controlled run: T_step / N, so that each section falls on an
    engine step (N nearest T_step / dt), and for a continuous engine, advanced sample to
    sample, on a recorded sample too (N a multiple of ``every`` engine steps per sample)."""
    unit = every if continuous else 1
    return period / (unit * max(1, round(period / (unit * dt))))


__all__ = ["CONTROL_KINDS", "Control", "NS", "NU", "NX", "SteppedProgram", "StepToStep",
           "augmented", "closed_loop_multipliers", "section_dt", "section_state", "swap"]
