"""Does the kernel find the true nearest hit? A dense float64 reference, case by case.

`reference_hit` minimises f = h - sqrt(g) on every g > 0 interval of [0, 1] (interval ends
from the certified counter, so no interval is missed) by dense sampling (clustered at the
ends) and a bounded scalar refinement (`scipy.optimize.minimize_scalar`), and maximises
h + sqrt(g) likewise, so the ray covers [min f, max (h + sqrt g)] per interval; the hit is
the first boundary beyond `near` of the union of those: the exit of the union's piece that
holds `near` (a ray starting inside), else the nearest entry. `kernel_errors` compares
`tubejax.intersect` (float64) with it: a *wrong hit* is a hit/miss disagreement or a
distance off by more than `tol` times the segment's ray-space scale.
"""

from __future__ import annotations

import functools

import jax
import numpy as np
from scipy.optimize import minimize_scalar

from .._intersect import intersect, ray_space
from ._cases import Cases, check_cases
from ._certified import count_polys, hg, require_x64

#: Samples per interval for the dense reference.
SAMPLES = 4097


def _poly(c, t):
    return np.polynomial.polynomial.polyval(t, c)


def _extreme(fun, t0, t1, samples=SAMPLES):
    """Minimum of fun on [t0, t1]: dense samples, then a bounded refinement near the best."""
    u = 0.5 * (1.0 - np.cos(np.pi * np.arange(samples) / (samples - 1)))
    t = t0 + (t1 - t0) * u
    v = fun(t)
    k = int(np.argmin(v))
    best_t, best_v = t[k], v[k]
    lo, hi = t[max(k - 1, 0)], t[min(k + 1, samples - 1)]
    if hi > lo:
        res = minimize_scalar(lambda x: float(fun(np.array([x]))[0]), bounds=(lo, hi), method="bounded", options={"xatol": 1e-14 * max(1.0, abs(hi))})
        if res.fun < best_v:
            best_t, best_v = float(res.x), float(res.fun)
    return best_v, best_t


def reference_hit(h, g, offset, scale, near=0.0, intervals=None):
    """(hit, distance, t) of the dense reference for ray-space h, g (see module docstring)."""
    if intervals is None:
        intervals = count_polys(h, g).intervals
    near_n = (near - offset) / scale
    s = lambda t: np.sqrt(np.maximum(_poly(g, t), 0.0))  # noqa: E731
    lo, hi, t_lo, t_hi = [], [], [], []
    for iv in intervals:
        front, tf = _extreme(lambda t: _poly(h, t) - s(t), iv.t0, iv.t1)
        back, tb = _extreme(lambda t: -(_poly(h, t) + s(t)), iv.t0, iv.t1)
        lo, hi, t_lo, t_hi = lo + [front], hi + [-back], t_lo + [tf], t_hi + [tb]
    # Pieces of the union, by entry; the one with start <= near_n < end gives the exit.
    start = reach = t_exit = None
    for k in np.argsort(lo):
        if start is None or lo[k] > reach:
            if start is not None and start <= near_n < reach:
                break
            start, reach, t_exit = lo[k], hi[k], t_hi[k]
        elif hi[k] > reach:
            reach, t_exit = hi[k], t_hi[k]
    if start is not None and start <= near_n < reach:
        return True, offset + scale * reach, t_exit
    ahead = [(x, t) for x, t in zip(lo, t_lo) if x > near_n]
    if not ahead:
        return False, np.inf, 0.0
    x, t = min(ahead)
    return True, offset + scale * x, t


@functools.cache
def _kernel(iterations: int):
    return jax.jit(jax.vmap(lambda o, d, c, r: intersect(o, d, c, r, iterations=iterations)))


@functools.cache
def _frame():
    def one(o, d, c, r):
        _, _, _, offset, scale = ray_space(o, d, c, r)
        return offset, scale

    return jax.jit(jax.vmap(one))


def kernel_errors(cases: Cases, iterations: int = 10, tol: float = 1e-4) -> dict:
    """Compare `tubejax.intersect` (float64) with the dense reference on every case.

    Returns arrays `kernel_hit`, `kernel_distance`, `reference_hit`, `reference_distance`,
    `error` (|difference| / scale, inf on a hit/miss disagreement) and `wrong` (error > tol).
    """
    require_x64()
    o, d, c, r = check_cases(cases.origin, cases.direction, cases.control, cases.control_radius, tube=False)
    hit = _kernel(int(iterations))(o, d, c, r)
    k_hit, k_dist = np.asarray(hit.hit), np.asarray(hit.distance)
    offset, scale = (np.asarray(x) for x in _frame()(o, d, c, r))
    h, g = hg(o, d, c, r)
    ref_hit = np.zeros(len(o), bool)
    ref_dist = np.full(len(o), np.inf)
    for i in range(len(o)):
        ref_hit[i], ref_dist[i], _ = reference_hit(h[i], g[i], offset[i], scale[i])
    err = np.where(k_hit & ref_hit, np.abs(k_dist - ref_dist) / scale, np.where(k_hit == ref_hit, 0.0, np.inf))
    return {
        "kernel_hit": k_hit,
        "kernel_distance": np.where(k_hit, k_dist, np.inf),
        "reference_hit": ref_hit,
        "reference_distance": ref_dist,
        "error": err,
        "wrong": err > tol,
    }


# --- the same reference in JAX, for the large run -----------------------------------------

#: Samples per interval of the JAX reference, and golden-section steps after them.
JAX_SAMPLES = 1025
GOLDEN_STEPS = 40


def _golden_min(fun, lo, hi, steps=GOLDEN_STEPS):
    """Golden-section minimum of a (locally unimodal) fun on [lo, hi]: (value, t)."""
    import jax.numpy as jnp

    inv = (jnp.sqrt(5.0) - 1.0) / 2.0

    def body(_, c):
        lo, hi = c
        x1 = hi - inv * (hi - lo)
        x2 = lo + inv * (hi - lo)
        left = fun(x1) < fun(x2)
        return jnp.where(left, lo, x1), jnp.where(left, x2, hi)

    lo, hi = jax.lax.fori_loop(0, steps, body, (lo, hi))
    t = 0.5 * (lo + hi)
    return fun(t), t


def dense_extreme(h, g, a, b, hsign, samples=JAX_SAMPLES):
    """Min over [a, b] of hsign * h - sqrt(g): dense Chebyshev-clustered samples + golden section."""
    import jax.numpy as jnp

    from .._poly import poly_eval

    fun = lambda t: hsign * poly_eval(h, t) - jnp.sqrt(jnp.maximum(poly_eval(g, t), 0.0))  # noqa: E731
    u = 0.5 * (1.0 - jnp.cos(jnp.pi * jnp.arange(samples, dtype=g.dtype) / (samples - 1)))
    t = a + (b - a) * u
    v = fun(t)
    k = jnp.argmin(v)
    lo, hi = t[jnp.maximum(k - 1, 0)], t[jnp.minimum(k + 1, samples - 1)]
    gv, gt = _golden_min(fun, lo, hi)
    better = gv < v[k]
    return jnp.where(better, gv, v[k]), jnp.where(better, gt, t[k])


def reference_case(origin, direction, control, control_radius, samples=JAX_SAMPLES, near=0.0):
    """JAX twin of `reference_hit` for one case (intervals from the kernel's g roots at
    float64 resolution): `(hit, distance)`; vmappable."""
    import jax.numpy as jnp

    from .._constants import FAR
    from .._intersect import g_coefficients, g_roots, real_intervals
    from ._checker import G_ITERATIONS

    q, r, _, offset, scale = ray_space(origin, direction, control, control_radius)
    h, g = g_coefficients(q, r)
    roots, valid = g_roots(g, G_ITERATIONS)
    a, b, _, _, ok = real_intervals(g, roots, valid)
    front = jax.vmap(lambda aa, bb: dense_extreme(h, g, aa, bb, 1.0, samples)[0])(a, b)
    back = -jax.vmap(lambda aa, bb: dense_extreme(h, g, aa, bb, -1.0, samples)[0])(a, b)
    near_n = (near - offset) / scale
    front, back = jnp.where(ok, front, FAR), jnp.where(ok, back, -FAR)
    # Sweep the intervals by entry (as `reference_hit`): a piece of the union
    # closes at a gap; the hit is the exit of the piece with start <= near_n < end, if any.
    order = jnp.argsort(front)
    start, reach, exit_ = FAR + 0.0 * front[0], -FAR + 0.0 * front[0], FAR + 0.0 * front[0]
    for k in range(front.shape[0] + 1):
        lo_k = front[order[k]] if k < front.shape[0] else FAR
        hi_k = back[order[k]] if k < front.shape[0] else -FAR
        gap = lo_k > reach
        exit_ = jnp.where(gap & (start <= near_n) & (reach > near_n), reach, exit_)
        start = jnp.where(gap, lo_k, start)
        reach = jnp.where(gap, hi_k, jnp.maximum(reach, hi_k))
    entry = jnp.min(jnp.where(front > near_n, front, FAR))
    x = jnp.where(exit_ < FAR, exit_, entry)
    return x < FAR, jnp.where(x < FAR, offset + scale * x, FAR), scale
