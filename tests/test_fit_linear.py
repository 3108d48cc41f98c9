"""The fitter's linear algebra (tubejax.fit._linear) against dense float64 references.

The normal equations are assembled per span (one `np.add.reduceat` over the points) into one
banded matrix for many tubes at once and solved by banded Cholesky; here both are compared
with the textbook route (an explicit design matrix, `numpy.linalg.solve` on the dense normal
matrix) on random chains, with stated tolerances.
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
    h = L.basis(t).T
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


def band_to_dense(band):
    """Symmetric matrix from LAPACK lower band storage (band[i - j, j] = A[i, j])."""
    n = band.shape[1]
    out = np.zeros((n, n))
    for d in range(band.shape[0]):
        j = np.arange(n - d)
        out[j + d, j] = band[d, : n - d]
        out[j, j + d] = band[d, : n - d]
    return out


def test_banded_normal_equations_match_dense_assembly_and_solve():
    rng = np.random.default_rng(0)
    x, start, node = random_batch(rng, [13, 9, 4])
    lay = L.Layout(x, start, node)
    t = rng.uniform(0, 1, len(x))
    w2 = rng.uniform(0.5, 2.0, len(x))
    q = rng.normal(size=(len(x), 3)) * 0.3
    g = len(lay.node_point)
    mu = rng.uniform(0.1, 1.0, g)
    prior = rng.normal(size=(g, 6, 1))
    for qq in (None, q):
        h = L.basis(t)
        qt = None if qq is None else qq.T
        band = L._banded_normal(lay.span, h, L._metric(w2, qt), 3, g)
        mx = w2 * x[:, :3].T - (0 if qt is None else qt * (qt * x[:, :3].T).sum(0))
        rhs = L._banded_rhs(lay.span, h, mx[:, None], g)
        dense, ref_rhs = dense_normal(lay, t, w2, qq, x[:, :3])
        # Tubes do not couple: the dense matrix is block diagonal by tube, which the band holds too.
        np.testing.assert_allclose(band_to_dense(band), dense, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(rhs.reshape(-1), ref_rhs, rtol=1e-12, atol=1e-12)
        sol = L._solve(band.copy(), rhs, prior, mu)
        ridge = np.repeat(mu, 6)
        ref = np.linalg.solve(dense + np.diag(ridge), ref_rhs + ridge * prior.reshape(-1))
        np.testing.assert_allclose(sol.reshape(-1), ref, rtol=1e-9, atol=1e-10)


def test_scalar_attribute_fit_in_any_span_order_matches_dense_least_squares():
    # Radius and colours: one banded matrix, several columns; points need not be in span order.
    rng = np.random.default_rng(1)
    x, start, node = random_batch(rng, [11, 7])
    lay = L.Layout(x, start, node)
    t = rng.uniform(0, 1, len(x))
    data = rng.normal(size=(len(x), 2))
    w2 = rng.uniform(0.5, 2.0, len(x))
    order = rng.permutation(len(x))
    shuffled = type("Lay", (), dict(span=lay.span[order], tube=lay.tube[order], node_tube=lay.node_tube))
    g = len(lay.node_point)
    zero = np.zeros((g, 2))
    value, tangent = L.fit_attribute(shuffled, t[order], data[order], w2[order], zero, zero, ridge=1e-3)
    # Reference: explicit design matrix, unknowns (value, tangent) per node, ridge towards 0.
    h = L.basis(t).T
    design = np.zeros((len(x), 2 * g))
    for k, s in enumerate(lay.span):
        design[k, [2 * s, 2 * s + 1, 2 * s + 2, 2 * s + 3]] = h[k]
    mean_w2 = np.bincount(lay.tube, weights=w2) / np.bincount(lay.tube)
    ridge = np.repeat(1e-6 * mean_w2[lay.node_tube], 2)
    ref = np.linalg.solve(design.T @ (w2[:, None] * design) + np.diag(ridge), design.T @ (w2[:, None] * data))
    np.testing.assert_allclose(np.stack([value, tangent], axis=1).reshape(2 * g, 2), ref, rtol=1e-9, atol=1e-10)


def test_fit_chains_reproduces_exact_hermite_chain():
    # Points sampled from a 3-node chain at the node set's own spans: the fit reaches the
    # chain (every point within 1e-4 of the curve) in a few Gauss-Newton steps.
    from tubejax import hermite_eval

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
