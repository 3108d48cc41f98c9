"""The BVH in GLSL: `trace_gl` through it and the compute-shader frame (`render_compute`)
against `tubejax.trace` (JAX, through its own BVH) and the raster renderer, on small scenes."""

import numpy as np
import pytest

from tubejax import datasets, orbit_camera, trace
from tubejax.constants import BVH_EMPTY

pytestmark = pytest.mark.gl


@pytest.fixture(scope="module")
def scene():
    tubes = datasets.furball(n_tubes=12, n_segments=1200, seed=1)
    cams = [orbit_camera(tubes, angle=a, view=v, width=48, height=40) for a, v in ((20, "close"), (200, "close"))]
    rays = [c.rays() for c in cams]
    # JAX reference per view (the default method), computed once for the module.
    ref = [trace(o, d, tubes, near=c.near) for (o, d), c in zip(rays, cams)]
    return tubes, cams, rays, ref


def test_pack_bvh_layout(gl):
    from tubejax._trace import tube_bvh

    bvh = tube_bvh(datasets.helix(n_segments=20), dtype=np.float32)
    words = gl._compute.pack_bvh(bvh).reshape(bvh.child.shape + (8,))
    np.testing.assert_array_equal(words[..., 0:3].view(np.float32), np.asarray(bvh.lower))
    np.testing.assert_array_equal(words[..., 3], np.asarray(bvh.child))
    np.testing.assert_array_equal(words[..., 4:7].view(np.float32), np.asarray(bvh.upper))
    assert (words[..., 3] == BVH_EMPTY).any() or bvh.child.shape[0] == 1
    with pytest.raises(ValueError, match="width"):
        gl._compute.bvh_defines(tube_bvh(datasets.helix(n_segments=20), width=2))


def test_trace_gl_through_the_bvh_matches_trace(gl, scene):
    """Same hits as JAX (both through a BVH; float32 kernels that agree within the
    method's bound, tests/test_gl_methods.py), same segments except at joints."""
    tubes, cams, rays, ref = scene
    for (o, d), cam, j in zip(rays, cams, ref):
        g = gl.trace_gl(o, d, tubes, near=cam.near)
        assert g.hit.mean() > 0.01
        assert np.mean(g.hit != j.hit) <= 1e-3
        both = g.hit & j.hit
        np.testing.assert_allclose(g.distance[both], j.distance[both], rtol=1e-4)
        assert np.mean(g.segment[both] == j.segment[both]) >= 0.99


def test_render_compute_matches_trace_and_raster(gl, scene):
    """The compute frame: hit masks >= 99.9% equal to `trace` and to the raster renderer,
    depth within the cubic kernel's bound (w (max|c'| + max|r'|), w = 2^-8, here ~4e-3 of
    a distance of ~40 at most), the same shading as the raster path."""
    tubes, cams, rays, ref = scene
    r = gl.ComputeRenderer(tubes)
    try:
        for cam, j in zip(cams, ref):
            img = r.render(cam)
            raster = gl.render_gl(tubes, cam)
            jh = j.hit.reshape(img.depth.shape)
            assert img.hit.mean() > 0.01
            assert np.mean(img.hit == jh) >= 0.999
            assert np.mean(img.hit == raster.hit) >= 0.999
            both = img.hit & jh
            assert np.all(np.abs(img.depth[both] - j.distance.reshape(jh.shape)[both]) <= 1e-2)
            same = img.hit & raster.hit & (img.segment == raster.segment)
            assert same.sum() >= 0.99 * (img.hit & raster.hit).sum()
            np.testing.assert_allclose(img.color[same], raster.color[same], atol=2e-2)
            np.testing.assert_array_equal(img.color[~img.hit & ~raster.hit], raster.color[~img.hit & ~raster.hit])
        assert r.build_seconds > 0 and len(r.time_frames(cams[:1])) == 1
    finally:
        r.release()


@pytest.mark.parametrize("method", ["cubic", "bisection"])
def test_trace_gl_brute_force_matches_trace(gl, scene, method):
    """`accel="none"` (every piece for every ray) on a set past llvmpipe's loop budget (1,200
    cubic / 2,400 quadratic pieces; the budget allows about 290 / 850 per invocation,
    docs/kernel.md): the same hits, segments and distances as `trace` and as the BVH path."""
    tubes, cams, rays, ref = scene
    (o, d), cam = rays[0], cams[0]
    j = ref[0] if method == "cubic" else trace(o, d, tubes, near=cam.near, method=method)
    g = gl.trace_gl(o, d, tubes, near=cam.near, method=method, accel="none")
    b = gl.trace_gl(o, d, tubes, near=cam.near, method=method)
    assert j.hit.mean() > 0.01
    assert np.mean(g.hit != j.hit) <= 1e-3
    np.testing.assert_array_equal(g.hit, b.hit)
    both = g.hit & j.hit
    np.testing.assert_allclose(g.distance[both], j.distance[both], rtol=1e-4)
    assert np.mean(g.segment[both] == j.segment[both]) >= 0.99
    np.testing.assert_array_equal(g.segment, b.segment)
