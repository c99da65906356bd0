"""The shared contact law of :mod:`bipedbench.core.contact` in JAX, for the batched rollout's scan.

The same equations as :meth:`bipedbench.core.contact.ContactLaw.force` (explicit friction) on both
feet at once: δ = −p·n, v_n = v·n, v_t = v·t, F_n = δ·(k − k_d·v_n) − c·v_n where δ > 0 and
that is > 0, else 0; F_t = −μ·F_n·tanh(v_t/v_eps); F = F_n·n + F_t·t (N, world frame), with
(k, c, k_d) from :func:`bipedbench.core.contact.normal_terms`. The stateful parts of the law (implicit
friction, the ``ahead`` touchdown rule) are not ported: :func:`check_supported` says so.
"""

from __future__ import annotations

from collections.abc import Callable

import jax.numpy as jnp
import numpy as np
from bipedbench.core.contact import normal_terms
from bipedbench.core.errors import Unsupported
from bipedbench.core.spec import ContactParams, Ground

from bipedbench_mjx.jaxsetup import jax

Law = Callable[[jax.Array, jax.Array], tuple[jax.Array, jax.Array, jax.Array]]


def check_supported(params: ContactParams) -> None:
    """Raise :class:`Unsupported` for the parts of the law the JAX port does not have."""
    if params.friction != "explicit":
        raise Unsupported("mjx batch: only the explicit friction of the shared law is ported to JAX")
    if params.touchdown != "anywhere":
        raise Unsupported("mjx batch: the 'ahead' touchdown rule is not ported to JAX")


def law_terms(params: ContactParams, ground: Ground) -> np.ndarray:
    """The law's numbers for :func:`shared_law`: (k N/m, c N s/m, k_d N s/m², μ, v_eps m/s,
    n_x, n_z), n the ground's unit normal (world x, z)."""
    check_supported(params)
    k, c, kd = normal_terms(params)
    return np.array([k, c, kd, params.mu, params.v_eps, *ground.normal], float)


def shared_law(terms: jax.Array, pos: jax.Array,
               vel: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
    """``(F (2, 2) N, F_n (2,) N, δ (2,) m)`` for feet at ``pos`` (2, 2) m moving at ``vel``
    (2, 2) m/s, world (x, z), under the law of ``terms`` (:func:`law_terms`)."""
    k, c, kd, mu, v_eps, nx, nz = (terms[i] for i in range(7))
    delta = -(pos[:, 0] * nx + pos[:, 1] * nz)
    vn = vel[:, 0] * nx + vel[:, 1] * nz
    raw = delta * (k - kd * vn) - c * vn
    fn = jnp.where((delta > 0.0) & (raw > 0.0), raw, 0.0)
    vt = vel[:, 0] * nz - vel[:, 1] * nx
    ft = -mu * fn * jnp.tanh(vt / v_eps)
    return jnp.stack([fn * nx + ft * nz, fn * nz - ft * nx], axis=1), fn, delta


def make_law(params: ContactParams, ground: Ground) -> Law:
    """``law(pos, vel)``: :func:`shared_law` with the terms of ``params`` on ``ground``."""
    terms = jnp.asarray(law_terms(params, ground))
    return lambda pos, vel: shared_law(terms, pos, vel)


def feet(q: jax.Array, qd: jax.Array, s0: float) -> tuple[jax.Array, jax.Array]:
    """World positions and velocities (2, 2) of both feet from the state (q, qd) in
    :mod:`bipedbench.core.state` order (the kinematics of :func:`bipedbench.core.state.feet_flat`)."""
    phi, w = q[2:4], qd[2:4]
    s, sd = s0 + q[4:6] + q[6:8], qd[4:6] + qd[6:8]
    sp, cp = jnp.sin(phi), jnp.cos(phi)
    pos = jnp.stack([q[0] + s * sp, q[1] - s * cp], axis=1)
    vel = jnp.stack([qd[0] + sd * sp + s * cp * w, qd[1] - sd * cp + s * sp * w], axis=1)
    return pos, vel


__all__ = ["Law", "check_supported", "feet", "law_terms", "make_law", "shared_law"]
