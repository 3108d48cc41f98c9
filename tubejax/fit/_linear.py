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
parameters fixed every step is linear; its normal matrix is block tridiagonal (6 x 6 blocks
per node), assembled per span by batched products (`_blocks`) and solved by block Thomas
elimination along the nodes, vectorised across tubes (`solve_block_tridiagonal`). Then the
parameters move to the nearest curve point of each point's own span (Newton, `project`).
The radius (column 3) is one linear fit at the final parameters (`fit_attribute`, also
used for colours). A node set gives one chain (a pure function of the input and the node
set), which is what lets the node selection (`_select`) reason about spans.

The ridge `mu` (relative to the mean data weight) keeps spans without interior points
determined.
"""

from __future__ import annotations

import numpy as np


def basis(t: np.ndarray) -> np.ndarray:
    """Hermite basis (h00, h10, h01, h11) at `t (P,)` -> `(P, 4)`."""
    t2 = t * t
    t3 = t2 * t
    return np.stack([2 * t3 - 3 * t2 + 1, t3 - 2 * t2 + t, -2 * t3 + 3 * t2, t3 - t2], axis=1)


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


def _span_groups(span: np.ndarray, n_spans: int):
    """Points grouped by span for batched products: yields (spans, rows, slot) per group of
    spans whose point counts round up to the same power of two; `rows` are the points of those
    spans and `slot` their (span in group, position in span) in a padded (spans, length) array."""
    count = np.bincount(span, minlength=n_spans)
    first = np.r_[0, np.cumsum(count)[:-1]]
    length = 1 << np.ceil(np.log2(np.maximum(count, 1))).astype(int)
    if np.all(span[1:] >= span[:-1]):
        pos = np.arange(len(span)) - first[span]
    else:  # points in any order (e.g. measured segments): rank within each span
        order = np.argsort(span, kind="stable")
        pos = np.empty(len(span), np.int64)
        pos[order] = np.arange(len(span)) - first[span[order]]
    for n in np.unique(length[count > 0]):
        spans = np.flatnonzero((length == n) & (count > 0))
        local = np.full(n_spans, -1)
        local[spans] = np.arange(len(spans))
        rows = np.flatnonzero(local[span] >= 0)
        yield spans, rows, (local[span[rows]], pos[rows]), int(n)


def _blocks(lay: Layout, h: np.ndarray, w2: np.ndarray, q: np.ndarray | None, data: np.ndarray, n_nodes: int):
    """Normal-equation blocks of sum_k (x_k - H(t_k))^T M_k (x_k - H(t_k)), M_k = w_k^2 I - q_k q_k^T,
    for 3-d data with unknowns ordered per node as (value xyz, tangent xyz): A (G,6,6),
    B (G,6,6) (node g to g+1), R (G,6,1). `q (P,3)` or None (point distance).

    Per span, the sums over its points are products of padded (points x 4) and (points x 12)
    arrays (`_span_groups`): hw = w h gives sum w^2 h h^T, g = h (x) q gives sum (h h^T) (x) (q q^T)."""
    P = len(h)
    w = np.sqrt(w2)
    hw = h * w[:, None]
    xw = data * w[:, None]
    M = np.zeros((n_nodes, 12, 12))  # per span (by its left node): the 4 slots x xyz
    r = np.zeros((n_nodes, 12))
    g = None
    if q is not None:
        g = (h[:, :, None] * q[:, None, :]).reshape(P, 12)
        qx = np.einsum("pi,pi->p", q, data)
    eye = np.eye(3)
    for spans, rows, (si, pi), n in _span_groups(lay.span, n_nodes):
        H = np.zeros((len(spans), n, 4))
        H[si, pi] = hw[rows]
        X = np.zeros((len(spans), n, 3))
        X[si, pi] = xw[rows]
        gram = np.swapaxes(H, 1, 2) @ H  # (s, 4, 4)
        M[spans] = np.einsum("sab,ij->saibj", gram, eye).reshape(len(spans), 12, 12)
        r[spans] = (np.swapaxes(H, 1, 2) @ X).reshape(len(spans), 12)
        if g is not None:
            Q = np.zeros((len(spans), n, 12))
            Q[si, pi] = g[rows]
            M[spans] -= np.swapaxes(Q, 1, 2) @ Q
            QX = np.zeros((len(spans), n))
            QX[si, pi] = qx[rows]
            r[spans] -= np.einsum("sni,sn->si", Q, QX)
    A = M[:, :6, :6].copy()
    A[1:] += M[:-1, 6:, 6:]
    B = M[:, :6, 6:].copy()
    R = r[:, :6].copy()
    R[1:] += r[:-1, 6:]
    return A, B, R[:, :, None]


def _blocks_scalar(lay: Layout, h: np.ndarray, w2: np.ndarray, data: np.ndarray, n_nodes: int):
    """`_blocks` for independent columns (radius, colour channels) with the point metric
    w^2 I: A, B (G,2,2), R (G,2,C)."""
    w = np.sqrt(w2)
    hw = h * w[:, None]
    xw = data * w[:, None]
    M = np.zeros((n_nodes, 4, 4))
    r = np.zeros((n_nodes, 4, data.shape[1]))
    for spans, rows, (si, pi), n in _span_groups(lay.span, n_nodes):
        H = np.zeros((len(spans), n, 4))
        H[si, pi] = hw[rows]
        X = np.zeros((len(spans), n, data.shape[1]))
        X[si, pi] = xw[rows]
        M[spans] = np.swapaxes(H, 1, 2) @ H
        r[spans] = np.swapaxes(H, 1, 2) @ X
    A = M[:, :2, :2].copy()
    A[1:] += M[:-1, 2:, 2:]
    R = r[:, :2].copy()
    R[1:] += r[:-1, 2:]
    return A, M[:, :2, 2:].copy(), R


def solve_block_tridiagonal(A, B, R, node_start, node_count) -> np.ndarray:
    """Solve the block-tridiagonal systems of all tubes (diagonal `A`, upper `B`, lower
    `B^T` of the previous node; B of a tube's last node is ignored) by block Thomas
    elimination, one node index at a time across all tubes. Returns `(G, b, C)`."""
    order = np.argsort(-node_count, kind="stable")
    starts, counts = node_start[order], node_count[order]
    neg = -counts
    b = A.shape[1]
    Cp = np.zeros_like(B)
    Rp = np.zeros_like(R)
    n_max = int(counts[0]) if len(counts) else 0
    for i in range(n_max):
        g = starts[: np.searchsorted(neg, -i, side="left")] + i
        m, r = A[g], R[g]
        if i > 0:
            bt = np.swapaxes(B[g - 1], 1, 2)
            m = m - bt @ Cp[g - 1]
            r = r - bt @ Rp[g - 1]
        sol = np.linalg.solve(m, np.concatenate([B[g], r], axis=2))
        Cp[g], Rp[g] = sol[:, :, :b], sol[:, :, b:]
    out = np.zeros((len(R) + 1,) + R.shape[1:])
    for i in range(n_max - 1, -1, -1):
        sel = counts > i
        g = starts[sel] + i
        nxt = np.where(counts[sel] - 1 == i, len(R), g + 1)  # row len(R) stays zero
        out[g] = Rp[g] - Cp[g] @ out[nxt]
    return out[:-1]


def point_coefficients(values, tangents, span) -> np.ndarray:
    """Power-basis coefficients `(P, 4, C)` of each point's span: C(t) = c0 + c1 t + c2 t^2 + c3 t^3."""
    p0, d0 = values[:-1], tangents[:-1]
    p1, d1 = values[1:], tangents[1:]
    coef = np.stack([p0, d0, 3 * (p1 - p0) - 2 * d0 - d1, 2 * (p0 - p1) + d0 + d1], axis=1)
    return coef[span]


def horner(c: np.ndarray, t: np.ndarray, derivatives: bool = False):
    """Curve (and, if asked, its first two derivatives) from `point_coefficients` at `t`."""
    tt = t[:, None]
    a0, a1, a2, a3 = c[:, 0], c[:, 1], c[:, 2], c[:, 3]
    val = a0 + tt * (a1 + tt * (a2 + tt * a3))
    if not derivatives:
        return val
    return val, a1 + tt * (2 * a2 + 3 * tt * a3), 2 * a2 + 6 * tt * a3


def project(values, tangents, lay: Layout, x, t, steps: int) -> tuple[np.ndarray, np.ndarray]:
    """`steps` Newton steps on |x_k - C(t)|^2 / 2 within each point's own span (clamped to
    [0, 1]; Gauss-Newton where the second derivative does not make it convex). Returns the
    parameters and the curve derivative there."""
    c = point_coefficients(values[:, :3], tangents[:, :3], lay.span)
    for _ in range(steps):
        val, dc, ddc = horner(c, t, derivatives=True)
        r = x[:, :3] - val
        g = -np.einsum("ij,ij->i", r, dc)
        gn = np.einsum("ij,ij->i", dc, dc)
        h = gn - np.einsum("ij,ij->i", r, ddc)
        h = np.where(h > 1e-3 * gn, h, gn)
        t = np.clip(t - np.where(h > 0, g / np.where(h > 0, h, 1.0), 0.0), 0.0, 1.0)
    return t, horner(c, t, derivatives=True)[1]


def _tangent_q(dc: np.ndarray, t: np.ndarray, w2: np.ndarray, beta: float) -> np.ndarray:
    """`q` with w^2 N^T N = w^2 I - q q^T, N = I - (1 - beta) T T^T at inner points (the
    tangent-distance residual); q = 0 at span ends (a point projected onto an end lies
    beyond it and keeps the full residual)."""
    tang = dc / np.maximum(np.linalg.norm(dc, axis=1, keepdims=True), 1e-300)
    c = np.where((t > 0) & (t < 1), 1.0 - beta * beta, 0.0)
    return tang * np.sqrt(w2 * c)[:, None]


def _solve(lay, blocks, prior, mu):
    """Add the ridge towards `prior (G, b)` and solve; returns (values, tangents)."""
    A, B, R = blocks
    b = A.shape[1]
    idx = np.arange(b)
    A[:, idx, idx] += mu[:, None]
    R += mu[:, None, None] * prior.reshape(R.shape)
    sol = solve_block_tridiagonal(A, B, R, lay.node_start, lay.node_count)
    return sol.reshape(len(sol), 2, -1)[:, 0], sol.reshape(len(sol), 2, -1)[:, 1]


def _ridge(lay: Layout, w2: np.ndarray, ridge: float) -> np.ndarray:
    """Ridge weight per node, relative to the mean data weight of its tube."""
    mean_w2 = np.bincount(lay.tube, weights=w2) / np.maximum(np.bincount(lay.tube), 1)
    return (ridge**2) * mean_w2[lay.node_tube]


def fit_attribute(lay, t: np.ndarray, data: np.ndarray, w2: np.ndarray, prior_value, prior_tangent, ridge: float = 1e-3):
    """Least-squares Hermite attribute `(G, C)` values and tangents through `data (P, C)` at
    the points' parameters `t` (linear), with the ridge towards the priors. `lay`: a
    `Layout`, or any object with its `span`, `tube`, `node_tube`, `node_start`, `node_count`."""
    n_nodes = len(lay.node_tube)
    prior = np.stack([prior_value, prior_tangent], axis=1)  # (G, 2, C)
    return _solve(lay, _blocks_scalar(lay, basis(t), w2, data, n_nodes), prior, _ridge(lay, w2, ridge))


def fit_chains(x, weight, lay: Layout, *, iterations: int = 3, project_steps: int = 2, ridge: float = 1e-3, beta=0.03, warm=None):
    """Fit every tube's chain for the node set of `lay`; returns (values (G,C), tangents
    (G,C), t (P,)) with `t` the points' projected parameters on the final chain.

    `beta`: tangential weight of the tangent-distance steps, a number or one per step (the
    last repeating). `warm`: (values, tangents, t) of an earlier fit of the same node set to
    continue from (every step then minimises tangent distances).
    """
    n_nodes = len(lay.node_point)
    w2 = weight * weight
    betas = beta if isinstance(beta, tuple) else (beta,)
    q = None  # the first step: point distance at chord-length parameters
    if warm is None:
        values, tangents, t = x[lay.node_point].copy(), chord_tangents(x, lay), lay.t0
    else:
        values, tangents, t = (np.array(a, np.float64) for a in warm)
        dc = horner(point_coefficients(values[:, :3], tangents[:, :3], lay.span), t, derivatives=True)[1]
        q = _tangent_q(dc, t, w2, betas[-1])
        betas = betas[-1:]
    mu = _ridge(lay, w2, ridge)
    for it in range(iterations):
        prior = np.concatenate([values[:, :3], tangents[:, :3]], axis=1)
        pos, tan = _solve(lay, _blocks(lay, basis(t), w2, q, x[:, :3], n_nodes), prior, mu)
        values[:, :3], tangents[:, :3] = pos, tan
        t, dc = project(values, tangents, lay, x, t, project_steps)
        q = _tangent_q(dc, t, w2, betas[min(it, len(betas) - 1)])
    r, dr = fit_attribute(lay, t, x[:, 3:4], w2, values[:, 3:4], tangents[:, 3:4], ridge)
    values[:, 3], tangents[:, 3] = r[:, 0], dr[:, 0]
    return values, tangents, t


def errors(values, tangents, lay: Layout, x, t) -> tuple[np.ndarray, np.ndarray]:
    """Per point: distance to the curve point at its parameter (an upper bound of its
    distance to the curve) and radius error there."""
    c = horner(point_coefficients(values, tangents, lay.span), t)
    return np.linalg.norm(x[:, :3] - c[:, :3], axis=1), np.abs(x[:, 3] - c[:, 3])
