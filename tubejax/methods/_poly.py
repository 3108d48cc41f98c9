"""The paper's intersection pipeline for any curve degree, with a pluggable root finder.

`tubejax._intersect` is the fixed kernel (quadratic sub-segments, bisection); this module
runs the same steps for quadratic *and* cubic Bezier tubes with any bracketing root finder
`root(fun, lo, hi, lo_positive, iterations) -> t` (the signature of `_intersect.bisect`):

1. `ray_space` (from `_intersect`, degree-free), `g_coefficients`: h = x(t), g = r^2 - y^2 - z^2.
2. `poly_roots`: the paper's derivative chain: the quadratic derivative in closed form, then
   each lower derivative bracketed between the roots of the one above (any degree >= 2).
3. `real_intervals`: the intervals of [0, 1] where g > 0 (n/2 + 1 of them for degree n).
4. `interval_minimum`: f''' -> f'' -> f' on each interval, closed ends as candidates, and
   sampled candidates on intervals closed at both ends (`_intersect.interval_minimum`).
5. `nearest`: the nearest candidate beyond `near`, else the exit (ray starting inside).

With `root = _intersect.bisect` and quadratic input this reproduces `_intersect.intersect`
bit for bit (tested), so every method differs from the paper's kernel only where it says.
"""

from __future__ import annotations

from typing import Callable

import jax.numpy as jnp

from .. import _intersect as K
from .._constants import FAR
from .._intersect import Hit, poly_derivative, poly_eval, quadratic_roots, ray_space

#: `root(fun, lo, hi, lo_positive, iterations) -> t`: a root of `fun` in [lo, hi], given that
#: fun changes sign there and fun(lo) > 0 iff `lo_positive`.
RootFinder = Callable


def bezier_to_monomial(b):
    """Bezier control points (degree 2 or 3, leading axis) -> ascending monomial coefficients."""
    if b.shape[0] == 3:
        return K.bezier_to_monomial(b)
    if b.shape[0] == 4:
        return jnp.stack([b[0], 3.0 * (b[1] - b[0]), 3.0 * (b[0] - 2.0 * b[1] + b[2]), b[3] - b[0] + 3.0 * (b[1] - b[2])])
    raise ValueError(f"Bezier curves of 3 or 4 control points are supported, got {b.shape[0]}")


def poly_mul(a, b):
    """Product of two polynomials (ascending coefficients, leading axis)."""
    n = a.shape[0] + b.shape[0] - 1
    out = []
    for k in range(n):
        terms = [a[i] * b[k - i] for i in range(a.shape[0]) if 0 <= k - i < b.shape[0]]
        acc = terms[0]
        for term in terms[1:]:
            acc = acc + term
        out.append(acc)
    return jnp.stack(out)


def g_coefficients(q, r):
    """h(t) = x(t) and g(t) = r(t)^2 - y(t)^2 - z(t)^2 in ascending coefficients."""
    if q.shape[0] == 3:
        return K.g_coefficients(q, r)
    m = bezier_to_monomial(q)
    rm = bezier_to_monomial(r)
    g = poly_mul(rm, rm) - poly_mul(m[:, 1], m[:, 1]) - poly_mul(m[:, 2], m[:, 2])
    return m[:, 0], g


def f_derivative(h, g, t, order: int, hsign=1.0):
    """k-th derivative (k <= 3) of f = hsign * h - sqrt(g), g floored (`_intersect.g_floor`); h of any degree."""
    if h.shape[0] <= 3:
        return K.f_derivative(h, g, t, order, hsign)
    g0 = jnp.maximum(poly_eval(g, t), K.g_floor(jnp.result_type(g, t)))
    s = jnp.sqrt(g0)
    dh, dg = poly_derivative(h), poly_derivative(g)
    if order == 0:
        return hsign * poly_eval(h, t) - s
    g1 = poly_eval(dg, t)
    if order == 1:
        return hsign * poly_eval(dh, t) - g1 / (2.0 * s)
    d2h, d2g = poly_derivative(dh), poly_derivative(dg)
    g2 = poly_eval(d2g, t)
    if order == 2:
        return hsign * poly_eval(d2h, t) - g2 / (2.0 * s) + g1 * g1 / (4.0 * g0 * s)
    g3 = poly_eval(poly_derivative(d2g), t)
    h3 = poly_eval(poly_derivative(d2h), t)
    return hsign * h3 - g3 / (2.0 * s) + 3.0 * g1 * g2 / (4.0 * g0 * s) - 3.0 * g1 * g1 * g1 / (8.0 * g0 * g0 * s)


def poly_roots(c, iterations, root: RootFinder = K.bisect):
    """Roots in [0, 1] of a polynomial of degree n >= 2 (n slots, ascending) and which hold one.

    The paper's scheme: the quadratic derivative c^(n-2) in closed form, then each lower
    derivative searched between consecutive roots of the one above. A slot without a root
    repeats its piece's right end, so the knots stay sorted. For n = 4 this is `g_roots`.
    """
    derivs = [c]
    while derivs[-1].shape[0] > 3:
        derivs.append(poly_derivative(derivs[-1]))
    zero, one = jnp.zeros_like(c[0]), jnp.ones_like(c[0])
    quad = derivs[-1]
    s1, s2 = quadratic_roots(quad[2], quad[1], quad[0])
    knots = [zero, s1, s2, one]
    levels = derivs[:-1][::-1]
    for depth, p in enumerate(levels):
        # All pieces of one level in one (elementwise) search: fewer loops to compile and run.
        a, b = jnp.stack(knots[:-1]), jnp.stack(knots[1:])
        pa = poly_eval(p, a) > 0
        change = pa != (poly_eval(p, b) > 0)
        found = root(lambda t, p=p: poly_eval(p, t), a, b, pa, iterations)
        valid = change & (b > a)
        if depth == len(levels) - 1:
            return found, valid
        knots = [zero] + [x for x in jnp.where(valid, found, b)] + [one]
    raise ValueError("poly_roots needs a polynomial of degree >= 3")


def real_intervals(g, roots, valid):
    """Maximal intervals of [0, 1] where g > 0 from its sorted sign-changing roots.

    Returns `(a, b, a_open, b_open, ok)`, each `(n/2 + 1,)` for n root slots; for n = 4 this is
    `_intersect.real_intervals`.
    """
    n = roots.shape[0]
    zero, one = jnp.zeros_like(roots[:1]), jnp.ones_like(roots[:1])
    ends = jnp.concatenate([zero, roots, one])
    is_root = jnp.concatenate([jnp.zeros(1, bool), jnp.ones(n, bool), jnp.zeros(1, bool)])
    use = jnp.concatenate([poly_eval(g, zero) > 0, valid, poly_eval(g, one) > 0])
    order = jnp.argsort(jnp.where(use, 0, 1) * (n + 4) + jnp.arange(n + 2))
    ends, is_root, use = ends[order], is_root[order], use[order]
    return ends[0::2], ends[1::2], is_root[0::2], is_root[1::2], use[1::2]


def interval_minimum(h, g, a, b, a_open, b_open, iterations, hsign=1.0, root: RootFinder = K.bisect):
    """Minimum of f = hsign*h - sqrt(g) over [a, b]: `(value, t)`; `_intersect.interval_minimum`
    (the paper's scheme, plus the sampled candidates on intervals closed at both ends) with
    the root finder as a parameter and h of any degree."""
    return K.interval_minimum(h, g, a, b, a_open, b_open, iterations, hsign, derivative=f_derivative, root=root)


def refine_distance(q, r, x, tt):
    """The ray parameter of the hit at curve parameter `tt`, from g evaluated in factored form.

    g's expanded coefficients (degree 6 for cubic pieces) cancel: in float32 its value is off
    by ~ eps sum|g_k|, which for a thin tube (r small against the piece) is a large part of
    r^2. At the hit, x = h(t) -/+ sqrt(g(t)) is stationary in t, so recomputing it from
    r(t)^2 - y(t)^2 - z(t)^2 (each coordinate evaluated on its own) at the found t keeps the
    distance accurate even where t is not; the sign is the one of the entry or exit found.
    """
    qm, rm = bezier_to_monomial(q), bezier_to_monomial(r)
    p = poly_eval(qm, tt)
    rr = poly_eval(rm, tt)
    gv = rr * rr - p[1] * p[1] - p[2] * p[2]
    s = jnp.sqrt(jnp.maximum(gv, 0.0))
    entry, exit_ = p[0] - s, p[0] + s
    refined = jnp.where(jnp.abs(entry - x) <= jnp.abs(exit_ - x), entry, exit_)
    return jnp.where(gv > 0, refined, x)  # t rounded out of the tube: keep the search's value


def finish(q, frame, offset, scale, x, tt, hit, control_color, dtype) -> Hit:
    """Hit record from the normalised ray parameter `x` and curve parameter `tt`."""
    qm = bezier_to_monomial(q)
    pc = poly_eval(qm, tt)
    n_rs = jnp.stack([x - pc[0], -pc[1], -pc[2]])
    n_len = jnp.linalg.norm(n_rs)
    normal = jnp.where(hit & (n_len > 0), (n_rs / jnp.where(n_len > 0, n_len, 1.0)) @ frame, 0.0)
    distance = jnp.where(hit, offset + scale * x, FAR)
    if control_color is None:
        color = jnp.zeros(3, dtype)
    else:
        color = poly_eval(bezier_to_monomial(control_color.astype(dtype)), tt)
    return Hit(hit=hit, distance=distance, t=jnp.where(hit, tt, 0.0), normal=normal, color=jnp.where(hit, color, 0.0))


def nearest(h, g, a, b, a_open, b_open, ok, near_n, iterations, root: RootFinder = K.bisect):
    """Nearest entry beyond `near_n` over the intervals, else the exit of the interval whose
    entry lies closest behind (ray starting inside); `(x, t)` normalised, x = FAR on a miss."""
    front, t_front = interval_minimum(h, g, a, b, a_open, b_open, iterations, 1.0, root)
    use_front = ok & (front > near_n)
    x = jnp.where(use_front, front, FAR)
    behind = ok & ~use_front
    j = jnp.argmax(jnp.where(behind, front, -FAR))
    back, t_back = interval_minimum(h, g, a[j], b[j], a_open[j], b_open[j], iterations, -1.0, root)
    back = -back
    use_back = behind[j] & (back > near_n)
    k = jnp.argmin(x)
    take_back = use_back & (back < x[k])
    return jnp.where(take_back, back, x[k]), jnp.where(take_back, t_back, t_front[k])


def polynomial_intersect(
    origin,
    direction,
    control,
    control_radius,
    control_color=None,
    *,
    iterations,
    near=0.0,
    root: RootFinder = K.bisect,
    g_solver=None,
) -> Hit:
    """Nearest hit beyond `near` of one ray with one Bezier tube (3 or 4 control points).

    `root` is the bracketing root finder used everywhere; `g_solver(g, iterations) ->
    (roots, valid)` replaces the derivative chain for the roots of g (e.g. closed form).
    """
    dtype = jnp.result_type(origin, direction, control, control_radius)
    origin, direction = origin.astype(dtype), direction.astype(dtype)
    control, control_radius = control.astype(dtype), control_radius.astype(dtype)
    q, r, frame, offset, scale = ray_space(origin, direction, control, control_radius)
    h, g = g_coefficients(q, r)
    roots, valid = (g_solver or (lambda g, it: poly_roots(g, it, root)))(g, iterations)
    a, b, a_open, b_open, ok = real_intervals(g, roots, valid)
    near_n = (jnp.asarray(near, dtype) - offset) / scale
    x, tt = nearest(h, g, a, b, a_open, b_open, ok, near_n, iterations, root)
    hit = x < FAR
    if q.shape[0] == 4:
        x = jnp.where(hit, refine_distance(q, r, x, tt), x)
    return finish(q, frame, offset, scale, x, tt, hit, control_color, dtype)
