"""Nearest hit of many rays over a whole tube set (brute force, chunked)."""

from __future__ import annotations

import functools

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int

from ._constants import FAR, ITERATIONS, SPLIT_CONSTANT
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
    """Rays as float arrays `(R,3)`; `ValueError` naming the first bad ray."""
    o = np.asarray(origins, dtype=dtype)
    d = np.asarray(directions, dtype=dtype)
    if o.ndim != 2 or o.shape[1] != 3 or d.shape != o.shape:
        raise ValueError(f"origins and directions must both have shape (R, 3), got {o.shape} and {d.shape}")
    for name, a in (("origin", o), ("direction", d)):
        bad = ~np.isfinite(a).all(axis=1)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise ValueError(f"{name} of ray {i} is not finite: {a[i]}")
    zero = np.linalg.norm(d, axis=1) == 0
    if zero.any():
        raise ValueError(f"direction of ray {int(np.flatnonzero(zero)[0])} is zero")
    return o, d


def _pad(x, n, axis=0):
    pad = n - x.shape[axis]
    if pad == 0:
        return x
    width = [(0, 0)] * x.ndim
    width[axis] = (0, pad)
    return jnp.pad(x, width, mode="edge")


@functools.partial(jax.jit, static_argnames=("seg_chunk", "kernel"))
def _trace_chunk(origins, directions, subs: SubSegments, nsub, iterations, near, seg_chunk, kernel=intersect):
    """Nearest hit for one chunk of rays, scanning the sub-segments in chunks."""
    dtype = origins.dtype
    s = subs.control.shape[0]
    nchunks = s // seg_chunk
    chunked = jax.tree_util.tree_map(lambda a: a.reshape((nchunks, seg_chunk) + a.shape[1:]), subs)
    idx = jnp.arange(s, dtype=jnp.int32).reshape(nchunks, seg_chunk)

    pair = lambda o, d, c, r, col: kernel(o, d, c, r, col, iterations=iterations, near=near)  # noqa: E731
    over_subs = jax.vmap(pair, in_axes=(None, None, 0, 0, 0))
    over_rays = jax.vmap(over_subs, in_axes=(0, 0, None, None, None))

    def step(best, chunk):
        sub, ids = chunk
        h = over_rays(origins, directions, sub.control, sub.control_radius, sub.control_color)
        dist = jnp.where(h.hit & (ids[None, :] < nsub), h.distance, FAR)
        k = jnp.argmin(dist, axis=1)
        take = lambda a: jnp.take_along_axis(a, k.reshape((-1,) + (1,) * (a.ndim - 1)), axis=1)[:, 0]  # noqa: E731
        d = take(dist)
        better = d < best[0]
        new = (
            d,
            ids[k],
            take(h.t),
            take(h.normal),
            take(h.color),
        )
        return tuple(jnp.where(better.reshape((-1,) + (1,) * (n.ndim - 1)), n, o) for n, o in zip(new, best)), None

    r = origins.shape[0]
    init = (
        jnp.full(r, FAR, dtype),
        jnp.full(r, -1, jnp.int32),
        jnp.zeros(r, dtype),
        jnp.zeros((r, 3), dtype),
        jnp.zeros((r, 3), dtype),
    )
    best, _ = jax.lax.scan(step, init, (chunked, idx))
    return best


def trace(
    origins,
    directions,
    tubes: Tubes,
    *,
    iterations: int = ITERATIONS,
    split_constant: float = SPLIT_CONSTANT,
    near: float = 0.0,
    method="bisection",
    ray_chunk: int = 2048,
    seg_chunk: int = 256,
    progress: bool = False,
) -> TraceResult:
    """Nearest hit beyond `near` over all segments of `tubes`, per ray.

    Brute force over the sub-segments, in chunks of `ray_chunk x seg_chunk` pairs, so memory
    stays bounded for any number of rays and segments. Inputs are validated on the host
    (`ValueError` naming the bad ray, node or segment). Returns numpy-backed arrays.
    `method` names the kernel (`tubejax.methods.METHODS`, or a `Method`); `cubic` runs on
    whole segments, the others on the two quadratic sub-segments of each.
    """
    from .methods import get_method
    from .methods.cubic import segment_pieces

    kernel = get_method(method)
    validate(tubes)
    dtype = np.dtype(tubes.position.dtype)
    o, d = check_rays(origins, directions, dtype)
    if iterations < 1:
        raise ValueError(f"iterations must be >= 1, got {iterations}")
    subs = split(tubes, split_constant) if kernel.control_points == 3 else segment_pieces(tubes)
    nsub = subs.control.shape[0]
    seg_chunk = int(min(seg_chunk, nsub))
    padded = -(-nsub // seg_chunk) * seg_chunk
    subs = jax.tree_util.tree_map(lambda a: _pad(a, padded), subs)
    seg_of_sub = np.asarray(subs.segment)
    half_of_sub = np.asarray(subs.half)

    nrays = o.shape[0]
    out = [np.empty(nrays, dtype), np.empty(nrays, np.int32), np.empty(nrays, dtype), np.empty((nrays, 3), dtype), np.empty((nrays, 3), dtype)]
    starts = range(0, nrays, ray_chunk)
    if progress:
        from tqdm import tqdm

        starts = tqdm(starts, desc="trace", unit="chunk")
    for s0 in starts:
        s1 = min(s0 + ray_chunk, nrays)
        oc = _pad(jnp.asarray(o[s0:s1]), ray_chunk) if nrays > ray_chunk else jnp.asarray(o[s0:s1])
        dc = _pad(jnp.asarray(d[s0:s1]), ray_chunk) if nrays > ray_chunk else jnp.asarray(d[s0:s1])
        res = _trace_chunk(oc, dc, subs, nsub, jnp.int32(iterations), jnp.asarray(near, dtype), seg_chunk, kernel.intersect)
        for buf, val in zip(out, res):
            buf[s0:s1] = np.asarray(val)[: s1 - s0]
    dist, sub, tloc, normal, color = out
    hit = dist < FAR
    seg = np.where(hit, seg_of_sub[np.maximum(sub, 0)], -1).astype(np.int32)
    pieces = 2 if kernel.control_points == 3 else 1
    t = np.where(hit, (half_of_sub[np.maximum(sub, 0)] + tloc) / pieces, 0.0).astype(dtype)
    return TraceResult(hit=hit, distance=dist, segment=seg, t=t, normal=normal, color=color)
