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


_IU = np.triu_indices(6)
_LOW = np.tril_indices(6, -1)
_PAIRS_L, _PAIRS_R = ((0, 0), (0, 1), (1, 1)), ((2, 2), (2, 3), (3, 3))
_PAIRS_X = ((0, 2), (0, 3), (1, 2), (1, 3))


def _sym6(upper: np.ndarray) -> np.ndarray:
    """(G, 21) upper-triangle entries -> symmetric (G, 6, 6)."""
    m = np.zeros((len(upper), 6, 6))
    m[:, _IU[0], _IU[1]] = upper
    m[:, _LOW[0], _LOW[1]] = m[:, _LOW[1], _LOW[0]]
    return m


def _blocks(lay: Layout, h: np.ndarray, w2: np.ndarray, q: np.ndarray | None, data: np.ndarray, n_nodes: int):
    """Normal-equation blocks of sum_k (x_k - H(t_k))^T M_k (x_k - H(t_k)), M_k = w_k^2 I - q_k q_k^T,
    for 3-d data with unknowns ordered per node as (value xyz, tangent xyz): A (G,6,6),
    B (G,6,6) (node g to g+1), R (G,6,1). `q (P,3)` or None (point distance).

    The sums over each span's points are sparse products with span indicators, one per side,
    on the upper triangles only (the blocks are symmetric)."""
    P = len(h)
    hs = np.stack([h[:, i] * h[:, j] for i, j in _PAIRS_L + _PAIRS_R + _PAIRS_X], axis=1) * w2[:, None]  # (P, 10)
    v = w2[:, None] * data
    if q is not None:
        g = (h[:, :, None] * q[:, None, :]).reshape(P, 12)  # slot-major: (L value, L tangent, R value, R tangent) x xyz
        gl, gr = g[:, :6], g[:, 6:]
        cols_l = [gl[:, _IU[0]] * gl[:, _IU[1]], (gl[:, :, None] * gr[:, None, :]).reshape(P, 36)]
        cols_r = [gr[:, _IU[0]] * gr[:, _IU[1]]]
        v = v - q * np.einsum("pi,pi->p", q, data)[:, None]
    else:
        cols_l, cols_r = [np.zeros((P, 21)), np.zeros((P, 36))], [np.zeros((P, 21))]
    rhs = (h[:, :, None] * v[:, None, :]).reshape(P, 12)
    sl = _indicator(lay.span, n_nodes) @ np.concatenate(cols_l + [hs[:, [0, 1, 2, 6, 7, 8, 9]], rhs[:, :6]], axis=1)
    sr = _indicator(lay.span + 1, n_nodes) @ np.concatenate(cols_r + [hs[:, [3, 4, 5]], rhs[:, 6:]], axis=1)
    eye = np.eye(3)
    scalar = lambda c: np.kron(c.reshape(-1, 2, 2), eye[None])  # (G, 2, 2) per-slot scalars -> (G, 6, 6)  # noqa: E731
    ll = sl[:, 57:60]
    rr = sr[:, 21:24]
    A = -_sym6(sl[:, :21]) - _sym6(sr[:, :21])
    A += scalar(np.stack([ll[:, 0], ll[:, 1], ll[:, 1], ll[:, 2]], axis=1)) + scalar(np.stack([rr[:, 0], rr[:, 1], rr[:, 1], rr[:, 2]], axis=1))
    x = sl[:, 60:64]  # cross pairs (0,2), (0,3), (1,2), (1,3)
    B = -sl[:, 21:57].reshape(n_nodes, 6, 6) + scalar(x)
    R = (sl[:, 64:70] + sr[:, 24:30])[:, :, None]
    return A, B, R


def _blocks_scalar(lay: Layout, h: np.ndarray, w2: np.ndarray, data: np.ndarray, n_nodes: int):
    """`_blocks` for 1-d data (radius): A, B (G,2,2), R (G,2,1)."""
    hs = np.stack([h[:, i] * h[:, j] for i, j in _PAIRS_L + _PAIRS_R + _PAIRS_X], axis=1) * w2[:, None]
    rhs = h * (w2 * data[:, 0])[:, None]
    sl = _indicator(lay.span, n_nodes) @ np.concatenate([hs[:, [0, 1, 2, 6, 7, 8, 9]], rhs[:, :2]], axis=1)
    sr = _indicator(lay.span + 1, n_nodes) @ np.concatenate([hs[:, [3, 4, 5]], rhs[:, 2:]], axis=1)
    A = np.stack([sl[:, 0] + sr[:, 0], sl[:, 1] + sr[:, 1], sl[:, 1] + sr[:, 1], sl[:, 2] + sr[:, 2]], axis=1).reshape(n_nodes, 2, 2)
    B = sl[:, 3:7].reshape(n_nodes, 2, 2)
    R = (sl[:, 7:9] + sr[:, 3:5])[:, :, None]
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
    """Curve (and, if asked, its first two derivatives) at each point's span and parameter
    (power-basis coefficients per span, gathered once per point)."""
    p0, d0 = values[:-1], tangents[:-1]
    p1, d1 = values[1:], tangents[1:]
    c2 = 3 * (p1 - p0) - 2 * d0 - d1
    c3 = 2 * (p0 - p1) + d0 + d1
    a0, a1, a2, a3 = p0[span], d0[span], c2[span], c3[span]
    tt = t[:, None]
    c = a0 + tt * (a1 + tt * (a2 + tt * a3))
    if not derivatives:
        return c
    return c, a1 + tt * (2 * a2 + 3 * tt * a3), 2 * a2 + 6 * tt * a3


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


def _tangent_q(dc: np.ndarray, t: np.ndarray, w2: np.ndarray, beta: float) -> np.ndarray:
    """`q` with w^2 N^T N = w^2 I - q q^T, N = I - (1 - beta) T T^T at inner points (the
    tangent-distance residual); q = 0 at span ends (a point projected onto an end lies
    beyond it and keeps the full residual)."""
    tang = dc / np.maximum(np.linalg.norm(dc, axis=1, keepdims=True), 1e-300)
    c = np.where((t > 0) & (t < 1), 1.0 - beta * beta, 0.0)
    return tang * np.sqrt(w2 * c)[:, None]


def _solve(lay, blocks, prior, mu, rough):
    A, B, R = blocks
    b = A.shape[1]
    idx = np.arange(b)
    A[:, idx, idx] += mu[:, None]
    R[:, :, 0] += mu[:, None] * prior
    if rough is not None:
        A += rough[0]
        B += rough[1]
    sol = solve_block_tridiagonal(A, B, R, lay.node_start, lay.node_count)[:, :, 0]
    return sol[:, : b // 2], sol[:, b // 2 :]


def fit_chains(x, weight, lay: Layout, *, iterations: int = 3, project_steps: int = 2, ridge: float = 1e-3, beta=0.03, smooth: np.ndarray | None = None, warm=None):
    """Fit every tube's chain for the node set of `lay`; returns (values (G,C), tangents
    (G,C), t (P,)) with `t` the points' projected parameters on the final chain.

    Positions: the first step minimises point distances at chord-length parameters, the
    following ones tangent distances (`beta`: tangential weight, a number or one per step,
    the last repeating) at the parameters projected onto the previous chain; radius
    (column 3): one linear fit at the final parameters. `smooth (G,)`: roughness weight per
    span (by its left node), or None. `warm`: (values, tangents, t) of an earlier fit of
    the same node set to continue from (every step then minimises tangent distances).
    """
    n_nodes = len(lay.node_point)
    w2 = weight * weight
    if warm is None:
        values, tangents, t = x[lay.node_point].copy(), chord_tangents(x, lay), lay.t0
    else:
        values, tangents, t = (np.array(a, np.float64) for a in warm)
    # Ridge relative to the mean data weight of the tube.
    mean_w2 = np.bincount(lay.tube, weights=w2) / np.maximum(np.bincount(lay.tube), 1)
    mu = (ridge**2) * mean_w2[lay.tube[lay.node_point]]
    rough3 = _roughness_blocks(n_nodes, lay, smooth, 3) if smooth is not None else None
    rough1 = _roughness_blocks(n_nodes, lay, smooth, 1) if smooth is not None else None
    betas = beta if isinstance(beta, tuple) else (beta,)
    q = None  # the first step: point distance at chord-length parameters
    if warm is not None:
        _, dc, _ = evaluate(values[:, :3], tangents[:, :3], lay.span, t, derivatives=True)
        q = _tangent_q(dc, t, w2, betas[-1])
        betas = betas[-1:]
    for it in range(iterations):
        prior = np.concatenate([values[:, :3], tangents[:, :3]], axis=1)
        pos, tan = _solve(lay, _blocks(lay, basis(t), w2, q, x[:, :3], n_nodes), prior, mu, rough3)
        values[:, :3], tangents[:, :3] = pos, tan
        t = project(values, tangents, lay, x, t, project_steps)
        if it + 1 < iterations:
            _, dc, _ = evaluate(pos, tan, lay.span, t, derivatives=True)
            q = _tangent_q(dc, t, w2, betas[min(it, len(betas) - 1)])
    prior = np.stack([values[:, 3], tangents[:, 3]], axis=1)
    r, dr = _solve(lay, _blocks_scalar(lay, basis(t), w2, x[:, 3:4], n_nodes), prior, mu, rough1)
    values[:, 3], tangents[:, 3] = r[:, 0], dr[:, 0]
    return values, tangents, t


def errors(values, tangents, lay: Layout, x, t) -> tuple[np.ndarray, np.ndarray]:
    """Per point: distance to the curve point at its parameter (an upper bound of its
    distance to the curve) and radius error there."""
    c = evaluate(values, tangents, lay.span, t)
    return np.linalg.norm(x[:, :3] - c[:, :3], axis=1), np.abs(x[:, 3] - c[:, 3])
