"""Nearest hit of a chunk of rays through a BVH in JAX: a wavefront in two phases.

A per-ray `while_loop` with a stack under `vmap` runs in lockstep (every lane pays for the
longest ray, and the kernel would run masked on all lanes), so the chunk works on flat
buffers of (ray, node) and (ray, piece) pairs instead:

1. `collect_candidates`: a shared stack of (ray, node) pairs, processed `block` pairs at a
   time: each pair's `width` child boxes are tested at once (one gather), hit inner
   children are pushed, hit pieces are appended to a candidate buffer. Memory is fixed by
   the capacities; an overflow is reported, never silently truncated (the host then
   splits the chunk). `collect_packet_candidates` does the same for packets of rays and
   returns per (packet, leaf) pair a mask of the rays that meet the leaf's box, which the
   host expands (`expand_masks`). `test_candidates` then drops the candidates whose
   bounding sphere or chord capsules the ray misses and keys each by the latest of its
   box, sphere and capsule entries; the host sorts them (`sort_candidates`).
2. `nearest_candidates`: the candidates sorted by (ray, entry distance); in rounds, the
   rays still open take their next candidates layer by layer, screened by
   `line_meets_tube`, until one kernel batch is full, and a ray closes at the first
   candidate farther than its best hit: nearest-first with early exit, the kernel only on
   compacted pairs in full batches.

Per ray it keeps the nearest entry and the farthest exit (`update_records`); a hit counts
as an exit when its normal points along the ray and the piece's box and sphere hold the
ray's start (`holds_start`), the rule `tubejax.trace` uses with and without the BVH.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int

from ._constants import BVH_EMPTY, FAR, SLAB_FLOOR, SPHERE_MARGIN
from ._intersect import g_coefficients, ray_space
from ._poly import bezier_to_monomial, g_value, poly_derivative, poly_eval
from ._roots import poly_roots
from ._xla import fence

#: Records per ray: key (distance, or -distance for exits), piece id, t, normal, colour.
Records = tuple


def empty_records(r: int, dtype) -> Records:
    """Records of `r` rays with nothing found yet."""
    return (jnp.full(r, FAR, dtype), jnp.full(r, -1, jnp.int32), jnp.zeros(r, dtype), jnp.zeros((r, 3), dtype), jnp.zeros((r, 3), dtype))


def update_records(rec: Records, ray_i, key, piece_i, h, nrays: int) -> Records:
    """Keep, per ray, the candidate of smallest `key` (FAR = none) with its payload; among
    equal keys the lowest piece id, so the answer does not depend on the order of batches."""
    best = rec[0].at[ray_i].min(key)
    tied = (key < FAR) & (key == best[ray_i])
    big = jnp.iinfo(jnp.int32).max
    old = jnp.where((rec[0] == best) & (rec[1] >= 0), rec[1], big)
    ids = old.at[jnp.where(tied, ray_i, nrays)].min(piece_i, mode="drop")
    win = tied & (piece_i == ids[ray_i])
    tgt = jnp.where(win, ray_i, nrays)  # out of bounds: dropped
    return (
        best,
        jnp.where(ids < big, ids, rec[1]),
        rec[2].at[tgt].set(h.t, mode="drop"),
        rec[3].at[tgt].set(h.normal, mode="drop"),
        rec[4].at[tgt].set(h.color, mode="drop"),
    )


def record_hits(state, ray_i, piece_i, valid, holds, h, directions, nrays):
    """Fold one kernel batch into the (entry, exit) records."""
    entry, exit_ = state
    ok = valid & h.hit
    is_exit = holds & (jnp.sum(h.normal * directions[ray_i], -1) > 0)
    entry = update_records(entry, ray_i, jnp.where(ok & ~is_exit, h.distance, FAR), piece_i, h, nrays)
    exit_ = update_records(exit_, ray_i, jnp.where(ok & is_exit, -h.distance, FAR), piece_i, h, nrays)
    return entry, exit_


def safe_inverse(d: Float[Array, "... 3"]) -> Float[Array, "... 3"]:
    """1 / d with zeros replaced by a tiny number of the same sign (finite slab products)."""
    tiny = jnp.asarray(SLAB_FLOOR, d.dtype)
    return 1.0 / jnp.where(jnp.abs(d) < tiny, jnp.where(d < 0, -tiny, tiny), d)


def ray_box(origin, inv_direction, lower, upper):
    """Entry and exit ray parameters of the slabs of boxes (`(..., 3)` arrays broadcast
    over leading axes)."""
    return slabs(*([x[..., a] for a in range(3)] for x in (origin, inv_direction, lower, upper)))


def slabs(origin, inv_direction, lower, upper):
    """`ray_box` with every argument given axis by axis (three arrays each): a trailing
    axis of 3 runs several times slower in XLA on the CPU, and the packets' leaf tests
    hold their rays by coordinate."""
    t_in = t_out = None
    for o, inv, lo, hi in zip(origin, inv_direction, lower, upper):
        t0, t1 = (lo - o) * inv, (hi - o) * inv
        near, far = jnp.minimum(t0, t1), jnp.maximum(t0, t1)
        t_in, t_out = (near, far) if t_in is None else (jnp.maximum(t_in, near), jnp.minimum(t_out, far))
    return t_in, t_out


def dot(x, y):
    """Dot products over the last axis of 3, written out (a sum or an einsum over so short
    an axis runs several times slower, in numpy and in XLA on the CPU); numpy or JAX."""
    return x[..., 0] * y[..., 0] + x[..., 1] * y[..., 1] + x[..., 2] * y[..., 2]


def sphere_entry(origin, direction, centre, radius):
    """Whether the ray's line meets the (slightly enlarged) sphere, its entry and exit
    parameters; the margin covers float32 cancellation, as in the brute force."""
    w = centre - origin
    proj, ww = dot(w, direction), dot(w, w)
    reach = radius * (1.0 + SPHERE_MARGIN)
    inside = reach * reach + 64 * jnp.finfo(origin.dtype).eps * ww - (ww - proj * proj)
    half = jnp.sqrt(jnp.maximum(inside, 0.0))
    return inside >= 0, proj - half, proj + half


def capsule_meets(origin, direction, start, chord, reach, xp=jnp):
    """Whether the ray's line passes within `reach` (slightly enlarged) of the segment
    from `start` to `start + chord`, for a unit `direction` (broadcast over leading axes).
    Across the line the segment is w + u e (w = start - origin, both less their components
    along the line), u in [0, 1]; its squared length is a quadratic in u, least at the
    clamped vertex, written with dot products alone. The same margin as `sphere_entry`."""
    w = start - origin
    wd, ed, we, ww = dot(w, direction), dot(chord, direction), dot(w, chord), dot(w, w)
    wpe = we - wd * ed
    epe = xp.maximum(dot(chord, chord) - ed * ed, xp.finfo(origin.dtype).tiny)
    u = xp.clip(-wpe / epe, 0.0, 1.0)
    dist2 = ww - wd * wd + u * (2.0 * wpe + u * epe)
    r = reach * (1.0 + SPHERE_MARGIN)
    return dist2 <= r * r + 64 * xp.finfo(origin.dtype).eps * ww


def capsule_entry(origin, direction, start, chord, reach, xp=jnp):
    """Where the line (unit `direction`) enters the capsule of radius `reach` (enlarged by
    `SPHERE_MARGIN`, as in `capsule_meets`) around the segment from `start` to
    `start + chord`, less a slack (1% of the reach and the rounding of the foot point):
    a lower bound on where the ray meets a tube the capsule holds, tighter than the
    piece's sphere or box. inf where the line misses; -inf (no bound) where it runs along
    the segment. The capsule is a finite cylinder and two balls that hold its end discs,
    so the line enters it at the earlier of its entry through the side (within the
    segment's span) and its entries into the balls. Worked from the foot of `start` on the
    line, so float32 keeps its digits far from the origin."""
    eps = xp.finfo(origin.dtype).eps
    r = reach * (1.0 + SPHERE_MARGIN)
    foot = dot(start - origin, direction)
    w = origin + foot[..., None] * direction - start  # start to its foot: across the line, short
    ee, ed, ew, dw, ww = dot(chord, chord), dot(chord, direction), dot(chord, w), dot(direction, w), dot(w, w)
    qa = ee - ed * ed  # |e|^2 sin^2 of the angle: the side's quadratic in the ray parameter
    qb = ee * dw - ew * ed
    qc = ee * ww - ew * ew - r * r * ee
    disc = qb * qb - qa * qc
    steep = qa > 64 * eps * ee
    side = (-qb - xp.sqrt(xp.maximum(disc, 0.0))) / xp.where(steep, qa, 1.0)
    along = ew + side * ed  # the side point's position along the chord, times |e|
    inf = xp.asarray(xp.inf, origin.dtype)
    entry = xp.where(disc >= 0, xp.where(steep, xp.where((along >= 0) & (along <= ee), side, inf), -inf), inf)
    for end in (w, w - chord):  # the balls, from the foot point
        b = dot(direction, end)
        c = dot(end, end) - r * r
        entry = xp.minimum(entry, xp.where(b * b >= c, -b - xp.sqrt(xp.maximum(b * b - c, 0.0)), inf))
    slack = 0.01 * r + 256 * eps * (xp.abs(foot) + xp.sqrt(ww + ee))
    return foot + entry - slack


def holds_start(start, lower, upper, centre, radius):
    """Whether the point `start` (the ray at `near`) lies in a piece's box and sphere: only
    such a piece can report an exit (the ray starts inside it)."""
    inside = (start >= lower) & (start <= upper)
    in_box = inside[..., 0] & inside[..., 1] & inside[..., 2]
    reach = radius * (1.0 + SPHERE_MARGIN)
    w = start - centre
    return in_box & (dot(w, w) <= reach * reach * (1.0 + 1e-5))


def push_and_append(start, who, kid, met, stack, out, n, leaf_values):
    """One traversal step's bookkeeping, for the popped block of (who, node) pairs (`who`:
    a ray or a packet; `kid (block, W)` the nodes' child codes, `met` which children were
    met): the met inner children are pushed as (who, child) over the popped block from
    `start`, the met leaves appended to the `out` buffers from `n` as (who, *leaf_values)
    (each `(block, W)`). Returns the new stack top, stack, buffers, count, and whether the
    stack or the buffers overflowed (what did not fit is dropped, never written elsewhere)."""
    block, w = kid.shape
    inner = met & (kid >= 0)
    leaf = met & (kid < 0) & (kid != BVH_EMPTY)
    ww = jnp.broadcast_to(who[:, None], (block, w)).ravel()
    fi, fl = inner.ravel(), leaf.ravel()
    cap_stack, cap_out = stack[0].shape[0], out[0].shape[0]
    dst = jnp.where(fi, start + jnp.cumsum(fi, dtype=jnp.int32) - 1, cap_stack)
    stack = tuple(a.at[dst].set(v, mode="drop") for a, v in zip(stack, (ww, kid.ravel())))
    dc = jnp.where(fl, n + jnp.cumsum(fl, dtype=jnp.int32) - 1, cap_out)
    out = tuple(a.at[dc].set(v, mode="drop") for a, v in zip(out, (ww, *(x.ravel() for x in leaf_values))))
    top = start + jnp.sum(fi, dtype=jnp.int32)
    n = n + jnp.sum(fl, dtype=jnp.int32)
    return top, stack, out, n, (top > cap_stack) | (n > cap_out)


def collect_candidates(
    origins: Float[Array, "R 3"],
    directions: Float[Array, "R 3"],
    near: Float[Array, " R"],
    roots: Int[Array, " R"],
    nroots,
    lower: Float[Array, "N W 3"],
    upper: Float[Array, "N W 3"],
    child: Int[Array, "N W"],
    *,
    block: int,
    stack_capacity: int,
    capacity: int,
):
    """Phase 1: every (ray, piece) pair whose piece box the ray meets beyond `near`, for the
    rays `roots[:nroots]` (those whose line meets the set's box). Returns (ray, piece)
    buffers of `capacity`, the count, and whether a buffer overflowed. The
    body is kept to box tests, gathers and two compactions: it runs once per `block` pairs,
    and the per-piece tests (bounding sphere, capsules, start inside) run afterwards on the
    candidates alone (`test_candidates`).

    (Pruning by distance here, in windows widened for the rays not yet resolved, was
    measured and dropped: on the furball the rays that cost most are those that hit
    nothing, and they need every box along their line anyway.)"""
    w = child.shape[1]
    inv = safe_inverse(directions)
    stack_ray = jnp.zeros(stack_capacity, jnp.int32).at[: roots.shape[0]].set(roots)
    stack_node = jnp.zeros(stack_capacity, jnp.int32)
    cand = (jnp.zeros(capacity, jnp.int32), jnp.zeros(capacity, jnp.int32))
    lane = jnp.arange(block, dtype=jnp.int32)

    def body(state):
        top, sr, sn, cand, nc, overflow = state
        start = jnp.maximum(top - block, 0)
        rays, nodes = fence((jax.lax.dynamic_slice(sr, (start,), (block,)), jax.lax.dynamic_slice(sn, (start,), (block,))), top)  # as in the packets' traversal
        valid = start + lane < top
        t_in, t_out = ray_box(origins[rays][:, None], inv[rays][:, None], lower[nodes], upper[nodes])
        t_in = jnp.maximum(t_in, near[rays][:, None])
        kid = child[nodes]
        met = valid[:, None] & fence(t_in <= t_out, top)
        top, (sr, sn), cand, nc, over = push_and_append(start, rays, kid, met, (sr, sn), cand, nc, (-1 - kid,))
        overflow = overflow | over
        return top, sr, sn, cand, nc, overflow

    state = (jnp.asarray(nroots, jnp.int32), stack_ray, stack_node, cand, jnp.int32(0), jnp.asarray(False))
    _, _, _, cand, nc, overflow = jax.lax.while_loop(lambda s: (s[0] > 0) & ~s[5], body, state)
    return cand, jnp.minimum(nc, capacity), overflow


def piece_rows(lower, upper, centre, radius, capsules=None):
    """Per piece one row of what `test_candidates` reads, so a candidate costs one gather:
    box (lower, upper), bounding sphere (centre, radius), then per chord capsule (start,
    chord, reach; `capsules` as from `tubejax._bvh.piece_capsules`, `(S, C, ...)`)."""
    cols = [lower, upper, centre, radius[:, None]]
    if capsules is not None:
        start, chord, reach = capsules
        for j in range(start.shape[1]):
            cols += [start[:, j], chord[:, j], reach[:, j, None]]
    return jnp.concatenate([jnp.asarray(c, lower.dtype) for c in cols], -1)


def test_candidates(cand, ncand, origins, directions, near, rows, *, block: int):
    """Phase 1's last step, on the `ncand` (ray, piece) candidates found (in blocks of
    `block`): each one's bounding-sphere test and its chord capsule tests (the tube lies
    inside them, so the kernel would find no hit where the line misses them all); its entry
    key, the latest of `near` and its box, sphere and capsule entries (`capsule_entry`),
    FAR where a test fails; and whether its box and sphere hold the ray's start
    (`holds_start`). `rows`: the pieces' `piece_rows` (their width gives the capsules per
    piece). Returns the buffers (ray, piece, key, holds)."""
    cr, cp = cand
    cap = cr.shape[0]
    ncaps = (rows.shape[1] - 10) // 7
    rays = jnp.concatenate([origins, directions, near[:, None]], -1)
    lane = jnp.arange(block, dtype=jnp.int32)

    def body(state):
        j, key, holds = state
        idx = j + lane
        ok = idx < ncand
        q = jnp.minimum(idx, cap - 1)
        ray, row = rays[cr[q]], rows[cp[q]]
        o, d, nr = ray[:, 0:3], ray[:, 3:6], ray[:, 6]
        lo, hi, centre, rad = row[:, 0:3], row[:, 3:6], row[:, 6:9], row[:, 9]
        t = jnp.maximum(ray_box(o, safe_inverse(d), lo, hi)[0], nr)  # a bound on any hit, met or not
        met, s_in, s_out = sphere_entry(o, d, centre, rad)
        good = ok & met & (s_out >= nr)
        t = jnp.maximum(t, s_in)
        if ncaps:
            meets = jnp.zeros(block, bool)
            entry = jnp.full(block, jnp.inf, t.dtype)
            for c in range(ncaps):
                start, chord, reach = row[:, 10 + 7 * c : 13 + 7 * c], row[:, 13 + 7 * c : 16 + 7 * c], row[:, 16 + 7 * c]
                m = capsule_meets(o, d, start, chord, reach)
                meets = meets | m
                entry = jnp.where(m, jnp.minimum(entry, capsule_entry(o, d, start, chord, reach)), entry)
            good = good & meets
            t = jnp.where(jnp.isfinite(entry), jnp.maximum(t, entry), t)  # a met capsule's entry lost to rounding bounds nothing
        key = jax.lax.dynamic_update_slice(key, jnp.where(good, t, FAR), (j,))
        holds = jax.lax.dynamic_update_slice(holds, holds_start(o + nr[:, None] * d, lo, hi, centre, rad), (j,))
        return j + block, key, holds

    # Room for a whole last block (a slice written past the end would be shifted back).
    state = (jnp.int32(0), jnp.full(cap + block, FAR, origins.dtype), jnp.zeros(cap + block, bool))
    _, key, holds = jax.lax.while_loop(lambda s: s[0] < ncand, body, state)
    return cr, cp, key[:cap], holds[:cap]


def packet_bounds(origins, directions, inv_direction, near, active, size: int):
    """Per packet of `size` consecutive rays (their active ones), two bounds of the rays:
    for the slab test, the box of the origins, the interval of each inverse direction
    component, whether its signs differ (the axis then bounds nothing) and the least
    `near`; and a cone around the mean direction (cos and sin of its half angle) from the
    ball of the origins (centre, radius), which bounds the axes whose signs differ."""
    dtype = origins.dtype
    big = jnp.finfo(dtype).max
    a = active.reshape(-1, size, 1)
    o, d, iv = origins.reshape(-1, size, 3), directions.reshape(-1, size, 3), inv_direction.reshape(-1, size, 3)
    ilo, ihi = jnp.min(jnp.where(a, iv, big), 1), jnp.max(jnp.where(a, iv, -big), 1)
    nlo = jnp.min(jnp.where(a[..., 0], near.reshape(-1, size), big), 1)
    count = jnp.maximum(jnp.sum(a, 1), 1)
    centre = jnp.sum(jnp.where(a, o, 0.0), 1) / count
    rel = o - centre[:, None]
    spread = jnp.sqrt(jnp.max(jnp.where(a[..., 0], dot(rel, rel), 0.0), 1))  # (sums over x, y, z written out: see `dot`)
    axis = jnp.sum(jnp.where(a, d, 0.0), 1)
    axis = axis / jnp.maximum(jnp.sqrt(dot(axis, axis))[:, None], jnp.finfo(dtype).tiny)
    # A little wider than the rays' own angles (float32 rounding of the dot products).
    cos = jnp.clip(jnp.min(jnp.where(a[..., 0], dot(d, axis[:, None]), 1.0), 1) - 1e-5, -1.0, 1.0)
    sin = jnp.sqrt(1.0 - cos * cos)
    slab = (jnp.min(jnp.where(a, o, big), 1), jnp.max(jnp.where(a, o, -big), 1), ilo, ihi, (ilo < 0) & (ihi > 0), nlo)
    return slab, (centre, spread, axis, cos, sin)


def packet_box(bounds, lower, upper):
    """Whether some ray of a packet (`packet_bounds`, broadcast against the boxes' leading
    axes) may meet each box beyond its near. Slab test in interval arithmetic: every ray's
    entry is at least the largest per-axis lower bound of min(t_lower, t_upper) and its
    exit at most the least upper bound of max(...). Cone test: the rays lie in the cone
    widened by the origins' ball, so the box's bounding sphere must come within its radius
    plus the ball's of the cone (distance to a cone: zero inside, else to its nearest
    generator, or to the apex behind it; a cone of half angle over 90 degrees is no bound).
    A box is skipped only when no ray can meet it. Written axis by axis: sums over a last
    axis of 3 run several times slower in XLA on the CPU."""
    (olo, ohi, ilo, ihi, mixed, nlo), (centre, spread, axis, cos, sin) = bounds
    inf = jnp.asarray(jnp.inf, lower.dtype)
    entry, exit_ = nlo + jnp.zeros_like(lower[..., 0]), jnp.full_like(lower[..., 0], inf)
    v, ext = [], []
    for a in range(3):
        lo, hi = lower[..., a], upper[..., a]
        t_lo = t_hi = None
        for b in (lo, hi):
            p0, p1 = b - ohi[..., a], b - olo[..., a]  # b - o over the packet's origins
            prods = (p0 * ilo[..., a], p0 * ihi[..., a], p1 * ilo[..., a], p1 * ihi[..., a])
            low, high = functools.reduce(jnp.minimum, prods), functools.reduce(jnp.maximum, prods)
            t_lo, t_hi = (low, high) if t_lo is None else (jnp.minimum(t_lo, low), jnp.maximum(t_hi, high))
        entry = jnp.maximum(entry, jnp.where(mixed[..., a], -inf, t_lo))
        exit_ = jnp.minimum(exit_, jnp.where(mixed[..., a], inf, t_hi))
        v.append(0.5 * (lo + hi) - centre[..., a])
        ext.append(hi - lo)
    slab = entry <= exit_
    reach = 0.5 * jnp.sqrt(ext[0] * ext[0] + ext[1] * ext[1] + ext[2] * ext[2]) + spread
    ll = v[0] * v[0] + v[1] * v[1] + v[2] * v[2]
    va = v[0] * axis[..., 0] + v[1] * axis[..., 1] + v[2] * axis[..., 2]
    perp = jnp.sqrt(jnp.maximum(ll - va * va, 0.0))
    dist = jnp.where(va * cos + perp * sin > 0, perp * cos - va * sin, jnp.sqrt(ll))
    # A cone wider than a half space is not convex: it bounds nothing then.
    return slab & ((cos <= 0) | (dist <= reach * (1.0 + 1e-4) + 1e-5 * jnp.sqrt(ll)))


def leaf_boxes(lower, upper):
    """Every child slot's box as one row (lower, upper), `(N W, 6)`: one gather per leaf
    test in `collect_packet_candidates`."""
    return jnp.concatenate([lower, upper], -1).reshape(-1, 6)


def collect_packet_candidates(
    origins: Float[Array, "R 3"],
    directions: Float[Array, "R 3"],
    near: Float[Array, " R"],
    active: Bool[Array, " R"],
    lower: Float[Array, "N W 3"],
    upper: Float[Array, "N W 3"],
    child: Int[Array, "N W"],
    *,
    packet: int,
    block: int,
    stack_capacity: int,
    packet_capacity: int,
    block_rays: int,
    boxes=None,
):
    """Phase 1 for coherent rays: `collect_candidates`' answer (every (ray, piece) pair
    whose piece box the ray meets beyond `near`, for the `active` rays), traversing with
    packets of `packet` consecutive rays (`packet_box`), which needs `packet` times fewer
    (packet, node) pairs than rays for rays that travel together (camera rays in Morton
    order), then testing each ray of a packet against the leaf boxes the packet met (dense,
    `block_rays` tests a step, the rays' coordinates laid out by axis: every lane's x, then y, ...).

    Returns the (packet, leaf slot) pairs met, as `((packet, slot, mask), count,
    overflow)`: `mask (packet_capacity, ceil(packet / 32))` holds per pair which of its rays
    meet the leaf's box (bit i of word w: ray 32 w + i), for `expand_masks` on the host.
    Compacting the sparse (ray, piece) pairs here (a cumulative sum and scatters over every
    lane) cost more than the box tests. `boxes`: `leaf_boxes(lower, upper)`, where the
    caller keeps them (made here otherwise, a copy of the whole BVH per call)."""
    w = child.shape[1]
    dtype = origins.dtype
    inv = safe_inverse(directions)
    bounds = packet_bounds(origins, directions, inv, near, active, packet)
    # One row per packet (one gather a step): the bounds' leaves side by side.
    leaves, treedef = jax.tree_util.tree_flatten(bounds)
    widths = [1 if x.ndim == 1 else x.shape[-1] for x in leaves]
    packed = jnp.concatenate([x.astype(dtype).reshape(x.shape[0], -1) for x in leaves], -1)
    cuts = [sum(widths[:i]) for i in range(len(widths) + 1)]

    def unpack(rows):
        parts = [rows[..., a:b] if width > 1 else rows[..., a] for a, b, width in zip(cuts, cuts[1:], widths)]
        parts = [p.astype(bool) if x.dtype == bool else p for p, x in zip(parts, leaves)]
        return jax.tree_util.tree_unflatten(treedef, parts)

    npk = origins.shape[0] // packet
    has = jnp.any(active.reshape(npk, packet), 1)
    (roots,) = jnp.nonzero(has, size=npk, fill_value=0)
    top0 = jnp.sum(has, dtype=jnp.int32)
    stack_pk = jnp.zeros(stack_capacity, jnp.int32).at[:npk].set(roots.astype(jnp.int32))
    stack_node = jnp.zeros(stack_capacity, jnp.int32)
    slots = jnp.zeros(packet_capacity, jnp.int32), jnp.zeros(packet_capacity, jnp.int32)
    lane = jnp.arange(block, dtype=jnp.int32)
    slot_of = jnp.arange(w, dtype=jnp.int32)

    def body(state):
        top, sp, sn, (qp, qs), nq, overflow = state
        start = jnp.maximum(top - block, 0)
        # Fenced: read inside the box test's fusion, the stack would be copied whole
        # before each step's pushes overwrite it.
        pks, nodes = fence((jax.lax.dynamic_slice(sp, (start,), (block,)), jax.lax.dynamic_slice(sn, (start,), (block,))), top)
        valid = start + lane < top
        bnd = unpack(packed[pks][:, None])
        met = valid[:, None] & fence(packet_box(bnd, lower[nodes], upper[nodes]), top)
        kid = child[nodes]
        top, (sp, sn), (qp, qs), nq, over = push_and_append(start, pks, kid, met, (sp, sn), (qp, qs), nq, (nodes[:, None] * w + slot_of[None],))
        overflow = overflow | over
        return top, sp, sn, (qp, qs), nq, overflow

    state = (top0, stack_pk, stack_node, slots, jnp.int32(0), jnp.asarray(False))
    _, _, _, (qp, qs), nq, overflow = jax.lax.while_loop(lambda s: (s[0] > 0) & ~s[5], body, state)
    nq = jnp.minimum(nq, packet_capacity)

    # Each ray of each (packet, leaf) pair against the leaf's box, by coordinate planes.
    box = leaf_boxes(lower, upper) if boxes is None else boxes
    per = block_rays // packet
    words = -(-packet // 32)
    planes = jnp.concatenate([origins, inv, near[:, None], active[:, None].astype(dtype)], -1).reshape(npk, packet, 8).transpose(0, 2, 1)
    bit = jnp.left_shift(jnp.uint32(1), jnp.arange(32, dtype=jnp.uint32))
    masks = jnp.zeros((packet_capacity + per, words), jnp.uint32)

    def expand(state):
        j, masks = state
        q = j + jnp.arange(per, dtype=jnp.int32)
        qc = jnp.minimum(q, packet_capacity - 1)
        b, rows = box[qs[qc]], planes[qp[qc]]  # (per, 6), (per, 8, packet)
        t_in, t_out = slabs([rows[:, a] for a in range(3)], [rows[:, 3 + a] for a in range(3)], [b[:, a : a + 1] for a in range(3)], [b[:, 3 + a : 4 + a] for a in range(3)])
        met = (q < nq)[:, None] & (rows[:, 7] > 0) & (jnp.maximum(t_in, rows[:, 6]) <= t_out)
        met = jnp.pad(met, ((0, 0), (0, 32 * words - packet))).reshape(per, words, 32)
        word = jnp.sum(jnp.where(met, bit, jnp.uint32(0)), -1, dtype=jnp.uint32)
        return j + per, jax.lax.dynamic_update_slice(masks, word, (j, jnp.int32(0)))

    _, masks = jax.lax.while_loop(lambda s: s[0] < nq, expand, (jnp.int32(0), masks))
    return (qp, qs, masks[:packet_capacity]), nq, overflow


def expand_masks(pairs, npairs: int, packet: int, leaf_piece):
    """Host step after `collect_packet_candidates`: its (packet, slot, mask) pairs as
    (lane, piece) candidates (lane = packet * `packet` + ray within it), numpy, in the
    pairs' order; `leaf_piece` maps a BVH slot to its piece (flattened child codes)."""
    import numpy as np

    qp, qs, masks = (np.asarray(a)[:npairs] for a in pairs)
    width = 32 * masks.shape[1]  # lanes per pair
    flat = np.flatnonzero(np.unpackbits(np.ascontiguousarray(masks).view(np.uint8), bitorder="little"))
    pair, ray = flat // width, flat % width
    return (qp[pair] * packet + ray).astype(np.int32), leaf_piece[qs[pair]]


def sort_candidates(cand, ncand: int, nrays: int, capacity=None):
    """Host step between the phases, on the `ncand` candidates alone (numpy): those of
    `test_candidates` (ray, piece, key, holds) that passed its tests (key below FAR),
    sorted by (ray, key), padded back to the `capacity` (default the buffers' length), and
    each ray's range [first, end). (XLA's CPU sort of a whole fixed-capacity buffer costs
    more than the traversal.)"""
    import numpy as np

    cray, cpiece, t, holds = (np.asarray(a)[:ncand] for a in cand)
    keep = np.flatnonzero(t < FAR)
    cray, cpiece, t, holds = cray[keep], cpiece[keep], t[keep], holds[keep]
    if t.dtype == np.float32:
        # One sort key: the ray in the high 32 bits, below it t's float bits mapped to
        # unsigned integers in the order of the floats.
        bits = t.view(np.uint32)
        bits = np.where(bits >> 31, ~bits, bits | np.uint32(1 << 31)).astype(np.uint64)
        order = np.argsort((cray.astype(np.uint64) << np.uint64(32)) | bits)
    else:
        order = np.lexsort((t, cray))
    k = capacity or len(cand[0])
    out = []
    for a in (cray[order], cpiece[order], t[order], holds[order]):
        b = np.zeros(k, a.dtype)
        b[: len(a)] = a
        out.append(b)
    first = np.searchsorted(out[0][: len(keep)], np.arange(nrays), side="left").astype(np.int32)
    end = np.searchsorted(out[0][: len(keep)], np.arange(nrays), side="right").astype(np.int32)
    return tuple(out), first, end


def line_meets_tube(origin, direction, control, control_radius, iterations):
    """Whether the ray's line may come within the radius of a piece's curve (K = 3 or 4
    control points), by the kernel's own test: the kernel finds an interval where g > 0
    iff g > 0 at one of the knots it splits [0, 1] at (0, 1 and the roots of g' from the
    derivative cascade), so this evaluates g there with the same functions and keeps a
    margin for rounding (a compiled program of other shapes rounds a little differently).
    False means the kernel finds no hit; about a sixth of its cost."""
    q, r, _, _, _ = ray_space(origin, direction, control, control_radius)
    qm, rm = bezier_to_monomial(q), bezier_to_monomial(r)
    _, g = g_coefficients(q, r)
    knots, _ = poly_roots(poly_derivative(g), iterations)
    t = jnp.concatenate([jnp.zeros(1, q.dtype), knots, jnp.ones(1, q.dtype)])
    gv, rr = g_value(qm, rm, t), poly_eval(rm, t)
    size = 2.0 * rr * rr - gv  # r^2 + y^2 + z^2: the scale of g's rounding
    return jnp.any(gv > -1024 * jnp.finfo(q.dtype).eps * size)


def nearest_candidates(origins, directions, near, cand, first, end, pieces, kernel, records, *, batch: int, prefilter=None):
    """Phase 2: per ray the nearest entry and farthest exit over its candidates (sorted by
    ray and entry distance, `sort_candidates`; ray `i`'s are [first[i], end[i])), nearest
    first: a ray closes at the first candidate farther than its best entry (those holding
    its start are always run: they may be exits). `kernel(o, d, control, radius, colour,
    near)` is the vmapped intersection; `records`: the (entry, exit) records so far
    (`empty_records`, or those of the ray's earlier windows).

    In rounds of one kernel batch: the open rays' next candidates are screened layer by
    layer (every open ray's first, then every one's second, ...) until a batch is full,
    by `prefilter(o, d, control, radius)` (vmapped, e.g. `line_meets_tube`) where given,
    and those that pass are queued; the kernel runs on the first `batch` of the queue, the
    rest wait for the next round. So every batch but the last is full: most candidates
    that reach this stage miss their piece, and a late round has few open rays. The
    records keep the best hit whatever the order, so the answer does not depend on how
    the rounds fall. Returns the records and the counts of candidates taken (screened)
    and run by the kernel."""
    r = origins.shape[0]
    _, cpiece, ct, chold = cand
    k = cpiece.shape[0]
    lane = jnp.arange(batch, dtype=jnp.int32)
    room = 2 * batch  # the queue: fewer than `batch` waiting, plus one screening step

    def open_rays(ptr, best):
        q = jnp.minimum(ptr, k - 1)
        return (ptr < end) & (chold[q] | (ct[q] <= best))

    def round_(state):
        ptr, records, (qray, qcand), waiting, (taken, ran) = state
        best = records[0][0]
        # The queue was screened against older hits: drop what the last batch put behind one.
        keep = (lane < waiting) & (chold[qcand[:batch]] | (ct[qcand[:batch]] <= best[qray[:batch]]))
        dst = jnp.where(keep, jnp.cumsum(keep, dtype=jnp.int32) - 1, room)
        qray, qcand = (jnp.zeros(room, jnp.int32).at[dst].set(x[:batch], mode="drop") for x in (qray, qcand))
        waiting = jnp.sum(keep, dtype=jnp.int32)
        alive = open_rays(ptr, best)
        n_alive = jnp.sum(alive, dtype=jnp.int32)
        (alive_list,) = jnp.nonzero(alive, size=r, fill_value=0)
        per = jnp.maximum(n_alive, 1)
        depth = jnp.minimum(jnp.max(jnp.where(alive, end - ptr, 0)), (1 << 30) // per)  # (int32 lanes)
        lanes = n_alive * depth  # layer-major: lane b is layer b // n_alive of open ray b % n_alive

        def screen(carry):
            j0, n, qray, qcand, seen = carry
            b = j0 + lane
            ray = alive_list[b % per].astype(jnp.int32)
            q = ptr[ray] + b // per
            qc = jnp.minimum(q, k - 1).astype(jnp.int32)
            ok = (b < lanes) & (q < end[ray]) & (chold[qc] | (ct[qc] <= best[ray]))
            seen = seen + jnp.sum(ok, dtype=jnp.int32)
            if prefilter is not None:
                piece = cpiece[qc]
                ok = ok & fence(prefilter(origins[ray], directions[ray], pieces.control[piece], pieces.control_radius[piece]), j0)
            dst = jnp.where(ok, n + jnp.cumsum(ok, dtype=jnp.int32) - 1, room)
            return j0 + batch, n + jnp.sum(ok, dtype=jnp.int32), qray.at[dst].set(ray, mode="drop"), qcand.at[dst].set(qc, mode="drop"), seen

        done, n, qray, qcand, seen = jax.lax.while_loop(lambda c: (c[0] < lanes) & (c[1] < batch), screen, (jnp.int32(0), waiting, qray, qcand, jnp.int32(0)))
        # Lanes [0, done) were screened: open ray a (of the list) took its next ceil((done - a) / n_alive).
        a = jnp.arange(r, dtype=jnp.int32)
        took = jnp.where(a < n_alive, jnp.maximum(jnp.minimum(done, lanes) - a + per - 1, 0) // per, 0)
        ptr = jnp.minimum(ptr.at[jnp.where(a < n_alive, alive_list, r)].add(took, mode="drop"), end)
        piece = cpiece[qcand[:batch]]
        ray = qray[:batch]
        h = fence(kernel(origins[ray], directions[ray], pieces.control[piece], pieces.control_radius[piece], pieces.control_color[piece], near[ray]), n)
        records = record_hits(records, ray, piece, lane < n, chold[qcand[:batch]], h, directions, r)
        rest = lambda x: jnp.concatenate([x[batch:], jnp.zeros(batch, x.dtype)])  # noqa: E731
        return ptr, records, (rest(qray), rest(qcand)), jnp.maximum(n - batch, 0), (taken + seen, ran + jnp.minimum(n, batch))

    def more(state):
        ptr, records, _, waiting, _ = state
        return jnp.any(open_rays(ptr, records[0][0])) | (waiting > 0)

    queue = (jnp.zeros(room, jnp.int32), jnp.zeros(room, jnp.int32))
    _, records, _, _, counts = jax.lax.while_loop(more, round_, (first, records, queue, jnp.int32(0), (jnp.int32(0), jnp.int32(0))))
    return records, counts
