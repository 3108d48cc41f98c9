"""Derivatives of one ray / piece hit (`tubejax.differentiable`, `tubejax.reevaluate`).

Reference: central differences, float64, of the same method's kernel at 60 iterations (t* to
rounding), along a random direction per input; the derivative under test runs the kernel at
its default count (8 or 10), so it must not depend on the search. Cases: interior hits (rays
aimed within 0.6 r of the centre curve), end-sphere hits (rays aimed into the end cap along
the end tangent: t* exactly 0 or 1), rays from inside (exits). The documented degenerate set
(where the outputs are not smooth at the difference step: a jump of the winner or of the
interval, a ray at the silhouette) is recognised by the one-sided differences disagreeing,
and must be rare.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import tubejax
from tubejax.methods import get_method
from tubejax.testing import FAST_COMPILE_OPTIONS, bezier_pieces, realistic_segments, stability_catalogue

from helpers import directional_differences, relative_errors

METHODS = ["bisection", "newton", "itp", "quartic", "cubic"]
# The default suite sweeps the paper's kernel and the default; the other shared-pipeline
# methods run with `-m slow` (same code path after the kernel: only the search differs).
SWEEP = [m if m in ("bisection", "cubic") else pytest.param(m, marks=pytest.mark.slow) for m in METHODS]
ARGS = ["origin", "direction", "control", "control_radius", "control_color"]
FIELDS = {"distance": slice(0, 1), "t": slice(1, 2), "normal": slice(2, 5), "color": slice(5, 8)}
N = 96  # rays per case set: 48 interior, 24 end spheres, 24 from inside
H = 1e-6
REFERENCE_ITERATIONS = 60


def _flat(h):
    return jnp.concatenate([h.distance[..., None], h.t[..., None], h.normal, h.color], axis=-1)


def _bezier(ctrl, t):
    """De Casteljau, numpy: `ctrl (n, K, ...)` at `t (n,)`."""
    pts = list(np.moveaxis(ctrl, 1, 0))
    tt = t.reshape((-1,) + (1,) * (ctrl.ndim - 2))
    while len(pts) > 1:
        pts = [(1 - tt) * a + tt * b for a, b in zip(pts[:-1], pts[1:])]
    return pts[0]


def cases(control_points, seed=0):
    """`(origin, direction, control, radius, color, kind)` for N rays, one piece each (the
    first half of a realistic segment, or the whole cubic)."""
    rng = np.random.default_rng(seed)
    seg = realistic_segments(N, seed=seed + 1, radius=(0.1, 0.3))
    ctrl, rad, _, _ = bezier_pieces(seg, control_points)
    ctrl, rad = ctrl[:, 0], rad[:, 0]
    col = rng.uniform(0, 1, ctrl.shape)
    kind = np.array(["interior"] * 48 + ["end"] * 24 + ["inside"] * 24)
    t = rng.uniform(0.15, 0.85, N)
    p, r = _bezier(ctrl, t), _bezier(rad, t)
    d = rng.normal(0, 1, (N, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    target = p + rng.normal(0, 1, (N, 3)) * (0.35 * r)[:, None]
    o = target - rng.uniform(2, 5, N)[:, None] * d
    # End spheres: along the end tangent into the cap, from outside.
    for idx, c, tan, rr in ((np.arange(48, 60), ctrl[:, 0], ctrl[:, 0] - ctrl[:, 1], rad[:, 0]), (np.arange(60, 72), ctrl[:, -1], ctrl[:, -1] - ctrl[:, -2], rad[:, -1])):
        u = -tan[idx] / np.linalg.norm(tan[idx], axis=1, keepdims=True)  # into the piece
        dd = u + rng.normal(0, 0.15, u.shape)
        dd /= np.linalg.norm(dd, axis=1, keepdims=True)
        tgt = c[idx] - 0.5 * rr[idx, None] * u + rng.normal(0, 0.15, u.shape) * rr[idx, None]
        d[idx], o[idx] = dd, tgt - 3.0 * dd
    inside = np.arange(72, N)
    o[inside] = p[inside] + rng.normal(0, 0.15, (24, 3)) * r[inside, None]
    return o, d, ctrl, rad, col, kind


_JVP = {}


def _jvp_fn(name):
    """jit(vmap(jvp)) of the differentiable kernel at the method's default count (one compile)."""
    if name not in _JVP:
        f = tubejax.differentiable(name)
        one = lambda args, tangents: jax.jvp(lambda *a: _flat(f(*a)), args, tangents)  # noqa: E731
        _JVP[name] = jax.jit(jax.vmap(one), compiler_options=FAST_COMPILE_OPTIONS)
    return _JVP[name]


_KERNEL = {}


def _kernel_fn(name):
    """jit(vmap) of the method's kernel with the iteration count as an argument (one compile
    serves the reference at REFERENCE_ITERATIONS and the default count)."""
    if name not in _KERNEL:
        m = get_method(name)
        one = lambda o, d, c, r, col, it: _flat(m.intersect(o, d, c, r, col, iterations=it))  # noqa: E731
        f = jax.jit(jax.vmap(one, in_axes=(0, 0, 0, 0, 0, None)), compiler_options=FAST_COMPILE_OPTIONS)
        _KERNEL[name] = lambda *a, it=REFERENCE_ITERATIONS: f(*a, jnp.int32(it))
    return _KERNEL[name]


@pytest.fixture(scope="module", params=SWEEP)
def method_case(request):
    name = request.param
    args = cases(get_method(name).control_points, seed=METHODS.index(name))
    return name, args


def test_forward_values_are_the_kernels(method_case):
    """The kernel's values (at its default count), up to the rounding of XLA fusing the two
    programs differently (a few ulp)."""
    name, (o, d, c, r, col, _) = method_case
    ref = _kernel_fn(name)(o, d, c, r, col, it=get_method(name).default_iterations)
    zeros = tuple(np.zeros_like(a) for a in (o, d, c, r, col))
    val, _ = _jvp_fn(name)((o, d, c, r, col), zeros)
    np.testing.assert_allclose(np.asarray(val), np.asarray(ref), rtol=4e-16, atol=4e-16)


def test_derivatives_match_central_differences(method_case):
    """Every input, every output, interior / end-sphere / inside rays: median relative error
    <= 1e-6, none above 1e-3 outside the degenerate set (<= 4% of the rays)."""
    name, (o, d, c, r, col, kind) = method_case
    args = (o, d, c, r, col)
    kernel = _kernel_fn(name)
    hit = np.asarray(kernel(*args))[:, 0] < 1e30
    t_ref = np.asarray(kernel(*args))[:, 1]
    assert hit.mean() > 0.9
    ends = (t_ref == 0.0) | (t_ref == 1.0)
    assert ends[kind == "end"].mean() > 0.7
    # Groups by what was hit: an end sphere (t* exactly 0 or 1), an exit (from inside), else interior.
    kind = np.where(kind == "inside", "inside", np.where(ends, "end", "interior"))
    assert min((hit & (kind == g)).sum() for g in ("interior", "end", "inside")) >= 15
    rng = np.random.default_rng(7)
    for k, arg in enumerate(ARGS):
        v = rng.normal(0, 1, args[k].shape)
        tangents = tuple(v if j == k else np.zeros_like(a) for j, a in enumerate(args))
        _, jv = _jvp_fn(name)(args, tangents)
        fd, smooth = directional_differences(kernel, args, k, v, H)
        for field, sl in FIELDS.items():
            rel = relative_errors(np.asarray(jv)[:, sl], fd[:, sl])
            ok = hit & smooth
            assert ok.sum() >= 0.96 * hit.sum(), (arg, field, int(hit.sum() - ok.sum()))
            for group in ("interior", "end", "inside"):
                sel = ok & (kind == group)
                assert np.median(rel[sel]) <= 1e-6, (name, arg, field, group, np.median(rel[sel]))
                assert rel[sel].max() <= 1e-3, (name, arg, field, group, rel[sel].max(), np.flatnonzero(sel)[np.argmax(rel[sel])])
        if arg in ("control", "control_radius", "origin"):
            # End spheres: t stays put (the sphere's own formula moves only the distance).
            e = hit & ends
            np.testing.assert_array_equal(np.asarray(jv)[e, 1], 0.0)


ROWS = 512  # every batch of the gradient tests is padded to this many rays (one compile each)


def _loss(f):
    weights = jnp.arange(1.0, 9.0)
    return lambda *a: jnp.sum(_flat(f(*a)) * weights)


_GRAD = {}


def _grad_rows(name, *args):
    """jit(vmap(grad)) of a weighted sum of every output, per ray, in the inputs' dtype;
    batches padded to ROWS (one compile per method and dtype)."""
    dtype = args[0].dtype
    if (name, dtype) not in _GRAD:
        g = jax.vmap(jax.grad(_loss(tubejax.differentiable(name)), argnums=(0, 1, 2, 3, 4)))
        _GRAD[name, dtype] = jax.jit(g, compiler_options=FAST_COMPILE_OPTIONS)
    n = args[0].shape[0]
    assert n <= ROWS
    pad = [np.concatenate([a, np.repeat(a[-1:], ROWS - n, axis=0)]) for a in args]
    return tuple(np.asarray(x)[:n] for x in _GRAD[name, dtype](*pad))


def test_reverse_mode_jit_and_vmap_agree_with_forward_mode():
    """jit(grad) of a scalar loss, vmapped over rays, equals the forward-mode directional
    derivative: grad . v == jvp(v) for every input."""
    name = "cubic"
    args = cases(4, seed=METHODS.index(name))[:5]
    grads = _grad_rows(name, *args)
    rng = np.random.default_rng(3)
    vs = tuple(rng.normal(0, 1, a.shape) for a in args)
    _, jv = _jvp_fn(name)(args, vs)
    lhs = sum(np.sum((g * v).reshape(N, -1), axis=1) for g, v in zip(grads, vs))
    rhs = np.asarray(jv) @ np.arange(1.0, 9.0)
    np.testing.assert_allclose(lhs, rhs, rtol=1e-9, atol=1e-9)


def _catalogue_rows(control_points):
    """The stability catalogue as rows (ray, piece), colour = control points, with its case names."""
    rows, names = [], []
    for case, (seg, o, d, _) in stability_catalogue(24, seed=0).items():
        ctrl, rad, _, _ = bezier_pieces(seg, control_points)
        p = ctrl.shape[1]
        rows.append((np.repeat(o, p, 0), np.repeat(d, p, 0), ctrl.reshape(-1, control_points, 3), rad.reshape(-1, control_points)))
        names += [case] * (o.shape[0] * p)
    o, d, c, r = (np.concatenate(x) for x in zip(*rows))
    return (o, d, c, r, c), np.array(names)


@pytest.mark.parametrize(
    "name, dtype",
    [("cubic", np.float32), ("cubic", np.float64), ("bisection", np.float32), pytest.param("bisection", np.float64, marks=pytest.mark.slow)],
)
def test_no_nan_on_the_stability_catalogue(name, dtype):
    """Every hard case (grazing, along the axis, zero length, collinear, radius > curvature
    radius, radius to zero, strongly varying radius, origin inside, far camera, offset 1e4),
    float32 and float64: every gradient finite, with the right dtype."""
    args, names = _catalogue_rows(get_method(name).control_points)
    grads = _grad_rows(name, *(a.astype(dtype) for a in args))
    for g in grads:
        assert g.dtype == dtype
        bad = ~np.isfinite(g.reshape(g.shape[0], -1)).all(axis=1)
        assert not bad.any(), sorted(set(names[bad]))


def test_float32_random_cases_finite_and_close():
    """float32 on the random cases: finite, and within 2e-2 (median 1e-3) of float64."""
    name = "cubic"
    args = cases(4, seed=METHODS.index(name))[:5]
    g64 = _grad_rows(name, *args)
    g32 = _grad_rows(name, *(a.astype(np.float32) for a in args))
    for a, b in zip(g32, g64):
        assert np.isfinite(a).all()
        rel = relative_errors(a.reshape(N, -1), b.reshape(N, -1))
        assert np.median(rel) < 1e-3 and np.percentile(rel, 90) < 2e-2, (np.median(rel), np.percentile(rel, 90))


def test_distance_derivative_matches_the_independent_reference():
    """`cubic` at its default 8 halvings against central differences of `tubejax.reference`
    (float64 brute force of the cubic tube, no shared code), moving the inner control points."""
    from tubejax import reference

    args = cases(4, seed=METHODS.index("cubic"))
    o, d, c, r, col, kind = args
    tan = np.zeros_like(c)
    tan[:, 1:3] = np.random.default_rng(5).normal(0, 1, (N, 2, 3))
    zeros = [np.zeros_like(a) for a in (o, d, c, r, col)]
    zeros[2] = tan
    _, jv = _jvp_fn("cubic")((o, d, c, r, col), tuple(zeros))

    def ref(cc):
        seg = reference.Segments(cc[:, 0], 3 * (cc[:, 1] - cc[:, 0]), cc[:, 3], 3 * (cc[:, 3] - cc[:, 2]), r[:, 0], 3 * (r[:, 1] - r[:, 0]), r[:, 3], 3 * (r[:, 3] - r[:, 2]))
        return reference.intersect_pairs(o, d, seg)["distance"]

    sel = kind == "interior"
    fd = (ref(c + 1e-6 * tan) - ref(c - 1e-6 * tan)) / 2e-6
    rel = relative_errors(np.asarray(jv)[sel, :1], fd[sel, None])
    assert np.median(rel) <= 1e-6 and rel.max() <= 1e-4, (np.median(rel), rel.max())


def test_unknown_method_and_bad_piece_are_value_errors():
    with pytest.raises(ValueError, match="unknown intersection method"):
        tubejax.differentiable("nope")
    with pytest.raises(ValueError, match="3 or 4 control points"):
        tubejax.bezier_jet(jnp.zeros((5, 3)), jnp.float64(0.5))
