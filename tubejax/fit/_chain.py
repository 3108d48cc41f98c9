"""One tube as a chain of Hermite segments sharing their nodes, and its evaluation.

A chain of `n` active nodes has `n - 1` segments; node `i` and `i + 1` bound segment `i`.
The global curve parameter `u` runs over `[0, n - 1]`: segment `floor(u)` at local
`t = u - floor(u)` (the last node belongs to the last segment). Arrays are padded to a
fixed `N >= n` so that chains of different node counts share one compiled kernel; the
padded nodes are never evaluated.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float, Int

from .._split import hermite_eval


class Chain(eqx.Module):
    """Node data of one chain: `position (N,3)`, `tangent (N,3)` (dp/du), `radius (N,)`,
    `radius_tangent (N,)` (dr/du). Batches carry a leading axis."""

    position: Float[Array, "N 3"]
    tangent: Float[Array, "N 3"]
    radius: Float[Array, " N"]
    radius_tangent: Float[Array, " N"]


def segment_of(u: Float[Array, ""], n_active: Int[Array, ""]) -> tuple[Int[Array, ""], Float[Array, ""]]:
    """Segment index and local parameter of the global parameter `u` (clamped to the chain)."""
    s = jnp.clip(jnp.floor(u), 0, n_active - 2).astype(jnp.int32)
    return s, u - s


def attribute_at(value: Float[Array, "N *C"], tangent: Float[Array, "N *C"], n_active, u: Float[Array, ""]) -> Float[Array, "*C"]:
    """A Hermite attribute (position, radius, colour) of the chain at global parameter `u`."""
    s, t = segment_of(u, n_active)
    return hermite_eval(value[s], tangent[s], value[s + 1], tangent[s + 1], t)


def point_and_derivatives(position, tangent, n_active, u):
    """Curve point, dC/du and d2C/du2 at `u` (forward-mode derivatives of `attribute_at`)."""
    f = lambda uu: attribute_at(position, tangent, n_active, uu)  # noqa: E731
    df = lambda uu: jax.jvp(f, (uu,), (jnp.ones_like(uu),))  # noqa: E731
    (c, dc), (_, ddc) = jax.jvp(df, (u,), (jnp.ones_like(u),))
    return c, dc, ddc
