"""No more halvings than the pixel needs: an iteration count from the projected size.

After N halvings of a parameter bracket of width w the midpoint is within w 2^-(N+1) of the
root, and the surface point it gives moves by at most (max|p'| + max|r'|) per unit of t:
for Bezier control points b_k of degree n, |p'| <= n max_k |b_{k+1} - b_k| (the hodograph's
hull), likewise for r. Seen from the ray's origin, a length L at depth z covers about
L / (z * pixel_angle) pixels. `adaptive_iterations` is the smallest N that keeps that below
`fraction` of a pixel (on the [0, 1] bracket, the widest any search starts from), clipped to
[`min_iterations`, `max_iterations`]; depth is the distance to the sub-segment's bounding
sphere, so the count is conservative.

That bounds where things are (silhouettes, hit points), not how they are shaded: the
normal (x - p(t)) / r(t) turns by about |p'| dt / r, which for tubes a few pixels wide is
far more than the pixel fraction. `normal_tolerance` (radians) also asks for
max|p'| 2^-(N+1) <= tolerance * min r (min r from the Bezier hull: the smallest control
radius), for images whose shading must match too. Measured on rendered images in
`experiments/adaptive_iterations.py`. GLSL twin: glsl/adaptive.glsl (same formula).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import jax.numpy as jnp
import numpy as np

from .._constants import ADAPTIVE_DEPTH_FLOOR, SCALE_FLOOR

#: Fewest halvings an adaptive count may give. The bound above assumes every search of the
#: root chain brackets its root; with fewer halvings the early stages (g', g, f'', f') are
#: too coarse for that and rendered images break the bound. Measured with
#: `experiments/adaptive_iterations.py` (largest geometric error in pixels over its images,
#: fixed counts 4 / 5 / 6 / 7): split methods 5.1 / 2.0 / 0.31 / 0.011, so 6; the cubic
#: method's longer chain (18 searches, g of degree 6) 6.5 / 4.9 / 3.6 / 0.28, so 7.
MIN_ITERATIONS: int = 6

#: Methods whose fewest halvings differ from `MIN_ITERATIONS`.
MIN_ITERATIONS_BY_METHOD: dict[str, int] = {"cubic": 7}


def min_iterations_for(method) -> int:
    """Fewest adaptive halvings for `method` (name or Method)."""
    from . import get_method

    return MIN_ITERATIONS_BY_METHOD.get(get_method(method).name, MIN_ITERATIONS)


def adaptive_iterations(origin, control, control_radius, pixel_angle, fraction=0.5, min_iterations=MIN_ITERATIONS, max_iterations=30, normal_tolerance=None):
    """Halvings for one ray / piece so the parameter error maps to < `fraction` pixel (and,
    with `normal_tolerance`, turns the normal by < that many radians) (int32)."""
    n = control.shape[0] - 1
    speed = n * (jnp.max(jnp.linalg.norm(jnp.diff(control, axis=0), axis=-1)) + jnp.max(jnp.abs(jnp.diff(control_radius))))
    centre = jnp.mean(control, axis=0)
    bound = jnp.max(jnp.linalg.norm(control - centre, axis=-1)) + jnp.max(jnp.abs(control_radius))
    depth = jnp.maximum(jnp.linalg.norm(centre - origin) - bound, ADAPTIVE_DEPTH_FLOOR * bound)
    pixels = speed / (depth * pixel_angle)  # pixels per unit of t, at most
    need = jnp.ceil(jnp.log2(jnp.maximum(pixels / (2.0 * fraction), 1.0)))
    if normal_tolerance is not None:
        r_min = jnp.maximum(jnp.min(jnp.abs(control_radius)), SCALE_FLOOR)
        need = jnp.maximum(need, jnp.ceil(jnp.log2(jnp.maximum(speed / (2.0 * normal_tolerance * r_min), 1.0))))
    return jnp.clip(need, min_iterations, max_iterations).astype(jnp.int32)


@dataclass(frozen=True)
class AdaptiveCount:
    """The parameters of an adaptive count (`adaptive_iterations`), carried by the `Method`
    that `adaptive` returns so the GLSL twin (glsl/adaptive.glsl) computes the same count."""

    pixel_angle: float
    fraction: float
    min_iterations: int
    normal_tolerance: float | None = None

    def uniforms(self) -> dict:
        """Uniform values of glsl/adaptive.glsl's callers (normal tolerance <= 0: none)."""
        tol = -1.0 if self.normal_tolerance is None else float(self.normal_tolerance)
        return {"u_pixel_angle": float(self.pixel_angle), "u_fraction": float(self.fraction), "u_min_iterations": int(self.min_iterations), "u_normal_tolerance": tol}


def adaptive(method, pixel_angle: float, fraction: float = 0.5, min_iterations: int | None = None, normal_tolerance: float | None = None):
    """The `Method` `method` (name or Method) with its iteration count chosen per ray and piece
    by `adaptive_iterations`; the `iterations` it is called with becomes the upper limit;
    `min_iterations` defaults to the method's (`min_iterations_for`); `normal_tolerance` as in
    `adaptive_iterations`. The GLSL backends (`TubeRenderer`, `render_gl`, `intersect_pairs`,
    `trace_gl`) take the returned method too and compute the same count per fragment / pair
    (glsl/adaptive.glsl).

    Under `vmap` (as in `trace`) the per-pair counts make each search loop a `while_loop`
    that runs to the batch's largest count with every lane masked, so the batch costs its
    maximum (plus the masking): the image gets the adaptive accuracy, not the saving. To
    save the work, run the pairs of each count as a batch of their own with a scalar count
    (`group_by_count`, measured in `experiments/adaptive_iterations.py`); per-fragment loops
    (GLSL) save it directly."""
    from . import Method, get_method

    base = get_method(method)
    if base.name.startswith(("newton", "sphere_tracing")):
        raise ValueError(f"adaptive iteration counts assume halving brackets; {base.name!r} does not halve")
    min_iterations = min_iterations_for(base) if min_iterations is None else min_iterations

    def intersect(origin, direction, control, control_radius, control_color=None, *, iterations=30, near=0.0):
        n = adaptive_iterations(origin, control, control_radius, pixel_angle, fraction, min_iterations, iterations, normal_tolerance)
        return base.intersect(origin, direction, control, control_radius, control_color, iterations=n, near=near)

    name = f"{base.name}+adaptive({fraction:g}px)"
    count = AdaptiveCount(float(pixel_angle), float(fraction), int(min_iterations), normal_tolerance)
    return Method(name, intersect, base.control_points, base.iterations, base.summary + ", adaptive count", base=base.name, adaptive=count)


def group_by_count(counts, run: Callable) -> tuple:
    """Per-pair results of `run`, computed one iteration count at a time.

    Under `vmap` a per-pair count makes each search loop a `while_loop` that runs every lane
    to the batch's largest count (masked), so a batch of mixed counts costs its maximum.
    Here `run(count: int, pairs: int array (n,))` is called once per distinct count with the
    indices of the pairs that have it, so it can run them with `count` as a scalar loop bound
    and the work is the sum of the counts; it returns a tuple of arrays with one row per
    given pair, which come back in pair order (host side, numpy)."""
    counts = np.asarray(counts)
    out = None
    for count in np.unique(counts):
        pairs = np.flatnonzero(counts == count)
        part = [np.asarray(x) for x in run(int(count), pairs)]
        if out is None:
            out = [np.empty((counts.size,) + x.shape[1:], x.dtype) for x in part]
        for buf, x in zip(out, part):
            buf[pairs] = x
    return tuple(out) if out is not None else ()
