"""Least-squares Hermite chains at fixed parameters, for many tubes at once (vectorised numpy).

Layout ("flat"): the points of all tubes of a batch in one array `x (P, C)` (columns
x, y, z, radius), tube `t` owning rows `start[t]:start[t + 1]`; a boolean `node (P,)`
marks the input points that start a node (every tube's first and last point always).
Node `g` (global, consecutive within a tube) and `g + 1` bound span `g`; every point
belongs to the span of the last node at or before it (a tube's last point to the last
span, at `t = 1`).

`fit_chains` minimises, per tube,

    sum_k w_k^2 |x_k - H_s(t_k)|^2  +  mu sum_g |(X_g, D_g) - (X0_g, D0_g)|^2
                                    +  lam sum_s int_0^1 |H_s''(t)|^2 dt

over node values `X_g` and tangents `D_g` (dX/du, every span one unit of u), where
`H_s(t)` is the cubic Hermite of span `s`, `t_k` the point's local parameter. With the
parameters fixed this is linear, and the normal matrix is block tridiagonal (2 x 2 blocks
per node: value and tangent; the same matrix serves every column), solved by the block
Thomas algorithm along the nodes, vectorised across tubes (`solve_block_tridiagonal`).
The parameters then move to the nearest curve point of the point's own span (Newton,
`project`), and the fit is repeated: alternating point-distance minimisation (Hoschek
1988), started from chord-length parameters. A fixed node set therefore gives one fixed
chain (a pure function of the input and the node set), which is what lets the node
selection (`_select`) reason about spans.

The ridge `mu` (relative to the mean data weight) keeps spans without interior points
determined; `lam` is the roughness penalty of `--smooth` (0 by default).
"""

from __future__ import annotations

import numpy as np

#: int_0^1 h_a''(t) h_b''(t) dt for the Hermite basis (a, b in h00, h10, h01, h11).
ROUGHNESS = np.array([[12.0, 6.0, -12.0, 6.0], [6.0, 4.0, -6.0, 2.0], [-12.0, -6.0, 12.0, -6.0], [6.0, 2.0, -6.0, 4.0]])


def basis(t: np.ndarray) -> np.ndarray:
    """Hermite basis (h00, h10, h01, h11) at `t (P,)` -> `(P, 4)`."""
    t2 = t * t
    t3 = t2 * t
    return np.stack([2 * t3 - 3 * t2 + 1, t3 - 2 * t2 + t, -2 * t3 + 3 * t2, t3 - t2], axis=1)


def basis_derivatives(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """First and second derivatives of the Hermite basis at `t` -> two `(P, 4)`."""
    t2 = t * t
    d1 = np.stack([6 * t2 - 6 * t, 3 * t2 - 4 * t + 1, -6 * t2 + 6 * t, 3 * t2 - 2 * t], axis=1)
    d2 = np.stack([12 * t - 6, 6 * t - 4, -12 * t + 6, 6 * t - 2], axis=1)
    return d1, d2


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


def _indicator(rows: np.ndarray, n_rows: int):
    """Sparse (n_rows, P) matrix with a 1 at (rows[k], k): sums per-point rows into nodes."""
    from scipy.sparse import csr_matrix

    return csr_matrix((np.ones(len(rows)), (rows, np.arange(len(rows)))), shape=(n_rows, len(rows)))


def _blocks(lay: Layout, h: np.ndarray, metric: np.ndarray, data: np.ndarray, n_nodes: int):
    """Normal-equation blocks of sum_k (x_k - H(t_k))^T M_k (x_k - H(t_k)) for unknowns ordered
    per node as (value, tangent) x `dim` coordinates: A (G,b,b), B (G,b,b) (node g to g+1),
    R (G,b,1), b = 2 dim. `metric (P, dim, dim)` is M_k (weights included)."""
    dim = metric.shape[1]
    b = 2 * dim
    contr = (h[:, :, None, None, None] * h[:, None, None, :, None]) * metric[:, None, :, None, :]
    contr = contr.reshape(len(h), 4 * dim, 4 * dim)
    rhs = (h[:, :, None] * np.einsum("pij,pj->pi", metric, data)[:, None, :]).reshape(len(h), 4 * dim)
    sl, sr = _indicator(lay.span, n_nodes), _indicator(lay.span + 1, n_nodes)
    flat = lambda m: m.reshape(len(h), -1)  # noqa: E731
    A = (sl @ flat(contr[:, :b, :b]) + sr @ flat(contr[:, b:, b:])).reshape(n_nodes, b, b)
    B = (sl @ flat(contr[:, :b, b:])).reshape(n_nodes, b, b)
    R = (sl @ rhs[:, :b] + sr @ rhs[:, b:]).reshape(n_nodes, b, 1)
    return A, B, R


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


def evaluate(values, tangents, span, t, derivatives: bool = False):
    """Curve (and, if asked, its first two derivatives) at each point's span and parameter."""
    l, r = span, span + 1
    h = basis(t)
    terms = lambda b: b[:, 0:1] * values[l] + b[:, 1:2] * tangents[l] + b[:, 2:3] * values[r] + b[:, 3:4] * tangents[r]  # noqa: E731
    if not derivatives:
        return terms(h)
    d1, d2 = basis_derivatives(t)
    return terms(h), terms(d1), terms(d2)


def project(values, tangents, lay: Layout, x, t, steps: int) -> np.ndarray:
    """`steps` Newton steps on |x_k - C(t)|^2 / 2 within each point's own span (clamped to
    [0, 1]; Gauss-Newton where the second derivative does not make it convex)."""
    pos, tan = values[:, :3], tangents[:, :3]
    for _ in range(steps):
        c, dc, ddc = evaluate(pos, tan, lay.span, t, derivatives=True)
        r = x[:, :3] - c
        g = -np.einsum("ij,ij->i", r, dc)
        gn = np.einsum("ij,ij->i", dc, dc)
        h = gn - np.einsum("ij,ij->i", r, ddc)
        h = np.where(h > 1e-3 * gn, h, gn)
        t = np.clip(t - np.where(h > 0, g / np.where(h > 0, h, 1.0), 0.0), 0.0, 1.0)
    return t


def _roughness_blocks(n_nodes: int, lay: Layout, lam: np.ndarray, dim: int):
    """Blocks of lam_s int_0^1 |H_s''(t)|^2 dt for every span s (left node g = s)."""
    rough = np.kron(ROUGHNESS, np.eye(dim))  # slot-major, like `_blocks`
    b = 2 * dim
    w = np.where(lay.is_last_node, 0.0, lam)[:, None, None]
    A = w * rough[None, :b, :b]
    A[1:] += w[:-1] * rough[None, b:, b:]
    return A, w * rough[None, :b, b:]


def _metric(dc: np.ndarray, t: np.ndarray, w2: np.ndarray, beta: float) -> np.ndarray:
    """w^2 N^T N with N = I - (1 - beta) T T^T at inner points (tangent-distance residual), the
    full residual at span ends (a point projected onto an end lies beyond it)."""
    tang = dc / np.maximum(np.linalg.norm(dc, axis=1, keepdims=True), 1e-300)
    c = np.where((t > 0) & (t < 1), 1.0 - beta * beta, 0.0)
    m = np.eye(3)[None] - c[:, None, None] * tang[:, :, None] * tang[:, None, :]
    return w2[:, None, None] * m


def _solve(lay, h, metric, data, prior, mu, rough):
    n_nodes = len(lay.node_point)
    dim = data.shape[1]
    A, B, R = _blocks(lay, h, metric, data, n_nodes)
    idx = np.arange(2 * dim)
    A[:, idx, idx] += mu[:, None]
    R[:, :, 0] += mu[:, None] * prior
    if rough is not None:
        A += rough[0]
        B += rough[1]
    sol = solve_block_tridiagonal(A, B, R, lay.node_start, lay.node_count)[:, :, 0]
    return sol[:, :dim], sol[:, dim:]


def fit_chains(x, weight, lay: Layout, *, iterations: int = 3, project_steps: int = 2, ridge: float = 1e-3, beta=0.03, smooth: np.ndarray | None = None):
    """Fit every tube's chain for the node set of `lay`; returns (values (G,C), tangents
    (G,C), t (P,)) with `t` the points' projected parameters on the final chain.

    Positions: tangent-distance Gauss-Newton steps (`iterations`), each at the parameters
    projected onto the previous chain; radius (column 3): one linear fit at the final
    parameters. `smooth (G,)`: roughness weight per span (by its left node), or None.
    """
    n_nodes = len(lay.node_point)
    w2 = weight * weight
    values = x[lay.node_point].copy()
    tangents = chord_tangents(x, lay)
    # Ridge relative to the mean data weight of the tube.
    mean_w2 = np.bincount(lay.tube, weights=w2) / np.maximum(np.bincount(lay.tube), 1)
    mu = (ridge**2) * mean_w2[lay.tube[lay.node_point]]
    rough3 = _roughness_blocks(n_nodes, lay, smooth, 3) if smooth is not None else None
    rough1 = _roughness_blocks(n_nodes, lay, smooth, 1) if smooth is not None else None
    t = lay.t0
    eye = np.broadcast_to(w2[:, None, None] * np.eye(3)[None], (len(x), 3, 3))
    metric = eye  # the first step: point distance at chord-length parameters
    for it in range(iterations):
        h = basis(t)
        prior = np.concatenate([values[:, :3], tangents[:, :3]], axis=1)
        pos, tan = _solve(lay, h, metric, x[:, :3], prior, mu, rough3)
        values[:, :3], tangents[:, :3] = pos, tan
        t = project(values, tangents, lay, x, t, project_steps)
        if it + 1 < iterations:
            _, dc, _ = evaluate(pos, tan, lay.span, t, derivatives=True)
            metric = _metric(dc, t, w2, beta[min(it, len(beta) - 1)] if isinstance(beta, tuple) else beta)
    h = basis(t)
    one = w2[:, None, None] * np.ones((1, 1, 1))
    prior = np.stack([values[:, 3], tangents[:, 3]], axis=1)
    r, dr = _solve(lay, h, one, x[:, 3:4], prior, mu, rough1)
    values[:, 3], tangents[:, 3] = r[:, 0], dr[:, 0]
    return values, tangents, t


def errors(values, tangents, lay: Layout, x, t) -> tuple[np.ndarray, np.ndarray]:
    """Per point: distance to the curve point at its parameter (an upper bound of its
    distance to the curve) and radius error there."""
    c = evaluate(values, tangents, lay.span, t)
    return np.linalg.norm(x[:, :3] - c[:, :3], axis=1), np.abs(x[:, 3] - c[:, 3])
