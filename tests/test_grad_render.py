"""Differentiable images: `render_diff` (soft coverage for silhouettes) and `render_raster`
under `jax.jvp`.

Coverage reference: the pixel-averaged (supersampled) silhouette, from `tubejax.trace`'s hit
mask on many rays per pixel, differenced centrally while the tube moves: its derivative is
what the coverage's must be wherever the tube's edge is straight across a pixel.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import tubejax
from tubejax.testing import FAST_COMPILE_OPTIONS
from tubejax.render import render_raster

CAM = tubejax.Camera(eye=(0.0, 0.0, 5.0), target=(0.0, 0.0, 0.0), up=(0.0, 1.0, 0.0), width=16, height=8)


def rod(x0, angle=0.0, radius=0.45, dtype=np.float64):
    """A straight tube through (x0, 0, 0) in the z = 0 plane, `angle` (degrees) from the image's
    vertical, longer than the view."""
    a = np.radians(angle)
    u = np.array([np.sin(a), np.cos(a), 0.0])
    c = np.array([x0, 0.0, 0.0])
    return tubejax.Tubes.from_arrays([c - 3 * u, c + 3 * u], radius, [6 * u, 6 * u], dtype=dtype)


def supersampled(tubes, camera, sx, sy, columns=None):
    """Pixel-averaged hit mask `(H, W)` from sx x sy rays per pixel on a regular sub-grid
    (only the pixel `columns` given, the others 0)."""
    right, up, fwd = camera.basis()
    tan = np.tan(np.radians(camera.fov_y) / 2)
    columns = np.arange(camera.width) if columns is None else np.asarray(columns)
    cols = ((columns[:, None] * sx + np.arange(sx)[None]).ravel() + 0.5) / (camera.width * sx)
    rows = (np.arange(camera.height * sy) + 0.5) / (camera.height * sy)
    xs = (cols * 2 - 1) * tan * camera.width / camera.height
    ys = (1 - rows * 2) * tan
    d = fwd + xs[None, :, None] * right + ys[:, None, None] * up
    d = d.reshape(-1, 3) / np.linalg.norm(d.reshape(-1, 3), axis=1, keepdims=True)
    o = np.broadcast_to(np.asarray(camera.eye), d.shape)
    hit = np.asarray(tubejax.trace(o, d, tubes).hit, np.float64)
    out = np.zeros((camera.height, camera.width))
    out[:, columns] = hit.reshape(camera.height, sy, len(columns), sx).mean(axis=(1, 3))
    return out


def _moved(tubes, p):
    """The tube moved sideways by p[0] and its radius grown by p[1]."""
    return eqx.tree_at(lambda tb: (tb.position, tb.radius), tubes, (tubes.position.at[:, 0].add(p[0]), tubes.radius + p[1]))


_COVERAGE = jax.jit(lambda tubes, p, v: jax.jvp(lambda x: tubejax.render_diff(_moved(tubes, x), CAM).coverage, (p,), (v,)), compiler_options=FAST_COMPILE_OPTIONS)


def test_coverage_is_the_pixel_average_and_moves_like_it():
    """A vertical edge (along a pixel column), the tube moving sideways: coverage within 0.01
    of the 1024-sample pixel average, and its derivative within 2% of the average's central
    difference on every edge pixel (whose sample counts quantise it to 0.8%), zero elsewhere."""
    x0, step = 0.11, 0.03
    alpha, dalpha = (np.asarray(a) for a in _COVERAGE(rod(0.0), jnp.array([x0, 0.0]), jnp.array([1.0, 0.0])))
    near = np.arange(5, 11)  # the tube's pixels and one beside them on each side
    avg = supersampled(rod(x0), CAM, 1024, 1, near)
    np.testing.assert_allclose(alpha[:, near], avg[:, near], atol=0.01)
    fd = (supersampled(rod(x0 + step), CAM, 1024, 1, near) - supersampled(rod(x0 - step), CAM, 1024, 1, near)) / (2 * step)
    edge = np.abs(fd) > 0
    assert edge.sum() == 2 * CAM.height  # one pixel per row on each side
    np.testing.assert_allclose(dalpha[edge], fd[edge], rtol=0.02)
    np.testing.assert_array_equal(dalpha[~edge], 0.0)


def test_tilted_edges_coverage_is_the_pixel_average_and_moves_like_it():
    """Edges 30 degrees off the pixel grid, the radius growing: per pixel, coverage within
    0.01 of the 32 x 32-sample average and its derivative within 3% (or 0.05: corners the
    edge reaches within the step) of the average's central difference; the total within 1%."""
    r0, step = 0.45, 0.01
    alpha, dalpha = (np.asarray(a) for a in _COVERAGE(rod(0.0, angle=30.0), jnp.array([0.0, r0 - 0.45]), jnp.array([0.0, 1.0])))
    image = lambda r: supersampled(rod(0.0, 30.0, radius=r), CAM, 32, 32)  # noqa: E731
    np.testing.assert_allclose(alpha, image(r0), atol=0.01)
    fd = (image(r0 + step) - image(r0 - step)) / (2 * step)
    np.testing.assert_allclose(dalpha, fd, rtol=0.03, atol=0.05)
    np.testing.assert_allclose(dalpha.sum(), fd.sum(), rtol=0.01)


def test_coverage_is_zero_far_from_the_tubes_and_at_least_half_on_hits():
    alpha, _ = _COVERAGE(rod(0.0), jnp.array([0.0, 0.0]), jnp.array([1.0, 0.0]))
    alpha = np.asarray(alpha)
    o, d = CAM.rays(np.float64)
    hit = np.asarray(tubejax.trace(o, d, rod(0.0)).hit).reshape(alpha.shape)
    assert (alpha[:, :3] == 0).all() and (alpha[:, -3:] == 0).all()
    assert hit.sum() >= CAM.height and (alpha[hit] >= 0.5).all() and (alpha[~hit] <= 0.5).all()


def test_render_raster_under_jvp_keeps_its_values_and_matches_differences():
    """`render_raster` on traced tubes: the host call's Image (to rounding); the depth's
    derivative (moving every node) matches central differences of render_raster at 50 halvings."""
    tubes = tubejax.datasets.helix(n_segments=6, turns=1.0, radius=0.2, dtype=np.float64)
    cam = tubejax.orbit_camera(tubes, width=24, height=16)
    v = np.random.default_rng(0).normal(0, 1, np.shape(tubes.position))

    def depth(x):
        img = render_raster(eqx.tree_at(lambda tb: tb.position, tubes, x), cam)
        return jnp.where(jnp.isfinite(img.depth), img.depth, 0.0), img.color

    (dep, col), (ddep, _) = jax.jit(lambda x, v: jax.jvp(depth, (x,), (v,)), compiler_options=FAST_COMPILE_OPTIONS)(tubes.position, jnp.asarray(v))
    host = render_raster(tubes, cam)
    np.testing.assert_allclose(np.asarray(dep), np.where(np.isfinite(host.depth), host.depth, 0.0), rtol=1e-12)
    np.testing.assert_allclose(np.asarray(col), host.color, atol=1e-6)
    h = 1e-6
    plus = render_raster(eqx.tree_at(lambda tb: tb.position, tubes, tubes.position + h * v), cam, iterations=50).depth
    minus = render_raster(eqx.tree_at(lambda tb: tb.position, tubes, tubes.position - h * v), cam, iterations=50).depth
    ok = np.isfinite(plus) & np.isfinite(minus) & np.isfinite(host.depth)
    fd = (plus[ok] - minus[ok]) / (2 * h)
    rel = np.abs(np.asarray(ddep)[ok] - fd) / np.maximum(np.abs(fd), 1e-3)
    assert ok.sum() > 60
    assert np.median(rel) <= 1e-6 and np.mean(rel > 1e-3) <= 0.05, (np.median(rel), np.sort(rel)[-5:])


def test_bad_width():
    with pytest.raises(ValueError, match="coverage_width"):
        tubejax.render_diff(rod(0.0), CAM, coverage_width=0.0)
