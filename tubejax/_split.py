"""Hermite segment -> two quadratic Bezier sub-segments (paper Sect. 3.2)."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float, Int

from ._constants import SPLIT_CONSTANT
from ._model import Tubes


class SubSegments(eqx.Module):
    """Quadratic Bezier sub-segments, two per Hermite segment, in segment order.

    Sub-segment `2k` is the first half of segment `k`, `2k+1` the second half; the segment's
    curve parameter is `(half + t_local) / 2`. `control_values (S, 3, K)`: the tubes' scalar
    splines split alike (None when the tubes have none).
    """

    control: Float[Array, "S 3 3"]
    control_radius: Float[Array, "S 3"]
    control_color: Float[Array, "S 3 3"]
    segment: Int[Array, " S"]
    half: Int[Array, " S"]
    control_values: Float[Array, "S 3 K"] | None = None


def split_attribute(n_i, t_i, n_j, t_j, c=SPLIT_CONSTANT):
    """Control points `(2, 3, ...)` of the two quadratics for one attribute.

    a1 = n_i, a2 = n_i + c t_i, b2 = n_j - c t_j, b3 = n_j and a3 = b1 = (a2 + b2)/2 (C1 joint).
    """
    a2 = n_i + c * t_i
    b2 = n_j - c * t_j
    m = 0.5 * (a2 + b2)
    return jnp.stack([jnp.stack([n_i, a2, m]), jnp.stack([m, b2, n_j])])


def split(tubes: Tubes, c: float = SPLIT_CONSTANT) -> SubSegments:
    """Split every segment of `tubes` into two quadratic sub-segments with constant `c`.

    Default `c = 0.25`: the unique constant that keeps the cubic's end tangents and its
    midpoint (see `tubejax._constants.SPLIT_CONSTANT`); the paper's 1/3 does neither.
    """
    i, j = tubes.segments[:, 0], tubes.segments[:, 1]
    c = jnp.asarray(c, tubes.position.dtype)
    sp = jax.vmap(split_attribute, in_axes=(0, 0, 0, 0, None))
    p = sp(tubes.position[i], tubes.tangent[i], tubes.position[j], tubes.tangent[j], c)
    r = sp(tubes.radius[i], tubes.radius_tangent[i], tubes.radius[j], tubes.radius_tangent[j], c)
    if tubes.color is None:
        col = jnp.ones_like(p)
    else:
        col = sp(tubes.color[i], tubes.color_tangent[i], tubes.color[j], tubes.color_tangent[j], c)
    m = tubes.segments.shape[0]
    val = None
    if tubes.values is not None:
        val = sp(tubes.values[i], tubes.value_tangent[i], tubes.values[j], tubes.value_tangent[j], c).reshape(2 * m, 3, -1)
    seg = jnp.repeat(jnp.arange(m, dtype=jnp.int32), 2)
    half = jnp.tile(jnp.arange(2, dtype=jnp.int32), m)
    return SubSegments(
        control=p.reshape(2 * m, 3, 3),
        control_radius=r.reshape(2 * m, 3),
        control_color=col.reshape(2 * m, 3, 3),
        segment=seg,
        half=half,
        control_values=val,
    )


def hermite_eval(n_i, t_i, n_j, t_j, t):
    """The cubic Hermite curve itself at parameter `t` (for references and tests)."""
    t2, t3 = t * t, t * t * t
    h00 = 2 * t3 - 3 * t2 + 1
    h10 = t3 - 2 * t2 + t
    h01 = -2 * t3 + 3 * t2
    h11 = t3 - t2
    return h00 * n_i + h10 * t_i + h01 * n_j + h11 * t_j


def bezier2_eval(control, t):
    """Quadratic Bezier with control points `control (3, ...)` at `t`."""
    s = 1 - t
    return s * s * control[0] + 2 * s * t * control[1] + t * t * control[2]
