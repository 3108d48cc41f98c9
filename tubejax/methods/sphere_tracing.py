"""`sphere_tracing`: Hart (1996) sphere tracing against the distance to the tube.

For a point P outside the tube (the union of balls B(p(t), r(t))) its distance to the
tube is D(P) = min_t |P - p(t)| - r(t), because the distance to a union is the least
distance to a member. `distance` evaluates it on the quadratic sub-segment: the stationary
points of |P - p(t)|^2 (a cubic, `quartic.cubic_roots`) and the ends are candidates, and the
best one is refined by one Newton step on d/dt (|P - p| - r) (exact for constant radius,
close otherwise). March x <- x + D(x) from where the ray enters the sub-segment's bounding
sphere; `iterations` is the number of steps. A ray starting inside (D < 0) marches by -D,
a lower bound of the distance to the boundary from inside, to the exit.

A hit is declared where |D| < `TOLERANCE` * (largest radius) after the last step, so rays
passing closer than that are false hits, and rays grazing the tube converge slowly (the
method's known weakness, as in Reina et al. 2006). GLSL twin: glsl/sphere_tracing.glsl.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from .._constants import FAR, ITERATIONS, SCALE_FLOOR, SPHERE_TRACING_CUBIC, SPHERE_TRACING_TOLERANCE
from .._intersect import hit_record, ray_space
from .._poly import bezier_to_monomial, poly_derivative, poly_eval, poly_mul
from .quartic import _quadratic_any, cubic_roots

#: Hit threshold on |D| relative to the sub-segment's largest radius (`_constants.SPHERE_TRACING_TOLERANCE`).
TOLERANCE: float = SPHERE_TRACING_TOLERANCE


def closest_candidates(qm, px):
    """Parameters in [0, 1] where |P - p(t)|^2 is stationary (P = (px, 0, 0)), plus 0 and 1: `(5,)`."""
    u = qm.at[0, 0].add(-px)
    dq = poly_derivative(qm)
    w = sum(poly_mul(u[:, a], dq[:, a]) for a in range(3))  # (p - P) . p', degree 3
    lead = w[3]
    big = jnp.maximum(jnp.max(jnp.abs(w)), SCALE_FLOOR)
    cubic = jnp.abs(lead) > SPHERE_TRACING_CUBIC * big
    x3, v3 = cubic_roots(w[2] / jnp.where(cubic, lead, 1.0), w[1] / jnp.where(cubic, lead, 1.0), w[0] / jnp.where(cubic, lead, 1.0))
    x2, v2 = _quadratic_any(w[:3])
    x = jnp.where(cubic, x3, jnp.concatenate([x2, x2[:1]]))
    v = jnp.where(cubic, v3, jnp.concatenate([v2, jnp.zeros_like(v2[:1])]))
    x = jnp.where(v & jnp.isfinite(x), jnp.clip(x, 0.0, 1.0), 0.0)
    return jnp.concatenate([x, jnp.array([0.0, 1.0], x.dtype)])


def distance(qm, rm, px):
    """`(D, t)`: distance estimate from (px, 0, 0) to the tube and the parameter that gives it."""

    def psi(t):
        p = poly_eval(qm, t)
        return jnp.sqrt((p[0] - px) ** 2 + p[1] ** 2 + p[2] ** 2) - poly_eval(rm, t)

    cand = closest_candidates(qm, px)
    vals = jax.vmap(psi)(cand)
    k = jnp.argmin(vals)
    t0 = cand[k]
    d1 = jax.grad(psi)
    d2 = jax.grad(d1)
    curv = d2(t0)
    t1 = jnp.clip(t0 - d1(t0) / jnp.where(curv > 0, curv, 1.0), 0.0, 1.0)
    t1 = jnp.where(curv > 0, t1, t0)
    v1 = psi(t1)
    better = v1 < vals[k]
    return jnp.where(better, v1, vals[k]), jnp.where(better, t1, t0)


def intersect(origin, direction, control, control_radius, control_color=None, *, iterations=ITERATIONS, near=0.0):
    """`tubejax.intersect` by sphere tracing (same inputs/outputs; `iterations` = steps)."""
    dtype = jnp.result_type(origin, direction, control, control_radius)
    origin, direction = origin.astype(dtype), direction.astype(dtype)
    control, control_radius = control.astype(dtype), control_radius.astype(dtype)
    q, r, frame, offset, scale = ray_space(origin, direction, control, control_radius)
    qm, rm = bezier_to_monomial(q), bezier_to_monomial(r)
    # Bounding sphere (the curve lies in its control points' hull).
    c = jnp.mean(q, axis=0)
    big_r = jnp.max(jnp.linalg.norm(q - c, axis=1)) + jnp.max(jnp.abs(r))
    disc = big_r * big_r - c[1] * c[1] - c[2] * c[2]
    half = jnp.sqrt(jnp.maximum(disc, 0.0))
    x_out = c[0] + half
    near_n = (jnp.asarray(near, dtype) - offset) / scale
    x0 = jnp.maximum(c[0] - half, near_n)
    d0, _ = distance(qm, rm, x0)
    sign = jnp.where(d0 < 0, -1.0, 1.0).astype(dtype)

    def body(_, x):
        d, _ = distance(qm, rm, x)
        return jnp.where(x <= x_out, x + sign * d, x)

    x = jax.lax.fori_loop(0, iterations, body, x0)
    d, tt = distance(qm, rm, x)
    tol = TOLERANCE * jnp.max(jnp.abs(r))
    hit = (disc > 0) & (near_n <= x_out) & (x <= x_out) & (jnp.abs(d) < tol)
    x = jnp.where(hit, x, FAR)
    return hit_record(qm, frame, offset, scale, x, tt, hit, control_color)
