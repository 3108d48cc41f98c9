"""Baselines for the fitter, measured with the same error definitions (`_measure`).

Each baseline returns a `Reduction` under the same per-point tolerance as `fit`, choosing
among its own candidates the one with the fewest segments that keeps every point within
tolerance (candidate sets below; the last candidate of each is exact at the points, so a
baseline never returns a result above tolerance either):

- `catmull_rom_all`: Catmull-Rom through every point (no reduction).
- `catmull_rom_stride`: Catmull-Rom through every m-th point (and the last), largest m.
- `catmull_rom_rdp`: Ramer-Douglas-Peucker decimation with `eps = f * tau_min`, then
  Catmull-Rom through the kept points, f from `RDP_FACTORS` (0 keeps every point).
- `dipy_compress`: DIPY's `compress_streamlines` (linear compression: every point within
  the tolerance of the kept points' polyline), with no limit on the segment length (DIPY's
  default 10 mm limit keeps more points), kept points joined by straight segments (Hermite
  segments with zero tangents: exactly the chords, one shared node per kept point).
- `spline_fit`: `scipy.interpolate.splprep` (cubic, on x, y, z and radius) with smoothing
  `s = K (f * tau_min)^2`, f from `SPLINE_FACTORS` (0 interpolates). A cubic B-spline is
  one Hermite cubic per knot span, converted exactly; its tangents differ on the two sides
  of a knot unless the knots are uniform, so it is stored with two nodes per segment.

`measure(tubes, polylines, tol)` measures any tube set against polylines (one chain of
touching segments per polyline, in order).
"""

from __future__ import annotations

import time

import numpy as np

from .._model import Tubes, catmull_rom_tangents
from .._polylines import Polylines
from ._measure import measure_many
from ._reduce import tolerances
from ._result import Reduction

RDP_FACTORS = (8.0, 5.6, 4.0, 2.8, 2.0, 1.4, 1.0, 0.7, 0.5, 0.35, 0.25, 0.125, 0.0)
SPLINE_FACTORS = (2.0, 1.4, 1.0, 0.7, 0.5, 0.35, 0.25, 0.18, 0.125, 0.09, 0.0625, 0.03, 0.0)


def rdp(points: np.ndarray, eps: float) -> np.ndarray:
    """Ramer-Douglas-Peucker: indices of the points kept so that every dropped point lies
    within `eps` of the chord between its kept neighbours (ends always kept)."""
    points = np.asarray(points, np.float64)
    n = len(points)
    keep = np.zeros(n, bool)
    keep[[0, n - 1]] = True
    stack = [(0, n - 1)]
    while stack:
        a, b = stack.pop()
        if b - a < 2:
            continue
        seg = points[b] - points[a]
        rel = points[a + 1 : b] - points[a]
        length2 = float(seg @ seg)
        if length2 > 0:
            tpar = np.clip(rel @ seg / length2, 0.0, 1.0)
            d = np.linalg.norm(rel - tpar[:, None] * seg, axis=1)
        else:
            d = np.linalg.norm(rel, axis=1)
        k = int(np.argmax(d))
        if d[k] > eps:
            keep[a + 1 + k] = True
            stack += [(a, a + 1 + k), (a + 1 + k, b)]
    return np.flatnonzero(keep)


def _cr_segments(points, radii) -> dict:
    tan = catmull_rom_tangents(points)
    rt = catmull_rom_tangents(radii[:, None])[:, 0]
    i = np.arange(len(points) - 1)
    pair = lambda a: np.stack([a[i], a[i + 1]], axis=1)  # noqa: E731
    return dict(position=pair(points), tangent=pair(tan), radius=pair(radii), radius_tangent=pair(rt))


def _measure_segments(segs: list[dict], polylines: Polylines, radii: tuple) -> list[dict]:
    """Measure world-space segment sets against their polylines (`_measure`)."""
    out = measure_many([dict(segments=seg, points=p, radii=r) for seg, p, r in zip(segs, polylines.points, radii)])
    return [dict(distance=m["distance"], radius_error=m["radius_error"]) for m in out]


def _ok(m, tau) -> bool:
    return bool(np.all(m["distance"] <= tau) and np.all(m["radius_error"] <= tau))


def _tubes_from_segments(segs: list[dict], shared: bool, dtype) -> tuple[Tubes, np.ndarray]:
    """One `Tubes`; `shared`: consecutive segments share their node (chains), else each
    segment has its own two nodes. Returns the tubes and the stored nodes per tube."""
    pos, tan, rad, rtan, idx, nodes = [], [], [], [], [], []
    off = 0
    for seg in segs:
        m = len(seg["position"])
        if shared:
            take = lambda a: np.concatenate([a[:, 0], a[-1:, 1]])  # noqa: E731
            ij = np.stack([off + np.arange(m), off + np.arange(1, m + 1)], axis=1)
            count = m + 1
        else:
            take = lambda a: a.reshape((2 * m,) + a.shape[2:])  # noqa: E731
            ij = off + np.arange(2 * m).reshape(m, 2)
            count = 2 * m
        pos.append(take(seg["position"]))
        tan.append(take(seg["tangent"]))
        rad.append(np.maximum(take(seg["radius"]), 0.0))
        rtan.append(take(seg["radius_tangent"]))
        idx.append(ij)
        nodes.append(count)
        off += count
    cat = np.concatenate
    return Tubes.from_arrays(cat(pos), cat(rad), cat(tan), cat(rtan), cat(idx), dtype=dtype), np.array(nodes)


def _result(method, segs, meas, taus, shared, seconds, dtype, info=None) -> Reduction:
    tubes, nodes = _tubes_from_segments(segs, shared, dtype)
    return Reduction.measured(tubes, [len(s["position"]) for s in segs], nodes, meas, taus, method=method, seconds=seconds, info=info)


def _choose(polylines, radii, taus, candidates):
    """`candidates[k]`: list of segment dicts for tube k, fewest segments first, last exact.
    Measures them all in one batch; returns per tube the first feasible and its measurement."""
    flat = [(k, c) for k, cands in enumerate(candidates) for c in cands]
    meas = _measure_segments([c for _, c in flat], polylines.subset([k for k, _ in flat]), tuple(radii[k] for k, _ in flat))
    chosen = [None] * len(candidates)
    for (k, c), m in zip(flat, meas):
        if chosen[k] is None and _ok(m, taus[k]):
            chosen[k] = (c, m)
    for k, cands in enumerate(candidates):  # the exact candidate is feasible but rounding may say otherwise
        if chosen[k] is None:
            c = cands[-1]
            chosen[k] = (c, next(m for (kk, cc), m in zip(flat, meas) if kk == k and cc is c))
    return chosen


def catmull_rom_all(polylines: Polylines, tol: float = 0.0, *, relative: bool = False, dtype=np.float32) -> Reduction:
    """Catmull-Rom through every point (the input as is)."""
    t0 = time.perf_counter()
    radii = polylines.radii()
    segs = [_cr_segments(p, r) for p, r in zip(polylines.points, radii)]
    seconds = time.perf_counter() - t0
    meas = _measure_segments(segs, polylines, radii)
    return _result("catmull-rom (all points)", segs, meas, tolerances(polylines, tol, relative), True, seconds, dtype)


def _dedupe(cands):
    out, seen = [], set()
    for c in sorted(cands, key=len):
        key = tuple(c)
        if key not in seen:
            seen.add(key)
            out.append(c)
    return out


def catmull_rom_stride(polylines: Polylines, tol: float, *, relative: bool = False, dtype=np.float32) -> Reduction:
    """Catmull-Rom through every m-th point (plus the last), the largest m within tolerance."""
    t0 = time.perf_counter()
    radii, taus = polylines.radii(), tolerances(polylines, tol, relative)
    cands = []
    for p, r in zip(polylines.points, radii):
        k = len(p)
        strides = sorted({max(1, int(round(x))) for x in np.geomspace(1, max(k - 1, 1), 16)}, reverse=True)
        idx = _dedupe([np.unique(np.r_[np.arange(0, k, m), k - 1]) for m in strides] + [np.arange(k)])
        cands.append([_cr_segments(p[i], r[i]) for i in idx])
    chosen = _choose(polylines, radii, taus, cands)
    seconds = time.perf_counter() - t0
    return _result("catmull-rom (every m-th point)", [c for c, _ in chosen], [m for _, m in chosen], taus, True, seconds, dtype)


def catmull_rom_rdp(polylines: Polylines, tol: float, *, relative: bool = False, dtype=np.float32) -> Reduction:
    """Ramer-Douglas-Peucker decimation, then Catmull-Rom through the kept points."""
    t0 = time.perf_counter()
    radii, taus = polylines.radii(), tolerances(polylines, tol, relative)
    cands = []
    for p, r, tau in zip(polylines.points, radii, taus):
        idx = _dedupe([rdp(p, f * float(tau.min())) for f in RDP_FACTORS] + [np.arange(len(p))])
        cands.append([_cr_segments(p[i], r[i]) for i in idx])
    chosen = _choose(polylines, radii, taus, cands)
    seconds = time.perf_counter() - t0
    return _result("RDP + catmull-rom", [c for c, _ in chosen], [m for _, m in chosen], taus, True, seconds, dtype)


def _linear_segments(points, radii) -> dict:
    """Straight segments between consecutive points as Hermite segments with zero tangents:
    the curve is the chord itself (traversed with a smoothstep speed), so a kept point is one
    shared node whatever the angle between its segments; the radius likewise runs
    monotonically between the kept points' radii."""
    i = np.arange(len(points) - 1)
    pair = lambda a: np.stack([a[i], a[i + 1]], axis=1)  # noqa: E731
    zero = np.zeros((len(i), 2))
    return dict(position=pair(points), tangent=np.zeros((len(i), 2, 3)), radius=pair(radii), radius_tangent=zero)


def dipy_compress(polylines: Polylines, tol: float, *, relative: bool = False, dtype=np.float32) -> Reduction:
    """DIPY's `compress_streamlines` at the tolerance (per polyline its smallest tolerance
    when `relative`); needs `dipy` (`pip install tubejax[bench]`)."""
    try:
        from dipy.tracking.streamlinespeed import compress_streamlines
    except ImportError as exc:
        raise ImportError("the DIPY baseline needs dipy: pip install 'tubejax[bench]'") from exc
    t0 = time.perf_counter()
    radii, taus = polylines.radii(), tolerances(polylines, tol, relative)
    kept = []
    if relative:
        comp = [compress_streamlines(p, tol_error=float(tau.min()), max_segment_length=np.inf) for p, tau in zip(polylines.points, taus)]
    else:
        comp = compress_streamlines(list(polylines.points), tol_error=float(tol), max_segment_length=np.inf)
    seconds = time.perf_counter() - t0
    for p, c in zip(polylines.points, comp):
        # compress_streamlines returns the kept points themselves: find their indices.
        idx = np.flatnonzero((p[:, None, :] == np.asarray(c)[None, :, :]).all(-1).any(1))
        kept.append(idx)
    segs = [_linear_segments(p[i], r[i]) for p, r, i in zip(polylines.points, radii, kept)]
    meas = _measure_segments(segs, polylines, radii)
    return _result("DIPY compress_streamlines (linear)", segs, meas, taus, True, seconds, dtype, info=dict(dipy_seconds=seconds))


def _spline_segments(p, r, s):
    """splprep on (x, y, z, r) with smoothing `s`, converted to Hermite segments (exact)."""
    import warnings

    from scipy.interpolate import splev, splprep

    k = min(3, len(p) - 1)
    with warnings.catch_warnings():  # FITPACK warns when s is not reached exactly; we measure anyway
        warnings.simplefilter("ignore", RuntimeWarning)
        (t, c, deg), _ = splprep([p[:, 0], p[:, 1], p[:, 2], r], s=s, k=k, quiet=2)
    knots = np.unique(t[deg : len(t) - deg])
    val = np.asarray(splev(knots, (t, c, deg))).T  # (m+1, 4)
    der = np.asarray(splev(knots, (t, c, deg), der=1)).T
    h = np.diff(knots)[:, None]
    return dict(
        position=np.stack([val[:-1, :3], val[1:, :3]], axis=1),
        tangent=np.stack([der[:-1, :3] * h, der[1:, :3] * h], axis=1),
        radius=np.stack([val[:-1, 3], val[1:, 3]], axis=1),
        radius_tangent=np.stack([der[:-1, 3] * h[:, 0], der[1:, 3] * h[:, 0]], axis=1),
    )


def spline_fit(polylines: Polylines, tol: float, *, relative: bool = False, dtype=np.float32) -> Reduction:
    """`scipy.interpolate.splprep` with the largest smoothing factor (fewest knots) within tolerance."""
    t0 = time.perf_counter()
    radii, taus = polylines.radii(), tolerances(polylines, tol, relative)
    cands = []
    for p, r, tau in zip(polylines.points, radii, taus):
        c = []
        for f in SPLINE_FACTORS:
            try:
                c.append(_spline_segments(p, r, len(p) * (f * float(tau.min())) ** 2))
            except (ValueError, TypeError):  # splprep refuses some inputs (e.g. repeated points)
                continue
        c.append(_cr_segments(p, r))  # exact at the points, always feasible
        cands.append(sorted(c[:-1], key=lambda x: len(x["position"])) + [c[-1]])
    chosen = _choose(polylines, radii, taus, cands)
    seconds = time.perf_counter() - t0
    return _result("scipy splprep", [c for c, _ in chosen], [m for _, m in chosen], taus, False, seconds, dtype)


def _chains_of(tubes: Tubes) -> list[np.ndarray]:
    """Segment indices grouped into chains: a chain continues while a segment starts where
    the previous one ended (same node, or a node at the same position)."""
    seg = np.asarray(tubes.segments)
    pos = np.asarray(tubes.position)
    chains, cur = [], [0]
    for k in range(1, len(seg)):
        a, b = seg[k, 0], seg[k - 1, 1]
        if a == b or np.array_equal(pos[a], pos[b]):
            cur.append(k)
        else:
            chains.append(np.array(cur))
            cur = [k]
    chains.append(np.array(cur))
    return chains


def measure(tubes: Tubes, polylines: Polylines, tol: float = 0.0, *, relative: bool = False, method: str = "tubes") -> Reduction:
    """Per-point errors of `tubes` (one chain per polyline, in order) against `polylines`."""
    chains = _chains_of(tubes)
    if len(chains) != len(polylines):
        raise ValueError(f"tube set has {len(chains)} chains of segments, polylines have {len(polylines)}")
    f = lambda a: np.asarray(a, np.float64)  # noqa: E731
    pos, tan, rad, rtan, seg = f(tubes.position), f(tubes.tangent), f(tubes.radius), f(tubes.radius_tangent), np.asarray(tubes.segments)
    segs = [dict(position=pos[seg[c]], tangent=tan[seg[c]], radius=rad[seg[c]], radius_tangent=rtan[seg[c]]) for c in chains]
    meas = _measure_segments(segs, polylines, polylines.radii())
    used = [np.unique(seg[c]) for c in chains]
    return Reduction(
        tubes=tubes,
        segments_per_tube=np.array([len(c) for c in chains]),
        nodes_per_tube=np.array([len(u) for u in used]),
        distance=tuple(m["distance"] for m in meas),
        radius_error=tuple(m["radius_error"] for m in meas),
        tolerance=tolerances(polylines, tol, relative),
        method=method,
    )
