"""The paper's per-interval minimum search (Sect. 3.2), kept as a strategy to compare against.

The paper finds min f = h - sqrt(g) on each interval where g > 0 by bisection on f''', then
f'', then f' between consecutive roots of the derivative above, and searches f' only where
it rises through zero, on the strength of three observed claims: (a) at most 1 root of
f''', 2 of f'' per interval, (c) the middle of three roots of f' is a maximum. The study
(README, "Root-count claims") found (a) and (c) false on intervals closed at both ends, where
this scheme then misses the minimum; the kernel (`tubejax._intersect.chord_extremes`) needs
no claims. `paper_extremes` has the signature of the kernel's strategy, so
`intersect(..., extremes=paper_extremes)` is the paper's kernel with everything else
shared (used by the study's "paper" column and experiments/kernel_repair.py). JAX only: the
GLSL renderer runs the kernel's strategy.

f's derivatives divide by powers of sqrt(g): g is floored at `g_floor(dtype)` there, and at
an open end (a root of g) the known limit signs are used instead of evaluating.
"""

from __future__ import annotations

import jax.numpy as jnp

from ._constants import FAR, G_FLOOR, G_FLOOR_FLOAT64
from ._poly import poly_derivative, poly_eval
from ._roots import bisect


def g_floor(dtype) -> float:
    """The floor of g where f's derivatives divide by it: `G_FLOOR_FLOAT64` in float64, else
    `G_FLOOR` (float32)."""
    return G_FLOOR_FLOAT64 if jnp.dtype(dtype) == jnp.float64 else G_FLOOR


def f_derivative(h, g, t, order: int, hsign=1.0):
    """k-th derivative (k in 0..3) of f = hsign * h - sqrt(g) at t, h of any degree, g floored
    (`g_floor`). hsign = -1 gives -e, e = h + sqrt(g) the exit."""
    g0 = jnp.maximum(poly_eval(g, t), g_floor(jnp.result_type(g, t)))
    s = jnp.sqrt(g0)
    if order == 0:
        return hsign * poly_eval(h, t) - s
    dh, dg = poly_derivative(h), poly_derivative(g)
    g1 = poly_eval(dg, t)
    if order == 1:
        return hsign * poly_eval(dh, t) - g1 / (2.0 * s)
    d2h, d2g = poly_derivative(dh), poly_derivative(dg)
    g2 = poly_eval(d2g, t)
    if order == 2:
        return hsign * poly_eval(d2h, t) - g2 / (2.0 * s) + g1 * g1 / (4.0 * g0 * s)
    g3 = poly_eval(poly_derivative(d2g), t)
    h3 = poly_eval(poly_derivative(d2h), t) if h.shape[0] > 3 else 0.0
    return hsign * h3 - g3 / (2.0 * s) + 3.0 * g1 * g2 / (4.0 * g0 * s) - 3.0 * g1 * g1 * g1 / (8.0 * g0 * g0 * s)


def _end_positive(h, g, t, is_open, order, left, hsign):
    """Sign of f^(order) at an interval end: the limit at a root of g, else evaluated.

    At a root of g the -sqrt(g) term dominates: at a left end (g rising) f', f'', f''' tend
    to -inf, +inf, -inf; at a right end (g falling) all three tend to +inf.
    """
    limit = True if not left else (order == 2)
    return jnp.where(is_open, limit, f_derivative(h, g, t, order, hsign) > 0)


def paper_minimum(h, g, a, b, a_open, b_open, iterations, hsign=1.0, find_root=bisect):
    """Minimum of f = hsign*h - sqrt(g) over [a, b] (elementwise) by the paper's scheme:
    `(value, t)`, value FAR where no candidate is found.

    f''' is assumed to have at most one root on the interval (claim (a)); it bounds two
    pieces where f'' is monotone, whose f'' roots bound three pieces where f' is monotone.
    The first and the last piece where f' rises through zero are searched (claim (c)), and
    closed ends are candidates (the end spheres).
    """
    fd = lambda order: (lambda t: f_derivative(h, g, t, order, hsign))  # noqa: E731
    pos = lambda t, is_open, order, left: _end_positive(h, g, t, is_open, order, left, hsign)  # noqa: E731

    # f''': one root splits [a, b]; without a sign change there is none (use b).
    p3a, p3b = pos(a, a_open, 3, True), pos(b, b_open, 3, False)
    t3 = jnp.where(p3a != p3b, find_root(fd(3), a, b, p3a, iterations), b)
    t3_open = jnp.where(p3a != p3b, False, b_open)

    # f'': a root in each monotone piece [a, t3], [t3, b] where it changes sign.
    p2a, p2m, p2b = pos(a, a_open, 2, True), pos(t3, t3_open, 2, False), pos(b, b_open, 2, False)
    r1 = jnp.where(p2a != p2m, find_root(fd(2), a, t3, p2a, iterations), a)
    r2 = jnp.where(p2m != p2b, find_root(fd(2), t3, b, p2m, iterations), b)

    # f': pieces [a, r1], [r1, r2], [r2, b]; keep those where f' goes from - to +.
    knots = [a, r1, r2, b]
    is_open = [a_open, jnp.zeros_like(a_open), jnp.zeros_like(a_open), b_open]
    p1 = [pos(knots[k], is_open[k], 1, k == 0) for k in range(4)]
    rising = [(~p1[k]) & p1[k + 1] & (knots[k + 1] > knots[k]) for k in range(3)]
    first = jnp.where(rising[0], 0, jnp.where(rising[1], 1, 2))
    last = jnp.where(rising[2], 2, jnp.where(rising[1], 1, 0))
    lo, hi, rise = jnp.stack(knots[:3]), jnp.stack(knots[1:]), jnp.stack(rising)
    pick = lambda arr, idx: jnp.take_along_axis(arr, idx[None], axis=0)[0]  # noqa: E731
    cand_t, cand_ok = [], []
    for idx in (first, last):
        cand_t.append(find_root(fd(1), pick(lo, idx), pick(hi, idx), jnp.zeros_like(a_open), iterations))
        cand_ok.append(pick(rise, idx))
    cand_t = jnp.stack(cand_t + [a, b])
    cand_f = jnp.where(jnp.stack(cand_ok + [~a_open, ~b_open]), f_derivative(h, g, cand_t, 0, hsign), FAR)
    k = jnp.argmin(cand_f, axis=0)
    return pick(cand_f, k), pick(cand_t, k)


def paper_extremes(h, g, qm, rm, intervals, iterations, find_root=bisect):
    """The kernel's strategy interface (`tubejax._intersect.chord_extremes`) by the paper's
    scheme: `paper_minimum` of f for the entries and of -e for the exits, on every interval
    (`qm`, `rm`, the curve, are not used)."""
    a, b, a_open, b_open, ok = intervals
    lo, t_lo = paper_minimum(h, g, a, b, a_open, b_open, iterations, 1.0, find_root)
    neg_hi, t_hi = paper_minimum(h, g, a, b, a_open, b_open, iterations, -1.0, find_root)
    return jnp.where(ok, lo, FAR), t_lo, jnp.where(ok & (neg_hi < FAR), -neg_hi, -FAR), t_hi
