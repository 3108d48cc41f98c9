"""The GLSL intersection (compute harness) against the JAX kernel, number for number.

Both sides run in float32 on the same 120,000 (ray, sub-segment) pairs: 80,000 rays aimed
near random curved sub-segments (about half hit) and 40,000 near-grazing rays (tangent to a
sphere of the tube, offset by r 10^U(-7,-1)). An independent float64 computation
(`_gl_pairs.tangency`, exact critical values of the quartic g) measures how close each ray
comes to touching the surface.

Bounds (w = 2^-ITERATIONS, the width of the final bisection bracket on [0, 1]):
- hit/miss: disagreements only inside the grazing band closeness < w * speed, speed =
  max|c'| + max|r'| (`sphere_speed`): a ray passing the surface closer than the sphere moves
  over one final bracket is within the kernel's resolution, where float32 rounding of the
  sign tests decides. At most 0.5% of all pairs and 5% of the pairs in the band disagree.
- t: |t_gl - t_jax| <= w outside the band: both return the midpoint of a final bracket of
  width <= w around the same root; a sign test flipped by rounding happens only next to
  the root and moves the bracket by at most its width.
- distance: |d_gl - d_jax| <= w * speed: the t bound carried through the hit point, which
  moves with the sphere by at most speed per unit of t (at the minimum of f the ray
  parameter itself is stationary, so this is generous away from silhouettes).
- normal: each side's normal is the float64 normal rebuilt from its own (t, distance) to
  4 u / r (u = eps32 (|offset| + scale): float32 rounding of the ray-space point, relative
  to the radius); between the sides |n_gl - n_jax| <= 2 (speed |dt| + |dd|) / r + 8 u / r
  (the unit vector from the curve point to the hit point, both moved by the differences).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from _gl_pairs import bezier, grazing_pairs, random_pairs, ray_scale, sphere_speed, tangency
from tubejax import ITERATIONS, intersect, obb, split
from tubejax.datasets import default_scene, helix

pytestmark = pytest.mark.gl

W = 2.0**-ITERATIONS
EPS32 = float(np.finfo(np.float32).eps)
CHUNK = 8192


@jax.jit
def _jax_chunk(o, d, c, r, col, iterations, near):
    return jax.vmap(lambda *a: intersect(*a, iterations=iterations, near=near))(o, d, c, r, col)


def jax_pairs(o, d, c, r, col=None, iterations=ITERATIONS, near=0.0):
    """The JAX kernel on float32 pairs, in padded chunks of one compiled shape."""
    col = np.ones_like(c) if col is None else col
    out = []
    for s0 in range(0, len(o), CHUNK):
        part = [x[s0 : s0 + CHUNK] for x in (o, d, c, r, col)]
        n = len(part[0])
        part = [np.concatenate([x, np.repeat(x[-1:], CHUNK - n, 0)]) for x in part]
        h = _jax_chunk(*(jnp.asarray(x, jnp.float32) for x in part), jnp.int32(iterations), jnp.float32(near))
        out.append(jax.tree_util.tree_map(lambda a, n=n: np.asarray(a)[:n], h))
    return jax.tree_util.tree_map(lambda *a: np.concatenate(a), *out)


@pytest.fixture(scope="module")
def pairs(gl):
    rng = np.random.default_rng(20240611)
    a, b = random_pairs(80_000, rng), grazing_pairs(40_000, rng)
    o, d, c, r = (np.concatenate([x, y]) for x, y in zip(a, b))
    o32, d32, c32, r32 = (x.astype(np.float32) for x in (o, d, c, r))
    # Float32 inputs rounded once; the float64 reference measures the same rounded geometry.
    o, d, c, r = (x.astype(np.float64) for x in (o32, d32, c32, r32))
    col = np.stack([c32[:, :, 0] * 0 + 0.2, np.abs(c32[:, :, 1]) % 1, np.full_like(c32[:, :, 0], 0.7)], -1).astype(np.float32)
    g = gl.intersect_pairs(o32, d32, c32, r32, col)
    j = jax_pairs(o32, d32, c32, r32, col)
    assert j.distance.dtype == np.float32
    truth, close = tangency(o, d, c, r)
    band = close < W * sphere_speed(c, r)
    return dict(o=o, d=d, c=c, r=r, col=col, g=g, j=j, truth=truth, close=close, band=band, n_random=80_000)


def test_hit_miss_agree_outside_the_grazing_band(pairs):
    g, j, band = pairs["g"], pairs["j"], pairs["band"]
    dis = g.hit != j.hit
    n = len(dis)
    ratio = (pairs["close"] / (W * sphere_speed(pairs["c"], pairs["r"])))[dis]
    print(f"\n{n} pairs, {g.hit.mean():.1%} hit; grazing band {band.sum()} ({band.mean():.1%}; random part {band[: pairs['n_random']].mean():.2%}); "
          f"hit/miss disagreements {dis.sum()}, largest closeness / band edge {ratio.max() if dis.any() else 0:.2f}")
    assert band.sum() > 5000, "the test set must probe the grazing band"
    assert not (dis & ~band).any(), f"{(dis & ~band).sum()} hit/miss disagreements outside the grazing band"
    assert dis.sum() <= 0.005 * n
    assert dis.sum() <= 0.05 * band.sum()
    # Both float32 kernels agree with the exact float64 answer outside the band as well.
    for name, h in (("glsl", g.hit), ("jax", j.hit)):
        wrong = (h != pairs["truth"]) & ~band
        assert not wrong.any(), f"{name}: {wrong.sum()} wrong hit/miss outside the band"


def test_distance_t_normal_within_derived_bounds(pairs):
    g, j = pairs["g"], pairs["j"]
    o, d, c, r = pairs["o"], pairs["d"], pairs["c"], pairs["r"]
    both = g.hit & j.hit & ~pairs["band"]
    scale = ray_scale(o, d, c, r)
    dt = np.abs(g.t - j.t)[both]
    dd = np.abs(g.distance.astype(np.float64) - j.distance)[both]
    speed = sphere_speed(c, r)[both]
    print(f"\n{both.sum()} common hits outside the band: max |dt| {dt.max():.2e} (bound {W:.2e}), "
          f"max |dd| / (w speed) {np.max(dd / (W * speed)):.2f}, median |dd| {np.median(dd):.1e}")
    assert both.sum() > 40_000
    assert dt.max() <= W
    assert np.all(dd <= W * speed)

    u = EPS32 * (np.abs(np.sum((c.mean(1) - o) * d, 1)) + scale)

    def rebuilt_normal(h):
        t = h.t.astype(np.float64)[:, None]
        p = o + h.distance.astype(np.float64)[:, None] * d - bezier(c, t)[:, 0]
        return p / np.linalg.norm(p, axis=1, keepdims=True)

    rad = np.abs(bezier(r[..., None], g.t.astype(np.float64)[:, None])[:, 0, 0])
    ng, nj = rebuilt_normal(g), rebuilt_normal(j)
    for name, h, n64 in (("glsl", g, ng), ("jax", j, nj)):
        own = np.linalg.norm(h.normal - n64, axis=1)[both]
        assert np.all(own <= 4 * u[both] / rad[both]), f"{name}: normal not the one of its own hit point"
        assert np.allclose(np.linalg.norm(h.normal[both], axis=1), 1, atol=1e-5)
    dn = np.linalg.norm(g.normal - j.normal, axis=1)[both]
    bound = (2 * (speed * dt + dd) + 8 * u[both]) / rad[both]
    print(f"max |dn| {dn.max():.2e}, max |dn| / bound {np.max(dn / bound):.2f}")
    assert np.all(dn <= bound)


def test_misses_and_colour(pairs):
    g, j = pairs["g"], pairs["j"]
    miss = ~g.hit
    assert np.all(g.distance[miss] == np.float32(3.0e38)) and np.all(g.t[miss] == 0) and np.all(g.normal[miss] == 0)
    both = g.hit & j.hit & ~pairs["band"]
    # Colour: the colour spline at t; the t bound times the spline's slope (< 2 here).
    assert np.abs(g.color - j.color)[both].max() <= 2 * W + 1e-5


def test_near_and_iterations_follow_jax(gl):
    rng = np.random.default_rng(5)
    o, d, c, r = (x.astype(np.float32) for x in random_pairs(4000, rng))
    for it, near in ((3, 0.0), (ITERATIONS, 7.9), (16, 8.1)):
        g = gl.intersect_pairs(o, d, c, r, iterations=it, near=near)
        j = jax_pairs(o, d, c, r, iterations=it, near=near)
        agree = np.mean(g.hit == j.hit)
        assert agree > 0.995, (it, near, agree)
        if near > 0:
            assert np.all(g.distance[g.hit] > near)


def test_origin_inside_the_tube_exits(gl):
    # Rays starting on the curve itself: the hit is where they leave the tube (as in JAX).
    rng = np.random.default_rng(7)
    n = 2000
    c = rng.normal(0, 0.6, (n, 3, 3))
    r = rng.uniform(0.1, 0.3, (n, 3))
    t = rng.uniform(0.2, 0.8, (n, 1))
    o = bezier(c, t)[:, 0]
    d = rng.normal(0, 1, (n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    o, d, c, r = (x.astype(np.float32) for x in (o, d, c, r))
    g = gl.intersect_pairs(o, d, c, r)
    j = jax_pairs(o, d, c, r)
    both = g.hit & j.hit
    assert g.hit.mean() > 0.95 and np.mean(g.hit == j.hit) > 0.99
    assert np.median(np.abs(g.distance - j.distance)[both]) < 1e-5


def test_split_and_boxes_match_jax(gl):
    for tubes in (default_scene(), helix(n_segments=40, radius=0.1, radius_variation=0.5)):
        out = gl.split_obb_gl(tubes)
        subs = jax.jit(split)(tubes)
        box = jax.jit(jax.vmap(obb))(subs.control, subs.control_radius)
        np.testing.assert_allclose(out["control"], subs.control, rtol=0, atol=1e-6)
        np.testing.assert_allclose(out["control_radius"], subs.control_radius, rtol=0, atol=1e-6)
        np.testing.assert_allclose(out["control_color"], subs.control_color, rtol=0, atol=1e-6)
        np.testing.assert_allclose(out["axes"], box.axes, rtol=0, atol=2e-5)
        np.testing.assert_allclose(out["lower"], box.lower, rtol=0, atol=2e-5)
        np.testing.assert_allclose(out["upper"], box.upper, rtol=0, atol=2e-5)


def test_trace_gl_matches_trace(gl):
    from tubejax import orbit_camera, trace

    tubes = default_scene()
    cam = orbit_camera(tubes, angle=75, view="far", width=40, height=40)
    o, d = cam.rays(np.float32)
    g = gl.trace_gl(o, d, tubes, near=cam.near, method="bisection")  # the split's bounds below
    j = trace(o, d, tubes, near=cam.near, method="bisection")
    assert g.hit.mean() > 0.2
    assert np.mean(g.hit != j.hit) <= 0.002
    both = g.hit & j.hit
    # Same surface; bound as for pairs, with the sub-segments' largest sphere speed.
    subs = split(tubes)
    speed = sphere_speed(np.asarray(subs.control, np.float64), np.asarray(subs.control_radius, np.float64)).max()
    assert np.abs(g.distance[both] - j.distance[both]).max() <= W * speed  # misses are inf
    same = both & (g.segment == j.segment)
    assert same.sum() >= 0.99 * both.sum()
    # The cubic's t is (half + t_local) / 2: within w / 2, or a tie at the joint t = 1/2
    # between the two halves (the same point, reached from either sub-segment).
    dt = np.abs(g.t - j.t)[same]
    joint = (np.abs(g.t - 0.5) <= W) & (np.abs(j.t - 0.5) <= W)
    assert np.all((dt <= W / 2) | joint[same])

    # The JAX rasterizer emulation (boxes -> covered pixels -> fragments) loses no hit of
    # the brute-force trace, and finds the same distances (same kernel, same float32 input).
    from tubejax.render import render_raster

    stats = {}
    img = render_raster(tubes, cam, stats=stats, method="bisection")
    np.testing.assert_array_equal(img.hit.ravel(), j.hit)
    np.testing.assert_allclose(img.depth.ravel()[j.hit], j.distance[j.hit], rtol=2e-6)
    assert stats["fragments"] < 0.2 * len(o) * 2 * tubes.num_segments  # far fewer than all pairs


def test_bad_input_is_a_value_error(gl):
    o = np.zeros((2, 3), np.float32)
    d = np.array([[1, 0, 0], [0, 0, 0]], np.float32)
    c = np.zeros((2, 3, 3), np.float32)
    r = np.ones((2, 3), np.float32)
    with pytest.raises(ValueError, match="direction of ray 1 is zero"):
        gl.intersect_pairs(o, d, c, r)
    with pytest.raises(ValueError, match="shape"):
        gl.intersect_pairs(o, d[:1], c, r)
    with pytest.raises(ValueError, match="finite"):
        gl.intersect_pairs(o, np.ones((2, 3), np.float32), c, np.full((2, 3), np.nan, np.float32))
    with pytest.raises(ValueError, match="iterations"):
        gl.intersect_pairs(o, np.ones((2, 3), np.float32), c, r, iterations=0)
