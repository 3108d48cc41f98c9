"""The orthonormal frame of a direction: the ray space of the kernel and the boxes' fallback axis.

GLSL twin: glsl/frame.glsl.
"""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, Float

from ._constants import FRAME_HELPER_THRESHOLD


def ray_frame(direction: Float[Array, "3"]) -> Float[Array, "3 3"]:
    """Rows: unit ray direction and two unit vectors completing a right-handed frame."""
    d = direction / jnp.linalg.norm(direction)
    # Helper axis: the world axis least aligned with d (never parallel to it).
    helper = jnp.where(jnp.abs(d[0]) < FRAME_HELPER_THRESHOLD, jnp.array([1.0, 0.0, 0.0], d.dtype), jnp.array([0.0, 1.0, 0.0], d.dtype))
    y = jnp.cross(d, helper)
    y = y / jnp.linalg.norm(y)
    z = jnp.cross(d, y)
    return jnp.stack([d, y, z])
