"""Random curved quadratic sub-segments against an independent float64 brute-force reference."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from helpers import bezier2, clearance, quadratic_tube_entry, random_quadratics, rays_at
from tubejax import intersect

N = 300


@pytest.fixture(scope="module")
def cases():
    rng = np.random.default_rng(7)
    ctrl, rad = random_quadratics(rng, N)
    o, d = rays_at(rng, ctrl, rad)
    ref = np.array([quadratic_tube_entry(o[i], d[i], ctrl[i], rad[i])[0] for i in range(N)])
    clear = np.array([clearance(o[i], d[i], ctrl[i], rad[i]) for i in range(N)])
    return o, d, ctrl, rad, ref, clear


@functools.lru_cache(maxsize=None)
def _batched(iterations):
    return jax.jit(jax.vmap(lambda *a: intersect(*a, iterations=iterations)))


def run(o, d, ctrl, rad, dtype, iterations):
    return _batched(iterations)(*(jnp.asarray(a, dtype) for a in (o, d, ctrl, rad)))


@pytest.mark.parametrize(
    "dtype, iterations, dist_tol",
    [
        # Bisection leaves |dt| <= 2^-(N+1) of the interval; at a minimum of f the distance
        # error is second order in dt, at an end sphere first order: bounds relative to size ~3.
        (jnp.float64, 10, 2e-3),
        (jnp.float64, 24, 1e-6),
        (jnp.float32, 10, 2e-3),
        # float32: rounding in g = r^2 - y^2 - z^2 near the silhouette, amplified by sqrt(g),
        # dominates: about 100 ulp of the distance (~6) here.
        (jnp.float32, 24, 1e-4),
    ],
)
def test_matches_brute_force(cases, dtype, iterations, dist_tol):
    o, d, ctrl, rad, ref, clear = cases
    h = run(o, d, ctrl, rad, dtype, iterations)
    hit = np.asarray(h.hit)
    ref_hit = np.isfinite(ref)
    assert 80 < ref_hit.sum() < N - 50  # the set holds both hits and misses
    # Away from grazing rays (line clearance beyond 1e-3), hit/miss agree exactly.
    clear_ok = np.abs(clear) > 1e-3
    assert np.array_equal(hit[clear_ok], ref_hit[clear_ok]), np.flatnonzero(hit[clear_ok] != ref_hit[clear_ok])
    both = hit & ref_hit
    err = np.abs(np.asarray(h.distance)[both] - ref[both])
    assert err.max() < dist_tol, (err.max(), np.flatnonzero(both)[np.argmax(err)])


def test_normal_is_unit_and_faces_the_ray(cases):
    o, d, ctrl, rad, ref, clear = cases
    h = run(o, d, ctrl, rad, jnp.float64, 16)
    hit = np.asarray(h.hit)
    n = np.asarray(h.normal)[hit]
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-9)
    assert np.all(np.sum(n * d[hit], axis=1) <= 1e-6)  # entry hits face the ray


def test_vmap_over_rays_and_segments_shapes():
    rng = np.random.default_rng(0)
    ctrl, rad = random_quadratics(rng, 5)
    o, d = rays_at(rng, ctrl[:7 % 5 + 2], rad[:4])
    o, d = np.resize(o, (7, 3)), np.resize(d, (7, 3))
    f = jax.jit(jax.vmap(jax.vmap(intersect, in_axes=(None, None, 0, 0)), in_axes=(0, 0, None, None)))
    h = f(jnp.asarray(o), jnp.asarray(d), jnp.asarray(ctrl), jnp.asarray(rad))
    assert h.hit.shape == (7, 5) and h.distance.shape == (7, 5) and h.normal.shape == (7, 5, 3) and h.color.shape == (7, 5, 3)
    # Each element equals the flat vmap over pairs (padded to the module's batch size so the
    # compiled function is reused).
    ri, si = np.meshgrid(np.arange(7), np.arange(5), indexing="ij")
    ri, si = np.resize(ri.ravel(), N), np.resize(si.ravel(), N)
    flat = run(o[ri], d[ri], ctrl[si], rad[si], jnp.float64, 10)
    np.testing.assert_array_equal(np.asarray(flat.hit)[:35].reshape(7, 5), np.asarray(h.hit))
    np.testing.assert_allclose(np.asarray(flat.distance)[:35].reshape(7, 5), np.asarray(h.distance), rtol=1e-12)


def test_end_hits_and_exits_keep_their_contract(cases):
    """What a wrapper of `Method.intersect` may rely on (gradients do): a hit on an end sphere
    has t exactly 0.0 or 1.0, and a ray that starts inside gets the exit, with its normal
    along the ray (normal . direction > 0)."""
    _, _, ctrl, rad, _, _ = cases
    rng = np.random.default_rng(11)
    end = np.arange(N) % 2
    centre = np.where(end[:, None] == 0, ctrl[:, 0], ctrl[:, 2])
    out = np.where(end[:, None] == 0, ctrl[:, 0] - ctrl[:, 1], ctrl[:, 2] - ctrl[:, 1])
    out /= np.linalg.norm(out, axis=1, keepdims=True)
    # From outside, along the end tangent at the end sphere's centre (slightly off it).
    o = centre + 6.0 * out + rng.normal(0, 0.02, (N, 3))
    d = centre - o
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    ref_t = np.array([quadratic_tube_entry(o[i], d[i], ctrl[i], rad[i])[1] for i in range(N)])
    on_end = ref_t == end
    assert on_end.sum() > N // 2
    h = run(o, d, ctrl, rad, jnp.float64, 16)
    assert np.all(np.asarray(h.hit)[on_end])
    assert np.all(np.asarray(h.t)[on_end] == end[on_end])
    # From the centre of the sphere at t = 1/2, in random directions: every ray exits.
    o = np.stack([bezier2(ctrl[i], np.array([0.5]))[0] for i in range(N)])
    d = rng.normal(0, 1, (N, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    h = run(o, d, ctrl, rad, jnp.float64, 16)
    assert np.all(np.asarray(h.hit)) and np.all(np.asarray(h.distance) > 0)
    assert np.all(np.sum(np.asarray(h.normal) * d, axis=1) > 0)
