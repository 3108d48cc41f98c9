"""The float64 reference of the cubic tube against closed forms (capsule, sphere), and the
exact `cubic` kernel against the reference."""

import functools

import numpy as np
import pytest

from tubejax import reference, testing
from tubejax.testing import bezier_pieces, errors, rays_at, realistic_segments

# Compiles dominate these tests: one per kernel and dtype (fixed shapes, batched iteration
# counts), without LLVM optimisation (same arithmetic, `testing.FAST_COMPILE_OPTIONS`).
nearest_over_pieces = functools.partial(testing.nearest_over_pieces, fast=True)


def capsule(p0, p1, r, n):
    """Straight constant-radius segments (exact capsules) with Hermite tangents p1 - p0."""
    p0, p1 = np.broadcast_to(p0, (n, 3)), np.broadcast_to(p1, (n, 3))
    z = np.zeros(n)
    return reference.Segments(p0, p1 - p0, p1, p1 - p0, np.full(n, r), z, np.full(n, r), z)


def ray_capsule(o, d, a, b, r):
    """Closed-form entry distance of a ray with the capsule (cylinder + 2 spheres), inf on a miss."""
    best = np.inf
    ax = (b - a) / np.linalg.norm(b - a)
    L = np.linalg.norm(b - a)
    w = o - a
    dp, wp = d - ax * (d @ ax), w - ax * (w @ ax)
    A, B, C = dp @ dp, 2 * dp @ wp, wp @ wp - r * r
    if A > 0 and B * B - 4 * A * C >= 0:
        s = (-B - np.sqrt(B * B - 4 * A * C)) / (2 * A)
        h = (w + s * d) @ ax
        if s > 0 and 0 <= h <= L:
            best = min(best, s)
    for c in (a, b):
        wc = o - c
        bb, cc = wc @ d, wc @ wc - r * r
        if bb * bb - cc >= 0:
            s = -bb - np.sqrt(bb * bb - cc)
            if s > 0:
                best = min(best, s)
    return best


def test_reference_matches_closed_form_capsule():
    rng = np.random.default_rng(0)
    n = 300
    a, b, r = np.array([0.0, 0, 0]), np.array([1.0, 0.3, -0.2]), 0.15
    seg = capsule(a, b, r, n)
    target = a + rng.uniform(-0.2, 1.2, (n, 1)) * (b - a) + rng.normal(0, 0.12, (n, 3))
    d = rng.normal(0, 1, (n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    o = target - 4 * d
    got = reference.intersect_pairs(o, d, seg, samples=257)
    want = np.array([ray_capsule(o[k], d[k], a, b, r) for k in range(n)])
    assert got["hit"].sum() > 50 and (~got["hit"]).sum() > 50
    np.testing.assert_array_equal(got["hit"], np.isfinite(want))
    both = np.isfinite(want)
    np.testing.assert_allclose(got["distance"][both], want[both], rtol=0, atol=1e-9)  # stated: 1e-9 absolute


def test_reference_origin_inside_exits_the_union():
    # Ray from the axis of a capsule along the axis: the exit is the far cap, at L + r.
    seg = capsule(np.zeros(3), np.array([1.0, 0, 0]), 0.2, 1)
    got = reference.intersect_pairs(np.array([[0.3, 0, 0]]), np.array([[1.0, 0, 0]]), seg)
    assert got["inside"][0] and got["hit"][0]
    assert abs(got["distance"][0] - (0.7 + 0.2)) < 1e-9


def test_tube_distance_capsule():
    seg = capsule(np.zeros(3), np.array([2.0, 0, 0]), 0.1, 3)
    pts = np.array([[1.0, 0.5, 0.0], [-1.0, 0.0, 0.0], [1.0, 0.05, 0.0]])
    np.testing.assert_allclose(reference.tube_distance(pts, seg), [0.4, 0.9, -0.05], atol=1e-9)


def test_cubic_kernel_matches_reference_float64():
    """The exact cubic method (30 halvings, float64) against the reference: errors < 1e-9 radius."""
    seg = realistic_segments(400, seed=11)
    o, d = rays_at(seg, seed=12)
    ref = reference.intersect_pairs(o, d, seg)
    ctrl, rad, t0, dt = bezier_pieces(seg, 4)
    res = nearest_over_pieces("cubic", o, d, ctrl, rad, t0, dt, 30)
    e = errors(ref, *res, seg.radius(ref["t"][:, None])[:, 0])
    assert e["reference_hits"] > 150
    assert e["missed"] == 0 and e["false_hits"] == 0 and e["nan"] == 0
    assert e["distance_rel_max"] < 1e-9
    assert e["normal_deg_p99"] < 1e-4


@pytest.mark.parametrize("c", [0.25])
def test_quadratic_pieces_as_hermite_segments(c):
    """A quadratic Bezier is a Hermite cubic (tangents 2(b1-b0), 2(b2-b1)): the reference of
    the split pieces equals the `bisection` kernel's geometry (float64, 30 halvings: 1e-7 r)."""
    seg = realistic_segments(200, seed=5)
    o, d = rays_at(seg, seed=6)
    ctrl, rad, t0, dt = bezier_pieces(seg, 3, c)
    half = ctrl[:, 0], rad[:, 0]
    b, rb = half
    q = reference.Segments(b[:, 0], 2 * (b[:, 1] - b[:, 0]), b[:, 2], 2 * (b[:, 2] - b[:, 1]), rb[:, 0], 2 * (rb[:, 1] - rb[:, 0]), rb[:, 2], 2 * (rb[:, 2] - rb[:, 1]))
    ref = reference.intersect_pairs(o, d, q)
    res = nearest_over_pieces("bisection", o, d, ctrl[:, :1], rad[:, :1], t0[:1], 1.0, 30)
    e = errors(ref, *res, q.radius(ref["t"][:, None])[:, 0])
    assert e["reference_hits"] > 40
    assert e["missed"] == 0 and e["false_hits"] == 0
    assert e["distance_rel_max"] < 1e-7
