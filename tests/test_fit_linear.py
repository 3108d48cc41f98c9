"""The fitter's linear algebra (tubejax.fit._linear) against dense float64 references.

The normal equations are assembled per span by batched products and solved by block Thomas
elimination across many tubes at once; here both are compared with the textbook route
(an explicit design matrix, `numpy.linalg.solve` on the dense normal matrix) on random
chains, with stated tolerances.
"""

import numpy as np

from tubejax.fit import _linear as L


def random_batch(rng, counts, nodes_every=5):
    """Random flat batch: tube k has counts[k] points on a wavy line, a node every few points."""
    xs, start, node = [], [0], []
    for k in counts:
        s = np.linspace(0, 1, k)
        p = np.stack([s * 10, np.sin(3 * s) + 0.01 * rng.normal(size=k), np.cos(2 * s), 0.2 + 0.05 * s], axis=1)
        xs.append(p)
        start.append(start[-1] + k)
        m = np.zeros(k, bool)
        m[:: nodes_every] = True
        m[-1] = True
        node.append(m)
    return np.concatenate(xs), np.array(start), np.concatenate(node)


def dense_normal(lay, t, w2, q, data):
    """Dense normal matrix and right-hand side of one tube set: unknowns per node (value xyz,
    tangent xyz), residual rows N_k (x_k - H(t_k)) with N_k^T N_k = w^2 I - q q^T."""
    g = len(lay.node_point)
    h = L.basis(t)
    rows, rhs = [], []
    for k in range(len(t)):
        s = lay.span[k]
        a = np.zeros((3, 6 * g))
        for slot, (node, role) in enumerate(((s, 0), (s, 1), (s + 1, 0), (s + 1, 1))):
            a[:, 6 * node + 3 * role : 6 * node + 3 * role + 3] += h[k, slot] * np.eye(3)
        m = w2[k] * np.eye(3) - (np.outer(q[k], q[k]) if q is not None else 0)
        rows.append(a.T @ m @ a)
        rhs.append(a.T @ m @ data[k])
    return sum(rows), sum(rhs)


def test_blocks_match_dense_assembly():
    rng = np.random.default_rng(0)
    x, start, node = random_batch(rng, [13, 9])
    lay = L.Layout(x, start, node)
    t = rng.uniform(0, 1, len(x))
    w2 = rng.uniform(0.5, 2.0, len(x))
    q = rng.normal(size=(len(x), 3)) * 0.3
    for qq in (None, q):
        A, B, R = L._blocks(lay, L.basis(t), w2, qq, x[:, :3], len(lay.node_point))
        dense, rhs = dense_normal(lay, t, w2, qq, x[:, :3])
        g = len(lay.node_point)
        for i in range(g):
            np.testing.assert_allclose(A[i], dense[6 * i : 6 * i + 6, 6 * i : 6 * i + 6], rtol=1e-12, atol=1e-12)
            np.testing.assert_allclose(R[i, :, 0], rhs[6 * i : 6 * i + 6], rtol=1e-12, atol=1e-12)
            if i + 1 < g and not lay.is_last_node[i]:
                np.testing.assert_allclose(B[i], dense[6 * i : 6 * i + 6, 6 * i + 6 : 6 * i + 12], rtol=1e-12, atol=1e-12)


def test_block_thomas_matches_dense_solve():
    rng = np.random.default_rng(1)
    counts = np.array([5, 1, 3, 7])  # nodes per tube, in any order
    starts = np.r_[0, np.cumsum(counts)[:-1]]
    g, b = int(counts.sum()), 6
    A = np.zeros((g, b, b))
    B = np.zeros((g, b, b))
    R = rng.normal(size=(g, b, 2))
    dense = np.zeros((g * b, g * b))
    for s, n in zip(starts, counts):
        for i in range(s, s + n):
            m = rng.normal(size=(b, b))
            A[i] = m @ m.T + b * np.eye(b)
            dense[i * b : i * b + b, i * b : i * b + b] = A[i]
            if i + 1 < s + n:
                B[i] = 0.5 * rng.normal(size=(b, b))
                dense[i * b : i * b + b, (i + 1) * b : (i + 2) * b] = B[i]
                dense[(i + 1) * b : (i + 2) * b, i * b : i * b + b] = B[i].T
        if n:
            B[s + n - 1] = rng.normal(size=(b, b))  # a tube's last coupling is ignored
    x = L.solve_block_tridiagonal(A, B, R, starts, counts)
    ref = np.linalg.solve(dense, R.reshape(g * b, 2)).reshape(g, b, 2)
    np.testing.assert_allclose(x, ref, rtol=1e-10, atol=1e-10)


def test_fit_chains_reproduces_exact_hermite_chain():
    # Points sampled from a 3-node chain at the node set's own spans: the fit reaches the
    # chain (every point within 1e-4 of the curve) in a few Gauss-Newton steps.
    from tubejax._split import hermite_eval

    p = np.array([[0, 0, 0], [1.0, 0.6, 0.2], [2.2, 0.1, -0.3]])
    d = np.array([[1.0, 1.2, 0.0], [1.1, -0.5, -0.2], [0.9, -0.4, 0.5]])
    t = np.linspace(0, 1, 21)[:-1]
    pts = np.concatenate([hermite_eval(p[i], d[i], p[i + 1], d[i + 1], t[:, None]) for i in range(2)] + [p[-1:]])
    x = np.c_[pts, np.full(len(pts), 0.1)]
    node = np.zeros(len(x), bool)
    node[[0, 20, 40]] = True
    lay = L.Layout(x, np.array([0, len(x)]), node)
    v, dv, tt = L.fit_chains(x, np.full(len(x), 1.0), lay, iterations=30, beta=0.03)
    dist, rerr = L.errors(v, dv, lay, x, tt)
    assert dist.max() < 1e-4 and rerr.max() < 1e-9
