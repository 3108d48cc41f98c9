"""Test and study cases: realistic Hermite segments and rays aimed at them (numpy, float64).

`realistic_segments` follows the authors' furball generator (random walk, step 1, direction
noise N(0, sigma) per component, tangents 0.75 * step along the averaged direction) and
takes the middle segment of 4 walk nodes; `rays_at` aims rays from a few segment lengths
away at points near the tube, so about half hit. `bezier_pieces` gives the inputs of the
kernels: quadratic sub-segments (split constant c) or the cubic Bezier segment.
"""

from __future__ import annotations

import functools

import numpy as np

from ..reference import Segments


def realistic_segments(n: int, seed: int = 0, sigma: float = 1.0 / 3.0, radius=(0.05, 0.3), radius_slope: float = 0.3) -> Segments:
    """`n` segments of unit step: furball-like bends (`sigma`), radii in `radius` (of the step),
    radius tangents up to `radius_slope` times the radius."""
    rng = np.random.default_rng(seed)
    u = rng.normal(0, 1, (n, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    pts = [np.zeros((n, 3))]
    dirs = []
    for _ in range(3):
        u = u + rng.normal(0, sigma, (n, 3))
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        dirs.append(u)
        pts.append(pts[-1] + u)
    tan = lambda a, b: 0.75 * (a + b) / np.linalg.norm(a + b, axis=1, keepdims=True)  # noqa: E731
    p0, p1 = pts[1], pts[2]
    m0, m1 = tan(dirs[0], dirs[1]), tan(dirs[1], dirs[2])
    r0, r1 = rng.uniform(*radius, n), rng.uniform(*radius, n)
    dr0 = rng.uniform(-radius_slope, radius_slope, n) * r0
    dr1 = rng.uniform(-radius_slope, radius_slope, n) * r1
    return Segments(p0, m0, p1, m1, r0, dr0, r1, dr1)


def rays_at(seg: Segments, seed: int = 0, distance=(3.0, 8.0), spread: float = 1.5):
    """One ray per segment from `distance` away, aimed at a point within `spread` radii of
    a random point of the centre curve: `(origins (n,3), unit directions (n,3))`."""
    rng = np.random.default_rng(seed)
    n = len(seg)
    t = rng.uniform(0, 1, n)
    c = seg.position(t[:, None])[:, 0]
    r = seg.radius(t[:, None])[:, 0]
    target = c + rng.normal(0, 1, (n, 3)) * (spread * r / np.sqrt(3.0))[:, None]
    d = rng.normal(0, 1, (n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return target - rng.uniform(*distance, n)[:, None] * d, d


def bezier_pieces(seg: Segments, control_points: int, c: float = 0.25):
    """Kernel inputs for each segment: `(control (n,P,K,3), radius (n,P,K), t0 (P,), dt)` with
    P = 2 quadratic halves (K = 3, split constant `c`) or P = 1 cubic (K = 4); the segment's
    parameter is t0[piece] + dt * t_local."""
    if control_points == 4:
        ctrl = np.stack([seg.p0, seg.p0 + seg.m0 / 3, seg.p1 - seg.m1 / 3, seg.p1], axis=1)[:, None]
        rad = np.stack([seg.r0, seg.r0 + seg.dr0 / 3, seg.r1 - seg.dr1 / 3, seg.r1], axis=1)[:, None]
        return ctrl, rad, np.zeros(1), 1.0

    def halves(n_i, t_i, n_j, t_j):
        a2, b2 = n_i + c * t_i, n_j - c * t_j
        m = 0.5 * (a2 + b2)
        return np.stack([np.stack([n_i, a2, m], axis=1), np.stack([m, b2, n_j], axis=1)], axis=1)

    return halves(seg.p0, seg.m0, seg.p1, seg.m1), halves(seg.r0, seg.dr0, seg.r1, seg.dr1), np.array([0.0, 0.5]), 0.5


_CHUNK = 512


@functools.lru_cache(maxsize=None)
def _pieces_fn(kernel):
    """jit(vmap over rays of vmap over pieces) of one kernel, with traced iterations / near."""
    import jax

    pair = lambda o, d, c, r, it, near: kernel(o, d, c, r, iterations=it, near=near)  # noqa: E731
    inner = jax.vmap(pair, in_axes=(None, None, 0, 0, None, None))
    return jax.jit(jax.vmap(inner, in_axes=(0, 0, 0, 0, None, 0)))


def nearest_over_pieces(method, origins, directions, control, radius, t0, dt, iterations, near=0.0, dtype=np.float64):
    """Nearest hit of ray k over the pieces of segment k (`bezier_pieces` layout), in `dtype`.

    Runs in fixed chunks of 512 rays so one compilation serves every call of a method and
    dtype. Returns numpy `(hit, distance, t (segment parameter), normal)`; distance inf on a miss.
    """
    import jax.numpy as jnp

    from . import get_method

    fn = _pieces_fn(get_method(method).intersect)
    n = origins.shape[0]
    near = np.broadcast_to(np.asarray(near, np.float64), (n,))
    outs = []
    for s0 in range(0, n, _CHUNK):
        sl = slice(s0, min(s0 + _CHUNK, n))
        pad = _CHUNK - (sl.stop - sl.start)
        args = [np.concatenate([a[sl], np.repeat(a[sl][-1:], pad, axis=0)]) for a in (origins, directions, control, radius, near)]
        args = [jnp.asarray(a, dtype) for a in args]
        h = fn(args[0], args[1], args[2], args[3], jnp.int32(iterations), args[4])
        outs.append([np.asarray(x)[: sl.stop - sl.start] for x in (h.hit, h.distance, h.t, h.normal)])
    hit, dist, tl, nrm = (np.concatenate([o[k] for o in outs]) for k in range(4))
    dist = np.where(hit, dist.astype(np.float64), np.inf)
    k = np.argmin(dist, axis=1)
    rows = np.arange(n)
    best = dist[rows, k]
    return np.isfinite(best), best, t0[k] + dt * tl[rows, k].astype(np.float64), nrm[rows, k].astype(np.float64)


def errors(ref, hit, distance, t, normal, radius):
    """Per-method error summary against a reference dict: counts and relative errors."""
    both = hit & ref["hit"]
    rel = np.abs(distance[both] - ref["distance"][both]) / radius[both]
    ang = np.degrees(np.arccos(np.clip(np.sum(normal[both] * ref["normal"][both], axis=1), -1, 1)))
    q = lambda a, p: float(np.percentile(a, p)) if a.size else 0.0  # noqa: E731
    return {
        "rays": int(hit.size),
        "reference_hits": int(ref["hit"].sum()),
        "missed": int((ref["hit"] & ~hit).sum()),
        "false_hits": int((hit & ~ref["hit"]).sum()),
        "nan": int(np.isnan(distance).sum() + np.isnan(normal).any(axis=1).sum()),
        "distance_rel_median": q(rel, 50),
        "distance_rel_p99": q(rel, 99),
        "distance_rel_max": float(rel.max()) if rel.size else 0.0,
        "t_err_max": float(np.abs(t - ref["t"])[both].max()) if both.any() else 0.0,
        "normal_deg_p99": q(ang, 99),
    }
