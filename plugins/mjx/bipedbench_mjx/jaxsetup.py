"""JAX as the plugin uses it: float64 on (``jax_enable_x64``, set here before any array is made)
and ``mujoco.mjx`` imported with its stdout muted (MJX 4.2 prints "Failed to import warp" on
stdout when its optional Warp backend is missing, which would corrupt ``--json`` output).

Every module of the plugin that makes JAX arrays takes ``jax`` and ``mjx`` from here, so the
registry can list the engine without importing JAX at all.
"""

import contextlib
import io

import jax

jax.config.update("jax_enable_x64", True)

with contextlib.redirect_stdout(io.StringIO()):
    from mujoco import mjx

__all__ = ["jax", "mjx"]
