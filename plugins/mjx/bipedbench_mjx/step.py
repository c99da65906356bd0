"""One engine step as a pure JAX function of flat float64 vectors (jit- and vmap-able).

``y = (qpos, qvel, qacc_warmstart)`` in MuJoCo's qpos order (3·nq floats); the inputs
``u = (target knee0, knee1, ankle0, ankle1 (m), F0x, F0z, F1x, F1z (N, world), hip x, z (m))``;
the outputs ``(slide forces (4) N, ground force on each foot (x, z) (4) N world)``: in native
mode the floor's force on each foot, Σ over its contacts of frameᵀ·(f_n, f_t1, f_t2) (the
contact rows' forces in the contact frame, whose normal points from the floor to the foot),
otherwise the applied forces.
"""

from __future__ import annotations

from collections.abc import Callable

import jax.numpy as jnp

from bipedbench_mjx.jaxsetup import jax, mjx
from bipedbench_mjx.model import MjxModel

NU = 10  #: length of the input vector u
NOUT = 8  #: length of the output vector

Step = Callable[[jax.Array, jax.Array], tuple[jax.Array, jax.Array]]
ModelStep = Callable[[mjx.Model, jax.Array, jax.Array], tuple[jax.Array, jax.Array]]


def make_step(model: MjxModel, native: bool, fixed_hip: bool) -> Step:
    """``step(y, u) -> (y⁺, out)`` on ``model`` (:func:`make_model_step` with its ``mx``)."""
    step, mx = make_model_step(model, native, fixed_hip), model.mx
    return lambda y, u: step(mx, y, u)


def make_model_step(model: MjxModel, native: bool, fixed_hip: bool) -> ModelStep:
    """``step(mx, y, u) -> (y⁺, out)`` on ``mx``, a device model of ``model``'s structure (its
    numbers may differ, e.g. the time step: the batched rollout vmaps over them): slide targets
    into the equality rows' data, the foot forces into ``xfrc_applied`` of the foot bodies (their
    COM is the foot point), then ``mjx.step``."""
    nq = model.mj.nq
    data0 = mjx.make_data(model.mx)
    feet = jnp.array(model.feet)
    fxz = jnp.array([0, 2])
    foot1 = model.foot_geoms[1]

    def step(mx: mjx.Model, y: jax.Array, u: jax.Array) -> tuple[jax.Array, jax.Array]:
        m = mx.replace(eq_data=mx.eq_data.at[:4, 0].set(u[:4]))
        if fixed_hip:
            hip = jnp.stack([u[8], 0.0, u[9]])
            m = m.replace(body_pos=m.body_pos.at[model.hip].set(hip))
        forces = u[4:8].reshape(2, 2)
        d = data0.replace(qpos=y[:nq], qvel=y[nq:2 * nq], qacc_warmstart=y[2 * nq:],
                          xfrc_applied=data0.xfrc_applied.at[feet[:, None], fxz[None, :]].set(forces))
        d = mjx.step(m, d)
        grf = _contact_grf(d, foot1) if native else u[4:8]
        y1 = jnp.concatenate([d.qpos, d.qvel, d.qacc_warmstart])
        return y1, jnp.concatenate([d._impl.efc_force[:4], grf])

    return step


def _contact_grf(d: mjx.Data, foot1: int) -> jax.Array:
    """(F0x, F0z, F1x, F1z) N, world: the floor's force on each foot from the contact rows."""
    con = d._impl.contact
    rows = d._impl.efc_force[con.efc_address[:, None] + jnp.arange(3)]  # (ncon, 3), contact frame
    world = jnp.einsum("ci,cij->cj", rows, con.frame)
    on1 = (con.geom[:, 1] == foot1)[:, None]
    per_foot = jnp.stack([jnp.sum(jnp.where(on1, 0.0, world), axis=0),
                          jnp.sum(jnp.where(on1, world, 0.0), axis=0)])
    return per_foot[:, ::2].reshape(4)


__all__ = ["NOUT", "NU", "ModelStep", "Step", "make_model_step", "make_step"]
