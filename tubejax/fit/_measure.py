"""The error of a fitted tube against its input points, measured apart from the fitter.

Definitions (used by the fitter's acceptance test, the reports and the baselines alike):

- **distance** `d_k`: distance of input point `p_k` to the tube's centre curve,
  `min over all segments s and t in [0,1] of |p_k - C_s(t)|`. Measured by dense sampling
  (`samples` per segment, ends included) and Newton steps on the squared distance in the
  two sample intervals beside the nearest sample (each within one segment; across a node
  where the sample is one), each step clamped to its interval and the best point seen
  kept. The value returned is the distance to an actual curve point, so it is never below
  the true distance (an upper bound, exact to the Newton steps' precision).
- **radius error** `e_k = |r_k - R_s(t)|` at that nearest curve point (the projected
  parameter).

A point is within tolerance `tau_k` when `d_k <= tau_k` and `e_k <= tau_k`. The measure
works on segments (two Hermite ends each), so it serves chains with shared nodes and
baselines with per-segment tangents (B-splines) alike.

Vectorised numpy in float64 over all points of many tubes at once (`measure_flat`; tubes
grouped by their segment and point counts rounded up to powers of two, in blocks of
bounded memory): no compilation, whatever the mix of sizes.
"""

from __future__ import annotations

import numpy as np

#: Elements (points x curve samples) one block of the nearest-sample search may hold.
BLOCK = 1 << 22
#: Newton steps per sample interval (from within 1/32 of a segment: quadratic convergence).
NEWTON_STEPS = 4
KEYS = ("position", "tangent", "radius", "radius_tangent")


def power(v0, d0, v1, d1) -> np.ndarray:
    """Power-basis coefficients `(S, 4, ...)` (c0, c1, c2, c3) of Hermite segments."""
    return np.stack([v0, d0, 3 * (v1 - v0) - 2 * d0 - d1, 2 * (v0 - v1) + d0 + d1], axis=1)


def _nearest_sample(grid, seg_start, n_seg, pts, n_pts, samples):
    """Per point: the nearest of the `samples + 1` samples per segment over all segments of
    its tube (`grid (S, samples + 1, 3)`): (distance, global parameter segment + t)."""
    m = samples + 1
    sq = np.r_[(grid * grid).sum(-1).reshape(-1), np.inf]  # a padded sample is infinitely far
    flat = np.r_[grid.reshape(-1, 3), np.zeros((1, 3))]
    pad = len(flat) - 1
    pt_start = np.r_[0, np.cumsum(n_pts)[:-1]]
    best = np.full(len(pts), np.inf)
    u0 = np.zeros(len(pts))
    width = 1 << np.ceil(np.log2(np.maximum(n_seg, 1))).astype(int)
    height = 1 << np.ceil(np.log2(np.maximum(n_pts, 1))).astype(int)
    key = width * (1 << 40) + height
    order = np.argsort(key, kind="stable")
    bounds = np.flatnonzero(np.r_[True, key[order][1:] != key[order][:-1], True])
    for lo_g, hi_g in zip(bounds[:-1], bounds[1:]):
        group = order[lo_g:hi_g]
        w, k = int(width[group[0]]), int(height[group[0]])
        block = max(1, BLOCK // (w * m * k))
        for lo in range(0, len(group), block):
            tubes = group[lo : lo + block]
            j = np.arange(w * m)
            real_seg = (j // m)[None, :] < n_seg[tubes][:, None]
            sidx = np.where(real_seg, (seg_start[tubes] * m)[:, None] + j[None, :], pad)  # (B, w m)
            pidx = pt_start[tubes][:, None] + np.minimum(np.arange(k)[None, :], n_pts[tubes][:, None] - 1)
            p = pts[pidx]  # (B, k, 3), padded by repeating the last point
            d2 = sq[sidx][:, None, :] - 2.0 * (p @ np.swapaxes(flat[sidx], 1, 2))
            jj = np.argmin(d2, axis=2)  # (B, k)
            real = np.arange(k)[None, :] < n_pts[tubes][:, None]
            rows, jj = pidx[real], jj[real]
            near = flat[sidx[np.nonzero(real)[0], jj]]
            best[rows] = np.sqrt(((near - pts[rows]) ** 2).sum(-1))
            u0[rows] = jj // m + jj % m / samples
    return best, u0


class DistancePolynomial:
    """|p - C(t)|^2 = |d|^2 + e1 t + ... + e6 t^6 for per-point cubics `c (4, 3, P)` (power
    basis) and points `p (3, P)`, d = p - c0: nine dot products once, then the squared
    distance, its derivatives and |C'(t)|^2 by Horner's rule on `(P,)` arrays."""

    def __init__(self, c: np.ndarray, p: np.ndarray):
        def dot(a, b):
            return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]

        d = p - c[0]
        c1, c2, c3 = c[1], c[2], c[3]
        self.s11, self.s12, self.s13 = dot(c1, c1), dot(c1, c2), dot(c1, c3)
        self.s22, self.s23, self.s33 = dot(c2, c2), dot(c2, c3), dot(c3, c3)
        self.e = (-2 * dot(d, c1), self.s11 - 2 * dot(d, c2), 2 * (self.s12 - dot(d, c3)), self.s22 + 2 * self.s13, 2 * self.s23, self.s33)

    def value(self, t):
        """|p - C(t)|^2 - |d|^2."""
        e1, e2, e3, e4, e5, e6 = self.e
        return t * (e1 + t * (e2 + t * (e3 + t * (e4 + t * (e5 + t * e6)))))

    def newton_step(self, t):
        """f'(t) / f''(t), with f'' replaced by 2 |C'(t)|^2 (Gauss-Newton) where it is not
        clearly positive; 0 where both vanish."""
        e1, e2, e3, e4, e5, e6 = self.e
        g = e1 + t * (2 * e2 + t * (3 * e3 + t * (4 * e4 + t * (5 * e5 + t * (6 * e6)))))
        h = 2 * e2 + t * (6 * e3 + t * (12 * e4 + t * (20 * e5 + t * (30 * e6))))
        gn = 2 * (self.s11 + t * (4 * self.s12 + t * (4 * self.s22 + 6 * self.s13 + t * (12 * self.s23 + t * (9 * self.s33)))))
        h = np.where(h > 1e-3 * gn, h, gn)
        return np.where(h > 0, g / np.where(h > 0, h, 1.0), 0.0)


def _newton(c: np.ndarray, p: np.ndarray, lo: np.ndarray, hi: np.ndarray, steps: int) -> np.ndarray:
    """Parameter in [lo, hi] of the least |p - C(t)|^2 seen by Newton from the interval's
    middle (each step clamped to the interval; the ends are candidates too), for per-point
    cubics `c (4, 3, P)` (power basis) and points `p (3, P)`."""
    poly = DistancePolynomial(c, p)
    best_t, best_f = lo, poly.value(lo)
    f_hi = poly.value(hi)
    best_t, best_f = np.where(f_hi < best_f, hi, best_t), np.minimum(f_hi, best_f)
    t = 0.5 * (lo + hi)
    for _ in range(steps + 1):
        f = poly.value(t)
        better = f < best_f
        best_t, best_f = np.where(better, t, best_t), np.where(better, f, best_f)
        t = np.clip(t - poly.newton_step(t), lo, hi)
    return best_t


def _refine(cpos, first_seg, s, t0, pts, h, steps):
    """`_newton` over [t0 - h, t0 + h] (clamped to the segment) in segment `first_seg + s` of
    each point: (distance, t)."""
    c = cpos[first_seg + s].transpose(1, 2, 0)  # (4, 3, P)
    p = pts.T
    t = _newton(c, p, np.clip(t0 - h, 0.0, 1.0), np.clip(t0 + h, 0.0, 1.0), steps)
    r = p - (c[0] + t * (c[1] + t * (c[2] + t * c[3])))  # the distance itself, evaluated directly
    return np.sqrt(r[0] * r[0] + r[1] * r[1] + r[2] * r[2]), t


def measure_flat(cpos, crad, seg_start, n_seg, pts, rad, n_pts, samples: int = 32, steps: int = NEWTON_STEPS) -> dict:
    """Measure many tubes given flat arrays: segment power coefficients `cpos (S, 4, 3)` and
    `crad (S, 4)` (tube k owns segments `seg_start[k] : seg_start[k] + n_seg[k]`, in chain
    order), points `pts (P, 3)` and radii `rad (P,)` (tube k owns `n_pts[k]` consecutive
    rows). Returns flat `(P,)` arrays `distance`, `radius_error`, `segment` (within the
    tube) and `t`."""
    tube = np.repeat(np.arange(len(n_pts)), n_pts)
    ts = np.linspace(0.0, 1.0, samples + 1)
    tpow = np.stack([np.ones_like(ts), ts, ts * ts, ts**3], axis=1)  # (m, 4)
    grid = np.einsum("mj,sjd->smd", tpow, cpos)  # (S, m, 3)
    best, u0 = _nearest_sample(grid, seg_start, n_seg, pts, n_pts, samples)
    # Newton over the sample intervals on both sides of the nearest sample, in its segment
    # (the samples include the segment ends) and, where the sample is an inner node, in the
    # segment before it as well.
    top = n_seg[tube]
    h = 1.0 / samples
    s = np.clip(np.floor(u0 + 1e-9).astype(np.int64), 0, top - 1)
    dist, t = _refine(cpos, seg_start[tube], s, u0 - s, pts, h, steps)
    node = np.flatnonzero((np.abs(u0 - np.round(u0)) < 1e-9) & (u0 > 0.5) & (u0 < top - 0.5))
    if len(node):
        s_left = s[node] - 1
        d_left, t_left = _refine(cpos, seg_start[tube[node]], s_left, u0[node] - s_left, pts[node], h, steps)
        better = d_left < dist[node]
        dist[node[better]], t[node[better]], s[node[better]] = d_left[better], t_left[better], s_left[better]
    # The nearest sample itself where the refinement found nothing nearer (rounding).
    keep = best < dist
    s0 = np.clip(np.floor(u0).astype(np.int64), 0, top - 1)
    s, t, dist = np.where(keep, s0, s), np.where(keep, u0 - s0, t), np.where(keep, best, dist)
    cr = crad[seg_start[tube] + s]
    rerr = np.abs(rad - (cr[:, 0] + t * (cr[:, 1] + t * (cr[:, 2] + t * cr[:, 3]))))
    return dict(distance=dist, radius_error=rerr, segment=s, t=t)


def chain_segments(position, tangent, radius, radius_tangent) -> dict:
    """Numpy segment arrays of one chain (shared nodes): each of `position (S,2,3)`,
    `tangent (S,2,3)`, `radius (S,2)`, `radius_tangent (S,2)` holds both ends of a segment."""
    i = np.arange(len(position) - 1)
    pair = lambda a: np.stack([a[i], a[i + 1]], axis=1)  # noqa: E731
    return dict(position=pair(position), tangent=pair(tangent), radius=pair(radius), radius_tangent=pair(radius_tangent))


def measure_many(problems: list[dict], samples: int = 32) -> list[dict]:
    """Measure many tubes. Each problem: `segments` (dict of arrays in the `chain_segments`
    layout, S rows, segments in chain order), `points (K,3)`, `radii (K,)`. Returns per
    problem a dict with `distance`, `radius_error`, `segment`, `t` (each `(K,)`)."""
    n_seg = np.array([len(p["segments"]["position"]) for p in problems])
    n_pts = np.array([len(p["points"]) for p in problems])
    seg = {k: np.concatenate([np.asarray(p["segments"][k], np.float64) for p in problems]) for k in KEYS}
    cpos = power(seg["position"][:, 0], seg["tangent"][:, 0], seg["position"][:, 1], seg["tangent"][:, 1])
    crad = power(seg["radius"][:, 0], seg["radius_tangent"][:, 0], seg["radius"][:, 1], seg["radius_tangent"][:, 1])
    pts = np.concatenate([np.asarray(p["points"], np.float64) for p in problems])
    rad = np.concatenate([np.asarray(p["radii"], np.float64) for p in problems])
    out = measure_flat(cpos, crad, np.r_[0, np.cumsum(n_seg)[:-1]], n_seg, pts, rad, n_pts, samples)
    cut = np.cumsum(n_pts)[:-1]
    split = {k: np.split(v, cut) for k, v in out.items()}
    return [dict(zip(split, vals)) for vals in zip(*split.values())]
