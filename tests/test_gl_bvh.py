"""The BVH in GLSL: `trace_gl` through it and the compute-shader frame (`render_compute`)
against `tubejax.trace` (JAX, through its own BVH) and the raster renderer, on small scenes."""

import jax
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
    # With the chord capsules (pieces whose capsules the ray misses skip the kernel): the same
    # frame, so no piece the capsules skip holds a hit.
    for cam in cams:
        with_capsules, without = gl.render_compute(tubes, cam, capsules=True), gl.render_compute(tubes, cam, capsules=False)
        for field in ("hit", "depth", "segment", "t", "color"):
            np.testing.assert_array_equal(getattr(with_capsules, field), getattr(without, field))


@pytest.mark.parametrize("method", ["cubic", "bisection"])
def test_trace_gl_brute_force_matches_trace(gl, scene, method):
    """`accel="none"` (every piece for every ray) on a set past llvmpipe's loop budget (1,200
    cubic / 2,400 quadratic pieces; one invocation's budget holds about 240 / 760 of them,
    docs/kernel.md): the same hits, segments and distances as the BVH path and as `trace`."""
    tubes, cams, rays, ref = scene
    (o, d), cam = rays[0], cams[0]
    o, d = o[::2], d[::2]  # half the rays: still a few dozen hits
    g = gl.trace_gl(o, d, tubes, near=cam.near, method=method, accel="none")
    b = gl.trace_gl(o, d, tubes, near=cam.near, method=method)
    np.testing.assert_array_equal(g.hit, b.hit)
    np.testing.assert_array_equal(g.segment, b.segment)
    np.testing.assert_allclose(g.distance[g.hit], b.distance[g.hit], rtol=1e-6)
    if method == "cubic":  # the BVH path against `trace` for the split's methods: test_gl_methods.py
        j = jax.tree_util.tree_map(lambda a: np.asarray(a)[::2], ref[0])
        assert j.hit.mean() > 0.01
        assert np.mean(g.hit != j.hit) <= 1e-3
        both = g.hit & j.hit
        np.testing.assert_allclose(g.distance[both], j.distance[both], rtol=1e-4)
        assert np.mean(g.segment[both] == j.segment[both]) >= 0.99


def _on_llvmpipe(gl):
    return "llvmpipe" in gl.default_context().info["GL_RENDERER"]


def test_trace_gl_brute_force_redoes_ranges_past_the_budget(gl, scene, monkeypatch):
    """All 1,200 pieces asked of one dispatch: on llvmpipe the shader reports the budget
    spent and the range is redone in halves, to the same records as the default ranges."""
    from tubejax.gl import _compute

    tubes, cams, rays, _ = scene
    (o, d), cam = rays[1], cams[1]
    o, d = o[::3], d[::3]
    spent = []
    dispatch = _compute._trace_dispatch

    def counted(*args):
        out = dispatch(*args)
        spent.append(out[1])
        return out

    monkeypatch.setattr(_compute, "_trace_dispatch", counted)
    whole = gl.trace_gl(o, d, tubes, near=cam.near, accel="none", piece_chunk=tubes.num_segments)
    assert spent[0] == _on_llvmpipe(gl)
    first = len(spent)
    ranges = gl.trace_gl(o, d, tubes, near=cam.near, accel="none")
    assert not any(spent[first:])  # the default ranges fit the budget here
    assert whole.hit.mean() > 0.01
    for field in ("hit", "distance", "segment", "t", "normal", "color"):
        np.testing.assert_array_equal(getattr(whole, field), getattr(ranges, field))


@pytest.fixture(scope="module")
def tight_helix():
    """A helix (radius 1, 4 cubic pieces a turn) whose 1,600 turns touch: a tube wall. A ray
    inside the wall, parallel to the axis at 0.86 from it at 22.5 degrees, passes through a
    chord capsule of one piece every turn (the chord of an eighth of a turn lies 0.92 from
    the axis, its capsule reaches 0.13) without meeting the tube: a thousand kernel calls
    for one ray, each a miss that stops after the roots of g. A ray along the axis passes
    through every piece's box, but no capsule."""
    return datasets.helix(n_segments=6400, turns=1600, pitch=0.05, radius=0.05)


#: Where a ray starts inside the tight helix's wall (see `tight_helix`).
WALL_START = (0.86 * np.cos(np.pi / 8), 0.86 * np.sin(np.pi / 8), -1.0)


def _count_redone(monkeypatch, module):
    """A list that gets the ray count of every `_trace_pieces` call made through `module`."""
    redone = []
    pieces = module._trace_pieces
    monkeypatch.setattr(module, "_trace_pieces", lambda ctx, sh, u, o, *a: redone.append(len(o)) or pieces(ctx, sh, u, o, *a))
    return redone


def test_trace_gl_bvh_rays_past_the_budget(gl, tight_helix, monkeypatch):
    """Rays inside the tight helix's wall, close to its axis' direction: the traversal runs the
    kernel on hundreds of pieces (capsules met, tube missed) before it hits (or leaves the
    helix), runs out of llvmpipe's budget, and those rays are traced by the brute force
    instead, to the same answers as `trace`."""
    from tubejax.gl import _compute

    a = np.linspace(0.0, 0.003, 64)  # tilted outwards: the later rays hit the wall
    phi = np.pi / 8 + np.linspace(-0.02, 0.02, 64)
    d = np.stack([np.sin(a) * np.cos(np.pi / 8), np.sin(a) * np.sin(np.pi / 8), np.cos(a)], 1).astype(np.float32)
    o = np.stack([0.86 * np.cos(phi), 0.86 * np.sin(phi), np.full(64, -1.0)], 1).astype(np.float32)
    redone = _count_redone(monkeypatch, _compute)
    g = gl.trace_gl(o, d, tight_helix)
    assert bool(redone) == _on_llvmpipe(gl)
    j = trace(o, d, tight_helix)
    assert 0.2 < j.hit.mean() < 0.9
    np.testing.assert_array_equal(g.hit, j.hit)
    np.testing.assert_array_equal(g.segment, j.segment)
    np.testing.assert_allclose(g.distance[j.hit], j.distance[j.hit], rtol=1e-4)


def _helix_camera(eye, fov_y):
    from tubejax.camera import Camera

    return Camera(eye=eye, target=(eye[0], eye[1], 1.0), up=(0.0, 1.0, 0.0), fov_y=fov_y, width=12, height=12)


def _assert_frame_is_trace(gl, img, tubes, cam):
    """The compute frame against `trace` (hit mask, segments, depth) and the raster renderer
    (hit mask, colours)."""
    o, d = cam.rays()
    j = trace(o, d, tubes, near=cam.near)
    jh = np.asarray(j.hit).reshape(img.hit.shape)
    assert 0.2 < jh.mean() < 1.0
    np.testing.assert_array_equal(img.hit, jh)
    np.testing.assert_array_equal(img.segment[jh], np.asarray(j.segment).reshape(jh.shape)[jh])
    np.testing.assert_allclose(img.depth[jh], np.asarray(j.distance).reshape(jh.shape)[jh], rtol=1e-4)
    raster = gl.render_gl(tubes, cam)
    np.testing.assert_array_equal(img.hit, raster.hit)
    np.testing.assert_allclose(img.color, raster.color, atol=2e-2)


def test_render_compute_redoes_samples_past_the_budget(gl, tight_helix, monkeypatch):
    """The compute frame from inside the tight helix's wall: most samples' BVH searches run
    out of llvmpipe's budget; they are listed (the list grown past a short start and the
    frame drawn again), traced again in piece ranges and stored, so the frame equals `trace`
    and the raster renderer, and a second frame the first."""
    from tubejax.gl import _raycast

    cam = _helix_camera(WALL_START, 5.0)
    redone = _count_redone(monkeypatch, _raycast)
    monkeypatch.setattr(_raycast, "SPENT_CAPACITY", 8)
    r = gl.ComputeRenderer(tight_helix, capsules=True)  # the budget runs out even with them
    try:
        img = r.render(cam)
        again = r.render(cam)
    finally:
        r.release()
    if _on_llvmpipe(gl):
        assert len(redone) == 2 and 8 < redone[0] < 144  # more than the list's first capacity
    _assert_frame_is_trace(gl, img, tight_helix, cam)
    for field in ("color", "depth", "segment", "t"):
        np.testing.assert_array_equal(getattr(again, field), getattr(img, field))


@pytest.fixture(scope="module")
def short_helix():
    """The tight helix's first 400 turns (`tight_helix`): a ray up its axis leaves it unhit."""
    return datasets.helix(n_segments=1600, turns=400, pitch=0.05, radius=0.05)


def test_chord_capsules_skip_pieces(gl, short_helix, monkeypatch):
    """Looking up the helix's axis the rays cross every piece's box and sphere but none of
    the chord capsules near the axis: with capsules the kernel is skipped; without them the
    centre samples run it on every piece, each a miss that stops after the roots of g, so
    neither frame runs out of llvmpipe's budget (without that early miss the frame without
    capsules did); both frames are `trace`'s."""
    from tubejax.gl import _raycast

    cam = _helix_camera((0.0, 0.0, -1.0), 40.0)
    redone = _count_redone(monkeypatch, _raycast)
    for capsules in (False, True):
        img = gl.render_compute(short_helix, cam, capsules=capsules)
        assert not redone
        _assert_frame_is_trace(gl, img, short_helix, cam)


def test_trace_gl_budget_errors(gl):
    """A bad `piece_chunk`, and a kernel that spends the whole budget on one piece (100,000
    halvings: llvmpipe's budget ends the search early), are ValueErrors, not wrong hits."""
    tubes = datasets.helix(n_segments=8)
    o, d = np.float32([[3.0, 0.0, 0.0]]), np.float32([[-1.0, 0.0, 0.0]])  # at the first node (1, 0, 0)
    assert gl.trace_gl(o, d, tubes).hit.all()
    with pytest.raises(ValueError, match="piece_chunk"):
        gl.trace_gl(o, d, tubes, accel="none", piece_chunk=0)
    if _on_llvmpipe(gl):
        for accel in ("none", "bvh"):
            with pytest.raises(ValueError, match="iterations=100000 needs more loop rounds"):
                gl.trace_gl(o, d, tubes, accel=accel, iterations=100000)
