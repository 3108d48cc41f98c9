"""Image options (`tubejax.Style`), colouring and cameras: each does what it says.

References are independent of the renderers: the coverage of a straight tube is counted
with 16 x 16 analytic ray/cylinder tests per pixel (float64), colours come from matplotlib,
footprint radii from the cubic Hermite formula (`tubejax.reference.hermite`), framing from
the bounding sphere's tangent cone projected by the camera's own matrices. The JAX
renderers are checked against the GL one with the same options. Images are small and use
one kernel (the default), so this file compiles little.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from tubejax import Style, Tubes, color_by, colorbar, datasets, direction_colors, frame_camera, look_at_camera, min_footprint, orbit_camera, standard_camera
from tubejax._colors import node_tangents
from tubejax.constants import MSAA4_OFFSETS
from tubejax.camera import STANDARD_VIEWS, bounding_sphere, check_look_at, fit_distance, orbit_direction
from tubejax.cli import main
from tubejax.reference import hermite

gl_only = pytest.mark.gl

ANGLE = np.radians(17.0)
AXIS = np.array([np.cos(ANGLE), 0.0, np.sin(ANGLE)])  # a rod tilted in the image: slanted edges
L = 20.0  # its ends lie far outside the frame


def rod(radius, segments=80):
    """A straight tube along AXIS through the origin, of `segments` equal segments (short
    ones: the root search resolves the curve parameter to 2^-8 of a segment)."""
    s = np.linspace(-L, L, segments + 1)[:, None]
    return Tubes.from_arrays(s * AXIS, radius, np.broadcast_to(2 * L / segments * AXIS, (segments + 1, 3)))


def rod_camera(tubes, width=64, height=48):
    return look_at_camera(tubes, eye=(0.0, -6.0, 0.0), target=(0.0, 0.0, 0.0), width=width, height=height)


def rod_coverage(cam, radius, n=16):
    """Share of n x n sample rays per pixel that pass within `radius` of the rod's axis."""
    g = (np.arange(n) + 0.5) / n
    o, d = cam.sample_rays(np.stack(np.meshgrid(g, g), -1).reshape(-1, 2), np.float64)
    w = np.cross(d, AXIS)
    dist = np.abs(((o + L * AXIS) * w).sum(1)) / np.linalg.norm(w, axis=1)
    return (dist <= radius).reshape(cam.height, n, cam.width, n).mean((1, 3))


def ndc(cam, points):
    clip = (cam.projection_matrix() @ cam.view_matrix() @ np.c_[points, np.ones(len(points))].T).T
    return clip[:, :2] / clip[:, 3:]


# ---------------------------------------------------------------- anti-aliasing


@gl_only
def test_anti_aliasing_changes_edges_only_and_follows_the_true_coverage(gl):
    tubes = rod(0.35)
    cam = rod_camera(tubes)
    ref = rod_coverage(cam, 0.35)
    edge, inside, outside = (ref > 0) & (ref < 1), ref == 1, ref == 0
    r = gl.TubeRenderer(tubes)
    img = {aa: r.render(cam, style=Style(aa=aa)) for aa in ("none", "msaa4", "ssaa2", "ssaa4")}
    err = {aa: np.abs(i.alpha - ref)[edge].mean() for aa, i in img.items()}
    print("\nmean coverage error on the", edge.sum(), "edge pixels:", {k: round(v, 4) for k, v in err.items()})
    assert edge.sum() > 100
    assert err["none"] > 0.15  # the staircase: 0 or 1 where the truth lies between
    assert err["msaa4"] < 0.5 * err["none"] and err["ssaa2"] < 0.5 * err["none"]
    assert err["ssaa4"] < 0.5 * err["msaa4"]  # 16 samples beat 4
    for aa, i in img.items():
        np.testing.assert_array_equal(i.alpha[inside], 1.0)
        np.testing.assert_array_equal(i.alpha[outside], 0.0)
        np.testing.assert_array_equal(i.color[outside], 1.0)  # the white background, untouched
    # MSAA against the aliased image: large changes only on edge pixels; inside, the
    # average of four shadings differs little from the centre's.
    diff = np.abs(img["msaa4"].color - img["none"].color).max(-1)
    assert np.all(edge[diff > 0.08])
    assert diff[inside].max() < 0.08 and diff[edge].mean() > 0.1


@gl_only
def test_frame_then_read_image(gl):
    """`frame` draws the style's sample image; `read_image` finishes it (darkening and outlines
    need the camera's pixel size; without it they are left out)."""
    tubes = datasets.default_scene()
    cam = orbit_camera(tubes, width=40, height=30)
    r = gl.TubeRenderer(tubes, style=Style(aa="ssaa2", darkening=0.5))
    full = r.render(cam)
    fbo = r.frame(cam)
    assert fbo.size == (80, 60)
    np.testing.assert_array_equal(r.read_image(cam).color, full.color)
    no_camera = r.read_image()
    np.testing.assert_array_equal(no_camera.color, r.read_image(cam, style=Style(aa="ssaa2")).color)
    with pytest.raises(ValueError, match="2x2 samples per pixel"):
        r.read_image(cam, style=Style())


@gl_only
def test_msaa_sample_positions_are_the_driver_s(gl):
    from tubejax.gl._render import msaa_cells, msaa_positions

    ctx = gl.default_context()
    pos = msaa_positions(ctx)
    np.testing.assert_allclose(pos[msaa_cells(ctx)], MSAA4_OFFSETS, atol=1e-6)
    assert ctx.error == "GL_NO_ERROR"


# ---------------------------------------------------------------- background, alpha


@gl_only
def test_background_and_alpha(gl):
    tubes = datasets.default_scene()
    cam = orbit_camera(tubes, width=64, height=48)
    bg = (0.2, 0.3, 0.4)
    r = gl.TubeRenderer(tubes)
    opaque = r.render(cam, style=Style(aa="msaa4", background=bg))
    clear = r.render(cam, style=Style(aa="msaa4", background=bg, transparent=True))
    miss = opaque.alpha == 0
    assert miss.mean() > 0.3 and (opaque.alpha == 1).mean() > 0.1
    np.testing.assert_array_equal(opaque.color[miss], np.broadcast_to(np.float32(bg), opaque.color[miss].shape))
    np.testing.assert_array_equal(clear.alpha, opaque.alpha)
    assert ((clear.alpha > 0) & (clear.alpha < 1)).any()  # edges are partly covered
    # Straight colour with alpha, composited over the background, is the opaque image.
    rgba = clear.rgba
    np.testing.assert_allclose(rgba[..., :3] * rgba[..., 3:] + (1 - rgba[..., 3:]) * np.asarray(bg), opaque.color, atol=2e-6)
    full = opaque.alpha == 1
    np.testing.assert_allclose(clear.color[full], opaque.color[full], atol=1e-6)
    assert gl.default_context().error == "GL_NO_ERROR"


# ---------------------------------------------------------------- darkening, outlines


def crossing():
    """Two rods crossing in an X, one 1.5 units nearer the eye (at -y) than the other."""
    a, b = np.array([1.0, 0.0, 1.0]) / np.sqrt(2), np.array([1.0, 0.0, -1.0]) / np.sqrt(2)
    front, back = np.array([0.0, -0.75, 0.0]), np.array([0.0, 0.75, 0.0])
    pos = [front - 3 * a, front + 3 * a, back - 3 * b, back + 3 * b]
    tan = [6 * a, 6 * a, 6 * b, 6 * b]
    return Tubes.from_arrays(pos, 0.25, tan, segments=[[0, 1], [2, 3]])


@gl_only
def test_depth_darkening_darkens_what_lies_behind(gl):
    tubes = crossing()
    cam = look_at_camera(tubes, eye=(0.0, -9.0, 0.0), target=(0.0, 0.0, 0.0), width=64, height=64)
    r = gl.TubeRenderer(tubes)
    plain, dark = r.render(cam), r.render(cam, style=Style(darkening=0.8, darkening_radius=4))
    drop = plain.color.mean(-1) - dark.color.mean(-1)
    front, back = plain.segment == 0, plain.segment == 1
    np.testing.assert_array_equal(dark.color[~plain.hit], plain.color[~plain.hit])
    behind = drop[back & ndimage.binary_dilation(front, iterations=3)].mean()  # the rear rod next to the front one
    alone = drop[back & ~ndimage.binary_dilation(front, iterations=16)].mean()  # far from it: only its own rims
    print(f"\nmean darkening: rear rod next to the front one {behind:.3f}, front rod {drop[front].mean():.3f}, rear rod alone {alone:.3f}")
    assert behind > 0.3
    assert drop[front].mean() < 0.1 * behind and alone < 0.1 * behind
    assert drop.min() >= 0  # darkening only


@gl_only
def test_outlines_lie_behind_silhouettes_and_grow_with_the_width(gl):
    tubes = crossing()
    cam = look_at_camera(tubes, eye=(0.0, -9.0, 0.0), target=(0.0, 0.0, 0.0), width=64, height=64)
    r = gl.TubeRenderer(tubes)
    plain = r.render(cam)
    lines = {}
    for width in (1, 2):
        img = r.render(cam, style=Style(outline=width))
        changed = np.abs(img.color - plain.color).max(-1) > 0
        line = changed & np.all(img.color == 0.0, -1)
        np.testing.assert_array_equal(changed, line)  # every change is a black line
        assert not (line & (plain.segment == 0)).any()  # the front rod keeps its colour
        assert not (line & (plain.segment == 1) & ~ndimage.binary_dilation(plain.segment == 0, iterations=width)).any()
        np.testing.assert_array_equal(img.alpha[line], 1.0)  # a line covers the background
        lines[width] = line.sum()
    assert lines[1] > 60 and 1.6 * lines[1] < lines[2] < 2.4 * lines[1]


# ---------------------------------------------------------------- footprint


def test_min_footprint_radius_is_the_footprint_along_the_curve():
    tubes = datasets.helix(n_segments=12, radius=1e-4, dtype=np.float64)
    cam = orbit_camera(tubes, width=80, height=60)
    out = min_footprint(tubes, cam, 2.0)
    assert min_footprint(tubes, cam, 0.0) is tubes
    _, _, fwd = cam.basis()
    k = 0.5 * 2.0 * cam.pixel_angle()
    i, j = np.asarray(tubes.segments).T
    t = np.linspace(0, 1, 9)[None].repeat(len(i), 0)
    p, m = np.asarray(out.position), np.asarray(out.tangent)
    pos = hermite(p[i], m[i], p[j], m[j], t)
    r, dr = np.asarray(out.radius), np.asarray(out.radius_tangent)
    rad = hermite(r[i], dr[i], r[j], dr[j], t)
    np.testing.assert_allclose(rad, k * ((pos - np.asarray(cam.eye)) @ fwd), rtol=1e-9)
    assert np.all(np.asarray(out.radius) > np.asarray(tubes.radius))
    thick = min_footprint(datasets.helix(n_segments=12, radius=0.3), cam, 2.0)  # already wider: kept
    np.testing.assert_array_equal(np.asarray(thick.radius), np.float32(0.3))
    with pytest.raises(ValueError, match="footprint"):
        min_footprint(tubes, cam, -1.0)


@gl_only
def test_footprint_keeps_a_sub_pixel_tube_connected(gl):
    tubes = rod(0.004)  # 0.04 pixels wide
    cam = rod_camera(tubes, 96, 64)
    r = gl.TubeRenderer(tubes)
    thin, kept = r.render(cam), r.render(cam, style=Style(footprint=1.0))
    eight = np.ones((3, 3))
    assert ndimage.label(thin.hit, eight)[1] != 1  # dots, or nothing
    labels, n = ndimage.label(kept.hit, eight)
    assert n == 1
    cols = kept.hit.sum(0)
    assert cols.min() >= 1 and np.median(cols) <= 2  # continuous, and about one pixel wide


# ---------------------------------------------------------------- JAX = GL


@gl_only
@pytest.mark.parametrize("style", [Style(aa="msaa4", darkening=0.5, outline=1.0, transparent=True), Style(aa="ssaa2", footprint=1.0, background=(0.1, 0.1, 0.1))], ids=["msaa4-dark-outline-alpha", "ssaa2-footprint"])
def test_jax_renderer_has_the_gl_options(gl, style):
    from skimage.metrics import structural_similarity

    from tubejax.render import render_raster

    tubes = datasets.helix(n_segments=24, radius=0.03, turns=3)
    cam = orbit_camera(tubes, width=48, height=40, angle=50)
    g, j = gl.render_gl(tubes, cam, style=style), render_raster(tubes, cam, style=style)
    same = np.abs(g.alpha - j.alpha) < 1e-6
    print(f"\n{style.aa}: alpha equal on {same.mean():.2%}, hit {g.hit.mean():.1%}")
    assert g.hit.mean() > 0.05
    assert same.mean() > 0.99
    assert structural_similarity(g.color, j.color, channel_axis=2, data_range=1.0) > 0.98
    np.testing.assert_array_equal(g.hit, j.hit)


@pytest.mark.parametrize("style", [Style(aa="msaa4", darkening=0.5, outline=1.0, transparent=True), Style(aa="ssaa2", footprint=1.0, background=(0.1, 0.1, 0.1))], ids=["msaa4-dark-outline-alpha", "ssaa2-footprint"])
def test_compute_renderer_has_the_gl_options(gl, style):
    """The compute-shader frame (`render_compute`) casts the same sample image as the raster
    path (MSAA at the driver's positions, supersampling, raised radii) and is finished alike."""
    tubes = datasets.helix(n_segments=24, radius=0.03, turns=3)
    cam = orbit_camera(tubes, width=48, height=40, angle=50)
    g, c = gl.render_gl(tubes, cam, style=style), gl.render_compute(tubes, cam, style=style)
    r = gl.ComputeRenderer(tubes, style=style)
    try:
        np.testing.assert_array_equal(r.render(cam).alpha, c.alpha)
        plain = r.render(cam, style=Style())  # back to the tubes' own radii and BVH
    finally:
        r.release()
    np.testing.assert_array_equal(plain.segment, gl.render_compute(tubes, cam).segment)
    same = np.abs(g.alpha - c.alpha) < 1e-6
    assert g.hit.mean() > 0.05 and same.mean() > 0.995 and np.mean(g.hit == c.hit) > 0.995
    assert np.mean(np.abs(c.alpha - plain.hit) > 0.1) > 0.02  # the options changed the picture
    np.testing.assert_allclose(c.color, g.color, atol=2e-2)  # test_gl_bvh: the same shading


@pytest.mark.slow  # 15 to 25 s of compiling `trace` for its shapes; the code it shares with render_raster is tested above
@gl_only
def test_brute_force_renderer_has_the_options(gl):
    """`render_trace` draws the same sample image as the GL renderer (every sample a ray)."""
    from tubejax.render import render_trace

    tubes = datasets.helix(n_segments=8, radius=0.08, turns=1)
    cam = orbit_camera(tubes, width=16, height=12, angle=50)
    style = Style(aa="msaa4", outline=1.0, transparent=True)
    a, b = render_trace(tubes, cam, style=style), gl.render_gl(tubes, cam, style=style)
    assert a.hit.mean() > 0.1 and ((a.alpha > 0) & (a.alpha < 1)).any()
    np.testing.assert_array_equal(a.alpha, b.alpha)
    np.testing.assert_allclose(a.color, b.color, atol=2e-3)


# ---------------------------------------------------------------- colour


def test_color_by_maps_node_values_through_the_colour_map():
    import matplotlib

    tubes = datasets.helix(n_segments=10)
    v = np.linspace(-1.0, 3.0, tubes.num_nodes)
    out = color_by(tubes, v, "magma", vmin=0.0, vmax=2.0)
    c, cm = np.asarray(out.color), matplotlib.colormaps["magma"]
    np.testing.assert_allclose(c[0], cm(0.0)[:3], atol=1e-6)  # below vmin: clamped
    np.testing.assert_allclose(c[-1], cm(1.0)[:3], atol=1e-6)  # above vmax
    k = int(np.argmin(np.abs(v - 1.0)))
    np.testing.assert_allclose(c[k], cm((v[k] - 0.0) / 2.0)[:3], atol=1e-6)
    default = np.asarray(color_by(tubes, v).color)  # the values' own range
    np.testing.assert_allclose(default[[0, -1]], np.asarray(matplotlib.colormaps["viridis"]([0.0, 1.0]))[:, :3], atol=1e-6)
    # Tangents: central differences along the chain (Catmull-Rom, as for polylines).
    from tubejax import catmull_rom_tangents

    np.testing.assert_allclose(node_tangents(tubes, c), catmull_rom_tangents(c), atol=1e-6)
    with pytest.raises(ValueError, match="one number per node"):
        color_by(tubes, v[:-1])
    with pytest.raises(ValueError, match="unknown colour map"):
        color_by(tubes, v, "nonsense")
    with pytest.raises(ValueError, match="vmin <= vmax"):
        color_by(tubes, v, vmin=2.0, vmax=1.0)


def test_direction_colors_are_the_absolute_unit_tangent():
    d = np.array([[0.6, -0.8, 0.0], [0.0, 0.0, -2.0], [3.0, 0.0, 0.0]])
    tubes = Tubes.from_arrays(np.cumsum(d, 0), 0.1, d)
    np.testing.assert_allclose(np.asarray(direction_colors(tubes).color), [[0.6, 0.8, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]], atol=1e-6)


def test_colorbar_shows_the_map_from_vmin_at_the_bottom_to_vmax_at_the_top():
    import matplotlib

    bar = colorbar("viridis", 0.0, 10.0, 200, label="fa")
    assert bar.shape[0] == 200 and bar.shape[2] == 4 and 40 < bar.shape[1] < 150
    np.testing.assert_array_equal(bar[..., 3], 1.0)  # opaque on the background
    font = 200 / 40
    col = int(font * 0.8 + font * 0.6)  # the middle of the bar (its axes start at 0.8 font sizes)
    for frac in (0.1, 0.5, 0.9):
        row = int(round((1 - (0.06 + 0.88 * frac)) * 200))
        np.testing.assert_allclose(bar[row, col, :3], matplotlib.colormaps["viridis"](frac)[:3], atol=0.03)
    clear = colorbar("viridis", 0.0, 10.0, 200, transparent=True)
    assert clear[..., 3].min() == 0.0


# ---------------------------------------------------------------- cameras


@pytest.mark.parametrize("size", [(100, 300), (300, 100), (200, 200)], ids=["tall", "wide", "square"])
def test_framing_fits_the_bounding_sphere_on_both_axes(size):
    tubes = datasets.bundle(n_tubes=20, n_segments=400, seed=1)
    w, h = size
    cam = orbit_camera(tubes, angle=90.0, elevation=0.0, width=w, height=h)
    c, rad = bounding_sphere(tubes)
    eye = np.asarray(cam.eye)
    dist = np.linalg.norm(eye - c)
    # The sphere's outline seen from the eye: its tangent cone's circle of contact.
    right, up, fwd = cam.basis()
    beta = np.arcsin(rad / dist)
    phi = np.linspace(0, 2 * np.pi, 721)
    rim = eye + dist * np.cos(beta) * (np.cos(beta) * fwd + np.sin(beta) * (np.cos(phi)[:, None] * right + np.sin(phi)[:, None] * up))
    q = np.abs(ndc(cam, rim))
    assert q.max() <= 1 + 1e-9
    limiting = 0 if w < h else 1
    assert q[:, limiting].max() > 1 - 1e-6  # it fits tightly
    # The vertical fit alone (before) cut a tall frame's sides.
    old = rad / np.sin(np.radians(cam.fov_y) / 2)
    if w < h:
        assert old < fit_distance(rad, cam.fov_y, w, h)


def test_bounding_sphere_holds_every_tube():
    tubes = datasets.furball(n_tubes=6, n_segments=120, seed=2)
    c, rad = bounding_sphere(tubes)
    i, j = np.asarray(tubes.segments).T
    p, m = np.asarray(tubes.position, np.float64), np.asarray(tubes.tangent, np.float64)
    r, dr = np.asarray(tubes.radius, np.float64), np.asarray(tubes.radius_tangent, np.float64)
    t = np.linspace(0, 1, 65)[None].repeat(len(i), 0)
    far = np.linalg.norm(hermite(p[i], m[i], p[j], m[j], t) - c, axis=-1) + hermite(r[i], dr[i], r[j], dr[j], t)
    assert far.max() <= rad * (1 + 1e-9)
    assert far.max() > 0.95 * rad


@gl_only
def test_tall_frame_of_the_issue_keeps_both_ends(gl):
    """`tubejax render bundle.npz --size 200 500 --angle 90 --elevation 0` cut both ends off."""
    from dataclasses import replace

    tubes = datasets.bundle(n_tubes=20, n_segments=400, seed=1)
    cam = orbit_camera(tubes, angle=90.0, elevation=0.0, width=40, height=100)
    c, rad = bounding_sphere(tubes)
    vertical_only = replace(cam, eye=tuple(c + rad / np.sin(np.radians(cam.fov_y) / 2) * orbit_direction(90.0, 0.0)))
    seg = np.asarray(tubes.segments)
    ends = np.asarray(tubes.position, np.float64)[np.flatnonzero(np.bincount(seg.ravel()) == 1)]  # each fibre's two ends

    def pixels(camera):  # (col, row) of the ends' projections
        q = ndc(camera, ends)
        return np.stack([(q[:, 0] + 1) / 2 * camera.width, (1 - q[:, 1]) / 2 * camera.height], 1)

    px, old = pixels(cam), pixels(vertical_only)
    assert ((old[:, 0] < 0) | (old[:, 0] >= 40)).mean() > 0.3  # the fit of before cut off the sides
    assert np.all((px >= 0) & (px < [40, 100]))
    img = gl.render_gl(tubes, cam, style=Style(footprint=1.0))
    near = ndimage.binary_dilation(img.hit, iterations=1)
    assert near[px[:, 1].astype(int), px[:, 0].astype(int)].all()  # and the ends are drawn


def test_standard_views_look_along_their_axes():
    tubes = datasets.default_scene()
    c, rad = bounding_sphere(tubes)
    for name, (direction, up) in STANDARD_VIEWS.items():
        cam = standard_camera(tubes, name, width=64, height=48)
        right, cam_up, fwd = cam.basis()
        np.testing.assert_allclose(fwd, -np.asarray(direction), atol=1e-12, err_msg=name)
        np.testing.assert_allclose(cam_up, up, atol=1e-12, err_msg=name)
    x, y, z = np.eye(3) * rad / 2
    # Radiological: the patient's right (+x) on the image's left; axial from the feet
    # with anterior (+y) up; sagittal from the left with anterior on the image's left.
    for name, point, axis, sign in [("axial", x, 0, -1), ("axial", y, 1, 1), ("coronal", x, 0, -1), ("coronal", z, 1, 1),
                                    ("sagittal", y, 0, -1), ("sagittal", z, 1, 1), ("top", y, 1, 1), ("right", y, 0, 1), ("front", x, 0, -1)]:
        q = ndc(standard_camera(tubes, name), c[None] + point)[0]
        assert np.sign(q[axis]) == sign, (name, point, q)
    assert standard_camera(tubes, "axial").eye[2] < c[2]  # from below
    with pytest.raises(ValueError, match="unknown standard view"):
        standard_camera(tubes, "oblique")


def test_look_at_camera_and_orbit_directions():
    tubes = datasets.default_scene()
    cam = look_at_camera(tubes, eye=(5.0, 1.0, 2.0), target=(0.0, 0.0, 1.0), up=(0.0, 1.0, 0.0), width=30, height=20)
    assert cam.eye == (5.0, 1.0, 2.0) and cam.target == (0.0, 0.0, 1.0) and cam.up == (0.0, 1.0, 0.0)
    c, rad = bounding_sphere(tubes)
    assert cam.far > np.linalg.norm(np.asarray(cam.eye) - c) + rad and cam.near > 0
    for bad, msg in [(((1, 1, 1), (1, 1, 1), (0, 0, 1)), "coincide"), (((0, 0, 5), (0, 0, 0), (0, 0, 1)), "parallel"), (((0, 0, 5), None, (0, 0, 0)), "zero"),
                     (((0, np.nan, 5), None, (0, 0, 1)), "finite")]:
        with pytest.raises(ValueError, match=msg):
            check_look_at(*bad)
    f = frame_camera(tubes, orbit_direction(30.0, 20.0), width=64, height=48)
    o = orbit_camera(tubes, angle=30.0, elevation=20.0, width=64, height=48)
    assert f == o


# ---------------------------------------------------------------- options and errors


def test_style_refuses_bad_values():
    for kwargs, msg in [(dict(aa="fxaa"), "aa must be one of"), (dict(darkening=1.5), "darkening must be"), (dict(outline=-1), "outline must be"),
                        (dict(background=(1, 2, 3)), "background must be"), (dict(darkening_radius=0), "darkening_radius"), (dict(footprint=float("nan")), "footprint")]:
        with pytest.raises(ValueError, match=msg):
            Style(**kwargs)
    assert Style(aa="ssaa4").factor == 4 and len(Style(aa="msaa4").samples) == 4


@gl_only
def test_render_command_with_image_options(gl, tmp_path, capsys):
    from PIL import Image

    out = tmp_path / "x.png"
    assert main(["render", "--size", "48", "36", "--aa", "ssaa2", "--outline", "1", "--transparent", "--color-by", "radius", "--colorbar", "--out", str(out)]) == 0
    assert "aa ssaa2" in capsys.readouterr().out
    im = np.asarray(Image.open(out))
    assert im.shape[0] == 36 and im.shape[1] > 48 + 20 and im.shape[2] == 4  # the colour bar beside it
    alpha = im[:, :48, 3]
    assert (alpha == 0).any() and (alpha == 255).any() and ((alpha > 0) & (alpha < 255)).any()
    vals = tmp_path / "v.txt"
    from tubejax import datasets as ds

    np.savetxt(vals, np.arange(ds.default_scene().num_nodes))
    assert main(["render", "--size", "32", "24", "--aa", "none", "--color-by", "values", "--values", str(vals), "--standard-view", "top", "--out", str(tmp_path / "y.png")]) == 0


@gl_only
def test_color_by_a_scalar_of_the_file(gl, tmp_path):
    """`--color-by NAME` colours by the tube file's per-node scalar `NAME` (`Tubes.values`),
    as `color_by` with that column does; a name the file lacks is a usage error naming the
    file's scalars."""
    from tubejax import save

    base = datasets.helix(n_segments=12, radius=0.08, turns=1)
    n = base.num_nodes
    fa = np.linspace(0.2, 0.9, n) ** 2
    tubes = Tubes.from_arrays(base.position, base.radius, base.tangent, base.radius_tangent, base.segments, values={"fa": fa, "md": -fa})
    path = tmp_path / "t.npz"
    save(path, tubes)
    out, bufs = tmp_path / "x.png", tmp_path / "x.npz"
    argv = ["render", str(path), "--size", "40", "32", "--aa", "none", "--darkening", "0", "--footprint", "0", "--angle", "40"]
    assert main(argv + ["--color-by", "fa", "--cmap", "magma", "--out", str(out), "--buffers", str(bufs)]) == 0
    cam = frame_camera(tubes, orbit_direction(40.0, 20.0), width=40, height=32)
    want = gl.render_gl(color_by(tubes, fa, "magma"), cam)
    got = np.load(bufs)
    assert want.hit.mean() > 0.05
    np.testing.assert_array_equal(got["segment"], want.segment)
    np.testing.assert_allclose(got["color"], want.color, atol=1e-6)
    plain = gl.render_gl(tubes, cam)
    assert np.abs(want.color - plain.color)[want.hit].max() > 0.2  # the map, not the default grey


@pytest.mark.parametrize(
    "argv, needle",
    [
        ("render --aa fxaa", "argument --aa: invalid choice"),
        ("render --darkening 2", "argument --darkening: must be a number in [0, 1]"),
        ("render --outline -1", "argument --outline"),
        ("render --footprint nan", "argument --footprint"),
        ("render --background nocolour", "argument --background: must be a colour"),
        ("render --color-by x --cmap nocmap", "argument --cmap: unknown colour map"),
        ("render --colorbar", "argument --colorbar: needs a scalar colouring"),
        ("render --color-by values", "argument --values: needed by --color-by values"),
        ("render --vmin 1", "argument --vmin: needs a scalar colouring"),
        ("render --color-by x --vmin 2 --vmax 1", "vmin 2 > vmax 1"),
        ("render --color-by fa", "argument --color-by: 'fa' is neither a colouring (file, direction, radius, x, y, z, values) nor a scalar of the tubes (they have: none)"),
        ("render --color-by a,b", "argument --color-by: must be one of file, direction"),
        ("render --eye 1 2 3 --angle 10", "argument --angle: not allowed with --eye"),
        ("render --eye 1 2 3 --standard-view top", "argument --standard-view: not allowed with --eye"),
        ("render --standard-view top --elevation 10", "argument --elevation: not allowed with --standard-view"),
        ("render --standard-view oblique", "argument --standard-view: invalid choice"),
        ("render --up 0 1 0", "argument --up: needs --eye"),
        ("render --eye 0 0 5 --target 0 0 5", "argument --eye: eye and target coincide"),
        ("render --eye 0 0 5 --target 0 0 0", "argument --eye: up [0.0, 0.0, 1.0] is parallel"),
        ("render --transparent --out {f}/x.jpg", "argument --transparent: {f}/x.jpg is JPEG"),
        ("render --backend jax --size 40000 40000 --aa msaa4", "(80000x80000 samples with --aa msaa4)"),
        ("view --aa nope", "argument --aa: invalid choice"),
        ("view --eye 1 2 3 --view close", "argument --view: not allowed with --eye"),
    ],
)
def test_bad_image_options_are_one_line(argv, needle, tmp_path, capsys):
    rc = main([a.format(f=tmp_path) for a in argv.split()])
    err = capsys.readouterr().err
    assert rc == 2, err
    assert needle.format(f=tmp_path) in err and "Traceback" not in err and err.count("\n") == 1, err
    assert not list(tmp_path.iterdir())
