"""Nearest hit of many rays over a whole tube set: through a BVH (default) or brute force."""

from __future__ import annotations

import functools
import hashlib
import os
import threading
import time
from collections import OrderedDict
from concurrent.futures import ThreadPoolExecutor

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int

from ._bvh import BVH, build_bvh, morton_codes, piece_bounds, piece_capsules
from ._constants import BVH_EMPTY, BVH_WIDTH, DEFAULT_METHOD, FAR, SPHERE_MARGIN, SPLIT_CONSTANT
from ._intersect import intersect
from ._model import Tubes, validate
from ._recentre import scene_offset, shift_points, shift_tubes
from ._split import SubSegments, split
from ._traverse import collect_candidates, collect_packet_candidates, dot, empty_records, expand_masks, holds_start, leaf_boxes, line_meets_tube, nearest_candidates, piece_rows, record_hits, sort_candidates, test_candidates


class TraceResult(eqx.Module):
    """Per ray: `hit`, `distance` (along the unit direction, inf on a miss), `segment` (index into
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
        if not np.isfinite(a).all():
            i = int(np.flatnonzero(~np.isfinite(a).all(axis=1))[0])
            raise ValueError(f"{name} of ray {i} is not finite: {a[i]}")
    d64 = d.astype(np.float64)
    norm = np.sqrt(dot(d64, d64))  # as np.linalg.norm(axis=1), without its slow short-axis sum
    zero = norm == 0
    if zero.any():
        raise ValueError(f"direction of ray {int(np.flatnonzero(zero)[0])} is zero")
    # Distances are along the unit direction (and the culling assumes unit length).
    return o, (d / norm[:, None]).astype(dtype)


def morton_order(points, bits: int = 10) -> np.ndarray:
    """Permutation sorting `points (S,3)` along a Z-order (Morton) curve of their bounding box."""
    return np.argsort(morton_codes(points, bits), kind="stable")


def packet_slots(codes_sorted, size: int) -> np.ndarray:
    """Slots of rays (sorted by Morton code) in packets of `size` lanes: a packet takes
    consecutive rays of one Morton cell, at most `size`, so its rays lie close together
    (a run of the Z-order curve that crosses a coarse cell boundary jumps far; cutting
    runs at the boundaries of the finest cells that hold on average at most
    `PACKET_OCCUPANCY` packets keeps every packet compact). Unused lanes are left out of the returned slots."""
    n = len(codes_sorted)
    if n == 0:
        return np.zeros(0, np.int64)
    best = 0
    for shift in range(0, 64, 3):
        cells = 1 + np.count_nonzero(np.diff(codes_sorted >> np.uint64(shift)))
        if n / cells > size * PACKET_OCCUPANCY:
            break
        best = shift
    cell = codes_sorted >> np.uint64(best)
    new_cell = np.concatenate([[True], cell[1:] != cell[:-1]])
    run_start = np.maximum.accumulate(np.where(new_cell, np.arange(n), 0))
    rank = np.arange(n) - run_start  # position within its cell
    starts = new_cell | (rank % size == 0)
    packet = np.cumsum(starts) - 1
    first = np.flatnonzero(starts)
    return packet * size + (np.arange(n) - first[packet])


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


def may_hit(origins, directions, centre, rad, near):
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
    reach = rad * (1.0 + SPHERE_MARGIN)
    return (perp2 <= reach * reach + eps * (cc[None, :] + oo[:, None])) & (proj + reach > near)


@functools.partial(jax.jit, static_argnames=("seg_chunk", "capacity", "method"))
def _trace_chunk(origins, directions, near, subs: SubSegments, bounds, nsub, iterations, seg_chunk, capacity, method=intersect):
    """Brute force: nearest entry and farthest exit per ray (of a chunk) over all pieces.

    Pieces are scanned in chunks; in each, the (ray, piece) pairs that pass the
    bounding-sphere test are compacted into batches of `capacity` and only those run the
    kernel, so the cost follows the candidates, not rays x segments, in bounded memory.
    `bounds`: per piece its box (lower, upper) and original id (`_traverse.holds_start`,
    the tie-break).
    """
    r = origins.shape[0]
    s = subs.control.shape[0]
    nchunks = s // seg_chunk
    centre, rad = bounding_spheres(subs)
    chunked = jax.tree_util.tree_map(lambda a: a.reshape((nchunks, seg_chunk) + a.shape[1:]), (subs, centre, rad, bounds))
    idx = jnp.arange(s, dtype=jnp.int32).reshape(nchunks, seg_chunk)
    kernel = jax.vmap(lambda o, d, c, rr, col, n: method(o, d, c, rr, col, iterations=iterations, near=n))
    start = origins + near[:, None] * directions

    def run_batch(state, ray_i, sub_i, valid, sub, c, rr, bnd):
        h = kernel(origins[ray_i], directions[ray_i], sub.control[sub_i], sub.control_radius[sub_i], sub.control_color[sub_i], near[ray_i])
        lo, hi, pid = bnd
        holds = holds_start(start[ray_i], lo[sub_i], hi[sub_i], c[sub_i], rr[sub_i])
        return record_hits(state, ray_i, pid[sub_i], valid, holds, h, directions, r)

    def process(state, sub, c, rr, bnd, ids):
        mask = may_hit(origins, directions, c, rr, near[:, None]) & (ids[None, :] < nsub)
        flat = mask.ravel()
        count = jnp.sum(flat)
        rank = jnp.cumsum(flat) - 1

        def body(carry):
            b, acc = carry
            sel = flat & (rank >= b * capacity) & (rank < (b + 1) * capacity)
            (pos,) = jnp.nonzero(sel, size=capacity, fill_value=0)
            valid = jnp.arange(capacity) < jnp.minimum(count - b * capacity, capacity)
            return b + 1, run_batch(acc, pos // seg_chunk, pos % seg_chunk, valid, sub, c, rr, bnd)

        _, state = jax.lax.while_loop(lambda st: st[0] * capacity < count, body, (jnp.int32(0), state))
        return state

    def step(state, chunk):
        (sub, c, rr, bnd), ids = chunk
        # One sphere around the whole chunk first: chunks are spatially sorted, so most are
        # skipped without the per-pair test.
        cc = jnp.mean(c, axis=0)
        cr = jnp.max(jnp.linalg.norm(c - cc, axis=-1) + rr)
        touch = jnp.any(may_hit(origins, directions, cc[None], cr[None], near[:, None]))
        state = jax.lax.cond(touch, process, lambda st, *_: st, state, sub, c, rr, bnd, ids)
        return state, None

    dtype = origins.dtype
    (entry, exit_), _ = jax.lax.scan(step, (empty_records(r, dtype), empty_records(r, dtype)), (chunked, idx))
    return entry, exit_


def _host_records(n, dtype):
    return [[np.empty(n, dtype), np.empty(n, np.int32), np.empty(n, dtype), np.empty((n, 3), dtype), np.empty((n, 3), dtype)] for _ in range(2)]


def _store(recs, res, s0, s1, first=0):
    """Records [s0, s1) from a chunk's records `res`, from its row `first` on."""
    for rec, out in zip(recs, res):
        for buf, val in zip(rec, out):
            buf[s0:s1] = np.asarray(val)[first : first + s1 - s0]


def _nearest(o, d, near, subs, bounds, nsub, iterations, seg_chunk, capacity, ray_chunk, progress=False, method=intersect):
    """Brute force, host loop over ray chunks: numpy (entry, exit) records, exit keys = -distance."""
    n = o.shape[0]
    recs = _host_records(n, o.dtype)
    starts = range(0, n, ray_chunk)
    if progress:
        from tqdm import tqdm

        starts = tqdm(starts, desc="trace", unit="chunk")
    for s0 in starts:
        s1 = min(s0 + ray_chunk, n)
        size = ray_chunk if n > ray_chunk else n
        oc, dc, nc = (_pad(jnp.asarray(a[s0:s1]), size) for a in (o, d, near))
        _store(recs, _trace_chunk(oc, dc, nc, subs, bounds, nsub, jnp.int32(iterations), seg_chunk, capacity, method), s0, s1)
    return recs


@functools.partial(jax.jit, static_argnames=("block", "stack_capacity", "capacity"))
def _collect_chunk(origins, directions, near, roots, nroots, lower, upper, child, *, block, stack_capacity, capacity):
    """BVH phase 1 for a chunk of rays, ray by ray (`_traverse.collect_candidates`). The
    BVH's arrays, not the module: its static depth and builder would compile one program
    per set."""
    return collect_candidates(origins, directions, near, roots, nroots, lower, upper, child, block=block, stack_capacity=stack_capacity, capacity=capacity)


@functools.partial(jax.jit, static_argnames=("packet", "block", "stack_capacity", "packet_capacity", "block_rays"))
def _collect_packets(origins, directions, near, active, lower, upper, child, boxes, **sizes):
    """BVH phase 1 for a chunk of rays, by packets (`_traverse.collect_packet_candidates`;
    `boxes`: the BVH's `leaf_boxes`)."""
    return collect_packet_candidates(origins, directions, near, active, lower, upper, child, boxes=boxes, **sizes)


@jax.jit
def _test_chunk(cand, n, origins, directions, near, rows):
    """The candidates' sphere and capsule tests and keys (`_traverse.test_candidates`)
    against the pieces' `rows` (`_traverse.piece_rows`)."""
    return test_candidates(cand, n, origins, directions, near, rows, block=TEST_BLOCK)


def _ray_groups(ray, nrays: int, capacity: int):
    """Ranges [g0, g1) of consecutive rays whose candidates (`ray`: each one's ray) fit
    `capacity`, all of them in one range where they fit."""
    if ray.size <= capacity:
        return [(0, nrays)]
    counts = np.bincount(ray, minlength=nrays)
    if counts.max() > capacity:
        raise RuntimeError(f"a single ray meets more than {capacity} piece boxes; trace it with a larger ray_chunk")
    cum = np.cumsum(counts)
    groups, g0 = [], 0
    while g0 < nrays:
        g1 = int(np.searchsorted(cum, (cum[g0 - 1] if g0 else 0) + capacity, side="right"))
        groups.append((g0, g1))
        g0 = g1
    return groups


@functools.partial(jax.jit, static_argnames=("method", "batch", "prefilter"))
def _resolve_chunk(origins, directions, near, cand, first, end, pieces: SubSegments, iterations, records, *, method, batch, prefilter):
    """BVH phase 2 for a chunk of rays (`_traverse.nearest_candidates`; `prefilter`: screen
    the candidates with `_traverse.line_meets_tube` first)."""
    kernel = jax.vmap(lambda o, d, c, rr, col, n: method(o, d, c, rr, col, iterations=iterations, near=n))
    screen = jax.vmap(lambda o, d, c, rr: line_meets_tube(o, d, c, rr, iterations)) if prefilter else None
    return nearest_candidates(origins, directions, near, cand, first, end, pieces, kernel, records, batch=batch, prefilter=screen)


#: Wavefront sizes of the BVH traversal: candidate pairs buffered per ray of a chunk (a
#: chunk that finds more is resolved in groups of rays that fit; ray by ray, it is split
#: in two and rerun), pairs popped per step, kernel batch.
CANDIDATES_PER_RAY = 24
TRAVERSAL_BLOCK = 2048
KERNEL_BATCH = 1024
#: Screen each round's candidates with `_traverse.line_meets_tube` before the kernel (most
#: of those that reach it miss their piece: two thirds on the furball).
PREFILTER = True
#: Candidates per step of their sphere and capsule tests (`test_candidates`).
TEST_BLOCK = 16384
#: Fewer rays are padded to this chunk (unless `ray_chunk` is smaller), so small calls
#: share one compilation; padding rays cost nothing (they are never pushed).
MIN_CHUNK = 1024
#: Likewise the pieces, the BVH's nodes and the traversal stack's depth are padded to at
#: least these (a few MiB): every set of up to 65,536 pieces shares one compiled program,
#: where each new size would compile the kernel again (seconds).
MIN_PIECES = 65536
MIN_NODES = 16384
STACK_DEPTH = 15
#: Rays per packet of the traversal (consecutive rays of one Morton cell, `packet_slots`;
#: 0: one ray at a time), the cells' mean occupancy in packets, leaf boxes buffered per
#: packet, and (ray, leaf box) tests per step when the packets' leaves are split into rays.
PACKET_RAYS = 64
PACKET_OCCUPANCY = 0.5
PACKET_CANDIDATES = 256
EXPAND_BLOCK = 16384
#: Rays per chunk of the BVH path, and packet lanes per ray of a chunk (packets are
#: about half full: a chunk whose packets need more lanes is halved).
RAY_CHUNK = 16384
LANES_PER_RAY = 4
#: Chord capsules per piece tested before the kernel (0: none; `piece_capsules`). One:
#: on the 100,000-segment furball at 512x512 a second one saves less kernel time than its
#: tests cost (far 1.17 / 1.29 s, close 2.91 / 2.99 s for one / two, interleaved best of 3).
CAPSULES = 1
#: Ray chunks traced at once (threads; each chunk's loops run on one core).
TRACE_WORKERS = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def _root_box(bvh):
    """The set's box (the union of the root's child boxes), float64."""
    used = np.asarray(bvh.child[0]) != BVH_EMPTY
    return np.asarray(bvh.lower[0])[used].min(0).astype(np.float64), np.asarray(bvh.upper[0])[used].max(0).astype(np.float64)


def _nearest_bvh(o, d, near, bvh, boxes, pieces, rows, iterations, ray_chunk, progress=False, method=intersect, stats=None, slots=None):
    """BVH, host loop over chunks of rays (a chunk whose traversal buffers overflow is
    halved; one with more candidates than its buffers hold is resolved in groups of rays,
    `_ray_groups`); only rays whose line meets the set's box are traversed. `boxes`: the
    BVH's `leaf_boxes`, kept with its padded arrays. `slots`: each ray's lane in the
    packets of the traversal (`packet_slots`, increasing; default: rays one at a time).
    A chunk's rays are laid out in their packets' lanes for the traversal, the candidates
    mapped back to the rays, and the kernel stage runs on the rays alone. `stats` gets the
    candidates and the seconds spent traversing, in the host step and in the kernel
    (summed over the chunks traced at once), the candidates taken in the resolve (`taken`:
    those ahead of their ray's hit) and the pairs the kernel ran on (`kernel_pairs`: those
    of them that pass the prefilter)."""
    n = o.shape[0]
    recs = _host_records(n, o.dtype)
    for rec in recs:
        rec[0][:], rec[1][:] = FAR, -1
        for a in rec[2:]:
            a[:] = 0
    size = int(min(ray_chunk, max(n, MIN_CHUNK)))
    size = 1 << max(size - 1, 1).bit_length()  # powers of two: few compiled shapes
    block = min(TRAVERSAL_BLOCK, size)
    tree = (bvh.lower, bvh.upper, bvh.child)
    depth = max(bvh.depth, STACK_DEPTH)  # one stack size (one compiled program) for most sets
    opts = dict(block=block, stack_capacity=size + (depth + 1) * bvh.width * block, capacity=CANDIDATES_PER_RAY * size)
    pk = PACKET_RAYS if slots is not None else 0
    nlanes = LANES_PER_RAY * size
    popts = dict(packet=pk, block=block, stack_capacity=nlanes // max(pk, 1) + (depth + 1) * bvh.width * block, packet_capacity=PACKET_CANDIDATES * nlanes // max(pk, 1), block_rays=EXPAND_BLOCK)
    capacity = opts["capacity"]
    leaf_piece = (-1 - np.asarray(bvh.child)).reshape(-1).astype(np.int32)
    batch = min(KERNEL_BATCH, size)
    empty = tuple(empty_records(size, o.dtype) for _ in range(2))
    box_lo, box_hi = _root_box(bvh)

    def meets(s0, s1):  # which rays of [s0, s1) meet the set's box (float64)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            inv = 1.0 / np.where(d[s0:s1] == 0, 1e-30, d[s0:s1].astype(np.float64))
            t0_, t1_ = (box_lo - o[s0:s1]) * inv, (box_hi - o[s0:s1]) * inv
        return np.maximum(np.minimum(t0_, t1_).max(1), near[s0:s1]) <= np.maximum(t0_, t1_).min(1) * (1 + 1e-6) + 1e-6

    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=n, desc="trace", unit="ray")
    lock = threading.Lock()

    def collect(s0, s1, roots, oc, dc, nc):
        """(ray, piece) candidates of rays [s0, s1) (ray ids within the chunk), numpy, or
        None where a buffer overflowed."""
        if not pk:
            cand, ncand, overflow = _collect_chunk(oc, dc, nc, jnp.asarray(np.pad(roots, (0, size - roots.size))), jnp.int32(roots.size), *tree, **opts)
            return None if bool(overflow) else tuple(np.asarray(a)[: int(ncand)] for a in cand)
        lane = slots[s0:s1] - slots[s0] // pk * pk
        if lane[-1] >= nlanes:  # packets too sparse for the lane buffer
            return None
        lanes = [np.repeat(a[s0 : s0 + 1], nlanes, 0) for a in (o, d, near)]  # unused lanes: a real ray, never traced
        for a, b in zip(lanes, (o, d, near)):
            a[lane] = b[s0:s1]
        active = np.zeros(nlanes, bool)
        active[lane[roots]] = True
        pairs, npairs, overflow = _collect_packets(*(jnp.asarray(a) for a in lanes), jnp.asarray(active), *tree, boxes, **popts)
        if bool(overflow):
            return None
        ray_of = np.zeros(nlanes, np.int32)
        ray_of[lane] = np.arange(s1 - s0, dtype=np.int32)
        lane_id, piece = expand_masks(pairs, int(npairs), pk, leaf_piece)
        return ray_of[lane_id], piece

    def run_chunk(s0, s1):
        roots = np.flatnonzero(meets(s0, s1)).astype(np.int32)
        times, counts = np.zeros(3), np.zeros(3, np.int64)
        if roots.size:
            oc, dc, nc = (_pad(jnp.asarray(a[s0:s1]), size) for a in (o, d, near))
            t0 = time.perf_counter()
            found = collect(s0, s1, roots, oc, dc, nc)
            if found is None:
                if s1 - s0 == 1:
                    raise RuntimeError(f"a single ray meets more than {opts['capacity']} piece boxes; trace it with a larger ray_chunk")
                mid = (s0 + s1) // 2
                run_chunk(s0, mid)
                run_chunk(mid, s1)
                return
            ray, piece = found
            times[0] += time.perf_counter() - t0
            # More candidates than the buffers hold: the chunk's rays in groups that fit.
            for g0, g1 in _ray_groups(ray, s1 - s0, capacity):
                t0 = time.perf_counter()
                cr, cp = (ray, piece) if g1 - g0 == s1 - s0 else (a[(ray >= g0) & (ray < g1)] for a in (ray, piece))
                ncand = cr.size
                cand = tuple(jnp.asarray(np.pad(a, (0, capacity - ncand))) for a in (cr, cp))
                tested = _test_chunk(cand, jnp.int32(ncand), oc, dc, nc, rows)
                jax.block_until_ready(tested)
                t1 = time.perf_counter()
                cand, first, end = sort_candidates(tested, ncand, size, capacity)
                t2 = time.perf_counter()
                res, (taken, ran) = _resolve_chunk(oc, dc, nc, cand, first, end, pieces, jnp.int32(iterations), empty, method=method, batch=batch, prefilter=PREFILTER)
                _store(recs, res, s0 + g0, s0 + g1, g0)
                times += (t1 - t0, t2 - t1, time.perf_counter() - t2)
                counts += (ncand, int(taken), int(ran))
        with lock:
            if roots.size and stats is not None:
                for k, v in zip(("candidates", "taken", "kernel_pairs", "traverse_s", "sort_s", "kernel_s"), (*(int(c) for c in counts), *(float(x) for x in times))):
                    stats[k] = stats.get(k, 0) + v
            if bar is not None:
                bar.update(s1 - s0)

    # Chunks in flight on every core: XLA's CPU backend runs each chunk's loops on one
    # thread, and the host step of one chunk overlaps the device work of another.
    chunks = [(s0, min(s0 + size, n)) for s0 in range(0, n, size)]
    with ThreadPoolExecutor(max(1, min(TRACE_WORKERS, len(chunks)))) as pool:
        for f in [pool.submit(run_chunk, *c) for c in chunks]:
            f.result()
    if bar is not None:
        bar.close()
    return recs


def tube_pieces(tubes: Tubes, method=DEFAULT_METHOD, split_constant: float = SPLIT_CONSTANT) -> SubSegments:
    """The pieces `method` intersects: whole cubic segments (4 Bezier control points) for
    `cubic`, the two quadratic sub-segments of the split otherwise; piece `k` of a segment
    with `P` pieces per segment has id `P * segment + half`, its index in this order."""
    from .methods import get_method
    from .methods.cubic import segment_pieces

    return split(tubes, split_constant) if get_method(method).control_points == 3 else segment_pieces(tubes)


def tube_bvh(tubes: Tubes, method=DEFAULT_METHOD, split_constant: float = SPLIT_CONSTANT, *, builder: str = "sah", width: int = BVH_WIDTH, dtype=None) -> BVH:
    """The BVH `trace` uses for `tubes` under `method` (over `tube_pieces`, tight boxes
    `_bvh.piece_bounds`); build it once and pass it as `trace(..., accel=bvh)` to trace the
    same set many times. Boxes in `dtype` (default the tubes'), in `trace`'s re-centred
    coordinates (`tubejax._recentre`); the set-up is `trace`'s own (`set_up`)."""
    from .methods import get_method

    setup = set_up(tubes, get_method(method), split_constant)
    return build_bvh(*setup.bounds, builder=builder, width=width, dtype=np.dtype(dtype or setup.dtype))


def _pad_pow2(tree, n, least):
    """Pad the leading axis of every array of `tree` to the next power of two >= `n`, at
    least `least` (small sets then share one compilation)."""
    size = max(least, 1 << max(n - 1, 1).bit_length())
    return jax.tree_util.tree_map(lambda a: _pad(jnp.asarray(a), size), tree)


def fingerprint(tree) -> bytes:
    """A digest of a pytree's structure, dtypes, shapes and array contents (BLAKE2b)."""
    leaves, treedef = jax.tree_util.tree_flatten(tree)
    h = hashlib.blake2b(repr(treedef).encode(), digest_size=20)
    for leaf in leaves:
        a = np.ascontiguousarray(np.asarray(leaf))
        h.update(repr((a.dtype.str, a.shape)).encode())
        h.update(a.reshape(-1).view(np.uint8))
    return h.digest()


class SetUp:
    """What `trace` derives from a tube set before any ray, on the host: the re-centring
    `offset` of the validated set, its `pieces` and their boxes (`bounds`, float64, as
    `_bvh.piece_bounds`; `lo`, `hi` in the set's dtype), the rays' sorting centre, and
    `parts` filled on first use by the runners (the BVH built here, the pieces' spheres,
    capsules and padded arrays)."""

    def __init__(self, tubes: Tubes, kernel, split_constant: float):
        validate(tubes)
        self.offset = scene_offset(tubes)  # float64 re-centring before any float32 work
        tubes = shift_tubes(tubes, self.offset)
        self.dtype = np.dtype(tubes.position.dtype)
        self.pieces = tube_pieces(tubes, kernel, split_constant)
        self.bounds = piece_bounds(np.asarray(self.pieces.control), np.asarray(self.pieces.control_radius))
        self.lo, self.hi = (jnp.asarray(b, self.dtype) for b in self.bounds)
        self.centre = np.asarray(tubes.position, np.float64).mean(0)
        self.parts: dict = {}


#: Set-ups (`SetUp`) of the tube sets traced last, by content: a set traced again (frame
#: by frame, or by an optimiser's line search) skips its boxes and capsules (0.5 s at
#: 100,000 segments, a third of a 512x512 trace).
SETUP_CACHE = 2
_setups: OrderedDict = OrderedDict()
_setups_lock = threading.Lock()


def set_up(tubes: Tubes, kernel, split_constant: float) -> SetUp:
    """The `SetUp` of `tubes` under `kernel` (a `Method`), from the cache where the same
    content was set up last (`SETUP_CACHE` sets). The pieces depend on the method only
    through its piece kind, so methods of one kind share a set-up."""
    quadratic = kernel.control_points == 3
    key = (fingerprint(tubes), kernel.control_points, float(split_constant) if quadratic else None)
    with _setups_lock:
        hit = _setups.get(key)
        if hit is not None:
            _setups.move_to_end(key)
            return hit
    made = SetUp(tubes, kernel, split_constant)
    with _setups_lock:
        _setups[key] = made
        while len(_setups) > SETUP_CACHE:
            _setups.popitem(last=False)
    return made


def _bvh_runner(setup: SetUp, accel, kernel, iterations, *, ray_chunk, stats, **_):
    """`run(o, d, near, progress)` -> (entry, exit) records through the BVH (`accel`, or built)."""
    pieces, parts = setup.pieces, setup.parts
    npieces = pieces.control.shape[0]
    if isinstance(accel, BVH):
        bvh = accel
    elif "bvh" in parts:
        bvh = parts["bvh"]
    else:
        t0 = time.perf_counter()
        bvh = parts["bvh"] = build_bvh(*setup.bounds, dtype=setup.dtype)  # as `tube_bvh`
        if stats is not None:
            stats["build_seconds"] = time.perf_counter() - t0
    tree = parts.get("tree")
    if tree is None or tree[0] is not bvh:  # the padded arrays and leaf boxes of the BVH last used
        kids = np.asarray(bvh.child)
        if int(np.max(np.where((kids < 0) & (kids != BVH_EMPTY), -1 - kids, -1), initial=-1)) != npieces - 1:
            raise ValueError(f"the BVH does not belong to these tubes under method {kernel.name!r} ({npieces} pieces)")
        padded_tree = eqx.tree_at(lambda b: (b.lower, b.upper, b.child), bvh, _pad_pow2((bvh.lower, bvh.upper, bvh.child), bvh.child.shape[0], MIN_NODES))
        tree = parts["tree"] = (bvh, padded_tree, leaf_boxes(padded_tree.lower, padded_tree.upper))
    arrays = parts.get(("pieces", CAPSULES))
    if arrays is None:
        c, rad = bounding_spheres(pieces)
        caps = piece_capsules(np.asarray(pieces.control), np.asarray(pieces.control_radius), CAPSULES) if CAPSULES else None
        arrays = parts[("pieces", CAPSULES)] = _pad_pow2((pieces, piece_rows(setup.lo, setup.hi, c, rad, caps)), npieces, MIN_PIECES)
    padded, rows = arrays
    return functools.partial(_nearest_bvh, bvh=tree[1], boxes=tree[2], pieces=padded, rows=rows, iterations=iterations, ray_chunk=ray_chunk or RAY_CHUNK, method=kernel.intersect, stats=stats)


def _brute_runner(setup: SetUp, accel, kernel, iterations, *, ray_chunk, seg_chunk, capacity, **_):
    """`run(o, d, near, progress)` -> (entry, exit) records by brute force over the pieces,
    in Morton order so that each chunk of pieces is compact and its sphere culls it whole."""
    pieces = setup.pieces
    npieces = pieces.control.shape[0]
    seg_chunk = int(min(seg_chunk, npieces))
    arrays = setup.parts.get(("brute", seg_chunk))
    if arrays is None:
        order = morton_order(np.asarray(jnp.mean(pieces.control, axis=1)))
        ids = jnp.arange(npieces, dtype=jnp.int32)
        subs, bounds = jax.tree_util.tree_map(lambda a: a[order], (pieces, (setup.lo, setup.hi, ids)))
        padded = -(-npieces // seg_chunk) * seg_chunk
        arrays = setup.parts[("brute", seg_chunk)] = jax.tree_util.tree_map(lambda a: _pad(a, padded), (subs, bounds))
    subs, bounds = arrays
    return functools.partial(_nearest, subs=subs, bounds=bounds, nsub=npieces, iterations=iterations, seg_chunk=seg_chunk, capacity=capacity, ray_chunk=ray_chunk or 1024, method=kernel.intersect)


def trace(
    origins,
    directions,
    tubes: Tubes,
    *,
    iterations: int | None = None,
    split_constant: float = SPLIT_CONSTANT,
    near: float = 0.0,
    method=DEFAULT_METHOD,
    accel="bvh",
    ray_chunk: int | None = None,
    seg_chunk: int = 256,
    capacity: int = 8192,
    progress: bool = False,
    stats: dict | None = None,
) -> TraceResult:
    """Nearest hit beyond `near` over all segments of `tubes`, per ray.

    `accel="bvh"` (default): through a BVH over the pieces (`tube_bvh`, built here; pass a
    prebuilt `BVH` as `accel` to reuse one), traversed as a wavefront in chunks of
    `ray_chunk` rays (default `RAY_CHUNK`), nearest first with early exit, the kernel only on the
    pieces whose box and bounding sphere the ray meets (`tubejax._traverse`).
    `accel="none"`: brute force over the pieces, in chunks of `ray_chunk x seg_chunk` pairs
    (default 1024 rays) culled by bounding spheres and run in batches of `capacity`. Both
    give the same answers and keep memory bounded by the chunk sizes.

    A ray that starts inside the tubes reports where it leaves the union of the pieces
    holding its start (followed exit by exit). Inputs are validated on the host
    (`ValueError` naming the bad ray, node or segment). Returns numpy-backed arrays.
    `method` names the kernel (`tubejax.methods.METHODS`, or a `Method`); `cubic` runs on
    whole segments, the others on the two quadratic sub-segments of each. `iterations`
    defaults to the method's (`Method.default_iterations`). `stats` (a dict, BVH only) gets
    the number of candidates (`candidates`; `taken`, those the resolve took; `kernel_pairs`,
    those the kernel ran on), the seconds in each stage (`traverse_s`, `sort_s`,
    `kernel_s`) and, where the BVH is built here, `build_seconds`. The set-up of a tube
    set (pieces, boxes, capsules, BVH) is kept for the last `SETUP_CACHE` sets, by content.
    """
    from ._difftrace import trace_differentiable, traced
    from .methods import get_method

    if traced(origins, directions, tubes):  # inside grad / jit / vmap: the same search chooses, the recomputation differentiates
        opts = dict(iterations=iterations, near=near, accel=accel, ray_chunk=ray_chunk, seg_chunk=seg_chunk, capacity=capacity, progress=progress, stats=stats)
        return trace_differentiable(origins, directions, tubes, method=method, split_constant=split_constant, **opts)
    kernel = get_method(method)
    iterations = kernel.default_iterations if iterations is None else iterations
    setup = set_up(tubes, kernel, split_constant)
    dtype = setup.dtype
    o, d = check_rays(shift_points(origins, setup.offset), directions, dtype)
    if iterations < 1:
        raise ValueError(f"iterations must be >= 1, got {iterations}")
    if not (isinstance(accel, BVH) or accel in ("bvh", "none")):
        raise ValueError(f"accel must be 'bvh', 'none' or a BVH (tube_bvh), got {accel!r}")
    per_segment = 2 if kernel.control_points == 3 else 1

    # Rays in a chunk should pass through the same region: sort them by the point where
    # each comes closest to the set's centre (camera rays then form image tiles).
    foot = o + dot(setup.centre - o, d)[:, None] * d
    codes = morton_codes(foot, 10)
    ray_order = np.argsort(codes, kind="stable")
    codes = codes[ray_order]
    inv = np.empty_like(ray_order)
    inv[ray_order] = np.arange(len(ray_order))
    o, d = o[ray_order], d[ray_order]
    near_arr = np.full(o.shape[0], near, dtype)
    runner = _bvh_runner if isinstance(accel, BVH) or accel == "bvh" else _brute_runner
    run = runner(setup, accel, kernel, iterations, ray_chunk=ray_chunk, seg_chunk=seg_chunk, capacity=capacity, stats=stats)

    def packets(rays):  # the packets of a subset of the (sorted) rays, for the BVH path
        return {"slots": packet_slots(codes[rays], PACKET_RAYS)} if PACKET_RAYS and runner is _bvh_runner else {}

    entry, exit_ = run(o, d, near_arr, progress=progress, **packets(slice(None)))
    exit_[0] = np.where(exit_[0] < FAR, -exit_[0], FAR)
    # Rays that start inside: follow the union of the pieces that hold the start,
    # exit by exit, until the point reached is inside none of them.
    inside = np.flatnonzero(exit_[0] < FAR)
    result = entry
    for a, b in zip(result, exit_):
        a[inside] = b[inside]
    for _ in range(64):
        if inside.size == 0:
            break
        cur = result[0][inside]
        step = np.maximum(np.abs(cur), 1.0) * (64 * np.finfo(dtype).eps)
        _, more = run(o[inside], d[inside], cur + step, **packets(inside))
        more[0] = np.where(more[0] < FAR, -more[0], FAR)
        go = (more[0] < FAR) & (more[0] > cur)
        for buf, val in zip(result, more):
            buf[inside[go]] = val[go]
        inside = inside[go]
    dist, piece, tloc, normal, color = (a[inv] for a in result)
    hit = dist < FAR
    seg = np.where(hit, piece // per_segment, -1).astype(np.int32)
    t = np.where(hit, (piece % per_segment + tloc) / per_segment, 0.0).astype(dtype)
    return TraceResult(hit=hit, distance=np.where(hit, dist, np.inf).astype(dtype), segment=seg, t=t, normal=normal, color=color)
