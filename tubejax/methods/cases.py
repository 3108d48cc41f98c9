"""Test and study cases: realistic Hermite segments and rays aimed at them (numpy, float64).

`realistic_segments` follows the authors' furball generator (random walk, step 1, direction
noise N(0, sigma) per component, tangents 0.75 * step along the averaged direction) and
takes the middle segment of 4 walk nodes; `rays_at` aims rays from a few segment lengths
away at points near the tube, so about half hit. `bezier_pieces` gives the inputs of the
kernels: quadratic sub-segments (split constant c) or the cubic Bezier segment. `catalogue`:
the hard cases of the stability table (experiments/stability.py) and of the gradient tests.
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


# --- The stability catalogue: hard cases, one Hermite segment and a fan of rays each ---------


def _seg(p0, m0, p1, m1, r0, dr0, r1, dr1):
    f32 = lambda a: np.asarray(np.asarray(a, np.float32), np.float64)  # noqa: E731
    return Segments(*(f32(a) for a in (p0, m0, p1, m1, r0, dr0, r1, dr1)))


def _fan(target, forward, n, spread, back=4.0, rng=None):
    """Rays from `back` before `target` along `forward`, aimed within `spread` of target."""
    rng = rng or np.random.default_rng(0)
    f = forward / np.linalg.norm(forward)
    tgt = target + rng.normal(0, spread, (n, 3))
    o = target - back * f + rng.normal(0, spread * 0.01, (n, 3))
    d = tgt - o
    return o, d / np.linalg.norm(d, axis=1, keepdims=True)


def catalogue(n: int = 64, seed: int = 0) -> dict:
    """The hard cases of the stability table: name -> (segment repeated per ray, origins,
    directions, near), every number rounded to float32 (the rendering precision)."""
    rng = np.random.default_rng(seed)
    cases = {}

    def add(name, s, o, d, near=0.0):
        k = o.shape[0]
        cases[name] = (s.take(np.zeros(k, int)), np.asarray(o, np.float32).astype(np.float64), np.asarray(d, np.float32).astype(np.float64), near)

    bent = _seg([[0, 0, 0]], [[1.0, 0.6, 0]], [[1, 0, 0]], [[1.0, -0.6, 0]], [0.1], [0], [0.1], [0])
    # Grazing: tangent to the silhouette at mid segment, offsets -1e-2..1e-2 r across it.
    mid = bent.position(np.array([[0.5]]))[0, 0]
    eps = np.concatenate([-np.logspace(-5, -1, n // 2), np.logspace(-5, -1, n - n // 2)])
    top = mid + np.array([0, 0, 0.1]) * (1 + eps)[:, None]
    d = np.tile([[0.0, 1.0, 0.0]], (n, 1))
    add("grazing", bent, top - 3 * d, d)
    # Along the axis: from before the start, along the start tangent, small offsets.
    t0 = np.array([1.0, 0.6, 0]) / np.linalg.norm([1.0, 0.6, 0])
    o = -2 * t0 + rng.normal(0, 0.03, (n, 3))
    add("along axis", bent, o, np.tile(t0, (n, 1)))
    # Zero-length segment: a sphere.
    sph = _seg([[0.3, 0.2, 0.1]], [[0, 0, 0]], [[0.3, 0.2, 0.1]], [[0, 0, 0]], [0.2], [0], [0.2], [0])
    add("zero length", sph, *_fan(np.array([0.3, 0.2, 0.1]), np.array([0.3, -1, 0.2]), n, 0.15, rng=rng))
    # Tangents collinear with the chord: a straight capsule-like cone.
    straight = _seg([[0, 0, 0]], [[1, 0, 0]], [[1, 0, 0]], [[1, 0, 0]], [0.1], [0.05], [0.15], [0.05])
    add("collinear tangent", straight, *_fan(np.array([0.5, 0, 0]), np.array([0.2, 1, 0.4]), n, 0.2, rng=rng))
    # Radius larger than the curvature radius: a tight hook, swept circles would bulge.
    hook = _seg([[0, 0, 0]], [[2.0, 2.0, 0]], [[0.2, 0, 0]], [[-2.0, 2.0, 0]], [0.35], [0], [0.35], [0])
    add("radius > curvature radius", hook, *_fan(np.array([0.1, 0.4, 0]), np.array([0.3, -0.2, 1.0]), n, 0.4, rng=rng))
    # Radius going to zero at the end (a cone to a point).
    taper = _seg([[0, 0, 0]], [[1.0, 0.4, 0]], [[1, 0, 0]], [[1.0, -0.4, 0]], [0.15], [-0.1], [0.0], [-0.1])
    add("radius to zero", taper, *_fan(np.array([0.8, 0.05, 0]), np.array([0.1, -0.3, 1.0]), n, 0.12, rng=rng))
    # Strongly varying radius.
    bulb = _seg([[0, 0, 0]], [[1.0, 0.3, 0]], [[1, 0, 0]], [[1.0, -0.3, 0]], [0.03], [0.8], [0.4], [-0.5])
    add("strongly varying radius", bulb, *_fan(np.array([0.6, 0, 0]), np.array([0.2, 0.3, 1.0]), n, 0.3, rng=rng))
    # Ray origin inside the tube (at mid segment, random directions).
    o = np.tile(mid, (n, 1)) + rng.normal(0, 0.03, (n, 3))
    dd = rng.normal(0, 1, (n, 3))
    add("origin inside", bent, o, dd / np.linalg.norm(dd, axis=1, keepdims=True))
    # Far camera: the segment is 1e-4 of the view distance.
    far = 1e4
    add("far camera (1e4)", bent, *_fan(mid, np.array([0.2, 0.1, -1.0]), n, 0.12, back=far, rng=rng))
    # Large offset: everything 1e4 from the origin, camera nearby.
    off = np.array([1e4, -1e4, 1e4])
    shifted = _seg(bent.p0 + off, bent.m0, bent.p1 + off, bent.m1, bent.r0, bent.dr0, bent.r1, bent.dr1)
    add("offset 1e4", shifted, *_fan(mid + off, np.array([0.2, 0.1, -1.0]), n, 0.12, back=3.0, rng=rng))
    return cases


_CHUNK = 512

#: XLA options of the harness's compiles when `fast_compile` is on: no LLVM optimisation.
#: The kernels' arithmetic is the same (no fast-math either way); compiles take about half
#: as long, runs are slower, which only matters for timing (use `speed_accuracy`'s own).
FAST_COMPILE_OPTIONS = {"xla_backend_optimization_level": 0, "xla_llvm_disable_expensive_passes": True}
_fast_compile = False


def fast_compile(on: bool = True) -> None:
    """Compile the harness's functions with `FAST_COMPILE_OPTIONS` from now on (tests)."""
    global _fast_compile
    _fast_compile = bool(on)


@functools.lru_cache(maxsize=None)
def _pieces_fn(kernel, fast: bool = False):
    """jit(vmap over rays of vmap over pieces) of one kernel, with per-ray traced iterations
    and near (one compile per kernel, dtype and fast flag serves fixed and adaptive counts)."""
    import jax

    pair = lambda o, d, c, r, it, near: kernel(o, d, c, r, iterations=it, near=near)  # noqa: E731
    inner = jax.vmap(pair, in_axes=(None, None, 0, 0, None, None))
    return jax.jit(jax.vmap(inner, in_axes=(0, 0, 0, 0, 0, 0)), compiler_options=FAST_COMPILE_OPTIONS if fast else None)


def pieces_hits(method, origins, directions, control, radius, iterations, near=0.0, dtype=np.float64):
    """Raw `Hit` of ray k with each piece of segment k (`bezier_pieces` layout), fields
    `(n, P, ...)` as numpy. `iterations` and `near`: scalars or one per ray.

    Runs in fixed chunks of 512 rays so one compilation serves every call of a method and
    dtype (the per-ray iteration count is always batched, so fixed and adaptive counts
    share it; a batch's loops run to its largest count)."""
    import jax
    import jax.numpy as jnp

    from . import get_method

    fn = _pieces_fn(get_method(method).intersect, _fast_compile)
    n = origins.shape[0]
    near = np.broadcast_to(np.asarray(near, np.float64), (n,))
    its = np.broadcast_to(np.asarray(iterations, np.int32), (n,))
    outs = []
    for s0 in range(0, n, _CHUNK):
        sl = slice(s0, min(s0 + _CHUNK, n))
        pad = _CHUNK - (sl.stop - sl.start)
        cut = [np.concatenate([a[sl], np.repeat(a[sl][-1:], pad, axis=0)]) for a in (origins, directions, control, radius, its, near)]
        args = [jnp.asarray(a, dtype) for a in cut[:4]] + [jnp.asarray(cut[4], jnp.int32), jnp.asarray(cut[5], dtype)]
        h = fn(*args)
        outs.append(jax.tree_util.tree_map(lambda x: np.asarray(x)[: sl.stop - sl.start], h))
    return jax.tree_util.tree_map(lambda *xs: np.concatenate(xs), *outs)


def nearest_over_pieces(method, origins, directions, control, radius, t0, dt, iterations, near=0.0, dtype=np.float64):
    """Nearest hit of ray k over the pieces of segment k (`bezier_pieces` layout), in `dtype`
    (`pieces_hits`, then the nearest piece). Returns numpy `(hit, distance, t (segment
    parameter), normal)`; distance inf on a miss."""
    h = pieces_hits(method, origins, directions, control, radius, iterations, near, dtype)
    n = origins.shape[0]
    dist = np.where(h.hit, h.distance.astype(np.float64), np.inf)
    k = np.argmin(dist, axis=1)
    rows = np.arange(n)
    best = dist[rows, k]
    return np.isfinite(best), best, t0[k] + dt * h.t[rows, k].astype(np.float64), h.normal[rows, k].astype(np.float64)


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
