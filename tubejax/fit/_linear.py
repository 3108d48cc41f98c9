"""Least-squares Hermite chains for many tubes at once (vectorised numpy).

Layout ("flat"): the points of all tubes of a batch in one array `x (P, C)` (columns
x, y, z, radius), tube `t` owning rows `start[t]:start[t + 1]`; a boolean `node (P,)`
marks the input points that start a node (every tube's first and last point always).
Node `g` (global, consecutive within a tube) and `g + 1` bound span `g`; every point
belongs to the span of the last node at or before it (a tube's last point to the last
span, at `t = 1`).

`fit_chains` minimises, per tube, the squared distances of the points to the chain,

    sum_k w_k^2 |N_k (x_k - H_s(t_k))|^2  +  mu sum_g |(X_g, D_g) - (X0_g, D0_g)|^2

over node positions `X_g` and tangents `D_g` (dX/du, every span one unit of u), `H_s(t)`
the cubic Hermite of span `s`, `t_k` the point's parameter in its span, `N_k` the identity
in the first step (point distance at chord-length parameters) and then
`I - (1 - beta) T_k T_k^T` (tangent distance, `T_k` the unit curve tangent at the point's
projection): Gauss-Newton for the distances with the parameters eliminated, as in the
tangent-distance minimisation of curve fitting (Wang, Pottmann and Liu 2006). With the
parameters fixed every step is linear; its normal matrix is banded (6 unknowns per node,
spans overlapping in their shared node), assembled from per-span sums of the points'
basis products (`_banded_normal`: one `np.add.reduceat` over all points of the batch) and
solved for all tubes of a batch in one banded Cholesky (`_solve`, LAPACK `pbsv`). Then the
parameters move to the nearest curve point of each point's own span (Newton, `project`).
The radius (column 3) is one linear fit at the final parameters (`fit_attribute`, also
used for colours). A node set gives one chain (a pure function of the input and the node
set), which is what lets the node selection (`_select`) reason about spans.

The ridge `mu` (relative to the mean data weight) keeps spans without interior points
determined.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from ._measure import DistancePolynomial


def basis(t: np.ndarray) -> np.ndarray:
    """Hermite basis (h00, h10, h01, h11) at `t (P,)` -> `(4, P)` (per-point arrays are
    coordinate-major here, so every elementwise step runs over P contiguous values)."""
    t2 = t * t
    t3 = t2 * t
    return np.stack([2 * t3 - 3 * t2 + 1, t3 - 2 * t2 + t, -2 * t3 + 3 * t2, t3 - t2])


class Layout:
    """Index bookkeeping of a flat batch for one node set (see the module docstring).

    - `span (P,)`: global index of each point's span (= its left node).
    - `t0 (P,)`: chord-length parameter of each point within its span.
    - `node_start (T,)`, `node_count (T,)`: first global node and nodes per tube.
    - `node_point (G,)`: the input point each node started from.
    """

    def __init__(self, x: np.ndarray, start: np.ndarray, node: np.ndarray):
        n_points = len(x)
        tube = np.repeat(np.arange(len(start) - 1), np.diff(start))
        gnode = np.cumsum(node) - 1
        self.tube = tube
        self.node_point = np.flatnonzero(node)
        self.node_tube = tube[self.node_point]
        self.node_start = gnode[start[:-1]]
        self.node_count = np.diff(np.r_[self.node_start, len(self.node_point)])
        span = gnode.copy()
        last = start[1:] - 1
        span[last] -= 1  # a tube's last point ends its last span
        self.span = span
        # Chord length along each tube; the parameter of a point within its span.
        step = np.zeros(n_points)
        step[1:] = np.linalg.norm(np.diff(x[:, :3], axis=0), axis=1)
        step[start[:-1]] = 0.0
        arc = np.cumsum(step)
        a0, a1 = arc[self.node_point[span]], arc[self.node_point[span + 1]]
        length = a1 - a0
        self.t0 = np.where(length > 0, (arc - a0) / np.where(length > 0, length, 1.0), 0.0)
        self.t0[last] = 1.0
        self.arc = arc
        self.is_last_node = np.zeros(len(self.node_point), bool)
        self.is_last_node[self.node_start + self.node_count - 1] = True


def chord_tangents(x: np.ndarray, lay: Layout) -> np.ndarray:
    """Initial node tangents (G, C): three-point derivative under chord-length parameters,
    scaled to the harmonic mean of the neighbouring chords (one-sided at the ends)."""
    v = x[lay.node_point]
    g = np.arange(len(v))
    first = g == lay.node_start[lay.tube[lay.node_point]]
    last = lay.is_last_node
    prev = np.where(first, g, g - 1)
    nxt = np.where(last, g, g + 1)
    d_left = v - v[prev]
    d_right = v[nxt] - v
    a = np.linalg.norm(d_left[:, :3], axis=1)
    b = np.linalg.norm(d_right[:, :3], axis=1)
    a_s, b_s = np.maximum(a, 1e-12), np.maximum(b, 1e-12)
    w = (b_s / (a_s + b_s))[:, None]
    direction = w * d_left / a_s[:, None] + (1 - w) * d_right / b_s[:, None]
    length = 2 * a_s * b_s / (a_s + b_s)
    tan = direction * length[:, None]
    tan[first] = d_right[first]
    tan[last] = d_left[last]
    return tan


def _pairs(n: int) -> np.ndarray:
    """Index of the unordered pair (a, b) among the n (n + 1) / 2 pairs a <= b (in
    `np.triu_indices` order), as an (n, n) table."""
    out = np.zeros((n, n), int)
    i, j = np.triu_indices(n)
    out[i, j] = out[j, i] = np.arange(len(i))
    return out


@lru_cache(maxsize=None)
def _band_gather(m: int):
    """Where the lower band of a span's normal matrix lies in its pair sums, for an m-dimensional
    metric: unknowns per span (slot a, coordinate i) -> a m + i, b = 2 m per node. Returns
    flat indices into the (10 x m(m+1)/2) pair sums and validity masks of (2b, b) arrays:
    `own[d, c]` is span entry (c + d, c) (columns of the span's left node), `next[d, c]` entry
    (b + c + d, b + c) (its right node's columns)."""
    b = 2 * m
    slots, coords = _pairs(4), _pairs(m)
    n_coord = m * (m + 1) // 2
    d, c = np.meshgrid(np.arange(2 * b), np.arange(b), indexing="ij")

    def flat(row, col):
        ok = row < 2 * b
        row, col = np.minimum(row, 2 * b - 1), np.minimum(col, 2 * b - 1)
        return slots[row // m, col // m] * n_coord + coords[row % m, col % m], ok

    return flat(c + d, c), flat(b + c + d, b + c)


def _span_sum(span: np.ndarray, values: np.ndarray, n_nodes: int) -> np.ndarray:
    """Per span (by its left node; zero where no point): sums of `values (K, P)` over its
    points, `(n_nodes, K)`; one `np.add.reduceat` over the points in span order."""
    if len(span) > 1 and np.any(span[1:] < span[:-1]):  # e.g. measured segments: any order
        order = np.argsort(span, kind="stable")
        span, values = span[order], values[:, order]
    out = np.zeros((n_nodes, len(values)))
    if len(span):
        first = np.flatnonzero(np.r_[True, span[1:] != span[:-1]])
        out[span[first]] = np.add.reduceat(values, first, axis=1).T
    return out


def _banded_normal(span: np.ndarray, h: np.ndarray, metric: np.ndarray, m: int, n_nodes: int) -> np.ndarray:
    """Lower band `(2b, G b)` (LAPACK storage, b = 2 m unknowns per node: value, tangent) of
    sum_k (H_k p)^T M_k (H_k p), H_k = h_k^T (x) I_m, the metric M_k given by its unique entries
    `metric (m(m+1)/2, P)` (i <= j) and `h (4, P)`. Per span the matrix is (h h^T) (x) M summed
    over its points (10 x m(m+1)/2 pair sums); the spans of a tube overlap in their shared
    node's block."""
    b = 2 * m
    i, j = np.triu_indices(4)
    hh = h[i] * h[j]  # (10, P), the order of `_pairs(4)`
    sums = _span_sum(span, (hh[:, None, :] * metric[None]).reshape(-1, len(span)), n_nodes)
    (own, own_ok), (nxt, nxt_ok) = _band_gather(m)
    band = np.where(own_ok, sums[:, own], 0.0)  # (G, 2b, b)
    band[1:] += np.where(nxt_ok, sums[:-1, nxt], 0.0)  # a tube's last node has no span: zero sums
    return np.ascontiguousarray(band.transpose(1, 0, 2)).reshape(2 * b, n_nodes * b)


def _banded_rhs(span: np.ndarray, h: np.ndarray, mx: np.ndarray, n_nodes: int) -> np.ndarray:
    """Right-hand side `(G, 2 m, C)` of the normal equations: per span sum_k h_k (x) (M_k x_k),
    `mx (m, C, P)` the points' metric times data; the shared node's rows add up."""
    m, n_col = mx.shape[0], mx.shape[1]
    r = _span_sum(span, (h[:, None, None, :] * mx[None]).reshape(-1, len(span)), n_nodes).reshape(n_nodes, 4 * m, n_col)
    out = r[:, : 2 * m].copy()
    out[1:] += r[:-1, 2 * m :]
    return out


def _solve(band: np.ndarray, rhs: np.ndarray, prior: np.ndarray, mu: np.ndarray) -> np.ndarray:
    """Add the ridge `mu (G,)` towards `prior` (the shape of `rhs`, `(G, b, C)`) and solve the
    banded system by Cholesky (LAPACK `pbsv` via `scipy.linalg.solveh_banded`; the normal
    matrix is symmetric, and positive definite by the ridge). Returns `(G, b, C)`."""
    from scipy.linalg import solveh_banded

    n, b = rhs.shape[0], rhs.shape[1]
    band[0] += np.repeat(mu, b)
    rhs = rhs + mu[:, None, None] * prior
    return solveh_banded(band, rhs.reshape(n * b, -1), lower=True, check_finite=False).reshape(rhs.shape)


def coefficients(values: np.ndarray, tangents: np.ndarray, span: np.ndarray) -> np.ndarray:
    """Power-basis coefficients `(4, C, P)` of each point's span, C(t) = c0 + c1 t + c2 t^2 + c3 t^3,
    from node `values`, `tangents` `(G, C)`."""
    p0, d0 = values[:-1].T, tangents[:-1].T
    p1, d1 = values[1:].T, tangents[1:].T
    coef = np.stack([p0, d0, 3 * (p1 - p0) - 2 * d0 - d1, 2 * (p0 - p1) + d0 + d1])  # (4, C, G - 1)
    return coef[:, :, span]


def horner(c: np.ndarray, t: np.ndarray, derivatives: bool = False):
    """Curve `(C, P)` (and, if asked, its first two derivatives) from `coefficients` at `t`."""
    a0, a1, a2, a3 = c
    val = a0 + t * (a1 + t * (a2 + t * a3))
    if not derivatives:
        return val
    return val, a1 + t * (2 * a2 + 3 * t * a3), 2 * a2 + 6 * t * a3


def project(values, tangents, lay: Layout, x, t, steps: int) -> tuple[np.ndarray, np.ndarray]:
    """`steps` Newton steps on |x_k - C(t)|^2 within each point's own span (clamped to
    [0, 1]; Gauss-Newton where the second derivative does not make it convex), `x (3, P)`,
    on the squared distance as a polynomial in t (`_measure.DistancePolynomial`). Returns
    the parameters and the curve derivative `(3, P)` there."""
    c = coefficients(values[:, :3], tangents[:, :3], lay.span)
    poly = DistancePolynomial(c, x)
    for _ in range(steps):
        t = np.clip(t - poly.newton_step(t), 0.0, 1.0)
    return t, c[1] + t * (2 * c[2] + 3 * t * c[3])


def _tangent_q(dc: np.ndarray, t: np.ndarray, w2: np.ndarray, beta: float) -> np.ndarray:
    """`q (3, P)` with w^2 N^T N = w^2 I - q q^T, N = I - (1 - beta) T T^T at inner points (the
    tangent-distance residual); q = 0 at span ends (a point projected onto an end lies
    beyond it and keeps the full residual)."""
    c = np.where((t > 0) & (t < 1), 1.0 - beta * beta, 0.0)
    return dc * (np.sqrt(w2 * c) / np.maximum(np.sqrt((dc * dc).sum(0)), 1e-300))


def _ridge(lay: Layout, w2: np.ndarray, ridge: float) -> np.ndarray:
    """Ridge weight per node, relative to the mean data weight of its tube."""
    mean_w2 = np.bincount(lay.tube, weights=w2) / np.maximum(np.bincount(lay.tube), 1)
    return (ridge**2) * mean_w2[lay.node_tube]


def fit_attribute(lay, t: np.ndarray, data: np.ndarray, w2: np.ndarray, prior_value, prior_tangent, ridge: float = 1e-3):
    """Least-squares Hermite attribute `(G, C)` values and tangents through `data (P, C)` at
    the points' parameters `t` (linear; the columns independent, one banded matrix), with the
    ridge towards the priors. `lay`: a `Layout`, or any object with its `span`, `tube` and
    `node_tube` (points in any span order)."""
    n_nodes = len(lay.node_tube)
    h = basis(t)
    band = _banded_normal(lay.span, h, w2[None], 1, n_nodes)
    rhs = _banded_rhs(lay.span, h, (w2 * data.T)[None], n_nodes)
    sol = _solve(band, rhs, np.stack([prior_value, prior_tangent], axis=1), _ridge(lay, w2, ridge))
    return sol[:, 0], sol[:, 1]


def _metric(w2: np.ndarray, q: np.ndarray | None) -> np.ndarray:
    """Unique entries (i <= j, `np.triu_indices` order) of each point's metric w^2 I - q q^T, `(6, P)`."""
    i, j = np.triu_indices(3)
    out = np.zeros((6, len(w2)))
    out[i == j] = w2
    if q is not None:
        out -= q[i] * q[j]
    return out


def fit_chains(x, weight, lay: Layout, *, iterations: int = 3, project_steps: int = 2, ridge: float = 1e-3, beta=0.03, warm=None):
    """Fit every tube's chain for the node set of `lay`; returns (values (G,C), tangents
    (G,C), t (P,)) with `t` the points' projected parameters on the final chain.

    `beta`: tangential weight of the tangent-distance steps, a number or one per step (the
    last repeating). `warm`: (values, tangents, t) of an earlier fit of the same node set to
    continue from (every step then minimises tangent distances).
    """
    n_nodes = len(lay.node_point)
    w2 = weight * weight
    p = np.ascontiguousarray(x[:, :3].T)  # (3, P)
    betas = beta if isinstance(beta, tuple) else (beta,)
    if warm is None:
        # The chain through the nodes' points with chord tangents, at chord-length parameters:
        # its tangent directions give the first step's tangent distances.
        values, tangents, t = x[lay.node_point].copy(), chord_tangents(x, lay), lay.t0
    else:
        values, tangents, t = (np.array(a, np.float64) for a in warm)
        betas = betas[-1:]
    dc = horner(coefficients(values[:, :3], tangents[:, :3], lay.span), t, derivatives=True)[1]
    q = _tangent_q(dc, t, w2, betas[0])
    mu = _ridge(lay, w2, ridge)
    for it in range(iterations):
        h = basis(t)
        mx = w2 * p - q * (q * p).sum(0)
        band = _banded_normal(lay.span, h, _metric(w2, q), 3, n_nodes)
        rhs = _banded_rhs(lay.span, h, mx[:, None], n_nodes)
        prior = np.concatenate([values[:, :3], tangents[:, :3]], axis=1)[:, :, None]
        sol = _solve(band, rhs, prior, mu)[:, :, 0]
        values[:, :3], tangents[:, :3] = sol[:, :3], sol[:, 3:]
        t, dc = project(values, tangents, lay, p, t, project_steps)
        q = _tangent_q(dc, t, w2, betas[min(it + 1, len(betas) - 1)])
    r, dr = fit_attribute(lay, t, x[:, 3:4], w2, values[:, 3:4], tangents[:, 3:4], ridge)
    values[:, 3], tangents[:, 3] = r[:, 0], dr[:, 0]
    return values, tangents, t


def errors(values, tangents, lay: Layout, x, t) -> tuple[np.ndarray, np.ndarray]:
    """Per point: distance to the curve point at its parameter (an upper bound of its
    distance to the curve) and radius error there."""
    c = horner(coefficients(values, tangents, lay.span), t)  # (C, P)
    d = x[:, :3].T - c[:3]
    return np.sqrt((d * d).sum(0)), np.abs(x[:, 3] - c[3])
