"""Whole-image rendering through the JAX reference, and Blinn-Phong shading.

- `render_trace`: every pixel's ray against every segment (brute force, `tubejax.trace`).
- `render_raster`: the GL pipeline emulated (boxes -> covered pixels -> fragments -> depth
  test), the JAX reference for `tubejax.gl.render_gl` that scales beyond toy sizes.
- `shade`: Blinn-Phong with a headlight (twin of glsl/shade.glsl); constants in `_constants`.

Both renderers take a `tubejax.Style` (anti-aliasing, darkening, outlines, background,
alpha, footprint): they draw its sample image and `tubejax._post.finish` makes the picture,
as the GL renderer does.
"""

from __future__ import annotations

import functools

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ._constants import AMBIENT, DEFAULT_ALBEDO, DEFAULT_METHOD, DIFFUSE, FAR, SHININESS, SPECULAR, SPLIT_CONSTANT
from ._footprint import min_footprint
from ._model import Tubes
from ._post import finish
from ._recentre import scene_offset, shift_camera, shift_tubes
from ._style import Style
from ._trace import trace
from .camera import Camera
from .io import save_image



@dataclass
class Image:
    """Render buffers, row 0 at the top: `color (H,W,3)` in [0,1] (over the style's
    background, or straight colour for a transparent style), `depth (H,W)` (ray distance,
    inf on misses), `t (H,W)` (curve parameter), `segment (H,W)` (-1 on misses), `alpha
    (H,W)` (coverage: the share of the pixel's samples that hit; None: `hit`)."""

    color: np.ndarray
    depth: np.ndarray
    t: np.ndarray
    segment: np.ndarray
    alpha: np.ndarray | None = None

    @property
    def hit(self) -> np.ndarray:
        return self.segment >= 0

    @property
    def rgba(self) -> np.ndarray:
        """`(H,W,4)`: colour and alpha (what a transparent PNG stores; the colour is straight
        only when the style was transparent, else already over the background)."""
        alpha = self.hit.astype(np.float32) if self.alpha is None else self.alpha
        return np.concatenate([self.color, alpha[..., None].astype(self.color.dtype)], -1)


def shade(albedo, normal, view_dir):
    """Blinn-Phong with a headlight, two-sided; `view_dir` points from the eye into the scene.
    numpy, or jax.numpy (differentiable) when any input is a JAX array."""
    xp = _array_module(albedo, normal, view_dir)
    n = normal * xp.where(xp.sum(normal * view_dir, -1, keepdims=True) > 0, -1.0, 1.0)
    light = -view_dir
    half = light  # headlight: light and view coincide
    diff = xp.clip(xp.sum(n * light, -1, keepdims=True), 0, 1)
    spec = xp.clip(xp.sum(n * half, -1, keepdims=True), 0, 1) ** SHININESS
    return xp.clip(albedo * (AMBIENT + DIFFUSE * diff) + SPECULAR * spec, 0, 1)


def _array_module(*arrays):
    import jax

    if any(isinstance(a, jax.Array) for a in arrays):
        import jax.numpy as jnp

        return jnp
    return np


def sample_rays(camera: Camera, style: Style, dtype):
    """The rays of `style`'s sample image (row-major over k x the camera's size): the
    supersampling grid as the GL renderer draws it (`camera.scaled(k)`), or MSAA's positions."""
    if style.aa == "msaa4":
        return camera.sample_rays(style.samples, dtype)
    return camera.scaled(style.factor).rays(dtype)


def styled_image(color, hit, depth, t, segment, camera: Camera, style: Style) -> Image:
    """An `Image` from a sample image's flat buffers (shaded colour, where `hit`)."""
    k = style.factor
    shape = (camera.height * k, camera.width * k)
    hit = np.asarray(hit).reshape(shape)
    color = np.where(hit[..., None], np.asarray(color, np.float64).reshape(*shape, 3), 0.0)
    segment = np.where(hit, np.asarray(segment).reshape(shape), -1)
    depth = np.asarray(depth).reshape(shape)
    col, alpha, depth, t, seg = finish(color, hit.astype(np.float64), depth, np.asarray(t).reshape(shape), segment, style, camera.pixel_angle())
    return Image(color=col, depth=depth, t=t, segment=seg, alpha=alpha)


def render_trace(tubes: Tubes, camera: Camera, *, iterations=None, split_constant=SPLIT_CONSTANT, method=DEFAULT_METHOD, progress=False, style: Style = Style()) -> Image:
    """Render by tracing every pixel's ray against every segment (brute force, exact order);
    `style`: `tubejax.Style` (every sample is a ray)."""
    offset = scene_offset(tubes)  # float64 re-centring before any float32 work
    tubes, camera = shift_tubes(tubes, offset), shift_camera(camera, offset)
    tubes = min_footprint(tubes, camera, style.footprint)
    o, d = sample_rays(camera, style, np.dtype(tubes.position.dtype))
    res = trace(o, d, tubes, iterations=iterations, split_constant=split_constant, near=camera.near, method=method, progress=progress)
    albedo = np.asarray(res.color) if tubes.color is not None else np.full((len(d), 3), DEFAULT_ALBEDO)
    col = shade(albedo, np.asarray(res.normal, np.float64), d.astype(np.float64))
    return styled_image(col, res.hit, np.where(res.hit, res.distance, np.inf), res.t, res.segment, camera, style)


def save_png(path, color) -> Path:
    """Write an `(H,W,3)` float image in [0,1] as PNG (whatever the extension), atomically."""
    return save_image(path, color, format="PNG")



# --- Rasterizer emulation: the GL pipeline's work, done by the JAX kernel -------------------


def _box_corners(lower, upper, axes):
    """World corners `(S, 8, 3)` of boxes; corner bit 0: x, bit 1: y, bit 2: z (as glsl/tubes.geom)."""
    bits = np.array([[(c >> k) & 1 for k in range(3)] for c in range(8)], np.float64)
    u = lower[:, None, :] + bits[None] * (upper - lower)[:, None, :]
    return np.einsum("sca,saj->scj", u, axes)


def fragment_bounds(camera: Camera, lower, upper, axes) -> np.ndarray:
    """Pixel rectangles `(S, 4)`: col0, col1, row0, row1 (inclusive, row 0 at the top) holding
    every pixel centre a projected box covers; empty (col1 < col0) for boxes behind the eye.

    A box with a corner at or behind the eye plane covers an unbounded screen region: it gets
    the whole screen (conservative; the slab test in `_fragments` sorts it out).
    """
    w, h = camera.width, camera.height
    corners = _box_corners(*(np.asarray(a, np.float64) for a in (lower, upper, axes)))
    vp = camera.projection_matrix() @ camera.view_matrix()
    clip = np.einsum("ij,scj->sci", vp[:, :3], corners) + vp[:, 3]
    front = clip[..., 3] > 0
    ndc = clip[..., :2] / np.where(front, clip[..., 3], 1.0)[..., None]
    px = (ndc[..., 0] + 1) * 0.5 * w
    py = (ndc[..., 1] + 1) * 0.5 * h  # from the bottom
    # Pixel centres c + 0.5 within [min, max], widened by one pixel against rounding.
    c0 = np.clip(np.ceil(px.min(1) - 0.5) - 1, 0, w)
    c1 = np.clip(np.floor(px.max(1) - 0.5) + 1, -1, w - 1)
    r0 = np.clip(h - 1 - (np.floor(py.max(1) - 0.5) + 1), 0, h)
    r1 = np.clip(h - 1 - (np.ceil(py.min(1) - 0.5) - 1), -1, h - 1)
    crosses = front.any(1) & ~front.all(1)
    c0, r0 = np.where(crosses, 0, c0), np.where(crosses, 0, r0)
    c1, r1 = np.where(crosses, w - 1, c1), np.where(crosses, h - 1, r1)
    c1 = np.where(front.any(1), c1, -1)
    return np.stack([c0, c1, r0, r1], axis=1).astype(np.int64)


def _fragments(bounds, width, origins, directions, lower, upper, axes, near, far, batch):
    """Yield `(pixel, sub)` arrays of candidate fragments, in sub-segment order: the pixels of
    each box's rectangle whose ray crosses the box (widened by 1e-5 of its size) between
    `near` and `far`, as the rasterizer's coverage of the box's far side gives them."""
    c0, c1, r0, r1 = bounds.T
    wb = np.maximum(c1 - c0 + 1, 0)
    start = np.concatenate([[0], np.cumsum(wb * np.maximum(r1 - r0 + 1, 0))])
    pad = 1e-5 * np.abs(upper - lower).max(1, keepdims=True) + 1e-7 * np.abs(np.concatenate([lower, upper], 1)).max(1, keepdims=True)
    lo, hi = lower - pad, upper + pad
    for f0 in range(0, int(start[-1]), batch):
        f = np.arange(f0, min(f0 + batch, int(start[-1])))
        b = np.searchsorted(start, f, side="right") - 1
        local = f - start[b]
        pix = (r0[b] + local // wb[b]) * width + c0[b] + local % wb[b]
        uo = np.einsum("fij,fj->fi", axes[b], origins[pix])
        ud = np.einsum("fij,fj->fi", axes[b], directions[pix])
        par = ud == 0
        with np.errstate(divide="ignore", invalid="ignore"):
            t1, t2 = (lo[b] - uo) / ud, (hi[b] - uo) / ud
        inside = (uo >= lo[b]) & (uo <= hi[b])  # axis-parallel rays: inside the slab or not
        tmin = np.where(par, np.where(inside, -np.inf, np.inf), np.minimum(t1, t2)).max(1)
        tmax = np.where(par, np.where(inside, np.inf, -np.inf), np.maximum(t1, t2)).min(1)
        keep = (tmax >= np.maximum(tmin, near)) & (tmin < far)
        yield pix[keep], b[keep]


def _rebatch(chunks, size):
    """Regroup a stream of `(pixel, sub)` arrays into arrays of exactly `size` (the last shorter)."""
    buf_p, buf_s, n = [], [], 0
    for p, s in chunks:
        buf_p.append(p)
        buf_s.append(s)
        n += len(p)
        while n >= size:
            p_all, s_all = np.concatenate(buf_p), np.concatenate(buf_s)
            yield p_all[:size], s_all[:size]
            buf_p, buf_s, n = [p_all[size:]], [s_all[size:]], n - size
    if n:
        yield np.concatenate(buf_p), np.concatenate(buf_s)


def _depth_test_chunk(intersect, best, o, d, control, radius, color, pix, sub, iterations, near, far):
    """Intersect one chunk of fragments and merge it into the per-pixel best (the depth test).

    `best` = (distance, sub-segment, t, normal, colour) per pixel, plus a dummy pixel at the
    end that padding fragments write to. Segment-wise minimum of the distance per pixel; ties
    go to the lowest sub-segment (the draw order), and a strict `<` keeps earlier chunks' winners.
    """
    import jax
    import jax.numpy as jnp

    npix = best[0].shape[0]
    h = jax.vmap(lambda *a: intersect(*a, iterations=iterations, near=near))(o, d, control, radius, color)
    dist = jnp.where(h.hit & (h.distance < far), h.distance, FAR)
    m = jax.ops.segment_min(dist, pix, num_segments=npix)
    win = (dist == m[pix]) & (dist < FAR)
    first = jax.ops.segment_min(jnp.where(win, sub, jnp.iinfo(jnp.int32).max), pix, num_segments=npix)
    slot = jnp.where(win & (sub == first[pix]), pix, npix - 1)  # the others write to the dummy pixel
    new = (m, first, best[2].at[slot].set(h.t), best[3].at[slot].set(h.normal), best[4].at[slot].set(h.color))
    better = m < best[0]
    return tuple(jnp.where(better.reshape((-1,) + (1,) * (n.ndim - 1)), n, b) for n, b in zip(new, best))


def _split_and_box(tubes, c, whole=False):
    """Sub-segments (or, `whole`, cubic segments) and their boxes, jitted once per shape."""
    if whole not in _SPLIT_AND_BOX:
        import jax

        from ._obb import obb, obb_cubic
        from ._split import split
        from .methods.cubic import segment_pieces

        if whole:
            fn = lambda tubes, c: (lambda s: (s, jax.vmap(obb_cubic)(s.control, s.control_radius)))(segment_pieces(tubes))  # noqa: E731
        else:
            fn = lambda tubes, c: (lambda s: (s, jax.vmap(obb)(s.control, s.control_radius)))(split(tubes, c))  # noqa: E731
        _SPLIT_AND_BOX[whole] = jax.jit(fn)
    return _SPLIT_AND_BOX[whole](tubes, c)


_SPLIT_AND_BOX = {}
_DEPTH_TEST = {}


def render_raster(
    tubes: Tubes,
    camera: Camera,
    *,
    iterations=None,
    split_constant=SPLIT_CONSTANT,
    method=DEFAULT_METHOD,
    chunk: int = 1 << 13,
    progress=False,
    stats: dict | None = None,
    style: Style = Style(),
) -> Image:
    """JAX reference renderer that emulates the GL pipeline, so it scales like a rasterizer.

    Split -> one OBB per sub-segment -> the pixel rectangle of each projected box -> candidate
    (pixel, sub-segment) fragments whose ray crosses the box -> the JAX `intersect` on chunks
    of `chunk` fragments (vmapped, one compiled shape) -> depth test by a segment-wise minimum
    over pixels. Work grows with the covered pixels (overdraw included), not with pixels x
    segments as in `render_trace`. Same `Image` buffers as `render_trace` and
    `tubejax.gl.render_gl`. `stats`, if given, receives the fragment count. `method` names
    the kernel (`tubejax.methods.METHODS`); `cubic` boxes and intersects whole segments
    (`tubejax._obb.obb_cubic`), the others the split's sub-segments. `style`:
    `tubejax.Style` (its sample image is drawn as the image of `camera.scaled(k)`).
    """
    import jax
    import jax.numpy as jnp

    from ._difftrace import render_raster_differentiable, traced
    from ._model import validate

    from .methods import get_method

    if traced(tubes):  # inside grad / jit: the same search chooses, the recomputation differentiates
        return render_raster_differentiable(tubes, camera, iterations=iterations, split_constant=split_constant, method=method)
    validate(tubes)
    offset = scene_offset(tubes)  # float64 re-centring before any float32 work
    tubes, camera = shift_tubes(tubes, offset), shift_camera(camera, offset)
    tubes = min_footprint(tubes, camera, style.footprint)
    kernel = get_method(method)
    iterations = kernel.default_iterations if iterations is None else iterations
    if iterations < 1:
        raise ValueError(f"iterations must be >= 1, got {iterations}")
    dtype = np.dtype(tubes.position.dtype)
    grid = camera.scaled(style.factor)  # the sample image's pixel grid
    w, h = grid.width, grid.height
    o, d = sample_rays(camera, style, dtype)
    whole = kernel.control_points == 4
    subs, boxes = _split_and_box(tubes, jnp.asarray(split_constant, dtype), whole)
    lower, upper, axes = (np.asarray(a, np.float64) for a in (boxes.lower, boxes.upper, boxes.axes))
    bounds = fragment_bounds(grid, lower, upper, axes)
    ctrl, rad, col = (np.asarray(a) for a in (subs.control, subs.control_radius, subs.control_color))

    npix = w * h
    best = (
        jnp.full(npix + 1, FAR, dtype),
        jnp.full(npix + 1, -1, jnp.int32),
        jnp.zeros(npix + 1, dtype),
        jnp.zeros((npix + 1, 3), dtype),
        jnp.zeros((npix + 1, 3), dtype),
    )
    if kernel.name not in _DEPTH_TEST:
        _DEPTH_TEST[kernel.name] = jax.jit(functools.partial(_depth_test_chunk, kernel.intersect))
    step = _DEPTH_TEST[kernel.name]
    frags = _fragments(bounds, w, o.astype(np.float64), d.astype(np.float64), lower, upper, axes, camera.near, camera.far, 4 * chunk)
    stream = _rebatch(frags, chunk)
    if progress:
        from tqdm import tqdm

        stream = tqdm(stream, desc="raster", unit="chunk")
    count = 0
    for pix, sub in stream:
        pad = chunk - len(pix)
        count += len(pix)
        pix = np.concatenate([pix, np.full(pad, npix)]).astype(np.int32)  # padding -> dummy pixel
        sub = np.concatenate([sub, np.zeros(pad, sub.dtype)]).astype(np.int32)
        ray = np.minimum(pix, npix - 1)
        near, far = jnp.asarray(camera.near, dtype), jnp.asarray(camera.far, dtype)
        best = step(best, o[ray], d[ray], ctrl[sub], rad[sub], col[sub], pix, sub, jnp.int32(iterations), near, far)
    if stats is not None:
        stats["fragments"] = count
    dist, sub, tloc, normal, color = (np.asarray(a)[:-1] for a in best)
    hit = dist < FAR
    if whole:
        seg = np.where(hit, sub, -1).astype(np.int32)
        t = np.where(hit, tloc, 0.0).astype(dtype)
    else:
        seg = np.where(hit, sub // 2, -1).astype(np.int32)
        t = np.where(hit, 0.5 * (sub % 2 + tloc), 0.0).astype(dtype)
    albedo = color if tubes.color is not None else np.full((npix, 3), DEFAULT_ALBEDO)
    shaded = shade(albedo, normal.astype(np.float64), d.astype(np.float64))
    return styled_image(shaded, hit, np.where(hit, dist, np.inf), t, seg, camera, style)
