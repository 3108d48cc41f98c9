"""The fitter's projection of points onto a chain: nearest of a coarse grid, then Newton.

This is the fitter's own, cheap estimate of each point's curve parameter. The reported
errors come from `tubejax.fit._measure` (dense sampling and golden-section search), so a
weak projection here can cost nodes but never hides an error.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float, Int

from ._chain import attribute_at, point_and_derivatives


def project_grid(position: Float[Array, "N 3"], tangent: Float[Array, "N 3"], n_active: Int[Array, ""], points: Float[Array, "K 3"], grid: int) -> Float[Array, " K"]:
    """Parameter of the nearest of `grid` samples per segment, for every point."""
    n_pad = position.shape[0]
    ug = jnp.arange((n_pad - 1) * grid + 1, dtype=points.dtype) / grid
    cg = jax.vmap(attribute_at, (None, None, None, 0))(position, tangent, n_active, ug)
    d2 = jnp.sum((points[:, None, :] - cg[None, :, :]) ** 2, axis=-1)
    d2 = jnp.where(ug[None, :] <= n_active - 1, d2, jnp.inf)
    return ug[jnp.argmin(d2, axis=1)]


def newton_project(position, tangent, n_active, points: Float[Array, "K 3"], u: Float[Array, " K"], steps: int, max_step: float) -> Float[Array, " K"]:
    """`steps` Newton steps on |p - C(u)|^2 / 2 per point, each clamped to `max_step` and to the chain.

    Where the second derivative is not positive (a maximum or inflection of the distance)
    the step falls back to Gauss-Newton (|C'|^2), which always descends.
    """

    def one(p, u):
        c, dc, ddc = point_and_derivatives(position, tangent, n_active, u)
        r = p - c
        g = -jnp.dot(r, dc)
        gn = jnp.dot(dc, dc)
        h = gn - jnp.dot(r, ddc)
        h = jnp.where(h > 1e-3 * gn, h, gn)
        step = jnp.where(h > 0, -g / jnp.where(h > 0, h, 1.0), 0.0)
        return jnp.clip(u + jnp.clip(step, -max_step, max_step), 0.0, n_active - 1.0)

    return jax.lax.fori_loop(0, steps, lambda _, u: jax.vmap(one)(points, u), u)


def project(position, tangent, n_active, points, grid: int, steps: int) -> Float[Array, " K"]:
    """Coarse grid, then Newton within a grid cell."""
    u = project_grid(position, tangent, n_active, points, grid)
    return newton_project(position, tangent, n_active, points, u, steps, 1.0 / grid)
