"""`tubejax.trace` under `jax.jit` / `jax.jvp` / `eqx.filter_grad` / `jax.vmap`.

Reference: central differences, float64, of the host `trace` itself at 50 iterations, along a
random direction in each `Tubes` field and in the rays, on random bent, coloured tubes; the
derivative runs at the method's default count. Rays that hit near a tie between segments or
a silhouette (where trace's outputs jump within the difference step) are recognised by their
one-sided differences disagreeing, and must be rare.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import tubejax
from tubejax.methods import get_method

from helpers import directional_differences, relative_errors

FIELDS = ["position", "radius", "tangent", "radius_tangent", "color", "color_tangent"]
RAYS = ["origins", "directions"]
OUT = {"distance": slice(0, 1), "t": slice(1, 2), "normal": slice(2, 5), "color": slice(5, 8)}
R = 64
H = 1e-6


def bent_tubes(seed=0, dtype=np.float64):
    """Three coloured tubes of three nodes, bent, radii 0.15..0.3 varying along them."""
    rng = np.random.default_rng(seed)
    lines, radii, colors = [], [], []
    for k in range(3):
        start = rng.normal(0, 1.5, 3)
        steps = rng.normal(0, 1, (2, 3))
        steps[1] = 0.6 * steps[0] + 0.8 * steps[1]  # bent, not folded back
        lines.append(start + np.concatenate([np.zeros((1, 3)), np.cumsum(steps, 0)]))
        radii.append(rng.uniform(0.15, 0.3, 3))
        colors.append(rng.uniform(0, 1, (3, 3)))
    return tubejax.Tubes.from_polylines(lines, radii, colors, dtype=dtype)


def rays_at_tubes(tubes, seed=1):
    """R rays: most aimed within 0.5 r of random curve points from 3..6 away, 8 from inside."""
    from tubejax.reference import Segments

    rng = np.random.default_rng(seed)
    seg = Segments.from_tubes(tubes, rng.integers(0, tubes.num_segments, R))
    t = rng.uniform(0.1, 0.9, (R, 1))
    p, r = seg.position(t)[:, 0], seg.radius(t)[:, 0]
    d = rng.normal(0, 1, (R, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    o = p + rng.normal(0, 0.3, (R, 3)) * r[:, None] - rng.uniform(3, 6, (R, 1)) * d
    o[-8:] = p[-8:] + rng.normal(0, 0.15, (8, 3)) * r[-8:, None]
    return o, d


def _flat(res):
    return jnp.concatenate([res.distance[:, None], res.t[:, None], res.normal, res.color], axis=1)


def _with(tubes, **fields):
    return eqx.tree_at(lambda tb: [getattr(tb, k) for k in fields], tubes, [jnp.asarray(v) for v in fields.values()])


_JVP = {}


def _jvp_fn(method):
    """jit of the jvp of trace's outputs in every float field and the rays (one compile)."""
    if method not in _JVP:

        def out(tubes, values):
            o, d = values[-2:]
            return _flat(tubejax.trace(o, d, _with(tubes, **dict(zip(FIELDS, values[:-2]))), method=method))

        _JVP[method] = jax.jit(lambda tubes, values, tangents: jax.jvp(lambda *v: out(tubes, v), values, tangents))
    return _JVP[method]


def _host(tubes, o, d, method, **fields):
    return np.asarray(_flat(tubejax.trace(o, d, _with(tubes, **fields), method=method, iterations=50)))


@pytest.fixture(scope="module", params=["cubic", "bisection"])
def case(request):
    tubes = bent_tubes()
    o, d = rays_at_tubes(tubes)
    return request.param, tubes, o, d


def test_forward_values_are_the_host_traces(case):
    method, tubes, o, d = case
    values = tuple(getattr(tubes, k) for k in FIELDS) + (jnp.asarray(o), jnp.asarray(d))
    val, _ = _jvp_fn(method)(tubes, values, tuple(jnp.zeros_like(v) for v in values))
    host = tubejax.trace(o, d, tubes, method=method)
    np.testing.assert_array_equal(np.asarray(val), np.asarray(_flat(host)))


def test_derivatives_match_central_differences_of_trace(case):
    """Every Tubes field and both ray arrays, every output: median relative error <= 1e-6,
    none above 1e-3 outside the rays that are not smooth at the step (<= 5%)."""
    method, tubes, o, d = case
    names = FIELDS + RAYS
    values = tuple(np.asarray(getattr(tubes, k)) for k in FIELDS) + (o, d)
    hit = np.asarray(tubejax.trace(o, d, tubes, method=method).hit)
    assert hit.mean() > 0.85
    rng = np.random.default_rng(11)

    def host(*vals):
        return _host(tubes, vals[-2], vals[-1], method, **dict(zip(FIELDS, vals[:-2])))

    for k, name in enumerate(names):
        v = rng.normal(0, 1, values[k].shape)
        tangents = tuple(v if j == k else np.zeros_like(x) for j, x in enumerate(values))
        _, jv = _jvp_fn(method)(tubes, tuple(jnp.asarray(x) for x in values), tuple(jnp.asarray(x) for x in tangents))
        fd, smooth = directional_differences(host, values, k, v, H)
        ok = hit & smooth
        assert ok.sum() >= 0.95 * hit.sum(), (name, int(hit.sum() - ok.sum()))
        for out, sl in OUT.items():
            rel = relative_errors(np.asarray(jv)[ok, sl], fd[ok, sl])
            assert np.median(rel) <= 1e-6, (method, name, out, np.median(rel))
            assert rel.max() <= 1e-3, (method, name, out, rel.max())


def test_filter_grad_returns_tubes_and_agrees_with_jvp():
    """`eqx.filter_grad` of a loss of `trace` gives a `Tubes` of gradients (and the rays'),
    jitted, and grad . v equals the jvp along a tangent `Tubes` for every field."""
    tubes = bent_tubes()
    o, d = rays_at_tubes(tubes)
    w = jnp.arange(1.0, 9.0)

    def loss(tb, o, d):
        return jnp.sum(_flat(tubejax.trace(o, d, tb)) * w)

    g_tubes, g_o, g_d = eqx.filter_jit(eqx.filter_grad(lambda args: loss(*args)))((tubes, jnp.asarray(o), jnp.asarray(d)))
    assert isinstance(g_tubes, tubejax.Tubes)
    rng = np.random.default_rng(2)
    vs = {k: rng.normal(0, 1, np.shape(getattr(tubes, k))) for k in FIELDS}
    tangent = tubejax.Tubes(segments=None, **{k: jnp.asarray(v) for k, v in vs.items()})  # no tangent for the indices
    _, jv = eqx.filter_jvp(lambda tb: loss(tb, o, d), (tubes,), (tangent,))
    lhs = sum(float(jnp.sum(getattr(g_tubes, k) * vs[k])) for k in FIELDS)
    np.testing.assert_allclose(lhs, float(jv), rtol=1e-9)
    assert np.isfinite(np.asarray(g_o)).all() and np.isfinite(np.asarray(g_d)).all()


def test_vmap_over_ray_batches_and_float32():
    """vmap of trace over two ray batches equals two host traces; float32 runs, grads finite."""
    tubes = bent_tubes()
    o, d = rays_at_tubes(tubes)
    ob, db = np.stack([o, o + 0.05]), np.stack([d, d[::-1]])
    dist = jax.jit(jax.vmap(lambda o, d: tubejax.trace(o, d, tubes).distance))(ob, db)
    for k in range(2):
        np.testing.assert_array_equal(np.asarray(dist[k]), np.asarray(tubejax.trace(ob[k], db[k], tubes).distance))
    t32 = bent_tubes(dtype=np.float32)
    g = eqx.filter_jit(eqx.filter_grad(lambda tb: jnp.sum(_flat(tubejax.trace(o, d, tb)))))(t32)
    for k in FIELDS:
        x = np.asarray(getattr(g, k))
        assert x.dtype == np.float32 and np.isfinite(x).all()


def test_bad_input_under_jit():
    tubes = bent_tubes()
    o, d = rays_at_tubes(tubes)
    with pytest.raises(ValueError, match=r"shape \(R, 3\)"):
        eqx.filter_grad(lambda tb: jnp.sum(tubejax.trace(o[:, :2], d[:, :2], tb).distance))(tubes)
    bad = _with(tubes, position=np.asarray(tubes.position).copy())
    bad = eqx.tree_at(lambda tb: tb.position, bad, bad.position.at[4, 1].set(jnp.nan))
    with pytest.raises(Exception, match="position of node 4 is not finite"):
        jax.block_until_ready(eqx.filter_jit(eqx.filter_grad(lambda tb: jnp.sum(tubejax.trace(o, d, tb).distance)))(bad))
    assert get_method("cubic").control_points == 4
