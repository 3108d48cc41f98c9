"""Every method against the float64 reference on random cases (bounds stated per method),
the registry, `trace(method=...)` and `tubejax trace --method`."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import tubejax
from tubejax import reference, testing
from tubejax.bench import random_pairs
from tubejax.methods import METHODS, adaptive, adaptive_iterations, get_method, min_iterations_for
from tubejax.methods._adaptive import MIN_ITERATIONS
from tubejax.testing import bezier_pieces, errors, rays_at, realistic_segments

# Compiles dominate these tests: one per kernel and dtype (fixed shapes, batched iteration
# counts), without LLVM optimisation (same arithmetic, `testing.FAST_COMPILE_OPTIONS`).
nearest_over_pieces = functools.partial(testing.nearest_over_pieces, fast=True)


def test_registry_names_and_errors():
    assert list(METHODS) == ["bisection", "newton", "itp", "quartic", "cubic", "sphere_tracing"]
    with pytest.raises(ValueError, match="unknown intersection method 'nope'"):
        get_method("nope")
    with pytest.raises(ValueError, match="does not halve"):
        adaptive("newton", pixel_angle=1e-3)


@pytest.fixture(scope="module")
def quadratic_case():
    """First halves of realistic segments as exact Hermite cubics, with their reference."""
    seg = realistic_segments(512, seed=21)
    o, d = rays_at(seg, seed=22, spread=1.2)
    ctrl, rad, t0, _ = bezier_pieces(seg, 3)
    b, rb = ctrl[:, 0], rad[:, 0]
    q = reference.Segments(b[:, 0], 2 * (b[:, 1] - b[:, 0]), b[:, 2], 2 * (b[:, 2] - b[:, 1]), rb[:, 0], 2 * (rb[:, 1] - rb[:, 0]), rb[:, 2], 2 * (rb[:, 2] - rb[:, 1]))
    ref = reference.intersect_pairs(o, d, q)
    return o, d, ctrl[:, :1], rad[:, :1], ref, q.radius(ref["t"][:, None])[:, 0]


def test_one_pipeline_for_both_degrees(quadratic_case):
    """A quadratic piece and the same piece degree-elevated to a cubic Bezier are one tube;
    the one pipeline runs them at degree 2 (g quartic, P1 of degree 6) and degree 3 (g of
    degree 6, P1 of degree 10) and finds the same hits (float64, 30 halvings: both within
    1e-7 r of the reference above, so within 2e-7 r of each other)."""
    o, d, ctrl, rad, ref, r = quadratic_case
    b, rb = ctrl[:, 0], rad[:, 0]
    elev = lambda x: np.stack([x[:, 0], (x[:, 0] + 2 * x[:, 1]) / 3, (2 * x[:, 1] + x[:, 2]) / 3, x[:, 2]], 1)[:, None]  # noqa: E731
    two = nearest_over_pieces("bisection", o, d, ctrl, rad, np.zeros(1), 1.0, 30)
    three = nearest_over_pieces("cubic", o, d, elev(b), elev(rb[..., None])[..., 0], np.zeros(1), 1.0, 30)
    assert two[0].sum() > 150
    np.testing.assert_array_equal(two[0], three[0])
    h = two[0]
    assert np.all(np.abs(two[1][h] - three[1][h]) <= 2e-7 * r[h])
    assert METHODS["bisection"].intersect is tubejax.intersect


# (method, iterations, max and 99th-percentile relative distance error, allowed misses +
# false hits in 512 rays). Sphere tracing stops at |D| < 1e-3 r, so grazing rays end off.
BOUNDS = [
    ("bisection", 30, 1e-7, 1e-7, 0),
    ("newton", 12, 1e-7, 1e-7, 0),
    ("itp", 16, 1e-7, 1e-7, 0),
    ("quartic", 30, 1e-6, 1e-6, 0),
    ("sphere_tracing", 96, 0.1, 1e-3, 8),
]


@pytest.mark.parametrize("name,iterations,tol,tol99,wrong", BOUNDS)
def test_quadratic_methods_against_reference(quadratic_case, name, iterations, tol, tol99, wrong):
    o, d, ctrl, rad, ref, r = quadratic_case
    e = errors(ref, *nearest_over_pieces(name, o, d, ctrl, rad, np.zeros(1), 1.0, iterations), r)
    assert e["reference_hits"] > 150 and e["nan"] == 0
    assert e["missed"] + e["false_hits"] <= wrong, e
    assert e["distance_rel_max"] < tol and e["distance_rel_p99"] < tol99, e


def test_default_and_cubic_in_float32():
    """The exact cubic method in float32 at the default 10 halvings: within 2e-3 r of the
    float64 reference of the cubic tube, no misses or false hits."""
    seg = realistic_segments(512, seed=31)
    o, d = rays_at(seg, seed=32)
    ref = reference.intersect_pairs(o, d, seg)
    r = seg.radius(ref["t"][:, None])[:, 0]
    ctrl, rad, t0, dt = bezier_pieces(seg, 4)
    e = errors(ref, *nearest_over_pieces("cubic", o, d, ctrl, rad, t0, dt, 10, dtype=np.float32), r)
    assert e["missed"] == 0 and e["false_hits"] == 0 and e["nan"] == 0, e
    assert e["distance_rel_max"] < 2e-3, e


@pytest.fixture(scope="module")
def helix_rays():
    tb = tubejax.datasets.helix(6, turns=0.75, radius=0.12, radius_variation=0.3)
    rng = np.random.default_rng(0)
    o = np.array([0.2, -0.1, 4.0]) + rng.normal(0, 0.01, (256, 3))
    tgt = np.asarray(tb.position)[rng.integers(0, 7, 256)] + rng.normal(0, 0.15, (256, 3))
    d = (tgt - o) / np.linalg.norm(tgt - o, axis=1, keepdims=True)
    return tb, o.astype(np.float32), d.astype(np.float32), reference.trace(o, d, tb)


def test_trace_cubic_method_on_segments(helix_rays):
    tb, o, d, ref = helix_rays
    res = tubejax.trace(o, d, tb, method="cubic", iterations=20)
    np.testing.assert_array_equal(res.hit, ref["hit"])
    h = ref["hit"]
    np.testing.assert_array_equal(res.segment[h], ref["segment"][h])
    np.testing.assert_allclose(res.distance[h], ref["distance"][h], atol=1e-5 * 4)  # float32 at distance 4
    np.testing.assert_allclose(res.t[h], ref["t"][h], atol=2e-3)


def test_cli_trace_method(helix_rays, tmp_path):
    from tubejax.cli import main

    tb, o, d, _ = helix_rays
    tubejax.save(tmp_path / "t.npz", tb)
    np.savez(tmp_path / "rays.npz", origin=o, direction=d)
    assert main(["trace", "--tubes", str(tmp_path / "t.npz"), "--rays", str(tmp_path / "rays.npz"), "--out", str(tmp_path / "o.npz"), "--method", "cubic", "--iterations", "20"]) == 0
    with np.load(tmp_path / "o.npz") as f:
        direct = tubejax.trace(o, d, tb, method="cubic", iterations=20)
        np.testing.assert_array_equal(f["distance"], direct.distance)
    assert main(["trace", "--tubes", str(tmp_path / "t.npz"), "--rays", str(tmp_path / "rays.npz"), "--out", str(tmp_path / "x.npz"), "--method", "nope"]) == 2


@pytest.fixture(scope="module")
def adaptive_case():
    seg = realistic_segments(512, seed=41)
    o, d = rays_at(seg, seed=42, distance=(20.0, 60.0))
    ctrl, rad, t0, dt = bezier_pieces(seg, 4)
    pixel, frac = 2e-3, 0.5
    low = min_iterations_for("cubic")
    counts = np.asarray(jax.jit(jax.vmap(lambda o, c, r: adaptive_iterations(o, c, r, pixel, frac, low)))(o, ctrl[:, 0], rad[:, 0]))
    return seg, o, d, ctrl, rad, t0, dt, pixel, frac, counts


def test_adaptive_count_and_error_bound(adaptive_case):
    """Adaptive halvings fall with depth, and the hits stay within the pixel fraction
    (float64, against the reference: the count alone bounds the error)."""
    ctrl = jnp.array([[0.0, 0, 0], [0.5, 0.3, 0], [1.0, 0, 0]])
    rad = jnp.full(3, 0.1)
    counts = [int(adaptive_iterations(jnp.array([0.5, 0, z]), ctrl, rad, 1e-4, 0.5)) for z in (2.0, 20.0, 200.0)]
    assert counts[0] > counts[1] > counts[2] == MIN_ITERATIONS
    seg, o, d, ctrl, rad, t0, dt, pixel, frac, n = adaptive_case
    assert min_iterations_for("cubic") <= n.min() and n.max() < 30 and n.mean() < 20  # fewer than a fixed 30 would use
    ref = reference.intersect_pairs(o, d, seg)
    hit, dist, t, nrm = nearest_over_pieces("cubic", o, d, ctrl, rad, t0, dt, n)
    both = hit & ref["hit"]
    pixels_off = np.abs(dist[both] - ref["distance"][both]) / (ref["distance"][both] * pixel)
    assert both.sum() > 150 and pixels_off.max() < frac


def test_adaptive_normal_tolerance(adaptive_case):
    """With a normal tolerance the count rises, and the normals (float64, against the
    reference) turn by less than the tolerance (first order in the parameter error)."""
    seg, o, d, ctrl, rad, t0, dt, pixel, frac, n = adaptive_case
    tol = 0.01
    low = min_iterations_for("cubic")
    fn = jax.jit(jax.vmap(lambda o, c, r: adaptive_iterations(o, c, r, pixel, frac, low, normal_tolerance=tol)))
    m = np.asarray(fn(o, ctrl[:, 0], rad[:, 0]))
    assert (m >= n).all() and m.mean() > n.mean()
    ref = reference.intersect_pairs(o, d, seg)
    hit, dist, t, nrm = nearest_over_pieces("cubic", o, d, ctrl, rad, t0, dt, m)
    both = hit & ref["hit"]
    ang = np.arccos(np.clip(np.sum(nrm[both] * ref["normal"][both], axis=1), -1, 1))
    assert both.sum() > 150 and ang.max() < tol, ang.max()


@pytest.mark.slow
def test_adaptive_method_is_the_count_then_the_base(adaptive_case):
    """`adaptive(...)` as a Method gives what the per-ray counts give (its own compile)."""
    seg, o, d, ctrl, rad, t0, dt, pixel, frac, n = adaptive_case
    got = nearest_over_pieces(adaptive("cubic", pixel_angle=pixel, fraction=frac), o, d, ctrl, rad, t0, dt, 30)
    want = nearest_over_pieces("cubic", o, d, ctrl, rad, t0, dt, n)
    for x, y in zip(got, want):
        np.testing.assert_array_equal(x, y)


def test_group_by_count_runs_each_count_once_and_keeps_pair_order():
    """`group_by_count` hands `run` each distinct count once, with the pairs that have it, and
    puts the rows back in pair order (what lets adaptive counts run with scalar loop bounds)."""
    from tubejax.methods import group_by_count

    counts = np.array([7, 5, 7, 6, 5, 7])
    calls = []

    def run(count, pairs):
        calls.append((count, pairs.tolist()))
        return np.full(pairs.size, count), np.stack([pairs, pairs * count], 1)

    got_count, got_rows = group_by_count(counts, run)
    assert calls == [(5, [1, 4]), (6, [3]), (7, [0, 2, 5])]
    np.testing.assert_array_equal(got_count, counts)
    np.testing.assert_array_equal(got_rows, np.stack([np.arange(6), np.arange(6) * counts], 1))
