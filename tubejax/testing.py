"""Helpers for tests and experiments: realistic Hermite segments, rays aimed at them, a
harness that runs a method on them, and an exact measure of how close a ray comes to grazing
a piece (`tangency`, `sphere_speed`: the grazing band) (numpy, float64), as `numpy.testing`
is to numpy.

`realistic_segments` follows the authors' furball generator (random walk, step 1, direction
noise N(0, sigma) per component, tangents 0.75 * step along the averaged direction) and
takes the middle segment of 4 walk nodes; `rays_at` aims rays from a few segment lengths
away at points near the tube, so about half hit. `bezier_pieces` gives the inputs of the
kernels: quadratic sub-segments (split constant c) or the cubic Bezier segment.
`stability_catalogue` holds the hard cases (grazing, axial, degenerate, inside, far) and
`run_case` scores a method on one of them against the reference of its own geometry.
"""

from __future__ import annotations

import functools

import numpy as np

from .reference import Segments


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

#: XLA options of the harness's compiles with `fast=True`: no LLVM optimisation (no
#: fast-math either way); compiles take about half as long, runs are slower, which only
#: matters for timing (tests that compare against a reference within a tolerance pass
#: fast=True; experiments time with the default). Not the optimised build's rounding, bit
#: for bit: with both compiled so, `trace`'s BVH and brute-force programs differed by up
#: to 5e-4 relative on 3 of 990 rays grazing along tubes, where optimised they agree to
#: 1e-5, so tests that compare two programs exactly use the default options.
FAST_COMPILE_OPTIONS = {"xla_backend_optimization_level": 0, "xla_llvm_disable_expensive_passes": True}


@functools.lru_cache(maxsize=None)
def _pieces_fn(kernel, fast: bool = False):
    """jit(vmap over rays of vmap over pieces) of one kernel, with per-ray traced iterations
    and near (one compile per kernel, dtype and fast flag serves fixed and adaptive counts)."""
    import jax

    pair = lambda o, d, c, r, it, near: kernel(o, d, c, r, iterations=it, near=near)  # noqa: E731
    inner = jax.vmap(pair, in_axes=(None, None, 0, 0, None, None))
    return jax.jit(jax.vmap(inner, in_axes=(0, 0, 0, 0, 0, 0)), compiler_options=FAST_COMPILE_OPTIONS if fast else None)


def pieces_hits(method, origins, directions, control, radius, iterations, near=0.0, dtype=np.float64, fast=False):
    """Raw `Hit` of ray k with each piece of segment k (`bezier_pieces` layout), fields
    `(n, P, ...)` as numpy. `iterations` and `near`: scalars or one per ray.

    Runs in fixed chunks of 512 rays so one compilation serves every call of a method and
    dtype (the per-ray iteration count is always batched, so fixed and adaptive counts
    share it; a batch's loops run to its largest count). `fast`: compile with
    `FAST_COMPILE_OPTIONS`."""
    import jax
    import jax.numpy as jnp

    from .methods import get_method

    fn = _pieces_fn(get_method(method).intersect, bool(fast))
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


def nearest_over_pieces(method, origins, directions, control, radius, t0, dt, iterations, near=0.0, dtype=np.float64, fast=False):
    """Nearest hit of ray k over the pieces of segment k (`bezier_pieces` layout), in `dtype`
    (`pieces_hits`, then the nearest piece). Returns numpy `(hit, distance, t (segment
    parameter), normal)`; distance inf on a miss."""
    h = pieces_hits(method, origins, directions, control, radius, iterations, near, dtype, fast)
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


def monomial(b):
    """Bezier controls `(P, K, ...)` -> ascending monomial coefficients `(P, K, ...)` (float64)."""
    k = b.shape[1]
    if k == 3:
        mat = np.array([[1, 0, 0], [-2, 2, 0], [1, -2, 1]], float)
    else:
        mat = np.array([[1, 0, 0, 0], [-3, 3, 0, 0], [3, -6, 3, 0], [-1, 3, -3, 1]], float)
    return np.einsum("ij,pj...->pi...", mat, b)


def tangency(o, d, ctrl, rad):
    """Exact (float64) hit flag and closeness of the ray to touching the surface (world units).

    g(t) = r(t)^2 - dist(c(t), line)^2 (degree 4 or 6); the line meets the tube iff max g > 0
    on [0, 1], and touches it where a critical value of g (t = 0, 1, real roots of g') is 0;
    the closeness is min |r - dist| over those t. Also returns sum |g_k| (world units^2; the
    same across the ray as in the kernel's ray space), which bounds float32 rounding of g.
    """
    m = monomial(ctrl - o[:, None])
    m = m - np.einsum("pkj,pj->pk", m, d)[..., None] * d[:, None]
    rm = monomial(rad)
    hit, close, size = np.zeros(len(o), bool), np.zeros(len(o)), np.zeros(len(o))
    for i in range(len(o)):
        g = np.polynomial.polynomial.polymul(rm[i], rm[i])
        for j in range(3):
            g = np.polynomial.polynomial.polysub(g, np.polynomial.polynomial.polymul(m[i, :, j], m[i, :, j]))
        crit = np.polynomial.polynomial.polyroots(np.polynomial.polynomial.polyder(g)) if np.any(g[1:]) else np.zeros(0)
        crit = crit[np.abs(crit.imag) < 1e-9].real
        ts = np.concatenate([[0.0, 1.0], crit[(crit > 0) & (crit < 1)]])
        vals = np.polynomial.polynomial.polyval(ts, g)
        r = np.abs(np.polynomial.polynomial.polyval(ts, rm[i]))
        rho = np.sqrt(np.maximum(r * r - vals, 0.0))
        hit[i] = vals.max() > 0
        close[i] = np.min(np.abs(vals) / (r + rho + 1e-300))
        size[i] = np.sum(np.abs(g))
    return hit, close, size


def sphere_speed(ctrl, rad):
    """Bound on how far the sphere moves per unit of t: n max|b_{k+1} - b_k| (+ radius)."""
    n = ctrl.shape[1] - 1
    return n * (np.linalg.norm(np.diff(ctrl, axis=1), axis=2).max(1) + np.abs(np.diff(rad, axis=1)).max(1))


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


def stability_catalogue(n: int = 64, seed: int = 0) -> dict:
    """Hard cases for every method (`experiments/stability.py`'s table): name -> (one
    Hermite segment rounded to float32 and repeated per ray, `n` origins, directions, near).
    Grazing rays, rays along the axis, a zero-length segment, tangents collinear with the
    chord, radius above the curvature radius, radius to zero, strongly varying radius, origins
    inside, a far camera and a large offset."""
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


def split_halves(seg, c=0.25):
    """The two quadratic halves of each segment as exact Hermite cubics (for the reference)."""
    ctrl, rad, _, _ = bezier_pieces(seg, 3, c)
    out = []
    for k in range(2):
        b, rb = ctrl[:, k], rad[:, k]
        out.append(Segments(b[:, 0], 2 * (b[:, 1] - b[:, 0]), b[:, 2], 2 * (b[:, 2] - b[:, 1]), rb[:, 0], 2 * (rb[:, 1] - rb[:, 0]), rb[:, 2], 2 * (rb[:, 2] - rb[:, 1])))
    return out


def reference_for(seg, o, d, near, control_points):
    """Reference of the method's own geometry: the cubic, or nearest over the two halves."""
    from . import reference

    if control_points == 4:
        r = reference.intersect_pairs(o, d, seg, near=near)
        return r, seg.radius(r["t"][:, None])[:, 0]
    parts = [reference.intersect_pairs(o, d, h, near=near) for h in split_halves(seg)]
    k = np.argmin(np.stack([p["distance"] for p in parts]), axis=0)
    r = {key: np.choose(k, [p[key] for p in parts]) if parts[0][key].ndim == 1 else np.where(k[:, None] == 0, parts[0][key], parts[1][key]) for key in ("distance", "t", "hit")}
    r["normal"] = np.where(k[:, None] == 0, parts[0]["normal"], parts[1]["normal"])
    r["t"] = 0.5 * (k + r["t"])
    r["hit"] = np.isfinite(r["distance"])
    return r, seg.radius(r["t"][:, None])[:, 0]


def run_case(case, method, iterations, dtype=np.float32, fast=False):
    """Outcome of one method on one `stability_catalogue` case against the float64
    reference of its own geometry (`reference_for`): `errors`' counts plus "ok" (rays whose
    hit / miss agrees). `fast`: compile with `FAST_COMPILE_OPTIONS`."""
    from .methods import get_method

    seg, o, d, near = case
    m = get_method(method)
    ref, r = reference_for(seg, o, d, near, m.control_points)
    ctrl, rad, t0, dt = bezier_pieces(seg, m.control_points)
    res = nearest_over_pieces(method, o, d, ctrl, rad, t0, dt, iterations, near=near, dtype=dtype, fast=fast)
    e = errors(ref, *res, r)
    e["ok"] = e["rays"] - e["missed"] - e["false_hits"]
    return e
