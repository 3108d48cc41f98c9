"""Every GLSL method (`#define METHOD`) against the JAX method of the same name.

Both sides run in float32 on the same pairs: 2,400 rays aimed near random pieces (about
half hit) and 1,200 near-grazing rays (tangent to a sphere of the tube, offset by
r 10^U(-7,-1)); quadratic sub-segments for the split methods, cubic Bezier segments for
`cubic`. An independent float64 computation (`tangency`: the exact critical values of g,
degree 4 or 6, from numpy's polynomial roots) measures how close each ray comes to touching
the surface.

Bounds, with w the final bracket width on [0, 1] after N steps (bisection: 2^-N, each
side's midpoint within w/2 of the root; ITP: 2^-(N - ITP_N0) by its minmax guarantee, the
regula falsi point anywhere in the bracket, so each side within w of the root):
- hit/miss agree outside the grazing band closeness < w * speed + rounding (speed: how far
  the sphere moves per unit of t, n max|b_{k+1} - b_k| of the Bezier controls, the
  hodograph's hull; rounding: float32 error of g, degree n, about 2 n eps32 sum|g_k|, as a
  closeness divided by the smallest radius: matters for g of degree 6, whose coefficients
  cancel); inside it float32 rounding of the sign tests decides. At most 1% of all pairs
  disagree, at most 0.1% outside the band: a hit next to a near-double root of g, where the
  float32 roots of g move by more than the band says (seen for `cubic`: 1 pair in 3,600,
  which float32 JAX misses too at some step counts; float64 finds it).
- t: |t_gl - t_jax| <= w (bisection), 2 w (ITP) outside the band.
- distance: |d_gl - d_jax| <= (bound on |dt|) * speed: the hit point moves with the sphere.
- quartic: g's roots in closed form (polished in float32), then the f' searches bisect:
  the bisection bounds.
- sphere_tracing marches and declares a hit where |D| < tol = SPHERE_TRACING_TOLERANCE * (the
  piece's largest radius): both sides run the same steps in float32, so hit/miss disagree on
  at most 0.2% of the pairs (where |D| ends next to tol); a hit lies where |D| < tol, i.e.
  within tol / |n.d| of the surface along the ray, so distances agree to 2 tol / |n.d|; false
  hits (exact miss) only within tol of the surface, on both sides.
- Newton has no bracket-width guarantee; it runs with enough steps (8) to converge to
  float32 resolution, and its bound is stated against that: outside the band the two sides
  agree in distance to 2^-10 * speed (the bisection bound at 10 halvings, what the renderer
  used before), and the ray parameters of the hits agree on 99.5% of the pairs to 2^-10.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from tubejax.constants import ITP_N0
from tubejax.methods import GLSL_METHODS, METHODS, get_method
from tubejax.testing import monomial, sphere_speed as speed, tangency

pytestmark = pytest.mark.gl

DISTANCE = 8.0
N_RANDOM, N_GRAZING = 2400, 1200
EPS32 = float(np.finfo(np.float32).eps)
#: Steps per method in these tests.
STEPS = {"bisection": 10, "newton": 8, "itp": 10, "quartic": 10, "cubic": 10, "sphere_tracing": 32}
#: Methods whose searches bracket a root (the band bounds above); sphere tracing marches.
BRACKETING = tuple(m for m in GLSL_METHODS if m != "sphere_tracing")


def bezier_basis(k, t):
    """Bernstein basis of degree k - 1 at t `(P, 1)` -> `(P, k)`."""
    from math import comb

    n = k - 1
    return np.concatenate([comb(n, i) * t**i * (1 - t) ** (n - i) for i in range(k)], 1)


def pieces(n, k, rng):
    ctrl = rng.normal(0, 0.6, (n, k, 3))
    rad = rng.uniform(0.05, 0.3, (n, k))
    return ctrl, rad


def random_pairs(n, k, rng):
    """Rays from DISTANCE aimed near random pieces of `k` control points."""
    ctrl, rad = pieces(n, k, rng)
    w = bezier_basis(k, rng.uniform(0, 1, (n, 1)))
    target = np.einsum("pk,pkj->pj", w, ctrl) + rng.normal(0, 0.2, (n, 3))
    d = rng.normal(0, 1, (n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return target - DISTANCE * d, d, ctrl, rad


def grazing_pairs(n, k, rng):
    """Rays tangent to the sphere at a random curve point, offset by +-r 10^U(-7,-1)."""
    ctrl, rad = pieces(n, k, rng)
    t = rng.uniform(0, 1, (n, 1))
    w = bezier_basis(k, t)
    p = np.einsum("pk,pkj->pj", w, ctrl)
    r = np.abs(np.sum(w * rad, 1))
    m = monomial(ctrl)
    tan = sum(j * m[:, j] * t ** (j - 1) for j in range(1, k))
    tan /= np.maximum(np.linalg.norm(tan, axis=1, keepdims=True), 1e-12)
    nrm = rng.normal(0, 1, (n, 3))
    nrm -= tan * np.sum(nrm * tan, 1, keepdims=True)
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    d = rng.normal(0, 1, (n, 3))
    d -= nrm * np.sum(d * nrm, 1, keepdims=True)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    off = r * 10 ** rng.uniform(-7, -1, n) * rng.choice([-1.0, 1.0], n)
    q = p + (r + off)[:, None] * nrm
    return q - DISTANCE * d, d, ctrl, rad


def bracket(name):
    """Final bracket width w after the test's steps, and the bound on |t_gl - t_jax| (None:
    no bracket guarantee)."""
    n = STEPS[name]
    if name == "itp":
        w = 2.0 ** -(n - ITP_N0)
        return w, 2 * w
    if name == "newton":
        return 2.0**-10, None
    if name == "sphere_tracing":
        raise ValueError("sphere tracing has no bracket (see sphere_tracing_bound)")
    w = 2.0**-n
    return w, w


def sphere_tracing_bound(radius_max, normal, direction):
    """Bound on |d_gl - d_jax| for sphere-tracing hits: 2 tol / |n.d| (world units), with
    tol = SPHERE_TRACING_TOLERANCE * the largest radius; |n.d| floored at 1e-3."""
    from tubejax.constants import SPHERE_TRACING_TOLERANCE

    cos = np.maximum(np.abs(np.sum(np.asarray(normal, np.float64) * direction, -1)), 1e-3)
    return 2.0 * SPHERE_TRACING_TOLERANCE * radius_max / cos


def jax_method(name, o, d, c, r, col):
    m = get_method(name)
    f = jax.jit(jax.vmap(lambda *a: m.intersect(*a, iterations=STEPS[name], near=0.0)))
    h = f(*(jnp.asarray(x, jnp.float32) for x in (o, d, c, r, col)))
    return jax.tree_util.tree_map(np.asarray, h)


_DATA = {}


def data(k):
    """Float32 pairs of `k` control points and their float64 reference (cached per k)."""
    if k not in _DATA:
        rng = np.random.default_rng(20261213 + k)
        a, b = random_pairs(N_RANDOM, k, rng), grazing_pairs(N_GRAZING, k, rng)
        o32, d32, c32, r32 = (np.concatenate([x, y]).astype(np.float32) for x, y in zip(a, b))
        o, d, c, r = (x.astype(np.float64) for x in (o32, d32, c32, r32))
        col = np.stack([np.full_like(c32[..., 0], 0.2), np.abs(c32[..., 1]) % 1, np.full_like(c32[..., 0], 0.7)], -1)
        truth, close, size = tangency(o, d, c, r)
        # Float32 rounding of g (degree n = 2k - 2): forming its coefficients and Horner's rule
        # each err by about n eps sum|g_k| (Higham's gamma_n); as a closeness that is divided
        # by r + rho >= the smallest radius.
        n = 2 * k - 2
        rounding = 2 * n * EPS32 * size / np.abs(r).min(1)
        _DATA[k] = dict(o32=o32, d32=d32, c32=c32, r32=r32, col=col, c=c, r=r, truth=truth, close=close, speed=speed(c, r), rounding=rounding)
    return _DATA[k]


def test_glsl_methods_are_a_subset_of_the_jax_methods():
    assert set(GLSL_METHODS) <= set(METHODS)
    assert set(GLSL_METHODS) == set(METHODS), "every method has a GLSL twin"


@pytest.mark.parametrize("name", BRACKETING)
def test_glsl_method_agrees_with_jax(gl, name):
    p = data(get_method(name).control_points)
    args = (p["o32"], p["d32"], p["c32"], p["r32"], p["col"])
    g = gl.intersect_pairs(*args, iterations=STEPS[name], method=name)
    j = jax_method(name, *args)
    w, t_bound = bracket(name)
    band = p["close"] < w * p["speed"] + p["rounding"]
    dis = g.hit != j.hit
    both = g.hit & j.hit & ~band
    dt = np.abs(g.t - j.t)[both]
    dd = np.abs(g.distance.astype(np.float64) - j.distance)[both]
    sp = p["speed"][both]
    dd_bound = (t_bound if t_bound is not None else w) * sp
    print(f"\n{name}: {len(dis)} pairs, {g.hit.mean():.1%} hit, band {band.mean():.1%}, hit/miss disagreements {dis.sum()} "
          f"({(dis & ~band).sum()} outside the band); max |dt| {dt.max():.2e} (bound {t_bound}), max |dd| / bound {np.max(dd / dd_bound):.3f}")
    assert band.sum() > 200, "the test set must probe the grazing band"
    assert both.sum() > 1200
    assert (dis & ~band).sum() <= 0.001 * len(dis), f"{(dis & ~band).sum()} hit/miss disagreements outside the grazing band"
    assert dis.sum() <= 0.01 * len(dis)
    for side, h in (("glsl", g.hit), ("jax", j.hit)):
        wrong = (h != p["truth"]) & ~band
        assert wrong.sum() <= 0.001 * len(dis), f"{side}: {wrong.sum()} wrong hit/miss outside the band"
    if t_bound is not None:
        assert dt.max() <= t_bound
        assert np.all(dd <= dd_bound)
    else:
        assert np.mean(dt <= w) >= 0.995
        assert np.all(dd <= dd_bound)
    for side, h in (("glsl", g), ("jax", j)):
        assert np.isfinite(h.distance).all() and np.isfinite(h.normal).all(), side


def test_glsl_sphere_tracing_agrees_with_jax(gl):
    """Sphere tracing, GLSL against JAX on the pairs (bounds in the module docstring)."""
    from tubejax.constants import SPHERE_TRACING_TOLERANCE

    name = "sphere_tracing"
    p = data(3)
    args = (p["o32"], p["d32"], p["c32"], p["r32"], p["col"])
    g = gl.intersect_pairs(*args, iterations=STEPS[name], method=name)
    j = jax_method(name, *args)
    rmax = np.abs(p["r"]).max(1)
    dis = g.hit != j.hit
    both = g.hit & j.hit
    dd = np.abs(g.distance.astype(np.float64) - j.distance)[both]
    bound = sphere_tracing_bound(rmax, j.normal, p["d32"].astype(np.float64))[both]
    print(f"\n{name}: {len(dis)} pairs, {g.hit.mean():.1%} hit (exact {p['truth'].mean():.1%}), disagreements {dis.sum()}, max |dd| / bound {np.max(dd / bound):.2e}")
    assert both.sum() > 1000
    assert dis.sum() <= 0.002 * len(dis)
    assert np.all(dd <= bound)
    for side, h in (("glsl", g), ("jax", j)):
        false_hit = h.hit & ~p["truth"]
        assert np.all(p["close"][false_hit] < SPHERE_TRACING_TOLERANCE * rmax[false_hit]), f"{side}: false hit farther than tol from the surface"
        assert np.isfinite(h.distance).all() and np.isfinite(h.normal).all(), side


#: Whole-set runs of the twins whose kernels `test_glsl_method_agrees_with_jax` already
#: compares pair by pair: in the slow set (each compiles a trace of its own).
WHOLE_SET_SLOW = ("itp", "newton", "sphere_tracing")


@pytest.mark.parametrize("name", [pytest.param(m, marks=pytest.mark.slow) if m in WHOLE_SET_SLOW else m for m in GLSL_METHODS])
def test_trace_gl_method_matches_trace(gl, name):
    """Whole sets: `trace_gl(method=)` against `tubejax.trace(method=)` on a small scene (same
    float32 input). Bounds as for pairs, with the scene's largest sphere speed."""
    from tubejax import orbit_camera, split, trace
    from tubejax.datasets import default_scene
    from tubejax.methods.cubic import segment_pieces

    tubes = default_scene()
    cam = orbit_camera(tubes, angle=75, view="far", width=32, height=32)
    o, d = cam.rays(np.float32)
    g = gl.trace_gl(o, d, tubes, near=cam.near, iterations=STEPS[name], method=name)
    j = trace(o, d, tubes, near=cam.near, iterations=STEPS[name], method=name)
    pcs = segment_pieces(tubes) if name == "cubic" else split(tubes)
    sp = speed(np.asarray(pcs.control, np.float64), np.asarray(pcs.control_radius, np.float64)).max()
    both = g.hit & j.hit
    if name == "sphere_tracing":
        bound = sphere_tracing_bound(float(np.abs(np.asarray(pcs.control_radius)).max()), np.asarray(j.normal), d.astype(np.float64))[both]
    else:
        w, t_bound = bracket(name)
        bound = (t_bound or w) * sp
    assert g.hit.mean() > 0.2
    assert np.mean(g.hit != j.hit) <= 0.005
    assert np.all(np.abs(g.distance[both] - np.asarray(j.distance)[both]) <= bound)  # misses are inf
    assert np.mean(g.segment[both] == np.asarray(j.segment)[both]) >= 0.99


def test_cli_trace_glsl_methods(gl, tmp_path, capsys):
    from tubejax import orbit_camera, save
    from tubejax.cli import main
    from tubejax.datasets import default_scene

    tubes = default_scene()
    save(tmp_path / "t.npz", tubes)
    # The rays of test_trace_gl_method_matches_trace (its JAX compiles are reused).
    cam = orbit_camera(tubes, angle=75, view="far", width=32, height=32)
    o, d = cam.rays(np.float32)
    np.savez(tmp_path / "rays.npz", origin=o, direction=d)
    base = ["trace", "--tubes", str(tmp_path / "t.npz"), "--rays", str(tmp_path / "rays.npz"), "--near", str(cam.near)]
    hits = {}
    for name in GLSL_METHODS:
        # JAX: `--method NAME` is `trace(method=NAME)` (test_trace_gl_method_matches_trace has
        # every name; test_methods.py the CLI with cubic): here the newest twins.
        for backend in ("glsl", "jax") if name in ("quartic", "sphere_tracing") else ("glsl",):
            out = tmp_path / f"{name}-{backend}.npz"
            assert main(base + ["--backend", backend, "--out", str(out), "--method", name, "--iterations", str(STEPS[name])]) == 0
            with np.load(out) as f:
                hits[name, backend] = f["hit"]
        if (name, "jax") in hits:  # the name reaches the same kernel on both backends
            assert np.mean(hits[name, "glsl"] != hits[name, "jax"]) <= 0.005, name
    for name in GLSL_METHODS:
        assert hits[name, "glsl"].mean() > 0.2 and np.mean(hits[name, "glsl"] != hits["cubic", "glsl"]) < 0.1, name
    base += ["--backend", "glsl"]
    assert main(base + ["--out", str(tmp_path / "x.npz"), "--method", "nonsense"]) == 2
    assert "argument --method: invalid choice: 'nonsense'" in capsys.readouterr().err
    with pytest.raises(ValueError, match=r"\(P,4,3\)"):
        gl.intersect_pairs(np.zeros((1, 3)), np.ones((1, 3)), np.zeros((1, 3, 3)), np.ones((1, 3)), method="cubic")


@pytest.mark.parametrize("case", ["scene-close", pytest.param("helix-far", marks=pytest.mark.slow)])
def test_cubic_image_glsl_matches_jax(gl, case):
    """The renderer with `cubic` (one box per segment, `obb_cubic`) against `render_raster`
    with `cubic`: same kernel on the same fragments in float32, so per pixel the pair bounds
    hold: depth within w * speed (the scene's largest cubic sphere speed). Mismatched pixels
    (hit on one side only, or depth beyond that bound: grazing) below 0.2%; SSIM >= 0.99.
    Also: every pixel the brute-force `trace(method="cubic")` hits is covered by a box."""
    from skimage.metrics import structural_similarity

    from tubejax import datasets, orbit_camera, trace
    from tubejax.methods.cubic import segment_pieces
    from tubejax.render import render_raster

    if case == "scene-close":
        tubes, view = datasets.default_scene(), dict(view="close", angle=120.0, elevation=-10.0)
    else:
        tubes, view = datasets.helix(n_segments=24, radius=0.15, radius_variation=0.6), dict(view="far", angle=60.0)
    cam = orbit_camera(tubes, width=96, height=72, **view)
    it = STEPS["cubic"]
    g = gl.render_gl(tubes, cam, iterations=it, method="cubic")
    j = render_raster(tubes, cam, iterations=it, method="cubic")
    pcs = segment_pieces(tubes)
    bound = 2.0**-it * speed(np.asarray(pcs.control, np.float64), np.asarray(pcs.control_radius, np.float64)).max()
    both = g.hit & j.hit
    dd = np.abs(np.where(both, g.depth, 0.0) - np.where(both, j.depth, 0.0))
    mismatch = (g.hit != j.hit) | (dd > bound)
    ssim = structural_similarity(g.color, j.color, channel_axis=2, data_range=1.0)
    print(f"\ncubic {case}: {g.hit.mean():.1%} hit, mismatched {mismatch.sum()} px, max depth diff {dd[both & ~mismatch].max():.2e} (bound {bound:.2e}), SSIM {ssim:.5f}")
    assert g.hit.mean() > 0.02
    assert mismatch.mean() < 0.002
    assert ssim >= 0.99
    assert np.mean(g.segment[both] == j.segment[both]) > 0.98
    assert np.all((g.t[g.hit] >= 0) & (g.t[g.hit] <= 1))
    o, d = cam.rays(np.float32)
    ref = trace(o, d, tubes, near=cam.near, iterations=it, method="cubic")
    assert np.array_equal(np.asarray(ref.hit).reshape(j.hit.shape), j.hit), "render_raster's boxes must cover every hit of the brute-force trace"


@pytest.mark.parametrize("name", ["quartic", pytest.param("sphere_tracing", marks=pytest.mark.slow)])
def test_split_method_image_glsl_matches_jax(gl, name, tmp_path):
    """`TubeRenderer(method=)` / `tubejax render --method` with the newest twins against
    `render_raster(method=)`: same kernel on the same fragments in float32. Per pixel the pair
    bounds hold (quartic: depth within 2^-N * speed; sphere tracing: within 2 tol / |n.d|);
    pixels outside them (hit on one side only: grazing) below 0.5%."""
    from tubejax import datasets, orbit_camera, split, trace
    from tubejax.cli import main
    from tubejax.render import render_raster

    tubes = datasets.default_scene()
    cam = orbit_camera(tubes, width=64, height=48, view="close", angle=120.0, elevation=-10.0)
    it = STEPS[name]
    assert main(["render", "--size", "64", "48", "--view", "close", "--angle", "120", "--elevation", "-10", "--method", name,
                 "--iterations", str(it), "--aa", "none", "--footprint", "0", "--out", str(tmp_path / "r.png"), "--buffers", str(tmp_path / "r.npz")]) == 0
    g = gl.render_gl(tubes, cam, iterations=it, method=name)
    with np.load(tmp_path / "r.npz") as f:  # the CLI draws the same image
        np.testing.assert_array_equal(np.isfinite(f["depth"]), g.hit)
    j = render_raster(tubes, cam, iterations=it, method=name)
    both = g.hit & j.hit
    dd = np.abs(np.where(both, g.depth, 0.0) - np.where(both, j.depth, 0.0))
    if name == "sphere_tracing":
        # |n.d| from the brute-force trace's normals (an Image has none).
        o, d = cam.rays(np.float32)
        ref = trace(o, d, tubes, near=cam.near, iterations=it, method=name)
        rmax = float(np.abs(np.asarray(split(tubes).control_radius)).max())
        bound = sphere_tracing_bound(rmax, np.asarray(ref.normal), d.astype(np.float64)).reshape(g.hit.shape)
    else:
        pcs = split(tubes)
        bound = 2.0**-it * speed(np.asarray(pcs.control, np.float64), np.asarray(pcs.control_radius, np.float64)).max()
    mismatch = (g.hit != j.hit) | (dd > bound)
    print(f"\n{name}: {g.hit.mean():.1%} hit, mismatched {mismatch.sum()} px, max depth diff {dd[both].max():.2e}")
    assert g.hit.mean() > 0.05
    assert mismatch.mean() < 0.005
    assert np.mean(g.segment[both] == j.segment[both]) > 0.98
