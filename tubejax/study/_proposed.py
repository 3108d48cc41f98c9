"""A proposed repair of the kernel's per-interval minimum, measured by the study.

The study finds the paper's claims (a) and (c) false, and only on intervals closed at
both ends (g > 0 on all of [0, 1]): there f''' can have 2 or 3 roots and f'' 3, so the
kernel's single f''' search can leave roots of f'' unbracketed and miss the minimum of f.
(On every interval with an open end the claims held in all cases counted.)

`interval_minimum_sampled` keeps the kernel's `interval_minimum` and, on closed-closed
intervals only, adds candidates that do not rely on the claims: f' is sampled at K + 1
equally spaced points, the first and the last cell where it rises through zero are
bisected, and the smallest sampled f is a candidate too. The answer is the smallest
candidate, so it is never worse than the kernel's. It can still miss a minimum whose f'
root pair falls into one cell, but then the smallest sample is within
max|f''| (1/K)^2 / 8 of it. `tubejax._intersect` is not changed here; this is the change
proposed for it (and its GLSL twin), as a function the study can measure.
"""

from __future__ import annotations

import jax.numpy as jnp

from .._constants import FAR, ITERATIONS
from .._intersect import bisect, f_derivative, g_coefficients, g_roots, interval_minimum, ray_space, real_intervals

#: Cells of the f' sampling on closed-closed intervals.
SAMPLES = 8


def interval_minimum_sampled(h, g, a, b, a_open, b_open, iterations, hsign=1.0, samples=SAMPLES):
    """`interval_minimum`, plus sampled candidates on intervals closed at both ends."""
    value, t = interval_minimum(h, g, a, b, a_open, b_open, iterations, hsign)
    j = jnp.arange(samples + 1, dtype=g.dtype) / samples
    ts = a[None] + (b - a)[None] * j.reshape((-1,) + (1,) * a.ndim)
    f1 = f_derivative(h, g, ts, 1, hsign) > 0
    rising = ~f1[:-1] & f1[1:]
    k = jnp.arange(samples).reshape((-1,) + (1,) * a.ndim)
    first = jnp.min(jnp.where(rising, k, samples - 1), axis=0)
    last = jnp.max(jnp.where(rising, k, 0), axis=0)
    pick = lambda idx: jnp.take_along_axis(ts, idx[None], axis=0)[0]  # noqa: E731
    cand_t = [bisect(lambda x: f_derivative(h, g, x, 1, hsign), pick(i), pick(i + 1), jnp.zeros_like(a_open), iterations) for i in (first, last)]
    any_rise = jnp.any(rising, axis=0)
    cand_f = [jnp.where(any_rise, f_derivative(h, g, c, 0, hsign), FAR) for c in cand_t]
    fs = f_derivative(h, g, ts, 0, hsign)
    ks = jnp.argmin(fs, axis=0)
    cand_t.append(jnp.take_along_axis(ts, ks[None], axis=0)[0])
    cand_f.append(jnp.min(fs, axis=0))
    closed = ~a_open & ~b_open
    for cf, ct in zip(cand_f, cand_t):
        better = closed & (cf < value)
        value, t = jnp.where(better, cf, value), jnp.where(better, ct, t)
    return value, t


def intersect_distance(origin, direction, control, control_radius, *, iterations=ITERATIONS, near=0.0, samples=SAMPLES):
    """Hit and distance as `tubejax.intersect` computes them, with the proposed minimum."""
    dtype = jnp.result_type(origin, direction, control, control_radius)
    q, r, _, offset, scale = ray_space(origin.astype(dtype), direction.astype(dtype), control.astype(dtype), control_radius.astype(dtype))
    h, g = g_coefficients(q, r)
    roots, valid = g_roots(g, iterations)
    a, b, a_open, b_open, ok = real_intervals(g, roots, valid)
    near_n = (jnp.asarray(near, dtype) - offset) / scale
    # The selection of `tubejax.intersect`, with `interval_minimum_sampled` in place of
    # `interval_minimum`.
    front, _ = interval_minimum_sampled(h, g, a, b, a_open, b_open, iterations, 1.0, samples)
    use_front = ok & (front > near_n)
    x = jnp.where(use_front, front, FAR)
    behind = ok & ~use_front
    j = jnp.argmax(jnp.where(behind, front, -FAR))
    back, _ = interval_minimum_sampled(h, g, a[j], b[j], a_open[j], b_open[j], iterations, -1.0, samples)
    back = -back
    use_back = behind[j] & (back > near_n)
    x = jnp.min(x)
    x = jnp.where(use_back & (back < x), back, x)
    hit = x < FAR
    return hit, jnp.where(hit, offset + scale * x, FAR)
