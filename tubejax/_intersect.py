"""Ray / quadratic tube sub-segment intersection, as in the paper (Sect. 3.2).

The kernel is written for one ray and one sub-segment; batches are `jax.vmap` wrappers.
`glsl/intersect.glsl` is its twin: the same functions, in the same order, with the same
names and the constants of `tubejax._constants`.

Outline (`intersect`):
1. `ray_frame`, `ray_space`: move the sub-segment into ray space (ray along +x), with the
   origin shifted along the ray to the foot of the segment's centre and lengths divided
   by the segment's size, so float32 keeps its digits for far and offset cameras.
2. `bezier_to_monomial`, `g_coefficients`: h(t) = x(t) (degree 2) and
   g(t) = r(t)^2 - y(t)^2 - z(t)^2 (degree 4).
3. `g_roots`: g'' in closed form (`quadratic_roots`), then g' and g by `bisect` between
   consecutive extrema: at most 3 + 4 = 7 searches.
4. `real_intervals`: the maximal intervals of [0, 1] where g > 0 (at most 3). An end is
   *open* when it is a root of g (f' is infinite there) and *closed* when it is t=0 or t=1
   with g > 0 (then the hit may lie on the end sphere).
5. `interval_minimum`: min of f = h - sqrt(g) on each interval. `paper_minimum`: f''' ->
   f'' -> f' by bisection, searching f' only on pieces where it rises through zero (the
   paper's "skip the middle root"): 5 searches, plus the closed ends as candidates. The
   claims behind it fail on intervals closed at both ends (g > 0 on all of [0, 1]), so
   there `sampled_minimum` (f' at CLOSED_SAMPLES + 1 points, 2 more searches) runs too and
   the smaller answer wins (README, "Root-count claims").
6. The same with h -> -h gives max(h + sqrt(g)), the exit point, used when the entry lies
   behind the ray's start (origin inside the tube). Nearest candidate beyond `near` wins.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float

from ._constants import CLOSED_SAMPLES, FAR, FRAME_HELPER_THRESHOLD, G_FLOOR, G_FLOOR_FLOAT64, ITERATIONS, LINEAR_EPS, SCALE_FLOOR


class Hit(eqx.Module):
    """Result of a ray / sub-segment (or ray / tube set) intersection.

    `distance` is the ray parameter along the unit direction, `t` the curve parameter
    (local to the sub-segment in `intersect`, of the cubic segment in `trace`), `normal` the
    outward unit surface normal. Where `hit` is False the other fields are filler
    (distance = FAR, t = 0, normal = 0).
    """

    hit: Bool[Array, "..."]
    distance: Float[Array, "..."]
    t: Float[Array, "..."]
    normal: Float[Array, "... 3"]
    color: Float[Array, "... 3"]


def ray_frame(direction: Float[Array, "3"]) -> Float[Array, "3 3"]:
    """Rows: unit ray direction and two unit vectors completing a right-handed frame."""
    d = direction / jnp.linalg.norm(direction)
    # Helper axis: the world axis least aligned with d (never parallel to it).
    helper = jnp.where(jnp.abs(d[0]) < FRAME_HELPER_THRESHOLD, jnp.array([1.0, 0.0, 0.0], d.dtype), jnp.array([0.0, 1.0, 0.0], d.dtype))
    y = jnp.cross(d, helper)
    y = y / jnp.linalg.norm(y)
    z = jnp.cross(d, y)
    return jnp.stack([d, y, z])


def ray_space(origin, direction, control, control_radius):
    """Control points in normalised ray space.

    Returns `(q (3,3), r (3,), frame (3,3), offset, scale)`: world point
    `p = origin + (offset + scale * q_x) d + scale * (q_y y + q_z z)` and radius `scale * r`.
    """
    frame = ray_frame(direction)
    d = frame[0]
    centre = jnp.mean(control, axis=0)
    rel = centre - origin
    offset = jnp.dot(rel, d)
    # Centre's ray-space coordinates with x measured from the foot point (x = 0 there).
    centre_rs = jnp.stack([0.0 * offset, jnp.dot(rel, frame[1]), jnp.dot(rel, frame[2])])
    q = (control - centre) @ frame.T + centre_rs
    scale = jnp.maximum(jnp.maximum(jnp.max(jnp.abs(q)), jnp.max(jnp.abs(control_radius))), SCALE_FLOOR)
    return q / scale, control_radius / scale, frame, offset, scale


def bezier_to_monomial(b: Float[Array, "3 ..."]) -> Float[Array, "3 ..."]:
    """Quadratic Bezier control points -> ascending monomial coefficients."""
    return jnp.stack([b[0], 2.0 * (b[1] - b[0]), b[0] - 2.0 * b[1] + b[2]])


def poly_mul2(a, b):
    """Product of two quadratics (ascending coefficients) -> degree 4."""
    return jnp.stack(
        [
            a[0] * b[0],
            a[0] * b[1] + a[1] * b[0],
            a[0] * b[2] + a[1] * b[1] + a[2] * b[0],
            a[1] * b[2] + a[2] * b[1],
            a[2] * b[2],
        ]
    )


def g_coefficients(q, r):
    """h(t) (3 coefficients) and g(t) = r^2 - y^2 - z^2 (5 coefficients), ascending."""
    m = bezier_to_monomial(q)  # (3 coeffs, 3 axes)
    rm = bezier_to_monomial(r)
    h = m[:, 0]
    g = poly_mul2(rm, rm) - poly_mul2(m[:, 1], m[:, 1]) - poly_mul2(m[:, 2], m[:, 2])
    return h, g


def poly_eval(c, t):
    """Horner evaluation of ascending coefficients `c` (leading axis) at `t`."""
    acc = c[-1] + 0.0 * t
    for k in range(c.shape[0] - 2, -1, -1):
        acc = acc * t + c[k]
    return acc


def poly_derivative(c):
    """Ascending coefficients of the derivative."""
    n = c.shape[0]
    return jnp.stack([k * c[k] for k in range(1, n)])


def g_floor(dtype) -> float:
    """The floor of g where f's derivatives divide by it: `G_FLOOR_FLOAT64` in float64, else
    `G_FLOOR` (float32, as in GLSL)."""
    return G_FLOOR_FLOAT64 if jnp.dtype(dtype) == jnp.float64 else G_FLOOR


def f_derivative(h, g, t, order: int, hsign=1.0):
    """k-th derivative of f = hsign * h - sqrt(g) at t, k in 0..3, g floored (`g_floor`)."""
    g0 = jnp.maximum(poly_eval(g, t), g_floor(jnp.result_type(g, t)))
    if order == 0:
        return hsign * poly_eval(h, t) - jnp.sqrt(g0)
    dg = poly_derivative(g)
    g1 = poly_eval(dg, t)
    s = jnp.sqrt(g0)
    if order == 1:
        return hsign * poly_eval(poly_derivative(h), t) - g1 / (2.0 * s)
    d2g = poly_derivative(dg)
    g2 = poly_eval(d2g, t)
    if order == 2:
        return hsign * 2.0 * h[2] - g2 / (2.0 * s) + g1 * g1 / (4.0 * g0 * s)
    g3 = poly_eval(poly_derivative(d2g), t)
    return -g3 / (2.0 * s) + 3.0 * g1 * g2 / (4.0 * g0 * s) - 3.0 * g1 * g1 * g1 / (8.0 * g0 * g0 * s)


def bisect(fun, lo, hi, lo_positive, iterations):
    """Bisection on [lo, hi] given the sign at `lo` only; returns the final midpoint.

    Only midpoints are evaluated, so `fun` may be singular at the ends. Works elementwise
    on arrays; `iterations` may be traced.
    """

    def body(_, carry):
        lo, hi = carry
        mid = 0.5 * (lo + hi)
        same = (fun(mid) > 0) == lo_positive
        return jnp.where(same, mid, lo), jnp.where(same, hi, mid)

    lo, hi = jax.lax.fori_loop(0, iterations, body, (lo, hi))
    return 0.5 * (lo + hi)


def quadratic_roots(a, b, c):
    """Real roots of a t^2 + b t + c inside (0, 1), sorted; a missing root is 1.0."""
    one = jnp.ones_like(a)
    disc = b * b - 4.0 * a * c
    linear = jnp.abs(a) <= LINEAR_EPS * (jnp.abs(b) + jnp.abs(c))
    sq = jnp.sqrt(jnp.maximum(disc, 0.0))
    qq = -0.5 * (b + jnp.where(b >= 0, sq, -sq))
    safe_a = jnp.where(linear, one, a)
    safe_q = jnp.where(qq == 0, one, qq)
    r1 = jnp.where(linear, -c / jnp.where(b == 0, one, b), qq / safe_a)
    r2 = jnp.where(linear, one, c / safe_q)
    ok1 = jnp.where(linear, b != 0, disc >= 0)
    ok2 = ~linear & (disc >= 0) & (qq != 0)
    r1 = jnp.where(ok1 & (r1 > 0) & (r1 < 1), r1, one)
    r2 = jnp.where(ok2 & (r2 > 0) & (r2 < 1), r2, one)
    return jnp.minimum(r1, r2), jnp.maximum(r1, r2)


def g_roots(g, iterations):
    """Roots of g in [0, 1] (4 slots, ascending) and which slots hold a root.

    Breakpoints: roots of g'' (closed form) bound intervals where g' is monotone; roots of
    g' found there by bisection bound intervals where g is monotone; g is bisected on each
    of those that changes sign. A slot without a root repeats its interval's right end, so
    the breakpoints stay sorted.
    """
    dg = poly_derivative(g)
    d2g = poly_derivative(dg)
    zero = jnp.zeros_like(g[0])
    one = jnp.ones_like(g[0])
    s1, s2 = quadratic_roots(d2g[2], d2g[1], d2g[0])
    knots = [zero, s1, s2, one]
    ext = [zero]
    for k in range(3):
        a, b = knots[k], knots[k + 1]
        pa = poly_eval(dg, a) > 0
        change = pa != (poly_eval(dg, b) > 0)
        root = bisect(lambda t: poly_eval(dg, t), a, b, pa, iterations)
        ext.append(jnp.where(change & (b > a), root, b))
    ext.append(one)
    roots, valid = [], []
    for k in range(4):
        a, b = ext[k], ext[k + 1]
        pa = poly_eval(g, a) > 0
        change = pa != (poly_eval(g, b) > 0)
        roots.append(bisect(lambda t: poly_eval(g, t), a, b, pa, iterations))
        valid.append(change & (b > a))
    return jnp.stack(roots), jnp.stack(valid)


def real_intervals(g, roots, valid):
    """The (at most 3) intervals of [0, 1] where g > 0.

    Returns `(a, b, a_open, b_open, ok)`, each `(3,)`. The sorted end list is
    [0 if g(0) > 0] + roots + [1 if g(1) > 0]; consecutive pairs are the intervals, because g
    changes sign exactly at the detected roots.
    """
    zero = jnp.zeros_like(roots[:1])
    one = jnp.ones_like(roots[:1])
    ends = jnp.concatenate([zero, roots, one])
    is_root = jnp.concatenate([jnp.zeros(1, bool), jnp.ones(4, bool), jnp.zeros(1, bool)])
    use = jnp.concatenate([poly_eval(g, zero) > 0, valid, poly_eval(g, one) > 0])
    # Stable compaction of the used ends to the front.
    order = jnp.argsort(jnp.where(use, 0, 1) * 8 + jnp.arange(6))
    ends, is_root, use = ends[order], is_root[order], use[order]
    return ends[0::2], ends[1::2], is_root[0::2], is_root[1::2], use[1::2]


def _end_positive(h, g, t, is_open, order, left, hsign, derivative=f_derivative):
    """Sign of f^(order) at an interval end: the limit at a root of g, else evaluated.

    At a root of g the -sqrt(g) term dominates: at a left end (g rising) f', f'', f''' tend
    to -inf, +inf, -inf; at a right end (g falling) all three tend to +inf.
    """
    limit = True if not left else (order == 2)
    return jnp.where(is_open, limit, derivative(h, g, t, order, hsign) > 0)


def paper_minimum(h, g, a, b, a_open, b_open, iterations, hsign=1.0, *, derivative=f_derivative, root=bisect):
    """Minimum of f = hsign*h - sqrt(g) over [a, b] by the paper's scheme alone: `(value, t)`.

    f''' is assumed to have at most one root on the interval (the paper's claim (a)); it
    bounds two pieces where f'' is monotone, whose f'' roots bound three pieces where f' is
    monotone. A piece holds a minimum of f only where f' rises through zero: the first and
    the last such piece are searched (claim (c): the middle piece of three is a maximum).
    Closed ends are candidates too (the end sphere). Right wherever the claims hold, which
    the study found on every interval with an open end; `interval_minimum` adds what
    intervals closed at both ends need. `derivative` (f^(k), `f_derivative`'s signature) and
    `root` (`bisect`'s) let `tubejax.methods` run it for cubic h and other root finders.
    """
    fd = lambda order: (lambda t: derivative(h, g, t, order, hsign))  # noqa: E731
    pos = lambda t, is_open, order, left: _end_positive(h, g, t, is_open, order, left, hsign, derivative)  # noqa: E731

    # f''': one root splits [a, b]; without a sign change there is none (use b).
    p3a, p3b = pos(a, a_open, 3, True), pos(b, b_open, 3, False)
    t3 = jnp.where(p3a != p3b, root(fd(3), a, b, p3a, iterations), b)
    t3_open = jnp.where(p3a != p3b, False, b_open)

    # f'': a root in each monotone piece [a, t3], [t3, b] where it changes sign.
    p2a, p2m, p2b = pos(a, a_open, 2, True), pos(t3, t3_open, 2, False), pos(b, b_open, 2, False)
    r1 = jnp.where(p2a != p2m, root(fd(2), a, t3, p2a, iterations), a)
    r2 = jnp.where(p2m != p2b, root(fd(2), t3, b, p2m, iterations), b)

    # f': pieces [a, r1], [r1, r2], [r2, b]; keep those where f' goes from - to +.
    knots = [a, r1, r2, b]
    is_open = [a_open, jnp.zeros_like(a_open), jnp.zeros_like(a_open), b_open]
    p1 = [pos(knots[k], is_open[k], 1, k == 0) for k in range(4)]
    rising = [(~p1[k]) & p1[k + 1] & (knots[k + 1] > knots[k]) for k in range(3)]
    first = jnp.where(rising[0], 0, jnp.where(rising[1], 1, 2))
    last = jnp.where(rising[2], 2, jnp.where(rising[1], 1, 0))
    lo = jnp.stack(knots[:3])
    hi = jnp.stack(knots[1:])
    pick = lambda arr, idx: jnp.take_along_axis(arr, idx[None], axis=0)[0]  # noqa: E731
    rise = jnp.stack(rising)
    cand_t, cand_ok = [], []
    for idx in (first, last):
        cand_t.append(root(fd(1), pick(lo, idx), pick(hi, idx), jnp.zeros_like(a_open), iterations))
        cand_ok.append(pick(rise, idx))
    cand_t += [a, b]
    cand_ok += [~a_open, ~b_open]
    cand_t = jnp.stack(cand_t)
    cand_f = jnp.where(jnp.stack(cand_ok), derivative(h, g, cand_t, 0, hsign), FAR)
    k = jnp.argmin(cand_f, axis=0)
    return pick(cand_f, k), pick(cand_t, k)


def sampled_minimum(h, g, a, b, iterations, hsign=1.0, *, derivative=f_derivative, root=bisect):
    """Minimum of f = hsign*h - sqrt(g) over [a, b] without the root-count claims: `(value, t)`.

    f' is sampled at CLOSED_SAMPLES + 1 equally spaced points (ends included); the first and
    the last cell where it rises through zero are searched, and every sample is a candidate
    too. It misses a minimum only where two roots of f' share a cell, and then the smallest
    sample is within max|f''| (b - a)^2 / (8 CLOSED_SAMPLES^2) of it. Meant for intervals
    closed at both ends (g > 0 on all of [a, b], every sample finite), where claims (a) and
    (c) fail; hooks as in `paper_minimum`.
    """
    n = CLOSED_SAMPLES
    u = (jnp.arange(n + 1, dtype=a.dtype) / n).reshape((-1,) + (1,) * a.ndim)
    ts = a[None] + (b - a)[None] * u
    up = derivative(h, g, ts, 1, hsign) > 0
    rising = ~up[:-1] & up[1:]
    cell = jnp.arange(n).reshape((-1,) + (1,) * a.ndim)
    found = []
    for k in (jnp.min(jnp.where(rising, cell, n - 1), axis=0), jnp.max(jnp.where(rising, cell, 0), axis=0)):
        # ts[k], ts[k + 1] without a gather (the same arithmetic, so the same values)
        lo, hi = a + (b - a) * (k.astype(a.dtype) / n), a + (b - a) * ((k + 1).astype(a.dtype) / n)
        found.append(root(lambda t: derivative(h, g, t, 1, hsign), lo, hi, jnp.zeros_like(rising[0]), iterations))
    cand_t = jnp.concatenate([jnp.stack(found), ts])
    cand_f = derivative(h, g, cand_t, 0, hsign)
    cand_f = jnp.concatenate([jnp.where(jnp.any(rising, axis=0), cand_f[:2], FAR), cand_f[2:]])
    k = jnp.argmin(cand_f, axis=0)
    pick = lambda arr: jnp.take_along_axis(arr, k[None], axis=0)[0]  # noqa: E731
    return pick(cand_f), pick(cand_t)


def interval_minimum(h, g, a, b, a_open, b_open, iterations, hsign=1.0, *, derivative=f_derivative, root=bisect):
    """Minimum of f = hsign*h - sqrt(g) over [a, b] (elementwise): `(value, t)`.

    `paper_minimum`, and on an interval closed at both ends (g > 0 on all of [0, 1]) the
    smaller of it and `sampled_minimum`: there f''' can have up to 4 roots (the paper's
    claims (a), (c) fail; README, "Root-count claims") and the paper's scheme alone can miss
    the minimum. Never worse than the paper's answer; hooks as in `paper_minimum`.

    A 1-d `a` is taken to be the intervals of one ray (`real_intervals`), of which at most
    one is closed at both ends (the one pairing t = 0 with t = 1): only that one is sampled,
    so vectorised JAX pays for one sampling, not one per interval (GLSL branches instead).
    """
    value, t = paper_minimum(h, g, a, b, a_open, b_open, iterations, hsign, derivative=derivative, root=root)
    closed = ~a_open & ~b_open
    if a.ndim == 1:
        k = jnp.argmax(closed)
        s_value, s_t = sampled_minimum(h, g, a[k], b[k], iterations, hsign, derivative=derivative, root=root)
        closed = closed & (jnp.arange(a.shape[0]) == k)
    else:
        s_value, s_t = sampled_minimum(h, g, a, b, iterations, hsign, derivative=derivative, root=root)
    better = closed & (s_value < value)
    return jnp.where(better, s_value, value), jnp.where(better, s_t, t)


def intersect(
    origin: Float[Array, "3"],
    direction: Float[Array, "3"],
    control: Float[Array, "3 3"],
    control_radius: Float[Array, "3"],
    control_color: Float[Array, "3 3"] | None = None,
    *,
    iterations=ITERATIONS,
    near=0.0,
) -> Hit:
    """Nearest intersection beyond `near` of one ray with one quadratic tube sub-segment.

    The tube is the union of spheres of radius |r(t)| centred on the quadratic Bezier curve
    of `control`, t in [0, 1]. `direction` need not be unit length; `distance` is measured
    along the unit direction. For a ray starting inside the tube the hit is where it leaves
    the sub-segment. Jit-able, vmappable; float32 or float64 from the inputs.
    """
    dtype = jnp.result_type(origin, direction, control, control_radius)
    origin, direction = origin.astype(dtype), direction.astype(dtype)
    control, control_radius = control.astype(dtype), control_radius.astype(dtype)
    q, r, frame, offset, scale = ray_space(origin, direction, control, control_radius)
    h, g = g_coefficients(q, r)
    roots, valid = g_roots(g, iterations)
    a, b, a_open, b_open, ok = real_intervals(g, roots, valid)

    near_n = (jnp.asarray(near, dtype) - offset) / scale
    front, t_front = interval_minimum(h, g, a, b, a_open, b_open, iterations, 1.0)
    use_front = ok & (front > near_n)
    x = jnp.where(use_front, front, FAR)
    # Entry behind `near`: the ray may start inside the tube. Search the exit of one interval,
    # the one whose entry lies closest behind (the one holding the start, unless another
    # interval lies wholly behind it yet ends nearer: a documented limitation).
    behind = ok & ~use_front
    j = jnp.argmax(jnp.where(behind, front, -FAR))
    back, t_back = interval_minimum(h, g, a[j], b[j], a_open[j], b_open[j], iterations, -1.0)
    back = -back
    use_back = behind[j] & (back > near_n)
    k = jnp.argmin(x)
    take_back = use_back & (back < x[k])
    x = jnp.where(take_back, back, x[k])
    tt = jnp.where(take_back, t_back, t_front[k])
    hit = x < FAR

    # Normal in ray space (ray point (x,0,0) minus curve point), rotated back to world.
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
