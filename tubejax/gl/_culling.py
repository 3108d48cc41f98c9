"""Host-side culling for the billboard renderer: what a frame needs to draw, per chunk.

Pieces are stored along a Morton (Z-order) curve of their centres, so a run of `chunk`
consecutive pieces is a compact cluster with a small axis-aligned box. Per frame, with
numpy over the chunks (thousands, not the pieces):

1. `frustum_visible`: a chunk wholly outside one of the six clip planes is dropped;
2. `box_distance`: the eye's distance to each chunk's box, to draw front to back;
3. `DepthPyramid` + `occluded`: between draw rounds the depth buffer (ray distance / far,
   the renderer's linear depth) is read back and reduced to a max-pyramid; a chunk whose
   box lies wholly beyond the farthest depth over its screen rectangle cannot add a
   visible pixel and is dropped (conservative: every hit on it is at least as far as the
   box's distance from the eye).
"""

from __future__ import annotations

import numpy as np
from jaxtyping import Bool, Float, Int

#: Corner signs of a box, (8, 3) in {0, 1}: bit 0 x, bit 1 y, bit 2 z.
_CORNERS = np.array([[(c >> a) & 1 for a in range(3)] for c in range(8)], np.float64)


def morton_order(points: Float[np.ndarray, "n 3"], bits: int = 10) -> Int[np.ndarray, " n"]:
    """Permutation that sorts `points` along a 3-D Morton curve (`bits` per axis)."""
    p = np.asarray(points, np.float64)
    if p.shape[0] == 0:
        return np.zeros(0, np.int64)
    lo, hi = p.min(0), p.max(0)
    q = ((p - lo) / np.maximum(hi - lo, 1e-30) * ((1 << bits) - 1)).astype(np.uint64)
    code = np.zeros(p.shape[0], np.uint64)
    for b in range(bits):
        for a in range(3):
            code |= ((q[:, a] >> np.uint64(b)) & np.uint64(1)) << np.uint64(3 * b + a)
    return np.argsort(code, kind="stable")


def box_corners(axes: Float[np.ndarray, "n 3 3"], lower: Float[np.ndarray, "n 3"], upper: Float[np.ndarray, "n 3"]) -> Float[np.ndarray, "n 8 3"]:
    """World corners of oriented boxes (rows of `axes` are the box directions)."""
    local = lower[:, None] + _CORNERS[None] * (upper - lower)[:, None]
    return np.einsum("nck,nkj->ncj", local, axes)


def chunk_bounds(lo: Float[np.ndarray, "n 3"], hi: Float[np.ndarray, "n 3"], chunk: int):
    """Axis-aligned bounds `(lo, hi)` of each run of `chunk` consecutive items, `(C, 3)` each."""
    starts = np.arange(0, lo.shape[0], chunk)
    return np.minimum.reduceat(lo, starts, axis=0), np.maximum.reduceat(hi, starts, axis=0)


def _aabb_corners(lo, hi):
    return lo[:, None] + _CORNERS[None] * (hi - lo)[:, None]


def frustum_visible(lo: Float[np.ndarray, "c 3"], hi: Float[np.ndarray, "c 3"], view_projection: Float[np.ndarray, "4 4"]) -> Bool[np.ndarray, " c"]:
    """False where a box lies wholly outside one clip plane (-w <= x, y, z <= w)."""
    c = _aabb_corners(lo, hi)
    clip = np.einsum("ij,ncj->nci", view_projection[:, :3], c) + view_projection[:, 3]
    x, w = clip[..., :3], clip[..., 3:]
    outside = np.any(np.all(x > w, axis=1), axis=1) | np.any(np.all(x < -w, axis=1), axis=1)
    return ~outside


def box_distance(eye, lo: Float[np.ndarray, "c 3"], hi: Float[np.ndarray, "c 3"]) -> Float[np.ndarray, " c"]:
    """Euclidean distance from `eye` to each box (0 inside)."""
    e = np.asarray(eye, np.float64)
    return np.linalg.norm(e - np.clip(e, lo, hi), axis=1)


def screen_rects(lo, hi, view_projection, width: int, height: int):
    """Pixel rectangles `(x0, y0, x1, y1)` (int, inclusive, rows from the bottom) of boxes'
    projections, clamped to the image, and `ok`: False where a corner is not in front of
    the near plane (no bounded rectangle: such a box counts as visible)."""
    c = _aabb_corners(lo, hi)
    clip = np.einsum("ij,ncj->nci", view_projection[:, :3], c) + view_projection[:, 3]
    w = clip[..., 3]
    ok = np.all(clip[..., 2] > -w, axis=1)
    ndc = clip[..., :2] / np.where(ok[:, None], w, 1.0)[..., None]
    px = (ndc * 0.5 + 0.5) * np.array([width, height])
    x0 = np.clip(np.floor(px[..., 0].min(1)), 0, width - 1).astype(np.int64)
    x1 = np.clip(np.floor(px[..., 0].max(1)), 0, width - 1).astype(np.int64)
    y0 = np.clip(np.floor(px[..., 1].min(1)), 0, height - 1).astype(np.int64)
    y1 = np.clip(np.floor(px[..., 1].max(1)), 0, height - 1).astype(np.int64)
    return x0, y0, x1, y1, ok


class DepthPyramid:
    """Max-pyramid of a depth image `(H, W)`: level k holds the maximum over 2^k x 2^k pixels."""

    def __init__(self, depth: Float[np.ndarray, "h w"]):
        levels = [np.asarray(depth, np.float32)]
        while max(levels[-1].shape) > 1:
            a = levels[-1]
            h, w = a.shape
            a = np.pad(a, ((0, h % 2), (0, w % 2)), mode="edge")
            levels.append(a.reshape(a.shape[0] // 2, 2, a.shape[1] // 2, 2).max(axis=(1, 3)))
        self.levels = levels

    def max_over(self, x0, y0, x1, y1) -> Float[np.ndarray, " c"]:
        """Maximum depth over each inclusive pixel rectangle (an upper bound: read at the
        level where the rectangle spans at most 2 x 2 cells, all four of them)."""
        span = np.maximum(x1 - x0, y1 - y0) + 1
        level = np.clip(np.ceil(np.log2(np.maximum(span, 1))).astype(np.int64), 0, len(self.levels) - 1)
        out = np.empty(x0.shape, np.float32)
        for k in np.unique(level):
            sel = level == k
            a = self.levels[k]
            cx0, cx1 = x0[sel] >> k, np.minimum(x1[sel] >> k, a.shape[1] - 1)
            cy0, cy1 = y0[sel] >> k, np.minimum(y1[sel] >> k, a.shape[0] - 1)
            out[sel] = np.maximum.reduce([a[cy0, cx0], a[cy0, cx1], a[cy1, cx0], a[cy1, cx1]])
        return out


def occluded(pyramid: DepthPyramid, lo, hi, eye, view_projection, far: float, width: int, height: int) -> Bool[np.ndarray, " c"]:
    """True where a box lies wholly behind the depths `pyramid` holds over its rectangle."""
    x0, y0, x1, y1, ok = screen_rects(lo, hi, view_projection, width, height)
    near = box_distance(eye, lo, hi) / far
    return ok & (near > pyramid.max_over(x0, y0, x1, y1))
