"""Every proxy / culling variant of the GLSL renderer draws the reference's image.

The reference is the paper's pipeline (`proxy="box"`: geometry-shader boxes, nothing culled,
submission order). Each variant of the billboard pipeline (frustum culling, front-to-back
order, occlusion rounds, early rejection by the depth already in the pixel, chunk sizes)
runs the same fragment ray cast on the same pixels, so per pixel the answer may differ only
where two tubes tie in depth (the order decides which one is kept): mismatched pixels
(hit / miss or depth beyond the kernel's bound w * speed, as in test_gl_render.py) below
0.1%, and the mismatch counted on real scenes is reported. The counters check that the
cuts do cut: occlusion drops chunks and early rejection drops ray casts on a dense scene.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest

from tubejax import datasets, orbit_camera
from tubejax.constants import CUBIC_ITERATIONS

pytestmark = pytest.mark.gl

VARIANTS = {
    "plain": dict(cull=False, order=False, occlusion=0, early_reject=False),
    "early-reject": dict(cull=False, order=False, occlusion=0, early_reject=True),
    "ordered": dict(cull=False, order=True, occlusion=0, early_reject=False),
    "culled": dict(cull=True, order=True, occlusion=0, early_reject=True),
    "default": dict(),
    "occlusion-4-chunk-16": dict(occlusion=4, chunk=16, occlusion_min_chunks=0),
}


@functools.lru_cache(maxsize=None)
def scene(name):
    if name == "furball":
        return datasets.furball(n_tubes=40, n_segments=3000, seed=2)
    return datasets.bundle(n_tubes=60, n_segments=1200, seed=1)


def cubic_bound(tubes):
    """w * (largest sphere speed) for the cubic pieces (bounds from test_gl_methods.py)."""
    from tubejax.methods.cubic import segment_pieces

    pcs = segment_pieces(tubes)
    ctrl, rad = np.asarray(pcs.control, np.float64), np.asarray(pcs.control_radius, np.float64)
    # |c'(t)| <= 3 max_k |b_{k+1} - b_k| for a cubic Bezier (and the same for the radius).
    speed = 3 * (np.linalg.norm(np.diff(ctrl, axis=1), axis=-1).max(1) + np.abs(np.diff(rad, axis=1)).max(1))
    return 2.0**-CUBIC_ITERATIONS * float(speed.max())


def mismatch(a, b, bound):
    both = a.hit & b.hit
    dd = np.abs(np.where(both, a.depth, 0.0) - np.where(both, b.depth, 0.0))
    return (a.hit != b.hit) | (dd > bound)


@functools.lru_cache(maxsize=None)
def reference(name, view, method):
    from tubejax.gl import render_gl

    tubes = scene(name)
    cam = orbit_camera(tubes, view=view, angle=35.0, width=160, height=120)
    return render_gl(tubes, cam, method=method, proxy="box")


@pytest.mark.parametrize("variant", sorted(VARIANTS))
@pytest.mark.parametrize("name,view", [("furball", "far"), ("furball", "close"), ("bundle", "close")])
def test_variant_draws_the_reference_image(gl, variant, name, view):
    tubes = scene(name)
    cam = orbit_camera(tubes, view=view, angle=35.0, width=160, height=120)
    ref = reference(name, view, "cubic")
    img = gl.render_gl(tubes, cam, method="cubic", **VARIANTS[variant])
    bad = mismatch(img, ref, cubic_bound(tubes))
    print(f"\n{name}-{view} {variant}: {ref.hit.mean():.1%} hit, mismatched {bad.sum()} px ({bad.mean():.4%})")
    assert ref.hit.mean() > 0.01
    assert bad.mean() < 1e-3
    same = img.hit & ref.hit
    # At a joint two segments tie in depth and the drawing order picks one.
    assert np.mean(img.segment[same] == ref.segment[same]) > 0.99
    ok = same & ~bad & (img.segment == ref.segment)
    assert np.abs(img.color[ok] - ref.color[ok]).max() < 1e-3


def test_split_method_billboards_match_boxes(gl):
    tubes = scene("furball")
    cam = orbit_camera(tubes, view="close", angle=35.0, width=160, height=120)
    ref = reference("furball", "close", "bisection")
    img = gl.render_gl(tubes, cam, method="bisection")
    from test_gl_render import W, max_speed

    bad = mismatch(img, ref, W * max_speed(tubes))
    assert bad.mean() < 1e-3
    assert np.all(img.t[img.hit] >= 0) and np.all(img.t[img.hit] <= 1)


def wall_and_hidden():
    """A wall of touching parallel tubes (plane x = 0) and a tangle of tubes behind it."""
    from tubejax import Tubes

    z = np.linspace(-4, 4, 9)
    wall = [np.stack([np.zeros(9), np.full(9, y), z], 1) for y in np.arange(-4.0, 4.01, 0.35)]
    rng = np.random.default_rng(0)
    hidden = [np.cumsum(rng.normal(0, 0.3, (9, 3)), 0) + [-4.0, 0.0, 0.0] for _ in range(60)]
    return Tubes.from_polylines(wall + hidden, radius=0.2, dtype=np.float32)


def test_cuts_cut(gl):
    """Occlusion rounds drop chunks hidden behind a wall, early rejection drops hidden ray
    casts, the frustum drops chunks out of view; the image stays the reference's."""
    from tubejax import Camera

    tubes = wall_and_hidden()
    cam = Camera(eye=(12.0, 0.0, 0.0), target=(0.0, 0.0, 0.0), width=120, height=120, fov_y=30.0)
    side = Camera(eye=(12.0, 9.0, 0.0), target=(0.0, 9.0, 0.0), width=120, height=120, fov_y=30.0)  # the wall's edge
    counts = {}
    for k, opts in {"plain": VARIANTS["plain"], "default": dict(chunk=4, occlusion_min_chunks=0)}.items():
        r = gl.TubeRenderer(tubes, count_fragments=True, **opts)
        try:
            img = r.render(cam)
            counts[k] = dict(r.last_stats)
            r.render(side)
            counts[k + "-side"] = dict(r.last_stats)
        finally:
            r.release()
        ref = gl.render_gl(tubes, cam, proxy="box")
        assert ref.hit.mean() > 0.5 and mismatch(img, ref, cubic_bound(tubes)).mean() < 1e-3
    plain, best = counts["plain"], counts["default"]
    print(f"\nplain {plain}\nculled {best}\nside view {counts['default-side']}")
    assert plain["drawn"] == plain["chunks"]
    assert best["drawn"] < 0.8 * best["in_view"]  # occlusion: the tangle behind the wall
    assert counts["default-side"]["in_view"] < best["chunks"]  # frustum
    frag_plain, frag_best = plain["fragments"], best["fragments"]
    assert frag_best[2] < 0.8 * frag_plain[2]  # ray casts
    assert frag_best[3] <= frag_plain[3]  # hits written
    assert frag_plain[0] >= frag_plain[1] >= frag_plain[2] >= frag_plain[3] > 0


def test_eye_among_the_pieces(gl):
    """Billboards of boxes cut by the near plane (eye inside the set, some boxes around it)."""
    from tubejax import Camera

    tubes = datasets.helix(n_segments=12, turns=1, radius=0.3)
    p = np.asarray(tubes.position, np.float64)
    eye = p[5] + np.array([0.0, 0.0, 0.35])  # just outside the tube, inside its box
    cam = Camera(eye=tuple(eye), target=tuple(p[8]), width=96, height=96, near=1e-3, far=50.0)
    ref = gl.render_gl(tubes, cam, method="cubic", proxy="box")
    img = gl.render_gl(tubes, cam, method="cubic")
    assert ref.hit.mean() > 0.05
    assert mismatch(img, ref, cubic_bound(tubes)).mean() < 1e-3


def test_bad_options(gl):
    tubes = datasets.default_scene()
    with pytest.raises(ValueError, match="proxy"):
        gl.TubeRenderer(tubes, proxy="sphere")
    with pytest.raises(ValueError, match="occlusion"):
        gl.TubeRenderer(tubes, occlusion=-1)
    with pytest.raises(ValueError, match="chunk"):
        gl.TubeRenderer(tubes, chunk=0)


@pytest.mark.parametrize("view", ["far", "close"])
def test_level_of_detail_error(gl, view):
    """`lod=0.5`: pieces within half a pixel of their polyline are drawn as round cones.
    The image is no longer the exact one; its error is bounded: the hit masks differ only
    on silhouettes (< 3% of the pixels on this scene of 1-3 px wide tubes), and where both
    images show the same segment the depth differs by at most a few pixel footprints (99th
    percentile <= 2 footprints of the pixel's distance). Some pieces must be drawn as cones."""
    tubes = scene("furball")
    cam = orbit_camera(tubes, view=view, angle=35.0, width=160, height=120)
    ref = reference("furball", view, "cubic")
    r = gl.TubeRenderer(tubes, lod=0.5)
    try:
        img = r.render(cam)
        codes = np.frombuffer(r._pieces["bufs"]["slot_piece"].read(), np.int32)
    finally:
        r.release()
    cones = (codes >> 28) & 7
    assert 0 < cones.max() <= 4 and (cones > 0).mean() > 0.1
    footprint = 2 * np.tan(np.radians(cam.fov_y) / 2) / cam.height
    flips = np.mean(img.hit != ref.hit)
    same = img.hit & ref.hit & (img.segment == ref.segment)
    err = np.abs(img.depth[same] - ref.depth[same]) / (footprint * ref.depth[same])
    print(f"\nlod 0.5 {view}: {(cones > 0).mean():.0%} of slots as cones, hit mask flips {flips:.3%}, depth error p99 {np.percentile(err, 99):.2f} px footprints, max {err.max():.2f}")
    assert flips < 0.03
    assert np.percentile(err, 99) <= 2.0
    with pytest.raises(ValueError, match="lod"):
        gl.TubeRenderer(tubes, lod=-1.0)
