"""Where the cubic kernel's time goes, per lane of a vmapped batch on one CPU core: the
kernel at several batch sizes, then each stage of `tubejax._intersect.intersect` cut off
after it (the stages before it included), and the prefilter `line_meets_tube`.

    python experiments/kernel_stages.py [--lanes 16384] [--iterations 8]

Rays from the close orbit camera of the 100,000-segment furball towards a random piece's
second control point (so most hit). Prints microseconds per lane, best of 5."""

from __future__ import annotations

import argparse
import os
import time

import jax
import jax.numpy as jnp
import numpy as np

from tubejax import datasets, orbit_camera
from tubejax import _intersect as I
from tubejax._poly import bezier_to_monomial, g_value, p1_value
from tubejax._trace import tube_pieces
from tubejax._traverse import line_meets_tube
from tubejax.methods import get_method


def _stage(k: int, iterations: int):
    """The kernel cut off after stage `k` (0: ray space and coefficients ... 6: the polish;
    7: the whole kernel), summed so nothing is dead code."""

    def f(origin, direction, control, control_radius):
        q, r, frame, offset, scale = I.ray_space(origin, direction, control, control_radius)
        qm, rm = bezier_to_monomial(q), bezier_to_monomial(r)
        h, g = I.g_coefficients(q, r)
        if k == 0:
            return jnp.sum(h) + jnp.sum(g) + jnp.sum(qm)
        g_at = lambda t: g_value(qm, rm, t)  # noqa: E731
        roots, valid = I.g_roots(g, iterations, I.bisect, g_at)
        if k == 1:
            return jnp.sum(roots) + jnp.sum(valid)
        intervals = I.real_intervals(g, roots, valid, g_at)
        if k == 2:
            return sum(jnp.sum(x) for x in intervals)
        if k == 3:
            return jnp.sum(I.stationary_points(h, g, iterations, I.bisect, lambda t: p1_value(qm, rm, t))) + jnp.sum(intervals[0])
        lo, t_lo, hi, t_hi = I.chord_extremes(h, g, qm, rm, intervals, iterations, I.bisect)
        if k == 4:
            return jnp.sum(lo) + jnp.sum(hi) + jnp.sum(t_lo)
        near_n = (0.0 - offset) / scale
        x, t, kk, exits = I.union_hit(lo, t_lo, hi, t_hi, near_n)
        if k == 5:
            return x + t
        x, t = I.polish_hit(qm, rm, x, t, kk, exits, intervals, near_n)
        if k == 6:
            return x + t
        hit = I.hit_record(qm, frame, offset, scale, x, t, x < I.FAR, None)
        return hit.distance + jnp.sum(hit.normal)

    return jax.jit(jax.vmap(f))


STAGES = ("ray space, coefficients", "+ roots of g", "+ intervals", "+ stationary points (P1 cascade)", "+ chord extremes", "+ union hit", "+ polish", "whole kernel")


def _per_lane(f, args, lanes: int) -> float:
    jax.block_until_ready(f(*args))
    best = np.inf
    for _ in range(5):
        t0 = time.perf_counter()
        jax.block_until_ready(f(*args))
        best = min(best, time.perf_counter() - t0)
    return 1e6 * best / lanes


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--lanes", type=int, default=16384)
    ap.add_argument("--iterations", type=int, default=get_method("cubic").default_iterations)
    args = ap.parse_args(argv)
    tubes = datasets.furball(1000, 100_000, seed=0)
    cam = orbit_camera(tubes, view="close", width=512, height=512)
    pieces = tube_pieces(tubes, "cubic")
    rng = np.random.default_rng(0)
    m = get_method("cubic")
    print(f"load average {os.getloadavg()[0]:.1f}; cubic kernel, {args.iterations} halvings; us per lane, best of 5")

    def batch(n):
        idx = rng.integers(0, pieces.control.shape[0], n)
        o = np.repeat(np.asarray(cam.eye, np.float32)[None], n, 0)
        d = np.asarray(pieces.control)[idx, 1] - o
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        return jnp.asarray(o), jnp.asarray(d), pieces.control[idx], pieces.control_radius[idx]

    whole = jax.jit(jax.vmap(lambda o, d, c, r: m.intersect(o, d, c, r, iterations=args.iterations).distance))
    for n in (256, 1024, 4096, args.lanes):
        print(f"  batch {n:6d}: {_per_lane(whole, batch(n), n):.2f}")
    data = batch(args.lanes)
    print(f"stages at batch {args.lanes}:")
    for k, name in enumerate(STAGES):
        print(f"  {name:36s} {_per_lane(_stage(k, args.iterations), data, args.lanes):.2f}")
    screen = jax.jit(jax.vmap(lambda o, d, c, r: line_meets_tube(o, d, c, r, args.iterations)))
    print(f"  {'prefilter line_meets_tube':36s} {_per_lane(screen, data, args.lanes):.2f}")


if __name__ == "__main__":
    main()
