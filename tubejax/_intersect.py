"""Ray / tube piece intersection: one pipeline for quadratic and cubic pieces that cannot miss
a minimum of f (after the paper, Sect. 3.2).

A piece is the union of spheres of radius |r(t)| centred on a Bezier curve p(t), t in
[0, 1], of K = 3 (the paper's quadratic sub-segments) or K = 4 control points (whole cubic
segments). The kernel is written for one ray and one piece; batches are `jax.vmap` wrappers.
`glsl/intersect.glsl` is its twin (the same functions, in the same order, with the same
names, sizes from `CONTROL_POINTS`).

Outline (`intersect`; n = K - 1 the degree):
1. `ray_space` (frame from `tubejax._frame.ray_frame`): the piece in ray space (ray along
   +x), the origin moved along the ray to the foot of the piece's centre and lengths
   divided by the piece's size, so float32 keeps its digits for far and offset cameras.
2. `g_coefficients`: h(t) = x(t) (degree n) and g(t) = r^2 - y^2 - z^2 (degree 2n). The
   sphere at t meets the ray iff g(t) >= 0, in the chord [f(t), e(t)], f = h - sqrt(g) (the
   entry), e = h + sqrt(g) (the exit).
3. `g_roots`: the roots of g in [0, 1] by the derivative cascade (`tubejax._roots.poly_roots`;
   `g_solver` replaces it, e.g. the closed-form quartic).
4. `real_intervals`: the maximal intervals of [0, 1] where g > 0 (at most n + 1). An end is
   open where it is a root of g, closed where it is t = 0 or 1 with g > 0 (an end sphere).
5. `chord_extremes` (the default strategy `extremes`): lo_i = min f, hi_i = max e on each
   interval; the ray meets the interval's spheres exactly in [lo_i, hi_i] (f and e are
   continuous). The guarantee: on g > 0, f' = h' - g'/(2 sqrt g) and e' = h' + g'/(2 sqrt g),
   so 4 g f' e' = 4 h'^2 g - g'^2 = P1 (`p1_coefficients`, degree 4n - 2). Every point where
   f or e changes direction is a root of P1 where P1 changes sign, except where f' and e'
   vanish together (h' = g' = 0: a double root of P1, found as a root of h'); if P1 vanishes
   identically, f or e is constant and the other one turns where h' does. So the candidates
   of `stationary_points` (every root of P1 and P1' in [0, 1] by the cascade, which skips
   none, and the roots of h') contain every extremum of f and e. At an open end f' -> -inf
   (left) or +inf (right), and e' the opposite, so an open end is neither min f nor max e:
   the extremes on an interval are among its closed ends and the candidates inside it.
   Evaluating f or e at any other point of the interval gives a real chord end, never below
   min f or above max e, so no root needs classifying, and an interval's own ends (f = e = h
   at an open end) are candidates too, so every interval has one. Exact up to the root
   finder's resolution; none of the paper's root-count claims is used.
   `tubejax._paper_scheme.paper_extremes` is the paper's scheme under the same interface.
6. `union_hit`: the ray covers the union of the [lo_i, hi_i]; the hit is its first boundary
   beyond `near`: the exit of the union's piece that holds `near` (a ray starting inside),
   else the nearest entry lo_i > near.
7. `polish_hit`: Newton steps on the hit's curve parameter (`polish`): the root searches
   leave t first-order off, so the normal too; x is second-order accurate already.
8. `hit_record`: distance, curve parameter, normal (ray point minus curve point), colour.

f and e are evaluated from the curve's coordinates (`chord`), not from g's expanded
coefficients, which cancel for thin tubes in float32.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float

from ._constants import FAR, ITERATIONS, POLISH_SLACK, POLISH_STEPS, SCALE_FLOOR
from ._frame import ray_frame
from ._poly import bezier_to_monomial, g_value, p1_value, poly_derivative, poly_eval, poly_mul
from ._roots import bisect, poly_roots, quadratic_roots


class Hit(eqx.Module):
    """Result of a ray / piece (or ray / tube set) intersection.

    `distance` is the ray parameter along the unit direction, `t` the curve parameter
    (local to the piece in `intersect`, of the cubic segment in `trace`), `normal` the
    outward unit surface normal. Where `hit` is False the other fields are filler
    (distance = FAR, t = 0, normal = 0).
    """

    hit: Bool[Array, "..."]
    distance: Float[Array, "..."]
    t: Float[Array, "..."]
    normal: Float[Array, "... 3"]
    color: Float[Array, "... 3"]


def ray_space(origin: Float[Array, "3"], direction: Float[Array, "3"], control: Float[Array, "K 3"], control_radius: Float[Array, "K"]):
    """Control points in normalised ray space.

    Returns `(q (K,3), r (K,), frame (3,3), offset, scale)`: world point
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


def g_coefficients(q: Float[Array, "K 3"], r: Float[Array, "K"]):
    """h(t) = x(t) (K coefficients) and g(t) = r^2 - y^2 - z^2 (2K - 1), ascending."""
    m = bezier_to_monomial(q)  # (K coeffs, 3 axes)
    rm = bezier_to_monomial(r)
    return m[:, 0], poly_mul(rm, rm) - poly_mul(m[:, 1], m[:, 1]) - poly_mul(m[:, 2], m[:, 2])


def p1_coefficients(h, g):
    """P1 = 4 h'^2 g - g'^2 (degree 4n - 2 for h of degree n), ascending: 4 g f' e' on g > 0,
    so its roots hold every stationary point of f = h - sqrt(g) and of e = h + sqrt(g)."""
    dh, dg = poly_derivative(h), poly_derivative(g)
    return 4.0 * poly_mul(poly_mul(dh, dh), g) - poly_mul(dg, dg)


def g_roots(g, iterations, find_root=bisect, value=None):
    """Roots of g in [0, 1] (2n slots, ascending) and which slots hold one: the derivative
    cascade (`poly_roots`; for a quartic g: g'' in closed form, 3 + 4 = 7 searches), g itself
    evaluated by `value(t)` where given (the pipeline's `g_value`)."""
    return poly_roots(g, iterations, find_root, value=value)


def real_intervals(g, roots, valid, value=None):
    """The maximal intervals of [0, 1] where g > 0, from its sorted sign-changing roots.

    Returns `(a, b, a_open, b_open, ok)`, each `(n + 1,)` for 2n root slots. The sorted end
    list is [0 if g(0) > 0] + roots + [1 if g(1) > 0]; consecutive pairs are the intervals,
    because g changes sign exactly at the detected roots. `value(t)`: g's evaluation, as
    in `g_roots` (default Horner on `g`).
    """
    value = (lambda t: poly_eval(g, t)) if value is None else value
    n = roots.shape[0]
    zero, one = jnp.zeros_like(roots[:1]), jnp.ones_like(roots[:1])
    ends = jnp.concatenate([zero, roots, one])
    is_root = jnp.concatenate([jnp.zeros(1, bool), jnp.ones(n, bool), jnp.zeros(1, bool)])
    use = jnp.concatenate([value(zero) > 0, valid, value(one) > 0])
    # Stable compaction of the used ends to the front.
    order = jnp.argsort(jnp.where(use, 0, 1) * (n + 4) + jnp.arange(n + 2))
    ends, is_root, use = ends[order], is_root[order], use[order]
    return ends[0::2], ends[1::2], is_root[0::2], is_root[1::2], use[1::2]


def stationary_points(h, g, iterations, find_root=bisect, value=None):
    """Candidate parameters in [0, 1] that hold every stationary point of f and e (module
    docstring, step 5): all slots of the roots of P1 and of P1' (`poly_roots`, 2 levels; P1
    itself evaluated by `value(t)` where given, the pipeline's `p1_value`), and the roots of
    h' (closed form; 1.0 where missing). `(8n - 3,)`; slots without a root hold some point
    of [0, 1], harmless as a candidate."""
    p1_t, _ = poly_roots(p1_coefficients(h, g), iterations, find_root, levels=2, value=value)
    dh = poly_derivative(h)
    dh = jnp.concatenate([dh, jnp.zeros((3 - dh.shape[0],) + dh.shape[1:], dh.dtype)]) if dh.shape[0] < 3 else dh
    s1, s2 = quadratic_roots(dh[2], dh[1], dh[0])
    return jnp.concatenate([p1_t, jnp.stack([s1, s2])])


def chord(qm, rm, t):
    """The chord of the sphere at `t` (any shape): `(f, e, g)`, entry f = x - sqrt(g), exit
    e = x + sqrt(g), with g = r^2 - y^2 - z^2 evaluated from the curve's monomial
    coefficients `qm (K,3)`, `rm (K,)` (f = e = x where g <= 0)."""
    x = poly_eval(qm[:, 0], t)
    gv = g_value(qm, rm, t)
    s = jnp.sqrt(jnp.maximum(gv, 0.0))
    return x - s, x + s, gv


def chord_extremes(h, g, qm, rm, intervals, iterations, find_root=bisect):
    """The kernel's strategy: `(lo, t_lo, hi, t_hi)` per interval, lo = min f and hi = max e
    over the interval's ends and the `stationary_points` inside it (module docstring, step
    5); lo = FAR, hi = -FAR for an unused slot. Ties go to the ends, so an end hit has t = a
    or b exactly (0 or 1 at a closed end).

    A candidate within the resolution of an open end can fall where g < 0 (the root of g or
    of P1 found on the wrong side); its f = e = x is then off by at most |x'| times that
    resolution, where leaving it out can lose the minimum next to the end altogether.
    `polish_hit` moves such a winner onto the tube.
    """
    a, b, _, _, ok = intervals
    ts = stationary_points(h, g, iterations, find_root, lambda t: p1_value(qm, rm, t))
    f, e, _ = chord(qm, rm, ts)
    inside = (ts >= a[:, None]) & (ts <= b[:, None])  # (intervals, candidates)
    fa, ea, _ = chord(qm, rm, a)
    fb, eb, _ = chord(qm, rm, b)
    cand_t = jnp.concatenate([a[:, None], b[:, None], jnp.broadcast_to(ts, inside.shape)], axis=1)
    cand_f = jnp.concatenate([fa[:, None], fb[:, None], jnp.where(inside, f, FAR)], axis=1)
    cand_e = jnp.concatenate([ea[:, None], eb[:, None], jnp.where(inside, e, -FAR)], axis=1)
    i, j = jnp.argmin(cand_f, axis=1), jnp.argmax(cand_e, axis=1)
    lo, t_lo, hi, t_hi = _pick(cand_f, i), _pick(cand_t, i), _pick(cand_e, j), _pick(cand_t, j)
    return jnp.where(ok, lo, FAR), t_lo, jnp.where(ok, hi, -FAR), t_hi


def _pick(arr, k):
    """arr[..., k] along the last axis by a one-hot sum, not a gather (faster vmapped)."""
    return jnp.sum(jnp.where(jnp.arange(arr.shape[-1]) == jnp.expand_dims(k, -1), arr, 0.0), axis=-1)


def union_hit(lo, t_lo, hi, t_hi, near_n):
    """First boundary beyond `near_n` of the union of the intervals [lo_i, hi_i]:
    `(x, t, k, exits)`, x = FAR on a miss, k the interval that gives the hit and `exits`
    whether it is an exit. Where near_n lies in an interval (lo_i <= near_n < hi_i) the
    intervals it reaches are merged (one pass per interval suffices) and the exit of that
    piece of the union is returned; else the nearest entry lo_i > near_n."""
    reach, t_reach, k_reach = near_n + 0.0 * lo[0], 0.0 * t_hi[0], jnp.int32(0)
    for _ in range(lo.shape[0]):
        extend = jnp.where((lo <= reach) & (hi > reach), hi, -FAR)
        k = jnp.argmax(extend)
        longer = _pick(extend, k) > -FAR
        reach, t_reach, k_reach = jnp.where(longer, _pick(hi, k), reach), jnp.where(longer, _pick(t_hi, k), t_reach), jnp.where(longer, k, k_reach)
    ahead = jnp.where(lo > near_n, lo, FAR)
    k = jnp.argmin(ahead)
    exits = reach > near_n
    return jnp.where(exits, reach, _pick(ahead, k)), jnp.where(exits, t_reach, _pick(t_lo, k)), jnp.where(exits, k_reach, k), exits


def polish(qm, rm, x, t, exits):
    """One Newton step on the curve parameter of a chord end at a stationary point:
    `(x1, t1, g1)`, the new chord end on the same side (entry, or exit where `exits`) and g
    there (-1 where the step is undefined).

    X = (x, 0, 0) lies on the sphere at t, and f (or e) is stationary there iff
    F(t) = (x - p_x) p_x' - p_y p_y' - p_z p_z' + r r' = 0 (half the t-derivative of
    r^2 - |X - p(t)|^2 at fixed X). A root search leaves t off by about its resolution, and
    by more where P1's root is ill-conditioned in float32 (a flat minimum); x is off by the
    square of that, the normal and t by its first power. A Newton step on F at fixed x
    squares the error of t.
    """
    d1, d2 = poly_derivative(qm), poly_derivative(rm)
    p, dp, ddp = poly_eval(qm, t), poly_eval(d1, t), poly_eval(poly_derivative(d1), t)
    r, dr, ddr = poly_eval(rm, t), poly_eval(d2, t), poly_eval(poly_derivative(d2), t)
    u = jnp.stack([x - p[0], -p[1], -p[2]])  # X - p(t)
    fun = jnp.dot(u, dp) + r * dr
    slope = -jnp.dot(dp, dp) + jnp.dot(u, ddp) + dr * dr + r * ddr
    t1 = t - fun / jnp.where(slope != 0, slope, 1.0)
    f1, e1, g1 = chord(qm, rm, t1)
    return jnp.where(exits, e1, f1), t1, jnp.where(slope != 0, g1, -1.0)


def polish_hit(qm, rm, x, t, k, exits, intervals, near_n):
    """The hit `(x, t)` after `POLISH_STEPS` `polish` steps, each kept where it stays in the
    hit's interval k, lands on g > 0, and does not worsen the value by more than its rounding
    (`POLISH_SLACK` ulps; an entry stays beyond near_n) unless the hit was not on the tube
    (g <= 0 there, `chord_extremes`): every chord end of the interval is a valid candidate,
    so this never overshoots min f or max e. A closed-end hit (t = 0 or 1) is left alone, so
    t stays exact."""
    a, b = _pick(intervals[0], k), _pick(intervals[1], k)
    inner = (t > 0) & (t < 1) & (x < FAR)
    for _ in range(POLISH_STEPS):
        x1, t1, g1 = polish(qm, rm, x, t, exits)
        slack = POLISH_SLACK * jnp.finfo(x.dtype).eps * (1.0 + jnp.abs(x))  # rounding of x at a flat extremum
        better = jnp.where(exits, x1 >= x - slack, (x1 <= x + slack) & (x1 > near_n)) | (g_value(qm, rm, t) <= 0)
        keep = inner & (t1 >= a) & (t1 <= b) & (g1 > 0) & better
        x, t = jnp.where(keep, x1, x), jnp.where(keep, t1, t)
    return x, t


def hit_record(qm, frame, offset, scale, x, t, hit, control_color=None) -> Hit:
    """The `Hit` from the normalised ray parameter `x` and curve parameter `t`: the normal is
    ray point (x, 0, 0) minus curve point in ray space, rotated back to world (it faces the
    ray at an entry and points along it at an exit; -direction where the hit point lies on
    the curve itself); colour from the colour spline."""
    pc = poly_eval(qm, t)
    n_rs = jnp.stack([x - pc[0], -pc[1], -pc[2]])
    n_len = jnp.linalg.norm(n_rs)
    # A hit on the centre curve itself (a tube thinner than float32 resolves there) has no
    # radial direction: its normal faces the ray.
    n_unit = jnp.where(n_len > 0, n_rs / jnp.where(n_len > 0, n_len, 1.0), jnp.array([-1.0, 0.0, 0.0], x.dtype))
    normal = jnp.where(hit, n_unit @ frame, 0.0)
    distance = jnp.where(hit, offset + scale * x, FAR)
    if control_color is None:
        color = jnp.zeros(3, x.dtype)
    else:
        color = poly_eval(bezier_to_monomial(control_color.astype(x.dtype)), t)
    return Hit(hit=hit, distance=distance, t=jnp.where(hit, t, 0.0), normal=normal, color=jnp.where(hit, color, 0.0))


def intersect(
    origin: Float[Array, "3"],
    direction: Float[Array, "3"],
    control: Float[Array, "K 3"],
    control_radius: Float[Array, "K"],
    control_color: Float[Array, "K 3"] | None = None,
    *,
    iterations=ITERATIONS,
    near=0.0,
    find_root=bisect,
    g_solver=None,
    extremes=chord_extremes,
) -> Hit:
    """Nearest intersection beyond `near` of one ray with one tube piece (K = 3 or 4 Bezier
    control points).

    The piece is the union of spheres of radius |r(t)| centred on the Bezier curve of
    `control`, t in [0, 1]. `direction` need not be unit length; `distance` is measured
    along the unit direction. A ray whose point at `near` lies inside the piece hits where
    it leaves the union of the piece's chords. Jit-able, vmappable; float32 or float64 from
    the inputs. The stages are parameters: `find_root` (every root search, `bisect`'s
    signature), `g_solver(g, iterations) -> (roots, valid)` in place of `g_roots`, and
    `extremes` (`chord_extremes`'s signature; `tubejax._paper_scheme.paper_extremes`).
    """
    if control.shape[0] not in (3, 4) or control_radius.shape != control.shape[:1] or control.shape[1:] != (3,):
        raise ValueError(f"a piece has 3 or 4 control points (K, 3) and K radii, got control {control.shape} and radius {control_radius.shape}")
    dtype = jnp.result_type(origin, direction, control, control_radius)
    origin, direction = origin.astype(dtype), direction.astype(dtype)
    control, control_radius = control.astype(dtype), control_radius.astype(dtype)
    q, r, frame, offset, scale = ray_space(origin, direction, control, control_radius)
    qm, rm = bezier_to_monomial(q), bezier_to_monomial(r)
    h, g = g_coefficients(q, r)
    g_at = lambda t: g_value(qm, rm, t)  # noqa: E731
    roots, valid = g_roots(g, iterations, find_root, g_at) if g_solver is None else g_solver(g, iterations)
    intervals = real_intervals(g, roots, valid, g_at)
    # (GLSL returns the miss here where no interval exists: the record the rest gives.)
    lo, t_lo, hi, t_hi = extremes(h, g, qm, rm, intervals, iterations, find_root)
    near_n = (jnp.asarray(near, dtype) - offset) / scale
    x, tt, k, exits = union_hit(lo, t_lo, hi, t_hi, near_n)
    x, tt = polish_hit(qm, rm, x, tt, k, exits, intervals, near_n)
    return hit_record(qm, frame, offset, scale, x, tt, x < FAR, control_color)
