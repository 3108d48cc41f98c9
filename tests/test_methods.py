"""Every method against the float64 reference on random cases (bounds stated per method),
the registry, `trace(method=...)` and `tubejax trace --method`."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import tubejax
from tubejax import reference
from tubejax.bench import random_pairs
from tubejax.methods import METHODS, adaptive, adaptive_iterations, get_method
from tubejax.methods._poly import polynomial_intersect
from tubejax.methods.cases import bezier_pieces, errors, nearest_over_pieces, rays_at, realistic_segments


def test_generic_pipeline_with_bisection_is_the_paper_kernel_bit_for_bit():
    o, d, c, r = (jnp.asarray(a) for a in random_pairs(512, seed=3, dtype=np.float32))
    ref = jax.jit(jax.vmap(lambda *a: tubejax.intersect(*a, iterations=10)))(o, d, c, r)
    gen = jax.jit(jax.vmap(lambda *a: polynomial_intersect(*a, iterations=10)))(o, d, c, r)
    for x, y in zip(jax.tree_util.tree_leaves(ref), jax.tree_util.tree_leaves(gen)):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    assert METHODS["bisection"].intersect is tubejax.intersect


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
    assert main(["trace", "--tubes", str(tmp_path / "t.npz"), "--rays", str(tmp_path / "rays.npz"), "--out", str(tmp_path / "x.npz"), "--method", "nope"]) == 1


def test_adaptive_count_and_error_bound():
    """Adaptive halvings fall with depth, and the hits stay within the pixel fraction."""
    ctrl = jnp.array([[0.0, 0, 0], [0.5, 0.3, 0], [1.0, 0, 0]])
    rad = jnp.full(3, 0.1)
    counts = [int(adaptive_iterations(jnp.array([0.5, 0, z]), ctrl, rad, 1e-3, 0.5)) for z in (2.0, 20.0, 200.0)]
    assert counts[0] > counts[1] > counts[2] >= 4
    seg = realistic_segments(512, seed=41)
    o, d = rays_at(seg, seed=42, distance=(20.0, 60.0))
    ctrl, rad, t0, dt = bezier_pieces(seg, 4)
    pixel, frac = 2e-3, 0.5
    ref = reference.intersect_pairs(o, d, seg)
    m = adaptive("cubic", pixel_angle=pixel, fraction=frac)
    hit, dist, t, nrm = nearest_over_pieces(m, o, d, ctrl, rad, t0, dt, 30)
    both = hit & ref["hit"]
    pixels_off = np.abs(dist[both] - ref["distance"][both]) / (ref["distance"][both] * pixel)
    assert both.sum() > 150 and pixels_off.max() < frac
