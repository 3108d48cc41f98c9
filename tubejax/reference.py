"""Float64 reference of the true cubic Hermite tube, by brute force with refinement.

Independent of the kernels (no shared code: plain numpy, its own Hermite basis, no ray
space, no root chain). The tube of a segment is the union of the balls B(p(t), r(t)),
t in [0, 1], with p and r the cubic Hermite interpolants.

- `intersect_pairs`: ray k against segment k. Sample t densely; for each ball the ray's
  entry/exit l = b -+ sqrt(b^2 - c); the hit is the smallest entry beyond `near` when the
  point at `near` is outside the tube, else the exit of the union's piece holding it. The
  best sample is refined by golden-section search on the continuous extension
  F(t) = b - sqrt(disc) (disc >= 0), b + sqrt(-disc) (disc < 0), whose minimum is the entry
  (it equals b on the silhouette, so grazing rays are found between samples too).
- `tube_distance`: min_t |P - p(t)| - r(t), the signed distance-type function of the tube
  (exact distance outside), for surface errors of any hit point.
- `trace`: nearest hit over all segments of a `Tubes`.

Accuracy: golden-section refinement to ~1e-15 in t around the best of `samples` samples;
it relies on the entry being the minimum of F within +-1 sample of the best sample, true
unless two separate minima lie within 1/samples of each other.
"""

from __future__ import annotations

import numpy as np

FAR = np.inf
_GOLD = (np.sqrt(5.0) - 1.0) / 2.0


def hermite(n_i, t_i, n_j, t_j, t):
    """Cubic Hermite interpolant at `t (P, S)` for per-pair ends `(P, ...)`: `(P, S, ...)`."""
    t2, t3 = t * t, t * t * t
    basis = (2 * t3 - 3 * t2 + 1, t3 - 2 * t2 + t, -2 * t3 + 3 * t2, t3 - t2)
    out = 0.0
    for b, v in zip(basis, (n_i, t_i, n_j, t_j)):
        v = np.asarray(v, np.float64)
        out = out + b.reshape(b.shape + (1,) * (v.ndim - 1)) * v[:, None]
    return out


class Segments:
    """Per-pair cubic Hermite segments (float64): positions/tangents `(P,3)`, radii `(P,)`."""

    def __init__(self, p0, m0, p1, m1, r0, dr0, r1, dr1):
        f = lambda a: np.asarray(a, np.float64)  # noqa: E731
        self.p0, self.m0, self.p1, self.m1 = f(p0), f(m0), f(p1), f(m1)
        self.r0, self.dr0, self.r1, self.dr1 = f(r0), f(dr0), f(r1), f(dr1)

    @classmethod
    def from_tubes(cls, tubes, index=None):
        """Segments `index` (default all) of a `Tubes`."""
        seg = np.asarray(tubes.segments)
        seg = seg if index is None else seg[np.asarray(index)]
        i, j = seg[:, 0], seg[:, 1]
        P, T = np.asarray(tubes.position, np.float64), np.asarray(tubes.tangent, np.float64)
        R, RT = np.asarray(tubes.radius, np.float64), np.asarray(tubes.radius_tangent, np.float64)
        return cls(P[i], T[i], P[j], T[j], R[i], RT[i], R[j], RT[j])

    def take(self, idx):
        return Segments(*(getattr(self, k)[idx] for k in ("p0", "m0", "p1", "m1", "r0", "dr0", "r1", "dr1")))

    def __len__(self):
        return self.p0.shape[0]

    def position(self, t):
        return hermite(self.p0, self.m0, self.p1, self.m1, t)

    def radius(self, t):
        return hermite(self.r0, self.dr0, self.r1, self.dr1, t)


def _ray_terms(seg: Segments, o, d, t):
    """b = d.(p - o), disc = b^2 - |p - o|^2 + r^2 at `t (P, S)`."""
    w = seg.position(t) - o[:, None, :]
    b = np.einsum("psk,pk->ps", w, d)
    r = seg.radius(t)
    return b, b * b - np.einsum("psk,psk->ps", w, w) + r * r


def _golden(fun, lo, hi, iters=80):
    """Vectorised golden-section minimisation of `fun(t (P,)) -> (P,)` on [lo, hi]: `(t, f(t))`."""
    a, b = np.array(lo, np.float64), np.array(hi, np.float64)
    for _ in range(iters):
        c = b - _GOLD * (b - a)
        e = a + _GOLD * (b - a)
        left = fun(c) < fun(e)
        a, b = np.where(left, a, c), np.where(left, e, b)
    t = 0.5 * (a + b)
    return t, fun(t)


def _around(ts, k):
    return ts[np.maximum(k - 1, 0)], ts[np.minimum(k + 1, ts.shape[0] - 1)]


def _refine(fun_s, ts, vals):
    """Refine the per-row minimum of sampled `vals (P,S)` at `ts (S,)` by golden section on
    [t_{k-1}, t_{k+1}], also trying the ends t = 0 and t = 1."""
    lo, hi = _around(ts, np.argmin(vals, axis=1))
    t, v = _golden(fun_s, lo, hi)
    for end in (0.0, 1.0):
        te = np.full_like(t, end)
        ve = fun_s(te)
        better = ve < v
        t, v = np.where(better, te, t), np.where(better, ve, v)
    return t, v


def intersect_pairs(origins, directions, seg: Segments, near=0.0, samples=1025, chunk=256):
    """Reference hit of ray k with segment k: dict of `hit, distance, t, normal, inside`.

    `distance` is along the unit direction (inf on a miss); `inside` marks rays whose point
    at `near` lies inside the tube (the hit is then the exit).
    """
    o = np.asarray(origins, np.float64)
    d = np.asarray(directions, np.float64)
    d = d / np.linalg.norm(d, axis=1, keepdims=True)
    n = o.shape[0]
    out = {"distance": np.full(n, np.inf), "t": np.zeros(n), "normal": np.zeros((n, 3)), "inside": np.zeros(n, bool)}
    ts = np.linspace(0.0, 1.0, samples)
    near = np.broadcast_to(np.asarray(near, np.float64), (n,))
    for s0 in range(0, n, chunk):
        sl = slice(s0, min(s0 + chunk, n))
        sg, oc, dc, nr = seg.take(sl), o[sl], d[sl], near[sl]
        m = oc.shape[0]
        b, disc = _ray_terms(sg, oc, dc, np.broadcast_to(ts, (m, samples)))
        sq = np.sqrt(np.abs(disc))
        F = np.where(disc >= 0, b - sq, b + sq)  # entry, continued across the silhouette

        def terms(t, sg=sg, oc=oc, dc=dc):
            bb, dd = _ray_terms(sg, oc, dc, t[:, None])
            return bb[:, 0], dd[:, 0]

        def entry_ext(t):
            bb, dd = terms(t)
            s = np.sqrt(np.abs(dd))
            return np.where(dd >= 0, bb - s, bb + s)

        inside = tube_distance(oc + nr[:, None] * dc, sg, samples=samples) < 0
        # Outside: the smallest entry beyond near among balls the ray meets.
        ahead = np.where((disc >= 0) & (F > nr[:, None]), F, np.inf)
        any_s = np.isfinite(ahead).any(axis=1)
        k = np.argmin(ahead, axis=1)
        # No sampled ball met: the ray may still graze one between samples (max of disc).
        kg = np.argmax(np.where(F > nr[:, None], disc, -np.inf), axis=1)
        k = np.where(any_s, k, kg)
        lo, hi = _around(ts, k)
        t1, v1 = _golden(lambda t: np.where((v := entry_ext(t)) > nr, v, np.inf), lo, hi)
        _, dd1 = terms(t1)
        r1 = sg.radius(t1[:, None])[:, 0]
        met = dd1 >= -1e-9 * r1 * r1
        # A refined point that slid off the silhouette falls back to the best met sample.
        v_s = np.take_along_axis(ahead, k[:, None], axis=1)[:, 0]
        t_ent = np.where(met, t1, ts[k])
        v_ent = np.where(met, v1, np.where(any_s, v_s, np.inf))
        for end in (0.0, 1.0):  # end balls
            te = np.full(m, end)
            bb, dd = terms(te)
            ve = np.where(dd >= 0, bb - np.sqrt(np.maximum(dd, 0.0)), np.inf)
            better = (ve > nr) & (ve < v_ent)
            t_ent, v_ent = np.where(better, te, t_ent), np.where(better, ve, v_ent)
        dist = np.where(inside, np.inf, v_ent)
        tpar = t_ent.copy()
        # Inside: the exit of the union's piece holding near, refined by maximising the exit.
        for row in np.flatnonzero(inside):
            ok = disc[row] >= 0
            ex, kk = _union_exit(F[row][ok], (b[row] + sq[row])[ok], nr[row])
            if kk is None:
                continue
            kk = np.flatnonzero(ok)[kk]
            lo, hi = _around(ts, np.array([kk]))
            rowseg = sg.take(np.array([row]))

            def neg_exit(t, rowseg=rowseg, row=row):
                bb, dd = _ray_terms(rowseg, oc[row : row + 1], dc[row : row + 1], t[:, None])
                return np.where(dd[:, 0] >= 0, -(bb[:, 0] + np.sqrt(np.maximum(dd[:, 0], 0.0))), np.inf)

            tr, vr = _golden(neg_exit, lo, hi)
            dist[row], tpar[row] = (-vr[0], tr[0]) if -vr[0] > ex else (ex, ts[kk])
        hit = np.isfinite(dist)
        pc = sg.position(tpar[:, None])[:, 0]
        nvec = oc + np.where(hit, dist, 0.0)[:, None] * dc - pc
        nlen = np.linalg.norm(nvec, axis=1, keepdims=True)
        out["distance"][sl] = dist
        out["t"][sl] = np.where(hit, tpar, 0.0)
        out["normal"][sl] = np.where(hit[:, None] & (nlen > 0), nvec / np.where(nlen > 0, nlen, 1.0), 0.0)
        out["inside"][sl] = inside
    out["hit"] = np.isfinite(out["distance"])
    return out


def _union_exit(lo, hi, near):
    """Right end of the piece of the union of intervals [lo_k, hi_k] that holds `near`, and the
    index of the interval giving it (None if no piece holds near)."""
    reach, arg = -np.inf, None
    for k in np.argsort(lo):
        if lo[k] > reach:  # a gap: the piece so far is closed
            if arg is not None and reach >= near:
                break
            reach, arg = hi[k], k
        elif hi[k] > reach:
            reach, arg = hi[k], k
    if arg is None or reach < near:
        return -np.inf, None
    return reach, arg


def tube_distance(points, seg: Segments, samples=1025):
    """min_t |P_k - p_k(t)| - r_k(t) for point k and segment k (negative inside), refined."""
    P = np.asarray(points, np.float64)
    ts = np.linspace(0.0, 1.0, samples)
    m = P.shape[0]

    def psi(t):
        t = np.asarray(t)
        tt = t[:, None] if t.ndim == 1 else t
        p = seg.position(tt)
        r = seg.radius(tt)
        v = np.linalg.norm(P[:, None, :] - p, axis=-1) - r
        return v[:, 0] if t.ndim == 1 else v

    vals = psi(np.broadcast_to(ts, (m, samples)))
    _, v = _refine(psi, ts, vals)
    return v


def trace(origins, directions, tubes, near=0.0, samples=513):
    """Nearest reference hit over all segments of `tubes`: dict of `hit, distance, segment, t, normal`."""
    o = np.asarray(origins, np.float64)
    d = np.asarray(directions, np.float64)
    n = o.shape[0]
    best = {"distance": np.full(n, np.inf), "segment": np.full(n, -1), "t": np.zeros(n), "normal": np.zeros((n, 3))}
    segs = Segments.from_tubes(tubes)
    for k in range(len(segs)):
        sg = segs.take(np.full(n, k))
        r = intersect_pairs(o, d, sg, near=near, samples=samples)
        better = r["distance"] < best["distance"]
        best["distance"] = np.where(better, r["distance"], best["distance"])
        best["segment"] = np.where(better, k, best["segment"])
        best["t"] = np.where(better, r["t"], best["t"])
        best["normal"] = np.where(better[:, None], r["normal"], best["normal"])
    best["hit"] = np.isfinite(best["distance"])
    return best
