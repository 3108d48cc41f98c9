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
from tubejax.testing import FAST_COMPILE_OPTIONS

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
    """distance, t, normal, colour and (last, no derivative) the segment, per ray."""
    return jnp.concatenate([res.distance[:, None], res.t[:, None], res.normal, res.color, res.segment[:, None].astype(res.distance.dtype)], axis=1)


def _with(tubes, **fields):
    return eqx.tree_at(lambda tb: [getattr(tb, k) for k in fields], tubes, [jnp.asarray(v) for v in fields.values()])


_JVP = {}


def _jvp_fn(method):
    """jit of `eqx.filter_jvp` of trace's outputs along a tangent `Tubes` and ray tangents
    (one compile per method): `(tubes, tangent, o, d, do, dd) -> (values, derivatives)`."""
    if method not in _JVP:
        out = lambda tb, o, d: _flat(tubejax.trace(o, d, tb, method=method))  # noqa: E731
        _JVP[method] = jax.jit(lambda tb, tan, o, d, do, dd: eqx.filter_jvp(out, (tb, o, d), (tan, do, dd)), compiler_options=FAST_COMPILE_OPTIONS)
    return _JVP[method]


def _tangent(tubes, **fields):
    """A tangent `Tubes`: the given fields, zeros elsewhere, no tangent for the indices."""
    zeros = {k: jnp.zeros_like(getattr(tubes, k)) for k in FIELDS}
    return tubejax.Tubes(segments=None, **{**zeros, **{k: jnp.asarray(v) for k, v in fields.items()}})


def _host(tubes, o, d, method, **fields):
    return np.asarray(_flat(tubejax.trace(o, d, _with(tubes, **fields), method=method, iterations=50)))


# The trace-level sweep runs the default `cubic`; `bisection` (the split's halves) with -m slow.
@pytest.fixture(scope="module", params=["cubic", pytest.param("bisection", marks=pytest.mark.slow)])
def case(request):
    tubes = bent_tubes()
    o, d = rays_at_tubes(tubes)
    return request.param, tubes, o, d


def test_forward_values_are_the_host_traces(case):
    """The in-program search finds what the host `trace` finds: the same segments, the same
    values up to the rounding of a differently compiled program."""
    method, tubes, o, d = case
    zero = jnp.zeros((R, 3))
    val, _ = _jvp_fn(method)(tubes, _tangent(tubes), jnp.asarray(o), jnp.asarray(d), zero, zero)
    host = np.asarray(_flat(tubejax.trace(o, d, tubes, method=method)))
    np.testing.assert_array_equal(np.asarray(val)[:, -1], host[:, -1])
    np.testing.assert_allclose(np.asarray(val), host, rtol=1e-12, atol=1e-12)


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
        tan = _tangent(tubes, **({name: v} if name in FIELDS else {}))
        do, dd = (jnp.asarray(v) if name == r else jnp.zeros((R, 3)) for r in RAYS)
        _, jv = _jvp_fn(method)(tubes, tan, jnp.asarray(o), jnp.asarray(d), do, dd)
        fd, smooth = directional_differences(host, values, k, v, H)
        ok = hit & smooth
        assert ok.sum() >= 0.95 * hit.sum(), (name, int(hit.sum() - ok.sum()))
        for out, sl in OUT.items():
            rel = relative_errors(np.asarray(jv)[ok, sl], fd[ok, sl])
            assert np.median(rel) <= 1e-6, (method, name, out, np.median(rel))
            assert rel.max() <= 1e-3, (method, name, out, rel.max())


_W = jnp.concatenate([jnp.arange(1.0, 9.0), jnp.zeros(1)])


def _loss(args, stats=None):
    """A weighted sum of every output of every ray that hits (misses have distance inf)."""
    tb, o, d = args
    res = tubejax.trace(o, d, tb, stats=stats)
    return jnp.sum(jnp.where(res.hit[:, None], _flat(res), 0.0) * _W)


_GRAD = {}


def _jit_grad(args):
    """The jitted `eqx.filter_grad` of `_loss` (one compile for the module)."""
    if "f" not in _GRAD:
        _GRAD["f"] = jax.jit(lambda args: eqx.filter_grad(_loss)(args), compiler_options=FAST_COMPILE_OPTIONS)
    return _GRAD["f"](args)


def test_filter_grad_returns_tubes_and_agrees_with_jvp():
    """`eqx.filter_grad` of a loss of `trace` gives a `Tubes` of gradients (and the rays'),
    jitted, and grad . v equals the jvp along a tangent `Tubes` and the rays."""
    tubes = bent_tubes()
    o, d = (jnp.asarray(a) for a in rays_at_tubes(tubes))
    w = _W
    g_tubes, g_o, g_d = _jit_grad((tubes, o, d))
    assert isinstance(g_tubes, tubejax.Tubes)
    rng = np.random.default_rng(2)
    vs = {k: rng.normal(0, 1, np.shape(getattr(tubes, k))) for k in FIELDS}
    vo, vd = rng.normal(0, 1, (R, 3)), rng.normal(0, 1, (R, 3))
    _, jv = _jvp_fn("cubic")(tubes, _tangent(tubes, **vs), o, d, jnp.asarray(vo), jnp.asarray(vd))
    lhs = sum(float(jnp.sum(getattr(g_tubes, k) * vs[k])) for k in FIELDS) + float(jnp.sum(g_o * vo) + jnp.sum(g_d * vd))
    np.testing.assert_allclose(lhs, float(jnp.sum(jv * w)), rtol=1e-9)


def test_eager_grad_searches_through_the_bvh():
    """Outside `jit` the values are known, so the host `trace` searches (through its BVH: it
    reports its candidates in `stats`); the gradients are those of the in-program search
    under `jit`, and finite on the misses (distance inf) among the rays."""
    tubes = bent_tubes()
    o, d = rays_at_tubes(tubes)
    o[:4] += 50.0  # four rays that miss everything
    o, d = jnp.asarray(o), jnp.asarray(d)
    stats = {}
    eager = eqx.filter_grad(lambda args: _loss(args, stats))((tubes, o, d))
    assert stats["candidates"] > 0
    assert not np.asarray(tubejax.trace(o, d, tubes).hit[:4]).any()
    jitted = _jit_grad((tubes, o, d))
    for a, b in zip(jax.tree_util.tree_leaves(eager), jax.tree_util.tree_leaves(jitted)):
        assert np.isfinite(np.asarray(a)).all()
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-9, atol=1e-9)
    np.testing.assert_array_equal(np.asarray(eager[1][:4]), 0.0)


@pytest.mark.slow  # a vmapped search compiles for a minute; the kernels' vmap is in the default suite
def test_vmap_over_ray_batches_in_float32():
    """vmap of the float32 value and gradient over two ray batches: the values are the host
    traces' (to float32 rounding), the gradients finite and float32."""
    t32 = bent_tubes(dtype=np.float32)
    o, d = rays_at_tubes(t32)
    ob, db = np.stack([o, o + 0.05]).astype(np.float32), np.stack([d, d[::-1]]).astype(np.float32)
    def value_and_grad(o, d):
        def loss(tb):
            res = tubejax.trace(o, d, tb)
            return jnp.sum(jnp.where(res.hit, res.distance, 0.0)) + jnp.sum(res.t) + jnp.sum(res.normal), res.distance

        grads, dist = eqx.filter_grad(loss, has_aux=True)(t32)
        return dist, grads

    f = jax.jit(jax.vmap(value_and_grad), compiler_options=FAST_COMPILE_OPTIONS)
    dist, grads = f(jnp.asarray(ob), jnp.asarray(db))
    for k in range(2):
        host = np.asarray(tubejax.trace(ob[k], db[k], t32).distance)
        np.testing.assert_allclose(np.asarray(dist[k]), host, rtol=1e-5)
    for k in FIELDS:
        x = np.asarray(getattr(grads, k))
        assert x.dtype == np.float32 and x.shape[0] == 2 and np.isfinite(x).all()


def test_bad_input_under_jit():
    """Shapes: `ValueError` while tracing. Values: equinox's runtime error naming the problem."""
    tubes = bent_tubes()
    o, d = (jnp.asarray(a) for a in rays_at_tubes(tubes))
    zero = jnp.zeros((R, 3))
    with pytest.raises(ValueError, match=r"shape \(R, 3\)"):
        _jvp_fn("cubic")(tubes, _tangent(tubes), o[:, :2], d[:, :2], zero[:, :2], zero[:, :2])
    bad = eqx.tree_at(lambda tb: tb.position, tubes, tubes.position.at[4, 1].set(jnp.nan))
    with pytest.raises(Exception, match="position of a node is not finite"):
        jax.block_until_ready(_jvp_fn("cubic")(bad, _tangent(tubes), o, d, zero, zero))
    neg = eqx.tree_at(lambda tb: tb.radius, tubes, tubes.radius.at[2].set(-0.1))
    with pytest.raises(Exception, match="radius is negative"):
        jax.block_until_ready(_jvp_fn("cubic")(neg, _tangent(tubes), o, d, zero, zero))
