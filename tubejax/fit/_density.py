"""How many spans a polyline needs, and where: a node density from free cubic fits.

The chain fit (`_linear`) is the expensive step of the fitter; this module guesses its
node set in one cheap sweep so that most tubes are within tolerance at their first fit.

1. **Free cubic ratios** (`cubic_ratio`): for a span of consecutive points `a..b`, the
   least-squares cubic (x, y, z and radius; chord-length parameters, no parameter
   correction, free ends) and its worst error over the points in tolerances. One batched
   4 x 4 solve per span, sums by `np.add.reduceat` over the points.
2. **Leaves** (`leaves`): the dyadic tree of every polyline (spans cut at their middle
   point, as the fitter's own splitting does) down to the spans whose ratio is at most
   `threshold`. A cubic's error grows as the fourth power of its length, so a span of
   length `L` and ratio `r` needs about `r^(1/4)` spans of ratio 1: its **density** is
   `r^(1/4) / L` spans per unit length, and a leaf takes the larger of its own and its
   parent's (short leaves are dominated by noise or hold too few points to tell).
3. **Placement** (`place`): `n` spans per polyline at equal increments of the
   cumulative density (de Boor's equidistribution of the error), each node at the input
   point nearest to its arc-length position. Neighbouring spans come out of similar
   length where the density is smooth, which suits a chain whose nodes share one tangent.

The density is only a guess: the fitter measures every chain it keeps and adds spans
where the guess was short (`_select.balance`).
"""

from __future__ import annotations

import numpy as np


def arc_length(x: np.ndarray, start: np.ndarray) -> np.ndarray:
    """Cumulative chord length `(P,)` of the flat points `x (P, >=3)`, not reset between
    polylines (so it is non-decreasing over the whole batch; differences within a polyline
    are its arc lengths)."""
    step = np.zeros(len(x))
    step[1:] = np.linalg.norm(np.diff(x[:, :3], axis=0), axis=1)
    step[start[:-1]] = 0.0
    return np.cumsum(step)


def _bernstein(t: np.ndarray) -> np.ndarray:
    s = 1.0 - t
    return np.stack([s * s * s, 3 * t * s * s, 3 * t * t * s, t * t * t])  # (4, P)


def cubic_ratio(x: np.ndarray, tau: np.ndarray, arc: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Worst error / tolerance of the free least-squares cubic through points `a[i]..b[i]`
    (inclusive rows of the flat `x (P, 4)`, chord-length parameters; distance in x, y, z
    and radius error, each against `tau`), one per span. Spans of up to 4 points are exact (0)."""
    n = b - a + 1
    first = np.r_[0, np.cumsum(n)[:-1]]
    seg = np.repeat(np.arange(len(a)), n)
    rows = np.arange(int(n.sum())) - first[seg] + a[seg]
    length = arc[b] - arc[a]
    t = (arc[rows] - arc[a][seg]) / np.where(length > 0, length, 1.0)[seg]
    basis = _bernstein(t)
    i, j = np.triu_indices(4)
    gram = np.zeros((len(a), 4, 4))
    gram[:, i, j] = gram[:, j, i] = np.add.reduceat(basis[i] * basis[j], first, axis=1).T
    gram += 1e-12 * np.eye(4)  # spans of fewer than 4 distinct points
    pts = x[rows].T  # (4, P)
    rhs = np.add.reduceat(basis[:, None, :] * pts[None], first, axis=2).transpose(2, 0, 1)  # (S, 4, 4)
    coef = np.linalg.solve(gram, rhs)  # (S, basis, column)
    res = pts - np.einsum("bp,bcp->cp", basis, coef[seg].transpose(1, 2, 0))
    err = np.maximum(np.sqrt((res[:3] * res[:3]).sum(0)), np.abs(res[3]))
    safe = np.where(tau[rows] > 0, tau[rows], 1.0)
    ratio = np.where(tau[rows] > 0, err / safe, np.where(err > 0, np.inf, 0.0))
    return np.maximum.reduceat(ratio, first)


def leaves(x: np.ndarray, tau: np.ndarray, start: np.ndarray, arc: np.ndarray, threshold: float, tubes: np.ndarray):
    """Leaves of the dyadic tree of the polylines `tubes` (module docstring): `(a, b, w)`,
    first and last point rows of each leaf, in row order, and `w`, the spans of ratio 1
    that the leaf needs by its density."""
    a, b = start[tubes].copy(), start[tubes + 1] - 1
    parent = np.zeros(len(a))  # the parent's density (spans per unit length)
    out = []
    while len(a):
        ratio = cubic_ratio(x, tau, arc, a, b)
        length = np.maximum(arc[b] - arc[a], 1e-300)
        own = ratio**0.25 / length
        split = (ratio > threshold) & (b - a >= 2)
        keep = ~split
        out.append((a[keep], b[keep], (np.maximum(own, parent) * length)[keep]))
        a, b, d = a[split], b[split], own[split]
        mid = (a + b) // 2
        a, b, parent = np.r_[a, mid], np.r_[mid, b], np.r_[d, d]
    a, b, w = (np.concatenate(v) for v in zip(*out))
    order = np.argsort(a)
    return a[order], b[order], w[order]


def place(start: np.ndarray, arc: np.ndarray, leaf, spans: np.ndarray, tubes: np.ndarray) -> np.ndarray:
    """Interior node rows for `spans[k]` spans on polyline `tubes[k]`, at equal increments of
    the cumulative density of its leaves (`leaf = leaves(...)` over at least these tubes),
    each at the input point nearest to its arc-length position (ends excluded; nodes that
    meet are merged by the caller's boolean mask)."""
    a, b, w = leaf
    owner = np.searchsorted(start, a, side="right") - 1
    total = np.bincount(owner, weights=w, minlength=len(start) - 1)
    cum = np.cumsum(w)
    offset = cum[np.searchsorted(owner, tubes, side="right") - 1] - total[tubes]  # density before each tube
    inner = spans - 1
    tube = np.repeat(tubes, inner)
    k = 1 + np.arange(int(inner.sum())) - np.repeat(np.cumsum(inner) - inner, inner)
    target = np.repeat(offset, inner) + k * np.repeat(total[tubes] / spans, inner)
    i = np.minimum(np.searchsorted(cum, target, side="left"), len(a) - 1)
    frac = np.clip((target - (cum[i] - w[i])) / np.maximum(w[i], 1e-300), 0.0, 1.0)
    s = arc[a[i]] + frac * (arc[b[i]] - arc[a[i]])
    j = np.clip(np.searchsorted(arc, s), 1, len(arc) - 1)
    j -= np.abs(arc[j - 1] - s) < np.abs(arc[j] - s)
    return np.clip(j, start[tube] + 1, start[tube + 1] - 2)
