"""The error of a fitted tube against its input points, measured apart from the fitter.

Definitions (used by the fitter's acceptance test, the reports and the baselines alike):

- **distance** `d_k`: distance of input point `p_k` to the tube's centre curve,
  `min over all segments s and t in [0,1] of |p_k - C_s(t)|`. Measured by dense sampling
  (`samples` per segment, ends included) and a golden-section search in the two sample
  intervals beside the nearest sample (across a node where the sample is one; segments
  of a tube are taken in chain order). The value returned is the distance to an actual
  curve point, so it is never below the true distance (an upper bound, exact to the
  search's precision).
- **radius error** `e_k = |r_k - R_s(t)|` at that nearest curve point (the projected
  parameter).

A point is within tolerance `tau_k` when `d_k <= tau_k` and `e_k <= tau_k`. The measure
works on segments (two Hermite ends each), so it serves chains with shared nodes and
baselines with per-segment tangents (B-splines) alike.

Vectorised numpy in float64 over all points of many tubes at once (tubes grouped by their
segment count, in blocks of bounded memory): no compilation, whatever the mix of sizes.
"""

from __future__ import annotations

import math

import numpy as np

INV_PHI = (math.sqrt(5.0) - 1.0) / 2.0
#: Elements (points x curve samples) one block of the nearest-sample search may hold.
BLOCK = 1 << 22
KEYS = ("position", "tangent", "radius", "radius_tangent")


def chain_segments(position, tangent, radius, radius_tangent) -> dict:
    """Numpy segment arrays of one chain (shared nodes): each of `position (S,2,3)`,
    `tangent (S,2,3)`, `radius (S,2)`, `radius_tangent (S,2)` holds both ends of a segment."""
    i = np.arange(len(position) - 1)
    pair = lambda a: np.stack([a[i], a[i + 1]], axis=1)  # noqa: E731
    return dict(position=pair(position), tangent=pair(tangent), radius=pair(radius), radius_tangent=pair(radius_tangent))


def _power(v0, d0, v1, d1):
    """Power-basis coefficients (c0, c1, c2, c3) of Hermite segments."""
    return np.stack([v0, d0, 3 * (v1 - v0) - 2 * d0 - d1, 2 * (v0 - v1) + d0 + d1], axis=1)


def _horner(c, t):
    """c (n, 4, D) at t (n,) -> (n, D)."""
    tt = t[:, None]
    return c[:, 0] + tt * (c[:, 1] + tt * (c[:, 2] + tt * c[:, 3]))


def measure_many(problems: list[dict], samples: int = 32, golden_steps: int = 30) -> list[dict]:
    """Measure many tubes. Each problem: `segments` (dict of arrays in the `chain_segments`
    layout, S rows, segments in chain order), `points (K,3)`, `radii (K,)`. Returns per
    problem a dict with `distance`, `radius_error`, `segment`, `t` (each `(K,)`)."""
    n_seg = np.array([len(p["segments"]["position"]) for p in problems])
    n_pts = np.array([len(p["points"]) for p in problems])
    seg = {k: np.concatenate([np.asarray(p["segments"][k], np.float64) for p in problems]) for k in KEYS}
    cpos = _power(seg["position"][:, 0], seg["tangent"][:, 0], seg["position"][:, 1], seg["tangent"][:, 1])  # (S, 4, 3)
    crad = _power(seg["radius"][:, 0], seg["radius_tangent"][:, 0], seg["radius"][:, 1], seg["radius_tangent"][:, 1])  # (S, 4)
    seg_start = np.r_[0, np.cumsum(n_seg)[:-1]]
    pts = np.concatenate([np.asarray(p["points"], np.float64) for p in problems])
    rad = np.concatenate([np.asarray(p["radii"], np.float64) for p in problems])
    tube = np.repeat(np.arange(len(problems)), n_pts)
    ts = np.linspace(0.0, 1.0, samples + 1)
    tpow = np.stack([np.ones_like(ts), ts, ts * ts, ts**3], axis=1)  # (m, 4)
    grid = np.einsum("mj,sjd->smd", tpow, cpos)  # (S, m, 3)
    m = samples + 1
    u0 = np.zeros(len(pts))
    best = np.full(len(pts), np.inf)
    # Nearest sample over all segments of the point's tube: tubes grouped by (segment,
    # point) counts rounded up to powers of two, squared distances by batched products.
    pt_start = np.r_[0, np.cumsum(n_pts)[:-1]]
    width = 1 << np.ceil(np.log2(np.maximum(n_seg, 1))).astype(int)
    height = 1 << np.ceil(np.log2(np.maximum(n_pts, 1))).astype(int)
    for w, k in sorted(set(zip(width.tolist(), height.tolist()))):
        group = np.flatnonzero((width == w) & (height == k))
        block = max(1, BLOCK // (w * m * k))
        for lo in range(0, len(group), block):
            tubes = group[lo : lo + block]
            sidx = seg_start[tubes][:, None] + np.minimum(np.arange(w)[None, :], n_seg[tubes][:, None] - 1)
            table = grid[sidx].reshape(len(tubes), w * m, 3)
            pidx = pt_start[tubes][:, None] + np.minimum(np.arange(k)[None, :], n_pts[tubes][:, None] - 1)
            p = pts[pidx]  # (B, k, 3), padded by repeating the last point
            d2 = (table * table).sum(-1)[:, None, :] - 2.0 * (p @ np.swapaxes(table, 1, 2))
            d2 = np.where(np.repeat(np.arange(w) < n_seg[tubes][:, None], m, axis=1)[:, None, :], d2, np.inf)
            j = np.argmin(d2, axis=2)  # (B, k)
            real = np.arange(k)[None, :] < n_pts[tubes][:, None]
            rows = pidx[real]
            jj = j[real]
            near = table[np.nonzero(real)[0], jj]
            best[rows] = np.sqrt(((near - pts[rows]) ** 2).sum(-1))
            u0[rows] = jj // m + ts[jj % m]
    # Golden section over the sample intervals on both sides of the nearest sample.
    top = n_seg[tube].astype(np.float64)
    h = 1.0 / samples

    def at(u):
        s = np.clip(np.floor(u), 0, top - 1).astype(np.int64)
        return s, u - s

    def f(u):
        s, t = at(u)
        return ((_horner(cpos[seg_start[tube] + s], t) - pts) ** 2).sum(-1)

    a, b = np.maximum(u0 - h, 0.0), np.minimum(u0 + h, top)
    c, d = b - INV_PHI * (b - a), a + INV_PHI * (b - a)
    fc, fd = f(c), f(d)
    for _ in range(golden_steps):  # one new evaluation per step: the kept interior point is reused
        left = fc < fd
        a, b = np.where(left, a, c), np.where(left, d, b)
        c_new, d_new = b - INV_PHI * (b - a), a + INV_PHI * (b - a)
        u_new = np.where(left, c_new, d_new)
        f_new = f(u_new)
        c, d = np.where(left, c_new, d), np.where(left, c, d_new)
        fc, fd = np.where(left, f_new, fd), np.where(left, fc, f_new)
    ug = 0.5 * (a + b)
    dg = np.sqrt(f(ug))
    better = dg < best
    u = np.where(better, ug, u0)
    dist = np.where(better, dg, best)
    s, t = at(u)
    rerr = np.abs(rad - _horner(crad[seg_start[tube] + s][:, :, None], t)[:, 0])
    cut = np.cumsum(n_pts)[:-1]
    return [dict(distance=d_, radius_error=e_, segment=s_, t=t_) for d_, e_, s_, t_ in zip(np.split(dist, cut), np.split(rerr, cut), np.split(s, cut), np.split(t, cut))]
