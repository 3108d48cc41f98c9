"""Bounding volume hierarchy over tube pieces: built on the host in numpy, flat and wide.

1. `piece_bounds`: the tight axis-aligned box of each piece's tube (a Bezier curve swept by
   a sphere): per axis the exact extrema of the two Bezier polynomials `x_k(t) -/+ r(t)`
   over [0, 1] (derivative roots in closed form), padded by a few ulps.
2. `build_bvh`: a binary tree built top-down, one level at a time for all nodes at once
   (vectorised numpy, no per-node Python), split either by binned SAH (`builder="sah"`:
   16 bins on each axis of the centroid box, surface-area cost) or at the highest differing
   bit of the pieces' Morton codes (`builder="morton"`, an LBVH; SAH nodes of at most
   `BVH_SAH_MIN` pieces are split so too, and SAH bins at most `BVH_SAH_SAMPLES` pieces of
   a node); then collapsed into a
   `width`-wide tree (each wide node takes its binary node's children and keeps opening the
   one of largest surface area until it has `width`).
3. `BVH`: per wide node the boxes of its `width` children and what each child is (an inner
   node, a piece, or an empty slot), the layout both traversals read: one gather gives all
   children of a node (JAX, `tubejax._trace`) and one node is two vec4 per child (GLSL,
   glsl/bvh.glsl).
"""

from __future__ import annotations

import equinox as eqx
import numpy as np
from jaxtyping import Array, Float, Int

from ._constants import BVH_BINS, BVH_EMPTY, BVH_SAH_MIN, BVH_SAH_SAMPLES, BVH_WIDTH, CAPSULES_PER_PIECE

BUILDERS = ("sah", "morton")


class BVH(eqx.Module):
    """A wide BVH: node `k`'s child slot `j` has the box `lower[k, j]`..`upper[k, j]` and
    `child[k, j]`: >= 0 an inner node, `BVH_EMPTY` an empty slot (its box is empty,
    lower > upper), otherwise the piece `-1 - child`. Node 0 is the root. `depth`: levels of
    wide nodes (bounds a traversal stack); `builder`: how it was split."""

    lower: Float[Array, "nodes width 3"]
    upper: Float[Array, "nodes width 3"]
    child: Int[Array, "nodes width"]
    depth: int = eqx.field(static=True)
    builder: str = eqx.field(static=True)

    @property
    def width(self) -> int:
        return self.child.shape[1]

    @property
    def nbytes(self) -> int:
        """Memory of the node arrays."""
        return sum(np.asarray(a).nbytes for a in (self.lower, self.upper, self.child))


def _bezier_extrema(c):
    """Min and max over t in [0, 1] of Bezier polynomials with control values `c (..., K)`,
    K = 3 or 4: ends and the roots of the derivative (degree <= 2, closed form)."""
    c = np.asarray(c, np.float64)
    k = c.shape[-1]
    cand = [c[..., 0], c[..., -1]]
    if k == 3:
        # B'(t) / 2 = (c1 - c0) + t (c0 - 2 c1 + c2)
        a, b = c[..., 0] - 2 * c[..., 1] + c[..., 2], c[..., 1] - c[..., 0]
        with np.errstate(divide="ignore", invalid="ignore"):
            roots = [np.where(a != 0, -b / a, -1.0)]
    elif k == 4:
        # B'(t) / 3 = A t^2 + 2 B t + C
        d0, d1, d2 = c[..., 1] - c[..., 0], c[..., 2] - c[..., 1], c[..., 3] - c[..., 2]
        a, b, cc = d0 - 2 * d1 + d2, d1 - d0, d0
        disc = np.maximum(b * b - a * cc, 0.0)
        sq = np.sqrt(disc)
        with np.errstate(divide="ignore", invalid="ignore"):
            lin = np.where(b != 0, -cc / (2 * b), -1.0)
            roots = [np.where(a != 0, (-b + sq) / a, lin), np.where(a != 0, (-b - sq) / a, -1.0)]
    else:
        raise ValueError(f"pieces must have 3 or 4 control points, got {k}")
    for t in roots:
        t = np.clip(np.nan_to_num(t, nan=0.0), 0.0, 1.0)
        s = 1.0 - t
        if k == 3:
            v = s * s * c[..., 0] + 2 * s * t * c[..., 1] + t * t * c[..., 2]
        else:
            v = s**3 * c[..., 0] + 3 * s * s * t * c[..., 1] + 3 * s * t * t * c[..., 2] + t**3 * c[..., 3]
        cand.append(v)
    cand = np.stack(cand, -1)
    return cand.min(-1), cand.max(-1)


def piece_bounds(control, control_radius):
    """Tight boxes `(lower, upper)`, float64 `(S, 3)`, of pieces `control (S,K,3)`,
    `control_radius (S,K)`: the tube is the union of spheres of radius |r(t)| around x(t),
    so along axis k it spans [min_t min(x_k -/+ r), max_t max(x_k +/- r)]. Padded by a
    relative 1e-6 (float32 rounding of the pieces and of the slab test)."""
    x = np.swapaxes(np.asarray(control, np.float64), -1, -2)  # (S, 3, K)
    r = np.asarray(control_radius, np.float64)[:, None, :]
    lo1, hi1 = _bezier_extrema(x - r)
    lo2, hi2 = _bezier_extrema(x + r)
    lo, hi = np.minimum(lo1, lo2), np.maximum(hi1, hi2)
    pad = 1e-6 * (np.abs(lo) + np.abs(hi) + (hi - lo)) + 1e-30
    return lo - pad, hi + pad


def _halves(c):
    """The two halves (de Casteljau at t = 1/2) of Bezier pieces `c (S, K, D)`."""
    left, right, cur = [c[:, 0]], [c[:, -1]], c
    while cur.shape[1] > 1:
        cur = 0.5 * (cur[:, 1:] + cur[:, :-1])
        left.append(cur[:, 0])
        right.append(cur[:, -1])
    return np.stack(left, 1), np.stack(right[::-1], 1)


def piece_capsules(control, control_radius, count: int = CAPSULES_PER_PIECE):
    """Chord capsules of pieces: `(start (S,C,3), chord (S,C,3), reach (S,C))`, float64,
    `C = count` (a power of two). Each piece is halved `log2 C` times (de Casteljau); part
    `j`'s tube lies within `reach[:, j]` of the segment from `start` to `start + chord`:
    a point of the tube is x(t) + v with |v| <= r(t), x(t) and r(t) convex combinations of
    the part's control points and radii, and the distance to a segment is convex, so it is
    at most max_i (dist(p_i, segment) + |r_i|)."""
    if count < 1 or count & (count - 1):
        raise ValueError(f"capsules per piece must be a power of two, got {count}")
    c = np.concatenate([np.asarray(control, np.float64), np.abs(np.asarray(control_radius, np.float64))[..., None]], -1)
    parts = [c]
    while len(parts) < count:
        parts = [h for part in parts for h in _halves(part)]
    c = np.stack(parts, 1)  # (S, C, K, 4)
    a, e = c[:, :, 0, :3], c[:, :, -1, :3] - c[:, :, 0, :3]
    ee = np.maximum(np.sum(e * e, -1), 1e-300)[..., None]
    u = np.clip(np.sum((c[..., :3] - a[:, :, None]) * e[:, :, None], -1) / ee, 0.0, 1.0)
    dist = np.linalg.norm(c[..., :3] - (a[:, :, None] + u[..., None] * e[:, :, None]), axis=-1)
    return a, e, np.max(dist + c[..., 3], -1)


def morton_codes(points, bits: int = 21) -> np.ndarray:
    """Morton (Z-order) codes, uint64, of `points (S,3)` in their bounding box, `bits` per axis."""
    p = np.asarray(points, np.float64)
    if len(p) == 0:
        return np.zeros(0, np.uint64)
    if not 1 <= bits <= 21:
        raise ValueError(f"Morton codes take 1 to 21 bits per axis, got {bits}")
    code = np.zeros(len(p), np.uint64)
    for a in range(3):  # axis by axis: numpy reduces over a leading axis of (S, 3) slowly
        c = p[:, a]
        lo, hi = c.min(), c.max()
        code |= _spread3(((c - lo) / max(hi - lo, 1e-30) * ((1 << bits) - 1)).astype(np.uint64)) << np.uint64(a)
    return code


def _spread3(x):
    """Bit b of `x` (uint64, < 2^21) moved to bit 3 b: shifts and masks, five steps."""
    for shift, mask in ((32, 0x1F00000000FFFF), (16, 0x1F0000FF0000FF), (8, 0x100F00F00F00F00F), (4, 0x10C30C30C30C30C3), (2, 0x1249249249249249)):
        x = (x | (x << np.uint64(shift))) & np.uint64(mask)
    return x


def _range_reduce(values, start, count, fn):
    """`fn.reduceat` of `values` over the ranges [start, start + count) (count >= 1)."""
    idx = np.empty(2 * len(start), np.int64)
    idx[0::2], idx[1::2] = start, start + count
    padded = np.concatenate([values, values[:1]])  # an end index may equal len(values)
    return fn.reduceat(padded, idx, axis=0)[0::2]


def _area(lo, hi):
    e = np.maximum(hi - lo, 0.0)
    return e[..., 0] * e[..., 1] + e[..., 1] * e[..., 2] + e[..., 2] * e[..., 0]


def _positions(start, count):
    """Node index and position in the piece order of every piece of the nodes
    [start, start + count), node by node."""
    seg = np.repeat(np.arange(len(start)), count)
    offset = np.concatenate([[0], np.cumsum(count)[:-1]])
    return seg, np.repeat(start - offset, count) + np.arange(int(count.sum()))


def _sah_split(plo, phi, seg, count, bins, samples=BVH_SAH_SAMPLES):
    """Binned SAH for nodes of `count` pieces with boxes `plo`, `phi` (node by node, `seg`
    the node of each): per piece whether it goes right, and per node whether a binned split
    separates its centroids at all."""
    k = len(count)
    c = 0.5 * (plo + phi)
    offset = np.concatenate([[0], np.cumsum(count)[:-1]])
    cmin = np.minimum.reduceat(c, offset, axis=0)
    cmax = np.maximum.reduceat(c, offset, axis=0)
    ext = cmax - cmin
    scale = np.where(ext > 0, bins * (1 - 1e-9) / np.where(ext > 0, ext, 1.0), 0.0)
    b = np.clip(((c - cmin[seg]) * scale[seg]).astype(np.int64), 0, bins - 1)  # (P, 3)
    best_cost = np.full(k, np.inf)
    best_axis = np.zeros(k, np.int64)
    best_bin = np.zeros(k, np.int64)
    # Bin statistics from at most `samples` pieces per node (every stride-th in the node's
    # order, which starts as Morton order: spatially even); the split is then applied to all.
    stride = np.maximum(count // samples, 1)
    pick = np.flatnonzero((np.arange(len(seg)) - offset[seg]) % stride[seg] == 0)
    sseg, sb, slo, shi = seg[pick], b[pick], plo[pick], phi[pick]
    for axis in range(3):
        key = sseg * bins + sb[:, axis]
        cnt = np.bincount(key, minlength=k * bins).reshape(k, bins)
        blo = np.full((k * bins, 3), np.inf)
        bhi = np.full((k * bins, 3), -np.inf)
        for j in range(3):
            np.minimum.at(blo[:, j], key, slo[:, j])
            np.maximum.at(bhi[:, j], key, shi[:, j])
        blo, bhi = blo.reshape(k, bins, 3), bhi.reshape(k, bins, 3)
        # Left: bins 0..i, right: bins i+1..bins-1, for i = 0..bins-2.
        llo, lhi = np.minimum.accumulate(blo, 1)[:, :-1], np.maximum.accumulate(bhi, 1)[:, :-1]
        rlo, rhi = np.minimum.accumulate(blo[:, ::-1], 1)[:, ::-1][:, 1:], np.maximum.accumulate(bhi[:, ::-1], 1)[:, ::-1][:, 1:]
        nl = np.cumsum(cnt, 1)[:, :-1]
        nr = cnt.sum(1)[:, None] - nl
        cost = np.where((nl > 0) & (nr > 0), nl * _area(llo, lhi) + nr * _area(rlo, rhi), np.inf)
        i = np.argmin(cost, 1)
        cst = cost[np.arange(k), i]
        better = cst < best_cost
        best_cost = np.where(better, cst, best_cost)
        best_axis = np.where(better, axis, best_axis)
        best_bin = np.where(better, i, best_bin)
    right = b[np.arange(len(seg)), best_axis[seg]] > best_bin[seg]
    return right, np.isfinite(best_cost)


def _morton_split(code, start, count):
    """Left counts splitting each node (codes sorted within it) at the highest bit where its
    codes differ (0 where all are equal): a vectorised lower bound of the prefix."""
    first, last = code[start], code[start + count - 1]
    diff = first ^ last
    nz = diff > 0
    h = np.zeros(len(start), np.uint64)
    for bit in range(63, -1, -1):  # highest set bit of diff
        h = np.where((h == 0) & ((diff >> np.uint64(bit)) & np.uint64(1) == 1), np.uint64(bit), h)
    prefix = (last >> h) << h
    lo, hi = start.copy(), start + count
    for _ in range(int(count.max()).bit_length() + 1):
        mid = (lo + hi) // 2
        go = (lo < hi) & (code[np.minimum(mid, len(code) - 1)] < prefix)
        stay = (lo < hi) & ~go
        lo, hi = np.where(go, mid + 1, lo), np.where(stay, mid, hi)
    return np.where(nz, lo - start, 0)


def _binary_tree(lo, hi, builder, bins, sah_min=BVH_SAH_MIN):
    """Binary tree with one piece per leaf: per node `box_lo`, `box_hi`, `left`, `right`
    (-1 for a leaf) and `piece` (the leaf's piece, -1 for an inner node). Nodes of more
    than `sah_min` pieces are split by SAH (builder "sah"), the rest by Morton bits."""
    n = len(lo)
    code = morton_codes(0.5 * (lo + hi))
    order = np.argsort(code, kind="stable")
    # Piece order and the pieces' data in it; every node is a range of it.
    perm, plo, phi, code = order, lo[order], hi[order], code[order]
    blo, bhi, left, right, piece = [], [], [], [], []
    start, count = np.zeros(1, np.int64), np.full(1, n, np.int64)
    in_order = np.ones(1, bool)  # codes sorted within the node (false after an SAH split)
    base = 0
    while len(start):
        k = len(start)
        blo.append(_range_reduce(plo, start, count, np.minimum))
        bhi.append(_range_reduce(phi, start, count, np.maximum))
        inner = count > 1
        sah = inner & (count > sah_min) & (builder == "sah")
        nl = np.zeros(k, np.int64)
        if sah.any():
            seg, pos = _positions(start[sah], count[sah])
            go_right, ok = _sah_split(plo[pos], phi[pos], seg, count[sah], bins)
            local = np.argsort(seg * 2 + go_right, kind="stable")
            for arr in (perm, plo, phi, code):
                arr[pos] = arr[pos][local]
            nl[sah] = np.where(ok, count[sah] - np.bincount(seg, weights=go_right, minlength=int(sah.sum())).astype(np.int64), 0)
        mort = inner & ~sah
        resort = mort & ~in_order
        if resort.any():  # entering Morton splits below an SAH split: sort by code
            seg, pos = _positions(start[resort], count[resort])
            local = np.lexsort((code[pos], seg))
            for arr in (perm, plo, phi, code):
                arr[pos] = arr[pos][local]
        if mort.any():
            nl[mort] = _morton_split(code, start[mort], count[mort])
        nl = np.where(inner & ((nl <= 0) | (nl >= count)), count // 2, nl)  # no separating split
        m = int(inner.sum())
        ids = base + k + 2 * np.arange(m)
        lft = np.full(k, -1, np.int64)
        rgt = np.full(k, -1, np.int64)
        lft[inner], rgt[inner] = ids, ids + 1
        left.append(lft)
        right.append(rgt)
        piece.append(np.where(inner, -1, perm[start]))
        base += k
        ns = np.empty(2 * m, np.int64)
        nc = np.empty(2 * m, np.int64)
        ns[0::2], nc[0::2] = start[inner], nl[inner]
        ns[1::2], nc[1::2] = start[inner] + nl[inner], count[inner] - nl[inner]
        in_order = np.repeat(~sah[inner], 2)
        start, count = ns, nc
    return np.concatenate(blo), np.concatenate(bhi), np.concatenate(left), np.concatenate(right), np.concatenate(piece)


def _collapse(blo, bhi, left, right, piece, width):
    """Wide nodes from the binary tree: (lower, upper, child, depth)."""
    area = _area(blo, bhi)
    lowers, uppers, childs = [], [], []
    level = np.zeros(1, np.int64)  # binary nodes that become the wide nodes of this level
    base, depth = 0, 0
    while len(level):
        k = len(level)
        slots = np.full((k, width), -1, np.int64)
        if left[level[0]] < 0:  # a single-piece tree: the root is a leaf
            slots[:, 0] = level
        else:
            slots[:, 0], slots[:, 1] = left[level], right[level]
        for j in range(2, width):
            inner = (slots >= 0) & (left[np.maximum(slots, 0)] >= 0)
            a = np.where(inner, area[np.maximum(slots, 0)], -1.0)
            pick = np.argmax(a, 1)
            go = inner.any(1)
            rows = np.flatnonzero(go)
            opened = slots[rows, pick[rows]]
            slots[rows, pick[rows]] = left[opened]
            slots[rows, j] = right[opened]
        used = slots >= 0
        s = np.maximum(slots, 0)
        is_inner = used & (left[s] >= 0)
        nxt = slots[is_inner]
        child = np.full((k, width), BVH_EMPTY, np.int64)
        child[is_inner] = base + k + np.arange(len(nxt))
        leaf = used & ~is_inner
        child[leaf] = -1 - piece[s[leaf]]
        lowers.append(np.where(used[..., None], blo[s], np.inf))
        uppers.append(np.where(used[..., None], bhi[s], -np.inf))
        childs.append(child)
        base += k
        depth += 1
        level = nxt
    return np.concatenate(lowers), np.concatenate(uppers), np.concatenate(childs), depth


def build_bvh(lower, upper, *, builder: str = "sah", width: int = BVH_WIDTH, bins: int = BVH_BINS, dtype=np.float32) -> BVH:
    """A `width`-wide BVH over boxes `lower`, `upper` `(S, 3)` (e.g. `piece_bounds`), one
    piece per child slot. `builder`: "sah" (binned surface-area heuristic) or "morton"
    (LBVH: splits at the highest differing Morton bit). Node boxes in `dtype`, rounded
    outwards so they still hold their pieces."""
    if builder not in BUILDERS:
        raise ValueError(f"builder must be one of {BUILDERS}, got {builder!r}")
    if width < 2:
        raise ValueError(f"width must be >= 2, got {width}")
    lo = np.asarray(lower, np.float64)
    hi = np.asarray(upper, np.float64)
    if lo.ndim != 2 or lo.shape[1] != 3 or hi.shape != lo.shape:
        raise ValueError(f"lower and upper must both have shape (S, 3), got {lo.shape} and {hi.shape}")
    if len(lo) == 0:
        raise ValueError("a BVH needs at least one piece")
    if not (np.isfinite(lo).all() and np.isfinite(hi).all()):
        raise ValueError("piece boxes must be finite")
    wlo, whi, child, depth = _collapse(*_binary_tree(lo, hi, builder, bins), width)
    dtype = np.dtype(dtype).type
    fin = np.finfo(dtype)
    used = np.isfinite(wlo)
    # Round outwards: a float64 bound cast to a nearer float must not cut into its box.
    wlo = np.where(used, np.nextafter(np.where(used, wlo, 0).astype(dtype), dtype(-np.inf)), fin.max).astype(dtype)
    whi = np.where(used, np.nextafter(np.where(used, whi, 0).astype(dtype), dtype(np.inf)), -fin.max).astype(dtype)  # empty: lower > upper
    return BVH(lower=wlo, upper=whi, child=child.astype(np.int32), depth=depth, builder=builder)
