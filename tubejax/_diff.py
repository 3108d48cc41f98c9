"""Derivatives of ray / tube hits that do not go through the root search.

Every method finds the curve parameter t* of its hit with a search loop (bisection, Newton,
ITP, closed forms, sphere tracing) whose output is piecewise constant in the inputs: autodiff
through it gives t a zero derivative and the normal a wrong one. This module differentiates
*what is found*, not how: from the kernel's hit (t*, distance, hit) on one Bezier piece (3 or 4
control points) it recomputes the outputs from the real inputs, so that the forward values
stay exactly the kernel's (`sg(kernel) + (x - sg(x))`, sg = stop_gradient) and the
derivatives are those of the exact intersection next to t*.

Outline (`reevaluate`):
1. `_ray`: unit direction d, the origin moved along the ray to the foot of the piece's centre
   (float32 keeps its digits), and that offset l0.
2. `_jet`: on the piece, b(t) = d . (p(t) - o), u(t) = p(t) - o - b d, g(t) = r(t)^2 - |u|^2
   (the kernel's h and g, rotation-free). The ray meets the sphere at t at l = l0 + b -/+
   sqrt(g); with sigma = +1 for an entry and -1 for an exit, phi(t) = sigma b - sqrt(g) is
   minimal at the hit, and returned with phi' and phi''.
3. Branch, from what was found: exit iff the kernel's distance lies beyond the foot b(t*) (the
   outward normal points along the ray); end sphere iff t* is exactly 0 or 1 (closed ends are
   returned exactly, a searched root never is).
4. `_polish`: GRAD_NEWTON_STEPS safeguarded Newton steps on phi'(t) = 0 from t*, without
   derivatives, so the derivative does not depend on the kernel's iteration count. Then
   t = t0 - (phi'(t0; theta) - sg phi'(t0; theta)) / sg phi''(t0): dt/dtheta = -phi'_theta / phi''
   (implicit function theorem), value t0. End spheres keep t = t* fixed.
5. distance = l0 + sigma phi(t), normal = -(u + sigma sqrt(g) d) / |.|, colour = c(t): the chain
   rule through t gives the envelope theorem for the distance (phi'(t0) = 0).

Degenerate points (the derivative there, always finite):
- silhouette, g(t*) -> 0: the distance's exact derivative is unbounded (a grazing ray); g is
  floored at GRAD_G_FLOOR scale^2 under the square root, so it is capped at ~1/sqrt(floor);
- phi''(t*) -> 0 (two minima merging, an inflection of phi): t jumps, dt/dtheta is unbounded;
  below GRAD_CURVATURE_FLOOR scale t is held fixed (the distance keeps its envelope derivative);
- ties between pieces or segments: the winner's derivative (one-sided);
- misses: zero derivatives (the outputs are the constant fillers); see `clearance` for the
  silhouette, which moves with the inputs.

`clearance` gives the signed distance of the ray's line to a piece, min_t |u(t)| - r(t), for
soft coverage (`tubejax.render_diff`), differentiated by the envelope theorem.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from ._constants import (
    CLEARANCE_GOLDEN,
    CLEARANCE_SAMPLES,
    GRAD_CURVATURE_FLOOR,
    GRAD_G_FLOOR,
    GRAD_G_FLOOR_FLOAT64,
    GRAD_NEWTON_STEPS,
    SCALE_FLOOR,
)
from ._intersect import Hit

sg = jax.lax.stop_gradient


def _bernstein(n: int, t):
    """Bernstein basis polynomials of degree n at t (list of n + 1)."""
    b = [jnp.ones_like(t)]
    for k in range(n):
        b = [(1 - t) * b[0]] + [(1 - t) * b[i] + t * b[i - 1] for i in range(1, k + 1)] + [t * b[k]]
    return b


def bezier_jet(control: Float[Array, "K ..."], t: Float[Array, ""]):
    """Value and first two t-derivatives of the Bezier curve with `control` (K = 3 or 4) at t."""
    n = control.shape[0] - 1
    if n not in (2, 3):
        raise ValueError(f"Bezier pieces of 3 or 4 control points are supported, got {n + 1}")
    comb = lambda basis, pts: sum(w * pts[i] for i, w in enumerate(basis))  # noqa: E731
    d1 = control[1:] - control[:-1]
    d2 = d1[1:] - d1[:-1]
    return comb(_bernstein(n, t), control), n * comb(_bernstein(n - 1, t), d1), n * (n - 1) * comb(_bernstein(n - 2, t), d2)


def _norm(v, floor):
    """|v| with a finite derivative everywhere (the double-where trick at |v|^2 <= floor)."""
    vv = jnp.sum(v * v, -1)
    small = vv <= floor
    return jnp.where(small, jnp.sqrt(floor), jnp.sqrt(jnp.where(small, floor, vv)))


def _ray(origin, direction, control, control_radius):
    """`(o, d, l0, scale)`: unit direction, origin at the foot of the piece's centre on the
    ray (o_world + l0 d), and the piece's size (the unit of every floor)."""
    length = _norm(direction, jnp.finfo(direction.dtype).tiny)
    d = direction / length
    centre = jnp.mean(control, axis=0)
    l0 = jnp.dot(centre - origin, d)
    scale = jnp.maximum(jnp.maximum(jnp.max(jnp.abs(control - centre)), jnp.max(jnp.abs(control_radius))), SCALE_FLOOR)
    return origin + l0 * d, d, l0, scale


def _g_floor(dtype, scale):
    return (GRAD_G_FLOOR_FLOAT64 if jnp.dtype(dtype) == jnp.float64 else GRAD_G_FLOOR) * scale * scale


def _jet(o, d, control, control_radius, t, sigma, floor):
    """`(phi, phi', phi'', b, u, sqrt g, g)` at t: phi = sigma b - sqrt(g), g floored."""
    p, p1, p2 = bezier_jet(control, t)
    r, r1, r2 = bezier_jet(control_radius, t)
    w = p - o
    b, b1, b2 = jnp.dot(d, w), jnp.dot(d, p1), jnp.dot(d, p2)
    u, u1, u2 = w - b * d, p1 - b1 * d, p2 - b2 * d
    g = r * r - jnp.dot(u, u)
    g1 = 2.0 * (r * r1 - jnp.dot(u, u1))
    g2 = 2.0 * (r1 * r1 + r * r2 - jnp.dot(u1, u1) - jnp.dot(u, u2))
    gs = jnp.maximum(g, floor)
    s = jnp.sqrt(gs)
    phi = sigma * b - s
    phi1 = sigma * b1 - g1 / (2.0 * s)
    phi2 = sigma * b2 - g2 / (2.0 * s) + g1 * g1 / (4.0 * s * gs)
    return phi, phi1, phi2, b, u, s, g


def _polish(o, d, control, control_radius, t, sigma, floor, curv_floor):
    """Safeguarded Newton on phi'(t) = 0 from t (no derivatives): a step is taken only where
    phi'' > `curv_floor`, it stays in [0, 1] and g > floor, and |phi'| decreases."""
    o, d, control, control_radius = sg(o), sg(d), sg(control), sg(control_radius)

    def step(_, t):
        _, f1, f2, *_ = _jet(o, d, control, control_radius, t, sigma, floor)
        ok = f2 > curv_floor
        tn = jnp.clip(t - f1 / jnp.where(ok, f2, 1.0), 0.0, 1.0)
        _, g1, _, _, _, _, gn = _jet(o, d, control, control_radius, tn, sigma, floor)
        return jnp.where(ok & (gn > floor) & (jnp.abs(g1) < jnp.abs(f1)), tn, t)

    return jax.lax.fori_loop(0, GRAD_NEWTON_STEPS, step, sg(t))


def recompute(origin, direction, control, control_radius, control_color, found: Hit):
    """`(distance, t, normal, color)` recomputed at `found`'s hit, differentiable, values
    within rounding of the kernel's (`reevaluate` puts the kernel's values back)."""
    dtype = jnp.result_type(origin, direction, control, control_radius)
    origin, direction = origin.astype(dtype), direction.astype(dtype)
    control, control_radius = control.astype(dtype), control_radius.astype(dtype)
    o, d, l0, scale = _ray(origin, direction, control, control_radius)
    floor, curv_floor = _g_floor(dtype, sg(scale)), GRAD_CURVATURE_FLOOR * sg(scale)
    hit = found.hit
    t_star = jnp.where(hit, sg(found.t).astype(dtype), 0.5)
    end = hit & ((t_star == 0.0) | (t_star == 1.0))
    # Exit iff the hit lies beyond the foot of the sphere centre at t*.
    foot = jnp.dot(sg(d), bezier_jet(sg(control), t_star)[0] - sg(o))
    sigma = jnp.where(sg(found.distance).astype(dtype) - sg(l0) > foot, -1.0, 1.0).astype(dtype)

    t0 = jnp.where(end | ~hit, t_star, _polish(o, d, control, control_radius, t_star, sigma, floor, curv_floor))
    _, f1, f2, *_ = _jet(o, d, control, control_radius, t0, sigma, floor)
    curved = sg(f2) > curv_floor
    dt = -(f1 - sg(f1)) / jnp.where(curved, sg(f2), 1.0)
    t = t0 + jnp.where(curved & ~end, dt, 0.0)

    phi, _, _, _, u, s, _ = _jet(o, d, control, control_radius, t, sigma, floor)
    distance = l0 + sigma * phi
    v = -(u + sigma * s * d)
    normal = v / _norm(v, floor)[..., None]
    color = jnp.zeros(3, dtype) if control_color is None else bezier_jet(control_color.astype(dtype), t)[0]
    return distance, t, normal, color


def keep(kernel, x, where):
    """`kernel`'s value, with x's derivative where `where` (else none): sg(kernel) + (x - sg(x))."""
    delta = x - sg(x)
    where = where.reshape(where.shape + (1,) * (delta.ndim - where.ndim))
    return sg(kernel) + jnp.where(where, delta, 0.0).astype(kernel.dtype)


def reevaluate(
    origin: Float[Array, "3"],
    direction: Float[Array, "3"],
    control: Float[Array, "K 3"],
    control_radius: Float[Array, " K"],
    control_color: Float[Array, "K 3"] | None,
    found: Hit,
) -> Hit:
    """`found` (a kernel's hit of this ray and piece) with the derivatives of the exact hit.

    Forward values are `found`'s, bit for bit; derivatives with respect to every input come
    from the implicit function theorem at t* (module docstring), never from the search.
    `found.t` is the piece's own parameter. Jit-able, vmappable, float32 or float64.
    """
    distance, t, normal, color = recompute(origin, direction, control, control_radius, control_color, found)
    h = found.hit
    return Hit(hit=h, distance=keep(found.distance, distance, h), t=keep(found.t, t, h), normal=keep(found.normal, normal, h), color=keep(found.color, color, h))


def _build(m):
    """The differentiable intersect of the `Method` m."""

    def intersect(origin, direction, control, control_radius, control_color=None, *, iterations=None, near=0.0):
        it = m.default_iterations if iterations is None else iterations
        col = None if control_color is None else sg(control_color)
        found = m.intersect(sg(origin), sg(direction), sg(control), sg(control_radius), col, iterations=it, near=sg(near))
        return reevaluate(origin, direction, control, control_radius, control_color, found)

    intersect.__doc__ = f"`{m.name}`'s intersect (same signature and forward values) with the derivatives of `tubejax.reevaluate`."
    return intersect


@functools.lru_cache(maxsize=None)
def _named(name):
    from .methods import get_method

    return _build(get_method(name))


def differentiable(method="cubic"):
    """The intersect of `method` (a name in `tubejax.methods.METHODS`, or a `Method`) made
    differentiable: the kernel runs on stop-gradient inputs, `reevaluate` carries the
    derivatives. Same signature as `tubejax.intersect` (`iterations` defaults to the method's).
    One function object per name, so jitted callers compile once."""
    from .methods import get_method

    m = get_method(method)  # ValueError naming the choices
    return _named(m.name) if isinstance(method, str) else _build(m)


def clearance(
    origin: Float[Array, "3"],
    direction: Float[Array, "3"],
    control: Float[Array, "K 3"],
    control_radius: Float[Array, " K"],
):
    """Signed distance of the ray's line to the piece's tube: `(c, t_c, depth)`.

    c = min over t in [0, 1] of |u(t)| - |r(t)|, the distance from the line to the union of
    the balls (exact outside; inside, minus the deepest penetration; 1-Lipschitz in the ray).
    t_c is found without derivatives: the best of CLEARANCE_SAMPLES + 1 samples, then
    CLEARANCE_GOLDEN golden-section steps in its two cells (|u| has a kink where the line
    crosses the curve, so no Newton). c = psi(t_c) then carries the envelope theorem's
    derivative. `depth`: the ray parameter of the foot of p(t_c) (the closest approach).
    """
    dtype = jnp.result_type(origin, direction, control, control_radius)
    origin, direction = origin.astype(dtype), direction.astype(dtype)
    control, control_radius = control.astype(dtype), control_radius.astype(dtype)
    o, d, l0, scale = _ray(origin, direction, control, control_radius)
    floor = _g_floor(dtype, sg(scale))

    def psi(o, d, control, control_radius, t):
        """|u(t)| - |r(t)| and the foot b(t)."""
        p = bezier_jet(control, t)[0]
        w = p - o
        b = jnp.dot(d, w)
        return _norm(w - b * d, floor) - jnp.abs(bezier_jet(control_radius, t)[0]), b

    args = (sg(o), sg(d), sg(control), sg(control_radius))
    n = CLEARANCE_SAMPLES
    ts = jnp.arange(n + 1, dtype=dtype) / n
    k = jnp.argmin(jax.vmap(lambda t: psi(*args, t)[0])(ts))
    lo, hi = ts[jnp.maximum(k - 1, 0)], ts[jnp.minimum(k + 1, n)]
    ratio = (jnp.sqrt(5.0) - 1.0) / 2.0

    def step(_, bracket):
        a, b = bracket
        x1, x2 = b - ratio * (b - a), a + ratio * (b - a)
        left = psi(*args, x1)[0] < psi(*args, x2)[0]
        return jnp.where(left, a, x1), jnp.where(left, x2, b)

    a, b = jax.lax.fori_loop(0, CLEARANCE_GOLDEN, step, (lo, hi))
    t_c = sg(0.5 * (a + b))
    c, foot = psi(o, d, control, control_radius, t_c)
    return c, t_c, l0 + foot


__all__ = ["bezier_jet", "clearance", "differentiable", "keep", "recompute", "reevaluate"]
