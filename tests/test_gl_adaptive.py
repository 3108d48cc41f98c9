"""The adaptive iteration count in GLSL (glsl/adaptive.glsl) against JAX (`tubejax.methods._adaptive`).

- Counts: for the same eye points and pieces (the split's quadratics, whole cubic segments),
  float32 on both sides, `adaptive_iterations_gl` equals `adaptive_iterations`, except where
  the unrounded log2 lies within 1e-4 of an integer (float32 log2 may round either way
  there; then they differ by at most 1). Eyes near and far, two pixel fractions and the
  optional normal tolerance, so the counts spread over many values.
- Images: `TubeRenderer(method=adaptive(...))` draws what `render_raster(method=adaptive(...))`
  draws (same kernel and counts per fragment: depth within 2^-min_iterations * speed, the
  fixed-count bound at the fewest halvings), and against the 30-halving GLSL image of the same
  method the surface moves by at most the chosen fraction of a pixel: |depth error| * |n.d|
  / (depth * pixel angle) <= fraction on every pixel both hit on the same segment, with n the
  surface normal at the reference hit (x - p(t)) / |x - p(t)| from the Hermite curve itself.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

pytestmark = pytest.mark.gl


def _pieces(control_points):
    from tubejax import datasets, split
    from tubejax.methods.cubic import segment_pieces

    tubes = datasets.default_scene()
    pcs = split(tubes) if control_points == 3 else segment_pieces(tubes)
    return np.asarray(pcs.control, np.float32), np.asarray(pcs.control_radius, np.float32)


def _log2_need(o, c, r, pixel_angle, fraction, tol):
    """The unrounded log2 terms of the count (float64), to find the ties of ceil."""
    n = c.shape[1] - 1
    c, r, o = c.astype(np.float64), r.astype(np.float64), o.astype(np.float64)
    speed = n * (np.linalg.norm(np.diff(c, axis=1), axis=-1).max(1) + np.abs(np.diff(r, axis=1)).max(1))
    centre = c.mean(1)
    bound = np.linalg.norm(c - centre[:, None], axis=-1).max(1) + np.abs(r).max(1)
    depth = np.maximum(np.linalg.norm(centre - o, axis=1) - bound, 1e-6 * bound)
    terms = [np.log2(np.maximum(speed / (depth * pixel_angle) / (2 * fraction), 1.0))]
    if tol is not None:
        terms.append(np.log2(np.maximum(speed / (2 * tol * np.abs(r).min(1)), 1.0)))
    return terms


@pytest.mark.parametrize("name", ["bisection", "cubic"])
def test_glsl_counts_equal_jax(gl, name):
    from tubejax.methods import adaptive, adaptive_iterations, get_method

    c, r = _pieces(get_method(name).control_points)
    rng = np.random.default_rng(5)
    centre = c.reshape(-1, 3).mean(0)
    # Eyes from inside the set to 30 units away (the scene spans ~2).
    eyes = centre + rng.normal(0, 1, (12, 3)) * np.geomspace(0.05, 30, 12)[:, None]
    o = np.repeat(eyes.astype(np.float32), len(c), 0)
    cc, rr = np.tile(c, (len(eyes), 1, 1)), np.tile(r, (len(eyes), 1))
    pixel_angle = 2 * np.tan(np.radians(45.0) / 2) / 1080  # the paper's 1080p view
    seen = set()
    for fraction, tol in ((0.5, None), (0.05, None), (0.5, 0.01)):
        m = adaptive(name, pixel_angle=pixel_angle, fraction=fraction, normal_tolerance=tol)
        low = m.adaptive.min_iterations
        fn = jax.jit(jax.vmap(lambda o, c, r: adaptive_iterations(o, c, r, pixel_angle, fraction, low, 30, tol)))
        j = np.asarray(fn(jnp.asarray(o), jnp.asarray(cc), jnp.asarray(rr)))
        g = gl.adaptive_iterations_gl(o, cc, rr, m, iterations=30)
        terms = _log2_need(o, cc, rr, pixel_angle, fraction, tol)
        tie = np.any([np.abs(t - np.rint(t)) < 1e-4 for t in terms], axis=0)
        print(f"\n{name} fraction {fraction} tol {tol}: {len(g)} pairs, counts {np.bincount(j).tolist()}, equal {np.mean(g == j):.4%}, ties {tie.sum()}")
        assert np.array_equal(g[~tie], j[~tie])
        assert np.all(np.abs(g - j) <= 1)
        seen |= set(j.tolist())
    assert len(seen) >= 8, f"counts too uniform to test: {sorted(seen)}"
    with pytest.raises(ValueError, match="no adaptive count"):
        gl.adaptive_iterations_gl(o[:1], cc[:1], rr[:1], name)


def _normals(tubes, cam, img):
    """Unit surface normals at the hits of `img`: (x - p(t)) / |x - p(t)| on the Hermite curve."""
    from tubejax import hermite_eval

    o, d = cam.rays(np.float64)
    hit = img.hit.ravel()
    seg = img.segment.ravel()[hit]
    t = img.t.ravel()[hit].astype(np.float64)[:, None]
    pos, tan = np.asarray(tubes.position, np.float64), np.asarray(tubes.tangent, np.float64)
    i, k = np.asarray(tubes.segments)[seg].T
    p = hermite_eval(pos[i], tan[i], pos[k], tan[k], t)
    x = o[hit] + img.depth.ravel()[hit].astype(np.float64)[:, None] * d[hit]
    n = np.zeros_like(o)
    n[hit] = (x - p) / np.linalg.norm(x - p, axis=1, keepdims=True)
    return n, d


def test_adaptive_image(gl):
    """The default method (`cubic`; the split methods share the count code, tested above)."""
    name = "cubic"
    from tubejax import datasets, orbit_camera, split
    from tubejax.methods import adaptive, get_method
    from tubejax.methods.cubic import segment_pieces
    from tubejax.render import render_raster

    tubes = datasets.default_scene()
    cam = orbit_camera(tubes, width=80, height=60, view="close", angle=120.0, elevation=-10.0)
    pixel_angle = 2 * np.tan(np.radians(cam.fov_y) / 2) / cam.height
    fraction = 0.5
    m = adaptive(name, pixel_angle=pixel_angle, fraction=fraction)
    r = gl.TubeRenderer(tubes, method=m)
    try:
        g = r.render(cam, iterations=30)
    finally:
        r.release()
    ref = gl.render_gl(tubes, cam, iterations=30, method=name)
    # The switch takes effect: a count that is always 2 (min 2, a 1000 px fraction) draws the
    # fixed-2 image, visibly off the 30-halving one.
    two = gl.render_gl(tubes, cam, iterations=30, method=adaptive(name, pixel_angle=pixel_angle, fraction=1e3, min_iterations=2))
    fixed2 = gl.render_gl(tubes, cam, iterations=2, method=name)
    np.testing.assert_array_equal(two.depth, fixed2.depth)
    off = np.abs(np.where(two.hit & ref.hit, two.depth, 0.0) - np.where(two.hit & ref.hit, ref.depth, 0.0)).max()
    assert off > 10 * pixel_angle * float(np.median(ref.depth[ref.hit])), off
    j = render_raster(tubes, cam, iterations=30, method=m)

    # Same counts, same kernel: the fixed-count bound at the fewest halvings.
    pcs = segment_pieces(tubes) if get_method(name).control_points == 4 else split(tubes)
    c64, r64 = np.asarray(pcs.control, np.float64), np.asarray(pcs.control_radius, np.float64)
    n = c64.shape[1] - 1
    speed = (n * (np.linalg.norm(np.diff(c64, axis=1), axis=-1).max(1) + np.abs(np.diff(r64, axis=1)).max(1))).max()
    both = g.hit & j.hit
    dd = np.abs(np.where(both, g.depth, 0.0) - np.where(both, j.depth, 0.0))
    mismatch = (g.hit != j.hit) | (dd > 2.0 ** -m.adaptive.min_iterations * speed)
    # Against the 30-halving image: surface displacement in pixel footprints.
    nrm, d = _normals(tubes, cam, ref)
    same = g.hit & ref.hit & (g.segment == ref.segment)
    cos = np.abs(np.sum(nrm * d, 1)).reshape(g.hit.shape)
    disp = np.abs(np.where(same, g.depth, 0.0) - np.where(same, ref.depth, 0.0)) * cos / (np.where(same, ref.depth, 1.0) * pixel_angle)
    coverage = np.mean((g.hit != ref.hit) | (g.hit & ref.hit & (g.segment != ref.segment)))
    print(f"\n{name}: {g.hit.mean():.1%} hit; vs render_raster: {mismatch.sum()} px outside the bound; vs 30 halvings: "
          f"max displacement {disp.max():.2e} px (bound {fraction}), coverage changed {coverage:.3%}")
    assert g.hit.mean() > 0.05
    assert mismatch.mean() < 0.002
    assert disp.max() <= fraction
    assert coverage < 0.005


def test_cli_render_adaptive(gl, tmp_path, capsys):
    """`tubejax render --adaptive F` draws `render_gl(method=adaptive(method, pixel angle, F))`
    with 30 as the upper limit; bad fractions and non-halving methods are clear errors."""
    from tubejax import datasets, orbit_camera
    from tubejax.cli import main
    from tubejax.methods import adaptive

    args = ["render", "--size", "48", "36", "--view", "close", "--aa", "none", "--footprint", "0", "--out", str(tmp_path / "a.png")]  # the exact buffers
    assert main(args + ["--adaptive", "0.25", "--buffers", str(tmp_path / "a.npz")]) == 0
    assert "cubic+adaptive(0.25px)" in capsys.readouterr().out
    tubes = datasets.default_scene()
    cam = orbit_camera(tubes, view="close", angle=30.0, width=48, height=36)
    want = gl.render_gl(tubes, cam, iterations=30, method=adaptive("cubic", pixel_angle=2 * np.tan(np.radians(cam.fov_y) / 2) / 36, fraction=0.25))
    with np.load(tmp_path / "a.npz") as f:
        np.testing.assert_array_equal(f["depth"], want.depth)
    assert main(args + ["--adaptive", "0"]) == 2
    assert "argument --adaptive: must be a number > 0" in capsys.readouterr().err
    assert main(args + ["--adaptive", "0.5", "--method", "sphere_tracing"]) == 2
    assert "does not halve" in capsys.readouterr().err
