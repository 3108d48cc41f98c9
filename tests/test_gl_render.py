"""Whole images: the GLSL renderer against the JAX reference renderer that emulates it.

Same scene, same camera, float32 both sides. The JAX side (`render_raster`) runs the same
kernel on the same fragments, so per pixel the bounds of test_gl_intersect.py apply:
depth within w * speed (w = 2^-ITERATIONS, speed = the largest sphere speed of the scene's
sub-segments). A pixel is *mismatched* if one side hits and the other not, or the depths
differ by more than that (a grazing ray hits a nearer tube on one side only); mismatched
pixels must stay below 0.1% (silhouette pixels). Colours: SSIM (scikit-image) >= 0.99.
"""

from __future__ import annotations

import numpy as np
import pytest

from _gl_pairs import sphere_speed
from tubejax import ITERATIONS, Tubes, datasets, orbit_camera, split
from tubejax.constants import BACKGROUND, DEFAULT_ALBEDO
from tubejax.render import render_raster

pytestmark = pytest.mark.gl

W = 2.0**-ITERATIONS


def max_speed(tubes):
    subs = split(tubes)
    return float(sphere_speed(np.asarray(subs.control, np.float64), np.asarray(subs.control_radius, np.float64)).max())


def compare(a, b, tubes):
    """Mismatched-pixel mask, depth bound and SSIM of two Images."""
    from skimage.metrics import structural_similarity

    bound = W * max_speed(tubes)
    both = a.hit & b.hit
    ddepth = np.abs(np.where(both, a.depth, 0.0) - np.where(both, b.depth, 0.0))
    mismatch = (a.hit != b.hit) | (ddepth > bound)
    ssim = structural_similarity(a.color, b.color, channel_axis=2, data_range=1.0)
    return mismatch, ddepth, bound, ssim


def no_colour(tubes):
    return Tubes(position=tubes.position, radius=tubes.radius, tangent=tubes.tangent, radius_tangent=tubes.radius_tangent, segments=tubes.segments)


CASES = {
    "scene-far": (datasets.default_scene, dict(view="far", angle=30.0)),
    "scene-close": (datasets.default_scene, dict(view="close", angle=120.0, elevation=-10.0)),
    "furball-close": (lambda: datasets.furball(n_tubes=24, n_segments=480, seed=3), dict(view="close", angle=10.0)),
    "bundle-far": (lambda: datasets.bundle(n_tubes=40, n_segments=800, seed=1), dict(view="far", angle=70.0, elevation=5.0)),
    "grey-helix-close": (lambda: no_colour(datasets.helix(n_segments=48, radius=0.15, radius_variation=0.6)), dict(view="close", angle=60.0)),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_glsl_image_matches_jax_reference(gl, case):
    make, view = CASES[case]
    tubes = make()
    cam = orbit_camera(tubes, width=128, height=96, **view)
    g = gl.render_gl(tubes, cam, method="bisection")  # the split's bounds (cubic: test_gl_methods.py)
    j = render_raster(tubes, cam, method="bisection")
    mismatch, ddepth, bound, ssim = compare(g, j, tubes)
    ok = g.hit & j.hit & ~mismatch
    dcol = np.abs(g.color - j.color).max(-1)
    print(f"\n{case}: {g.hit.mean():.1%} hit, mismatched {mismatch.sum()} px ({mismatch.mean():.3%}), "
          f"max depth diff {ddepth[ok].max():.2e} (bound {bound:.2e}), SSIM {ssim:.5f}, max colour diff {dcol[ok].max():.4f}")
    assert g.hit.mean() > 0.02
    assert mismatch.mean() < 0.001
    assert ssim >= 0.99
    # Shading differences follow from the normals' (|dn| small away from grazing).
    assert np.percentile(dcol[ok], 99.9) < 0.02
    np.testing.assert_array_equal(g.color[~g.hit], np.broadcast_to(np.float32(BACKGROUND), g.color[~g.hit].shape))
    same = ok & (g.segment == j.segment)
    assert same.sum() > 0.98 * ok.sum()
    assert np.all((g.segment[g.hit] >= 0) & (g.segment[g.hit] < tubes.num_segments))
    assert np.all((g.t[g.hit] >= 0) & (g.t[g.hit] <= 1))


def test_grey_tubes_use_the_default_albedo(gl):
    tubes = no_colour(datasets.helix(n_segments=32, radius=0.2))
    cam = orbit_camera(tubes, view="far", width=64, height=64)
    g = gl.render_gl(tubes, cam)
    # Grey albedo: r = g = b on every hit pixel (ambient + diffuse scale it, specular adds white).
    c = g.color[g.hit]
    assert np.allclose(c[:, 0], c[:, 1], atol=1e-6) and np.allclose(c[:, 1], c[:, 2], atol=1e-6)
    assert c.min() >= DEFAULT_ALBEDO * 0.15 - 1e-6


def test_empty_fragment_shader_draws_nothing(gl):
    tubes = datasets.default_scene()
    cam = orbit_camera(tubes, view="far", width=64, height=64)
    r = gl.TubeRenderer(tubes)
    try:
        img = r.render(cam, mode="empty")
        assert not img.hit.any()
        times = r.time_frames([cam, cam], mode="shade")
        assert times.shape == (2,) and np.all(times > 0)
        with pytest.raises(ValueError, match="mode"):
            r.render(cam, mode="fancy")
        with pytest.raises(ValueError, match="iterations"):
            r.render(cam, iterations=0)
    finally:
        r.release()


def test_render_command_defaults_to_glsl_and_the_embedded_scene(gl, tmp_path, monkeypatch, capsys):
    from PIL import Image

    from tubejax.cli import main

    monkeypatch.chdir(tmp_path)
    assert main(["render"]) == 0
    out = capsys.readouterr().out
    png = tmp_path / "tubejax_render.png"
    assert png.exists() and str(png.resolve()) in out and "backend glsl" in out and "embedded default scene" in out
    img = np.asarray(Image.open(png))
    assert img.shape == (512, 512, 3) and (img != 255).any(axis=2).mean() > 0.1


def test_render_command_options(gl, tmp_path, capsys):
    from tubejax.cli import main
    from tubejax.io import save

    f = tmp_path / "helix.npz"
    save(f, datasets.helix(n_segments=16, radius=0.1))
    assert main(["render", str(f), "--out", str(tmp_path / "a.png"), "--size", "48", "32", "--view", "close", "--buffers", str(tmp_path / "b.npz")]) == 0
    with np.load(tmp_path / "b.npz") as z:
        assert z["depth"].shape == (32, 48) and z["segment"].max() < 16 and z["color"].shape == (32, 48, 3)
    assert main(["render", str(tmp_path / "missing.npz")]) == 2
    assert "missing.npz" in capsys.readouterr().err
    assert main(["render", "--size", "0", "10"]) == 2


def test_trace_command_glsl_equals_jax(gl, tmp_path):
    from tubejax.cli import main
    from tubejax.io import save

    tubes = datasets.default_scene()
    save(tmp_path / "t.npz", tubes)
    cam = orbit_camera(tubes, angle=75, view="far", width=40, height=40)
    o, d = cam.rays(np.float32)
    np.savez(tmp_path / "rays.npz", origin=o, direction=d)
    outs = {}
    for backend in ("jax", "glsl"):
        assert main(["trace", "--tubes", str(tmp_path / "t.npz"), "--rays", str(tmp_path / "rays.npz"), "--out", str(tmp_path / f"{backend}.npz"), "--backend", backend, "--method", "bisection"]) == 0
        with np.load(tmp_path / f"{backend}.npz") as z:
            outs[backend] = {k: z[k] for k in z.files}
    a, b = outs["glsl"], outs["jax"]
    assert set(a) == set(b)
    assert np.mean(a["hit"] != b["hit"]) <= 0.002
    both = a["hit"] & b["hit"]
    assert np.abs(a["distance"][both] - b["distance"][both]).max() <= W * max_speed(tubes)  # misses are inf
    assert np.mean(a["segment"][both] == b["segment"][both]) > 0.99


def test_eye_inside_a_box(gl):
    """Only the boxes' far sides are drawn, so a box around the eye still yields its fragments."""
    from tubejax import Camera, obb
    from tubejax._split import bezier2_eval

    tubes = datasets.helix(n_segments=12, turns=1, radius=0.3)
    subs = split(tubes)
    k = 5
    ctrl, rad = np.asarray(subs.control[k], np.float64), np.asarray(subs.control_radius[k], np.float64)
    box = obb(subs.control[k], subs.control_radius[k])
    lo, up, axes = (np.asarray(a, np.float64) for a in (box.lower, box.upper, box.axes))
    eye = axes.T @ (lo + 0.04 * (up - lo))  # near a corner of the box: outside the round tube
    curve = bezier2_eval(ctrl, np.linspace(0, 1, 201)[:, None, None])[:, 0]
    assert np.min(np.linalg.norm(curve - eye, axis=1)) > rad.max()
    assert bool(box.contains(np.asarray(eye, np.float32)))
    cam = Camera(eye=tuple(eye), target=tuple(eye + axes[0]), width=96, height=96, near=1e-3, far=50.0)
    g = gl.render_gl(tubes, cam, method="bisection")  # the split's bounds (cubic: test_gl_methods.py)
    j = render_raster(tubes, cam, method="bisection")
    mismatch, ddepth, bound, ssim = compare(g, j, tubes)
    assert (g.segment == k // 2).any()  # the segment around the eye is drawn
    assert mismatch.mean() < 0.001 and ssim >= 0.99
