"""Least-squares fit of one chain to one polyline (kernel for one tube; batches via vmap).

Objective. For input points `p_k` with radii `r_k` and tolerances `tau_k`, minimise

    sum_k (d_k / tau_k)^2        d_k = min_u |p_k - C(u)|   (distance to the centre curve)

over node positions and tangents, then fit the radius nodes to `r_k` at the projected
parameters `u_k` (the radius does not move the projection, so it is a separate, linear
problem).

Method: Gauss-Newton (`optimistix.GaussNewton`) on tangent-distance residuals, with the
points' curve parameters re-projected at every evaluation (alternating projection folded
into the residual; Wang, Pottmann and Liu 2006, "Fitting B-spline curves to point clouds
by curvature-based squared distance minimization"). At every step

1. each point is projected onto the current curve (`_project.project`: coarse grid, then
   Newton), with gradients stopped: by the envelope theorem the distance's derivative
   with respect to the nodes does not involve the change of the projected parameter;
2. the residual is `w_k N_k (p_k - C(u_k))` with `w_k = 1 / tau_k` and
   `N_k = I - (1 - beta) t_k t_k^T`: the normal part of the residual and a fraction `beta`
   of the tangential part (`beta = 0` is pure tangent-distance minimisation, singular
   along the curve; `beta = 1` is point-distance minimisation, which converges slowly).
   The first and last point are pinned to the chain's ends (`pin_ends`); points projected
   onto an end keep the full residual (they lie beyond it);
3. a small ridge `sqrt(mu) (theta - theta_0)` towards the warm start keeps the normal
   equations positive definite for padded nodes and for segments with few points
   (relative weight `ridge^2` of the mean data weight: a bias far below the tolerance).

All data are in the tube's own normalised frame (see `_reduce`), so one set of constants
serves every scale.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import lineax as lx
import optimistix as optx
from jaxtyping import Array, Float, Int

from ._chain import Chain, attribute_at, point_and_derivatives, segment_of
from ._project import project


class FitConfig(eqx.Module):
    """Static settings of the chain fit (hashable: part of the compiled kernel)."""

    iterations: int = eqx.field(static=True, default=16)  # Gauss-Newton steps per fit
    grid: int = eqx.field(static=True, default=8)  # projection grid samples per segment
    newton_steps: int = eqx.field(static=True, default=2)  # projection Newton steps
    beta: float = eqx.field(static=True, default=0.03)  # tangential residual weight (0.01 unstable on noisy data, 0.1 slow)
    ridge: float = eqx.field(static=True, default=1e-3)  # ridge weight, relative


def _gauss_newton(rtol: float, atol: float):
    # Normal equations + Cholesky: the ridged systems are small and positive definite. On CPU,
    # XLA's batched QR is ~50x slower, and a block-tridiagonal solver (linear in the node
    # count) lost to this dense one at the node counts that occur (<= 32) when we tried it.
    return optx.GaussNewton(rtol=rtol, atol=atol, linear_solver=lx.Normal(lx.Cholesky()))


def _tolerances(dtype):
    return (1e-5, 1e-7) if jnp.dtype(dtype) == jnp.float32 else (1e-9, 1e-12)


def position_residual(y, args):
    """Weighted, projected residuals of the points at fixed parameters, plus the ridge."""
    position, tangent = y
    u, points, weight, projector, n_active, y_prev, sqmu = args
    c = jax.vmap(attribute_at, (None, None, None, 0))(position, tangent, n_active, u)
    res = weight[:, None] * jnp.einsum("kij,kj->ki", projector, points - c)
    return res, (sqmu * (position - y_prev[0]), sqmu * (tangent - y_prev[1]))


def _projectors(position, tangent, n_active, u, beta):
    _, dc, _ = jax.vmap(point_and_derivatives, (None, None, None, 0))(position, tangent, n_active, u)
    t = dc / jnp.maximum(jnp.linalg.norm(dc, axis=-1, keepdims=True), jnp.finfo(dc.dtype).tiny)
    eye = jnp.eye(3, dtype=dc.dtype)
    # A point projected onto an end of the chain lies beyond it: its residual is along the
    # tangent and must pull the end node, so it keeps the full residual.
    inner = ((u > 0) & (u < n_active - 1)).astype(dc.dtype)
    return eye - (inner * (1.0 - beta))[:, None, None] * t[:, :, None] * t[:, None, :]


def _sqmu(weight, ridge):
    # Ridge weight relative to the mean data weight, so it scales with the tolerance.
    valid = weight > 0
    mean_w2 = jnp.sum(jnp.where(valid, weight**2, 0.0)) / jnp.maximum(jnp.sum(valid), 1)
    return ridge * jnp.sqrt(mean_w2)


def hermite_design(u: Float[Array, " K"], n_nodes: int, n_active) -> Float[Array, "K 2N"]:
    """Design matrix of a Hermite attribute at parameters `u`: columns (value_i, tangent_i) per node."""
    s, t = jax.vmap(segment_of, (0, None))(u, n_active)
    t2, t3 = t * t, t * t * t
    basis = jnp.stack([2 * t3 - 3 * t2 + 1, t3 - 2 * t2 + t, -2 * t3 + 3 * t2, t3 - t2], axis=1)
    cols = jnp.stack([2 * s, 2 * s + 1, 2 * s + 2, 2 * s + 3], axis=1)
    rows = jnp.arange(u.shape[0])[:, None]
    return jnp.zeros((u.shape[0], 2 * n_nodes), u.dtype).at[rows, cols].add(basis)


def fit_attribute(
    value0: Float[Array, "N *C"],
    tangent0: Float[Array, "N *C"],
    u: Float[Array, " K"],
    data: Float[Array, "K *C"],
    weight: Float[Array, " K"],
    n_active: Int[Array, ""],
    ridge: float = 1e-3,
):
    """Least-squares Hermite attribute (node values and tangents) through `data` at `u`.

    Linear in the unknowns, so solved directly (normal equations, Cholesky), with the same
    relative ridge towards `(value0, tangent0)` as the position fit.
    """
    n = value0.shape[0]
    a = hermite_design(u, n, n_active) * weight[:, None]
    flat = lambda x: x.reshape(x.shape[0], -1)  # noqa: E731
    b = flat(data) * weight[:, None]
    y0 = jnp.stack([flat(value0), flat(tangent0)], axis=1).reshape(2 * n, -1)
    mu = _sqmu(weight, ridge) ** 2
    m = a.T @ a + mu * jnp.eye(2 * n, dtype=a.dtype)
    sol = jax.scipy.linalg.cho_solve(jax.scipy.linalg.cho_factor(m), a.T @ b + mu * y0).reshape(n, 2, -1)
    return sol[:, 0].reshape(value0.shape), sol[:, 1].reshape(tangent0.shape)


def pin_ends(u: Float[Array, " K"], weight: Float[Array, " K"], n_active) -> Float[Array, " K"]:
    """The first point sits at the chain's start and the last (real) point at its end.

    Without this the ends of the chain are free: no point projects onto an end segment that
    overshoots the data, so it can wander off (the distance of the points alone does not see
    it). Pinned, the end points pull the end nodes with their full residual.
    """
    k = jnp.arange(u.shape[0])
    last = jnp.max(jnp.where(weight > 0, k, 0))
    u = jnp.where(k == 0, 0.0, u)
    return jnp.where(k >= last, n_active - 1.0, u)


def projected_residual(y, args):
    """Position residuals with the points re-projected onto the current curve (gradients stopped)."""
    points, weight, n_active, y0, sqmu, config = args
    ys = jax.lax.stop_gradient(y)
    u = pin_ends(project(ys[0], ys[1], n_active, points, config.grid, config.newton_steps), weight, n_active)
    proj = _projectors(ys[0], ys[1], n_active, u, config.beta)
    return position_residual(y, (u, points, weight, proj, n_active, y0, sqmu))


def fit_chain(
    chain: Chain,
    points: Float[Array, "K 3"],
    radii: Float[Array, " K"],
    weight: Float[Array, " K"],
    n_active: Int[Array, ""],
    config: FitConfig = FitConfig(),
) -> tuple[Chain, Float[Array, " K"]]:
    """Fit one chain (warm start `chain`) to one polyline; returns the chain and the points'
    parameters `u (K,)`. `weight` is `1 / tau_k` for real points and 0 for padding."""
    rtol, atol = _tolerances(points.dtype)
    solver = _gauss_newton(rtol, atol)
    y0 = (chain.position, chain.tangent)
    sqmu = _sqmu(weight, config.ridge)
    sol = optx.least_squares(projected_residual, solver, y0, args=(points, weight, n_active, y0, sqmu, config), max_steps=config.iterations, throw=False)
    position, tangent = sol.value
    u = pin_ends(project(position, tangent, n_active, points, config.grid, config.newton_steps + 1), weight, n_active)
    radius, radius_tangent = fit_attribute(chain.radius, chain.radius_tangent, u, radii, weight, n_active, config.ridge)
    return Chain(position, tangent, radius, radius_tangent), u


@eqx.filter_jit
def fit_chains(chain: Chain, points, radii, weight, n_active, config: FitConfig):
    """`fit_chain` over a batch (leading axis on every array)."""
    return jax.vmap(fit_chain, in_axes=(0, 0, 0, 0, 0, None))(chain, points, radii, weight, n_active, config)
