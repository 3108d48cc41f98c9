"""The kernel's repair for intervals closed at both ends, and the paper's scheme for comparison.

The study finds the paper's claims (a) and (c) false, and only on intervals closed at both
ends (g > 0 on all of [0, 1]): there f''' can have 2 or 3 roots and f'' 3, so the paper's
single f''' search can leave roots of f'' unbracketed and miss the minimum of f. (On every
interval with an open end the claims held in all cases counted.)

The repair proposed here is now in the kernel: `tubejax._intersect.interval_minimum` (and
its GLSL twin) adds, on closed-closed intervals only, the candidates of `sampled_minimum`
(f' sampled at CLOSED_SAMPLES + 1 points, the first and the last rising cell searched, the
smallest sample a candidate) to those of `paper_minimum`, and keeps the smallest. This module
keeps the names the study runner measures: `interval_minimum_sampled` / `intersect_distance`
are the kernel's answer, and `paper=True` gives the paper's scheme alone (`paper_minimum`;
with the kernel's per-dtype floor of g) to show what the repair changes.
"""

from __future__ import annotations

import jax.numpy as jnp

from .._constants import CLOSED_SAMPLES, FAR, ITERATIONS
from .._intersect import g_coefficients, g_roots, interval_minimum, paper_minimum, ray_space, real_intervals

#: Cells of the f' sampling on closed-closed intervals (the kernel's constant).
SAMPLES = CLOSED_SAMPLES


def interval_minimum_sampled(h, g, a, b, a_open, b_open, iterations, hsign=1.0, paper=False):
    """The kernel's `interval_minimum` (with the sampled candidates on closed-closed intervals),
    or with `paper=True` the paper's scheme alone (`paper_minimum`)."""
    return (paper_minimum if paper else interval_minimum)(h, g, a, b, a_open, b_open, iterations, hsign)


def intersect_distance(origin, direction, control, control_radius, *, iterations=ITERATIONS, near=0.0, paper=False):
    """Hit and distance as `tubejax.intersect` computes them; `paper=True`: with the paper's
    per-interval minimum (`paper_minimum`) in place of the kernel's."""
    dtype = jnp.result_type(origin, direction, control, control_radius)
    q, r, _, offset, scale = ray_space(origin.astype(dtype), direction.astype(dtype), control.astype(dtype), control_radius.astype(dtype))
    h, g = g_coefficients(q, r)
    roots, valid = g_roots(g, iterations)
    a, b, a_open, b_open, ok = real_intervals(g, roots, valid)
    near_n = (jnp.asarray(near, dtype) - offset) / scale
    # The selection of `tubejax.intersect`.
    front, _ = interval_minimum_sampled(h, g, a, b, a_open, b_open, iterations, 1.0, paper)
    use_front = ok & (front > near_n)
    x = jnp.where(use_front, front, FAR)
    behind = ok & ~use_front
    j = jnp.argmax(jnp.where(behind, front, -FAR))
    back, _ = interval_minimum_sampled(h, g, a[j], b[j], a_open[j], b_open[j], iterations, -1.0, paper)
    back = -back
    use_back = behind[j] & (back > near_n)
    x = jnp.min(x)
    x = jnp.where(use_back & (back < x), back, x)
    hit = x < FAR
    return hit, jnp.where(hit, offset + scale * x, FAR)
