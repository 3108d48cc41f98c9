"""Nearest hit of many rays over a whole tube set (brute force, chunked)."""

from __future__ import annotations

import functools

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int

from ._constants import DEFAULT_METHOD, FAR, SPLIT_CONSTANT
from ._intersect import intersect
from ._model import Tubes, validate
from ._split import SubSegments, split


class TraceResult(eqx.Module):
    """Per ray: `hit`, `distance` (along the unit direction), `segment` (index into
    `tubes.segments`, -1 on a miss), `t` (the cubic segment's parameter), outward `normal`
    and interpolated `color`."""

    hit: Bool[Array, " R"]
    distance: Float[Array, " R"]
    segment: Int[Array, " R"]
    t: Float[Array, " R"]
    normal: Float[Array, "R 3"]
    color: Float[Array, "R 3"]


def check_rays(origins, directions, dtype):
    """Rays as float arrays `(R,3)`, directions normalised; `ValueError` naming the first bad ray."""
    o = np.asarray(origins, dtype=dtype)
    d = np.asarray(directions, dtype=dtype)
    if o.ndim != 2 or o.shape[1] != 3 or d.shape != o.shape:
        raise ValueError(f"origins and directions must both have shape (R, 3), got {o.shape} and {d.shape}")
    for name, a in (("origin", o), ("direction", d)):
        bad = ~np.isfinite(a).all(axis=1)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise ValueError(f"{name} of ray {i} is not finite: {a[i]}")
    norm = np.linalg.norm(d.astype(np.float64), axis=1)
    zero = norm == 0
    if zero.any():
        raise ValueError(f"direction of ray {int(np.flatnonzero(zero)[0])} is zero")
    # Distances are along the unit direction (and the culling assumes unit length).
    return o, (d / norm[:, None]).astype(dtype)


def morton_order(points, bits: int = 10) -> np.ndarray:
    """Permutation sorting `points (S,3)` along a Z-order (Morton) curve of their bounding box."""
    p = np.asarray(points, np.float64)
    lo, hi = p.min(0), p.max(0)
    q = ((p - lo) / np.maximum(hi - lo, 1e-30) * ((1 << bits) - 1)).astype(np.uint64)
    code = np.zeros(len(p), np.uint64)
    for b in range(bits):
        for k in range(3):
            code |= ((q[:, k] >> np.uint64(b)) & np.uint64(1)) << np.uint64(3 * b + k)
    return np.argsort(code, kind="stable")


def _pad(x, n, axis=0):
    pad = n - x.shape[axis]
    if pad == 0:
        return x
    width = [(0, 0)] * x.ndim
    width[axis] = (0, pad)
    return jnp.pad(x, width, mode="edge")


def bounding_spheres(subs: SubSegments):
    """Centre `(S,3)` and radius `(S,)` of a sphere around each sub-segment's tube.

    The quadratic lies in the hull of its control points and |r(t)| <= max |r_i| (Bezier
    hull property), so centroid + max distance + max radius is conservative."""
    c = jnp.mean(subs.control, axis=1)
    reach = jnp.max(jnp.linalg.norm(subs.control - c[:, None], axis=-1), axis=1)
    return c, reach + jnp.max(jnp.abs(subs.control_radius), axis=1)


def _may_hit(origins, directions, centre, rad, near):
    """(R, S) mask: the ray's line passes within the bounding sphere, not wholly behind `near`.

    Written with matrix products (|w|^2 = |c|^2 - 2 c.o + |o|^2, w.d = c.d - o.d) so it costs
    little next to the kernel; the margin covers the cancellation in float32.
    """
    cc = jnp.sum(centre * centre, -1)
    oo = jnp.sum(origins * origins, -1)
    od = jnp.sum(origins * directions, -1)
    ww = cc[None, :] - 2.0 * origins @ centre.T + oo[:, None]
    proj = directions @ centre.T - od[:, None]
    perp2 = ww - proj * proj
    eps = 64 * jnp.finfo(origins.dtype).eps
    reach = rad * (1.0 + 1e-3)
    return (perp2 <= reach * reach + eps * (cc[None, :] + oo[:, None])) & (proj + reach > near)


def _update(rec, ray_i, key, sub_i, h, nrays):
    """Keep, per ray, the candidate of smallest `key` (FAR = none) with its payload."""
    cur = rec[0].at[ray_i].min(key)
    win = (key < FAR) & (key == cur[ray_i]) & (key < rec[0][ray_i])
    tgt = jnp.where(win, ray_i, nrays)  # out of bounds: dropped (ties: scatter order)
    return (
        cur,
        rec[1].at[tgt].set(sub_i, mode="drop"),
        rec[2].at[tgt].set(h.t, mode="drop"),
        rec[3].at[tgt].set(h.normal, mode="drop"),
        rec[4].at[tgt].set(h.color, mode="drop"),
    )


@functools.partial(jax.jit, static_argnames=("seg_chunk", "capacity", "method"))
def _trace_chunk(origins, directions, near, subs: SubSegments, nsub, iterations, seg_chunk, capacity, method=intersect):
    """Nearest entry and farthest exit per ray (of a chunk) over all sub-segments.

    Sub-segments are scanned in chunks; in each, the (ray, sub-segment) pairs that pass the
    bounding-sphere test are compacted into batches of `capacity` and only those run the
    kernel, so the cost follows the candidates, not rays x segments, in bounded memory.
    A hit is an exit (the ray started inside that sub-segment) when its outward normal
    points along the ray.
    """
    dtype = origins.dtype
    r = origins.shape[0]
    s = subs.control.shape[0]
    nchunks = s // seg_chunk
    centre, rad = bounding_spheres(subs)
    chunked = jax.tree_util.tree_map(lambda a: a.reshape((nchunks, seg_chunk) + a.shape[1:]), (subs, centre, rad))
    idx = jnp.arange(s, dtype=jnp.int32).reshape(nchunks, seg_chunk)
    kernel = jax.vmap(lambda o, d, c, rr, col, n: method(o, d, c, rr, col, iterations=iterations, near=n))

    def run_batch(state, ray_i, sub_i, valid, sub, first):
        entry, exit_ = state
        h = kernel(origins[ray_i], directions[ray_i], sub.control[sub_i], sub.control_radius[sub_i], sub.control_color[sub_i], near[ray_i])
        ok = valid & h.hit
        is_exit = jnp.sum(h.normal * directions[ray_i], -1) > 0
        gid = sub_i.astype(jnp.int32) + first
        entry = _update(entry, ray_i, jnp.where(ok & ~is_exit, h.distance, FAR), gid, h, r)
        exit_ = _update(exit_, ray_i, jnp.where(ok & is_exit, -h.distance, FAR), gid, h, r)
        return entry, exit_

    def process(state, sub, c, rr, ids):
        mask = _may_hit(origins, directions, c, rr, near[:, None]) & (ids[None, :] < nsub)
        flat = mask.ravel()
        count = jnp.sum(flat)
        rank = jnp.cumsum(flat) - 1

        def body(carry):
            b, acc = carry
            sel = flat & (rank >= b * capacity) & (rank < (b + 1) * capacity)
            (pos,) = jnp.nonzero(sel, size=capacity, fill_value=0)
            valid = jnp.arange(capacity) < jnp.minimum(count - b * capacity, capacity)
            return b + 1, run_batch(acc, pos // seg_chunk, pos % seg_chunk, valid, sub, ids[0])

        _, state = jax.lax.while_loop(lambda st: st[0] * capacity < count, body, (jnp.int32(0), state))
        return state

    def step(state, chunk):
        (sub, c, rr), ids = chunk
        # One sphere around the whole chunk first: chunks are spatially sorted, so most are
        # skipped without the per-pair test.
        cc = jnp.mean(c, axis=0)
        cr = jnp.max(jnp.linalg.norm(c - cc, axis=-1) + rr)
        touch = jnp.any(_may_hit(origins, directions, cc[None], cr[None], near[:, None]))
        state = jax.lax.cond(touch, process, lambda st, *_: st, state, sub, c, rr, ids)
        return state, None

    def empty():
        return (jnp.full(r, FAR, dtype), jnp.full(r, -1, jnp.int32), jnp.zeros(r, dtype), jnp.zeros((r, 3), dtype), jnp.zeros((r, 3), dtype))

    (entry, exit_), _ = jax.lax.scan(step, (empty(), empty()), (chunked, idx))
    return entry, exit_


def _nearest(o, d, near, subs, nsub, iterations, seg_chunk, capacity, ray_chunk, progress=False, method=intersect):
    """Host loop over ray chunks: numpy (entry, exit) records, exit distances positive."""
    n = o.shape[0]
    dtype = o.dtype
    recs = [[np.empty(n, dtype), np.empty(n, np.int32), np.empty(n, dtype), np.empty((n, 3), dtype), np.empty((n, 3), dtype)] for _ in range(2)]
    starts = range(0, n, ray_chunk)
    if progress:
        from tqdm import tqdm

        starts = tqdm(starts, desc="trace", unit="chunk")
    for s0 in starts:
        s1 = min(s0 + ray_chunk, n)
        size = ray_chunk if n > ray_chunk else n
        oc, dc, nc = (_pad(jnp.asarray(a[s0:s1]), size) for a in (o, d, near))
        res = _trace_chunk(oc, dc, nc, subs, nsub, jnp.int32(iterations), seg_chunk, capacity, method)
        for rec, out in zip(recs, res):
            for buf, val in zip(rec, out):
                buf[s0:s1] = np.asarray(val)[: s1 - s0]
    recs[1][0] = np.where(recs[1][0] < FAR, -recs[1][0], FAR)
    return recs


def trace(
    origins,
    directions,
    tubes: Tubes,
    *,
    iterations: int | None = None,
    split_constant: float = SPLIT_CONSTANT,
    near: float = 0.0,
    method=DEFAULT_METHOD,
    ray_chunk: int = 1024,
    seg_chunk: int = 256,
    capacity: int = 8192,
    progress: bool = False,
) -> TraceResult:
    """Nearest hit beyond `near` over all segments of `tubes`, per ray.

    Brute force over the sub-segments, in chunks of `ray_chunk x seg_chunk` pairs culled by
    bounding spheres and run in batches of `capacity` candidates, so memory stays bounded
    (about ray_chunk * seg_chunk bytes plus capacity kernel evaluations) for any number of
    rays and segments. A ray that starts inside the tubes reports where it leaves the union
    of the sub-segments holding its start (followed exit by exit). Inputs are validated on the host
    (`ValueError` naming the bad ray, node or segment). Returns numpy-backed arrays.
    `method` names the kernel (`tubejax.methods.METHODS`, or a `Method`); `cubic` runs on
    whole segments, the others on the two quadratic sub-segments of each. `iterations`
    defaults to the method's (`Method.default_iterations`: CUBIC_ITERATIONS for `cubic`,
    ITERATIONS for the others).
    """
    from ._difftrace import trace_differentiable, traced
    from .methods import get_method
    from .methods.cubic import segment_pieces

    if traced(origins, directions, tubes):  # inside grad / jit / vmap: the same search chooses, the recomputation differentiates
        opts = dict(iterations=iterations, near=near, ray_chunk=ray_chunk, seg_chunk=seg_chunk, capacity=capacity, progress=progress)
        return trace_differentiable(origins, directions, tubes, method=method, split_constant=split_constant, **opts)
    kernel = get_method(method)
    iterations = kernel.default_iterations if iterations is None else iterations
    validate(tubes)
    dtype = np.dtype(tubes.position.dtype)
    o, d = check_rays(origins, directions, dtype)
    if iterations < 1:
        raise ValueError(f"iterations must be >= 1, got {iterations}")
    subs = split(tubes, split_constant) if kernel.control_points == 3 else segment_pieces(tubes)
    nsub = subs.control.shape[0]
    # Spatial (Morton) order, so that each chunk of sub-segments is compact and its
    # bounding sphere culls whole chunks; results map back through `segment`/`half`.
    order = morton_order(np.asarray(jnp.mean(subs.control, axis=1)))
    subs = jax.tree_util.tree_map(lambda a: a[order], subs)
    seg_chunk = int(min(seg_chunk, nsub))
    padded = -(-nsub // seg_chunk) * seg_chunk
    subs = jax.tree_util.tree_map(lambda a: _pad(a, padded), subs)
    seg_of_sub = np.asarray(subs.segment)
    half_of_sub = np.asarray(subs.half)

    # Rays in a chunk should pass through the same region: sort them by the point where
    # each comes closest to the set's centre (camera rays then form image tiles).
    centre = np.asarray(tubes.position, np.float64).mean(0)
    foot = o + np.sum((centre - o) * d, axis=1, keepdims=True) * d
    ray_order = morton_order(foot)
    inv = np.empty_like(ray_order)
    inv[ray_order] = np.arange(len(ray_order))
    o, d = o[ray_order], d[ray_order]
    near_arr = np.full(o.shape[0], near, dtype)
    run = functools.partial(_nearest, subs=subs, nsub=nsub, iterations=iterations, seg_chunk=seg_chunk, capacity=capacity, ray_chunk=ray_chunk, method=kernel.intersect)
    entry, exit_ = run(o, d, near_arr, progress=progress)
    # Rays that start inside: follow the union of the sub-segments that hold the start,
    # exit by exit, until the point reached is inside none of them.
    inside = np.flatnonzero(exit_[0] < FAR)
    result = [np.where((exit_[0] < FAR)[(...,) + (None,) * (a.ndim - 1)], b, a) for a, b in zip(entry, exit_)]
    for _ in range(64):
        if inside.size == 0:
            break
        cur = result[0][inside]
        step = np.maximum(np.abs(cur), 1.0) * (64 * np.finfo(dtype).eps)
        _, more = run(o[inside], d[inside], cur + step)
        go = (more[0] < FAR) & (more[0] > cur)
        for buf, val in zip(result, more):
            buf[inside[go]] = val[go]
        inside = inside[go]
    dist, sub, tloc, normal, color = (a[inv] for a in result)
    hit = dist < FAR
    seg = np.where(hit, seg_of_sub[np.maximum(sub, 0)], -1).astype(np.int32)
    pieces = 2 if kernel.control_points == 3 else 1
    t = np.where(hit, (half_of_sub[np.maximum(sub, 0)] + tloc) / pieces, 0.0).astype(dtype)
    return TraceResult(hit=hit, distance=dist, segment=seg, t=t, normal=normal, color=color)
