"""`trace` and images under `jax.grad` / `jit` / `vmap`: a search without derivatives chooses,
`tubejax.reevaluate` differentiates.

`tubejax.trace` and `render_raster` are host-side searches (validation, Morton order, culling,
chunks of numpy). Called on traced inputs (inside `jax.grad`, `jax.jit`, `eqx.filter_grad`,
`jax.jvp`, `jax.vmap`) they come here instead:

1. `select`: the host search itself, run by `jax.pure_callback` on stop-gradient inputs; it
   chooses per ray the segment, its parameter t*, the hit distance (and so the branch) and
   returns the kernel's values. No derivative passes through it.
2. `recompute`: the chosen pieces are rebuilt from the traced `Tubes` (`split` or
   `segment_pieces`, differentiable), and `tubejax.reevaluate` puts the derivatives of the
   exact hit on the kernel's values.

So forward values are exactly those of the host call, and derivatives flow to every `Tubes`
field and to the rays. `render_diff` adds a soft coverage for silhouettes: per ray the
`clearance` c of the piece it hits, or, for a miss, of the piece it passes near (chosen by a
second search on tubes dilated by the filter's reach), linearised across the pixel with its
pixel gradient (taken without derivative), and the exact area of the pixel inside that straight
edge (`box_coverage`). That is the pixel-averaged image wherever the silhouette is straight
across a pixel, so the coverage's derivative is the pixel average's.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int

from ._constants import BACKGROUND, COVERAGE_MARGIN, DEFAULT_ALBEDO, DEFAULT_METHOD, SPLIT_CONSTANT
from ._diff import clearance, keep, recompute, sg
from ._intersect import Hit
from ._model import Tubes
from ._trace import TraceResult
from .camera import Camera


def traced(*trees) -> bool:
    """Whether any leaf of `trees` is a JAX tracer (we are inside grad / jit / vmap)."""
    return any(isinstance(x, jax.core.Tracer) for x in jax.tree_util.tree_leaves(trees))


def check_shapes(origins, directions, tubes: Tubes) -> None:
    """Shape errors at trace time, as `ValueError` (values are checked by the host search)."""
    if np.shape(origins) != np.shape(directions) or np.ndim(origins) != 2 or np.shape(origins)[1] != 3:
        raise ValueError(f"origins and directions must both have shape (R, 3), got {np.shape(origins)} and {np.shape(directions)}")
    n = np.shape(tubes.position)[0] if np.ndim(tubes.position) == 2 else -1
    want = {"position": (n, 3), "radius": (n,), "tangent": (n, 3), "radius_tangent": (n,)}
    if tubes.color is not None:
        want.update(color=(n, 3), color_tangent=(n, 3))
    for name, shape in want.items():
        if np.shape(getattr(tubes, name)) != shape or n < 1:
            raise ValueError(f"{name} has shape {np.shape(getattr(tubes, name))}, expected {shape} (N nodes, from position)")
    if np.ndim(tubes.segments) != 2 or np.shape(tubes.segments)[1] != 2 or np.shape(tubes.segments)[0] == 0:
        raise ValueError(f"segments must have shape (M, 2) with M >= 1, got {np.shape(tubes.segments)}")


def _pieces(tubes: Tubes, control_points: int, split_constant):
    """`(control, radius, color)` of every piece, differentiable in `tubes`: 2 quadratic halves
    per segment (`split`) or 1 cubic Bezier segment (`segment_pieces`)."""
    from ._split import split
    from .methods.cubic import segment_pieces

    subs = split(tubes, split_constant) if control_points == 3 else segment_pieces(tubes)
    return subs.control, subs.control_radius, subs.control_color


def _host(fn, treedef):
    """A numpy function of the rays and the tubes' leaves, for `pure_callback`."""

    def call(o, d, *leaves):
        # JAX arrays, as `Tubes.from_arrays` makes them: numpy fields would round the split's
        # arithmetic differently (numpy divides, XLA multiplies by reciprocals).
        tubes = jax.tree_util.tree_unflatten(treedef, [jnp.asarray(x) for x in leaves])
        return fn(np.asarray(o), np.asarray(d), tubes)

    return call


def _callback(fn, shapes, o, d, tubes):
    leaves, treedef = jax.tree_util.tree_flatten(tubes)
    return jax.pure_callback(_host(fn, treedef), shapes, sg(o), sg(d), *(sg(x) for x in leaves), vmap_method="sequential")


def select(origins, directions, tubes: Tubes, **options) -> TraceResult:
    """`tubejax.trace`'s answer (the host search on stop-gradient inputs), usable under
    `jit` / `grad` / `vmap`; no derivatives."""
    from ._trace import trace

    dtype = jnp.result_type(tubes.position)
    r = np.shape(origins)[0]
    shapes = TraceResult(
        hit=jax.ShapeDtypeStruct((r,), jnp.bool_),
        distance=jax.ShapeDtypeStruct((r,), dtype),
        segment=jax.ShapeDtypeStruct((r,), jnp.int32),
        t=jax.ShapeDtypeStruct((r,), dtype),
        normal=jax.ShapeDtypeStruct((r, 3), dtype),
        color=jax.ShapeDtypeStruct((r, 3), dtype),
    )

    def run(o, d, tb):
        res = trace(o, d, tb, **options)
        return jax.tree_util.tree_map(lambda a, s: np.asarray(a, s.dtype), res, shapes)

    return _callback(run, shapes, origins, directions, tubes)


def _local(segment, t, pieces):
    """Piece index and the piece's own parameter from a segment and its parameter t*.

    With two halves, t* = (half + t_local) / 2; t* = 1/2 is the joint, the end of either half
    (the same sphere), taken as half 0 at t_local = 1 so that the end stays exact."""
    s = jnp.maximum(segment, 0)
    if pieces == 1:
        return s, t
    half = (t > 0.5).astype(s.dtype)
    return 2 * s + half, 2.0 * t - half.astype(t.dtype)


def recompute_hits(origins, directions, tubes: Tubes, found: TraceResult, *, method=DEFAULT_METHOD, split_constant=SPLIT_CONSTANT, keep_normal=True):
    """`found` (a trace's answer) with the derivatives of the exact hits, in the traced
    `tubes` and rays. `keep_normal=False`: the normal's value is recomputed (for selections
    that report none)."""
    from .methods import get_method

    m = get_method(method)
    pieces = 2 if m.control_points == 3 else 1
    dtype = jnp.result_type(tubes.position)
    control, radius, color = _pieces(tubes, m.control_points, jnp.asarray(split_constant, dtype))
    idx, t_local = _local(found.segment, found.t, pieces)
    piece_hit = Hit(hit=found.hit, distance=found.distance, t=t_local, normal=found.normal, color=found.color)
    o, d = jnp.asarray(origins, dtype), jnp.asarray(directions, dtype)
    dist, tl, normal, col = jax.vmap(recompute)(o, d, control[idx], radius[idx], color[idx], piece_hit)
    h = found.hit
    half = (idx % 2).astype(dtype) if pieces == 2 else 0.0
    return TraceResult(
        hit=h,
        distance=keep(found.distance, dist, h),
        segment=found.segment,
        t=keep(found.t, (half + tl) / pieces, h),
        normal=keep(found.normal, normal, h) if keep_normal else jnp.where(h[:, None], normal, 0.0),
        color=keep(found.color, col, h),
    )


def trace_differentiable(origins, directions, tubes: Tubes, *, method=DEFAULT_METHOD, split_constant=SPLIT_CONSTANT, **options) -> TraceResult:
    """`tubejax.trace` on traced inputs: `select` then `recompute_hits` (module docstring)."""
    check_shapes(origins, directions, tubes)
    found = select(origins, directions, tubes, method=method, split_constant=split_constant, **options)
    return recompute_hits(origins, directions, tubes, found, method=method, split_constant=split_constant)


class DiffImage(eqx.Module):
    """Differentiable render buffers, row 0 at the top: `hit`, `depth` (ray distance, inf on
    misses), `t` (segment parameter), `segment` (-1 on misses), outward `normal`, shaded
    `color` (background on misses, as `tubejax.render`), and the soft `coverage` in [0, 1]
    (`render_diff`; None when not asked for)."""

    hit: Bool[Array, "H W"]
    depth: Float[Array, "H W"]
    t: Float[Array, "H W"]
    segment: Int[Array, "H W"]
    normal: Float[Array, "H W 3"]
    color: Float[Array, "H W 3"]
    coverage: Float[Array, "H W"] | None = None


def _pixel_steps(camera: Camera, d):
    """d(direction)/d(pixel column) and d(direction)/d(pixel row) for unit directions `d (R,3)`
    of `Camera.rays` (v = fwd + x right + y up, d = v / |v|, |v| = 1 / (d . fwd))."""
    right, up, fwd = (np.asarray(v, np.float64) for v in camera.basis())
    tan = np.tan(np.radians(camera.fov_y) / 2)
    steps = []
    pixel = 2 * tan / camera.height  # square pixels: the same spacing along columns and rows
    for axis in (right, -up):
        a = pixel * axis
        steps.append((d @ fwd)[:, None] * (a[None] - d * (d @ a)[:, None]))
    return steps


def box_coverage(s, nx, ny):
    """Area of the unit pixel on the inside (n . x < -s) of a straight edge with unit normal
    (nx, ny) at signed distance s (pixels) from the pixel's centre: the pixel-averaged image of
    the edge. n . x is the sum of two uniform variables of widths |nx|, |ny|, so the area is
    their trapezoidal distribution function at -s (quadratic at the corners, linear between)."""
    a, b = jnp.minimum(jnp.abs(nx), jnp.abs(ny)), jnp.maximum(jnp.abs(nx), jnp.abs(ny))
    w = -s + 0.5 * (a + b)
    two_ab = jnp.maximum(2.0 * a * b, jnp.finfo(w.dtype).tiny)
    inner = jnp.where(w < a, w * w / two_ab, jnp.where(w < b, (w - 0.5 * a) / b, 1.0 - (a + b - w) ** 2 / two_ab))
    return jnp.where(w <= 0, 0.0, jnp.where(w >= a + b, 1.0, inner))


def _coverage(o, d, steps, control, radius, has, width):
    """Soft coverage per ray from the clearance c of its candidate piece (`has`): the box
    filter of a `width`-pixel pixel over the straight edge c = 0, with c's pixel gradient
    (dc/dcol, dc/drow) taken without derivative (`box_coverage`)."""

    def one(o, d, sx, sy, c, r):
        cval = lambda dd: clearance(o, dd, c, r)[0]  # noqa: E731
        _, cx = jax.jvp(cval, (sg(d),), (sx,))
        _, cy = jax.jvp(cval, (sg(d),), (sy,))
        norm = sg(jnp.sqrt(cx * cx + cy * cy))
        safe = jnp.where(norm > 0, norm, 1.0)
        return jnp.where(norm > 0, box_coverage(cval(d) / (width * safe), cx / safe, cy / safe), 0.0)

    alpha = jax.vmap(one)(o, d, steps[0], steps[1], control, radius)
    return jnp.where(has, alpha, 0.0)


def render_diff(
    tubes: Tubes,
    camera: Camera,
    *,
    method=DEFAULT_METHOD,
    iterations: int | None = None,
    split_constant: float = SPLIT_CONSTANT,
    selection: str = "trace",
    coverage_width: float | None = 1.0,
) -> DiffImage:
    """Render buffers of `tubes` seen by `camera`, differentiable in `tubes` (jit-able).

    `selection`: the search that chooses each pixel's hit, `"trace"` (`tubejax.trace`) or
    `"raster"` (`tubejax.render.render_raster`, the GL pipeline's work); the forward values
    are that search's. `coverage_width` (pixels; None skips it): side of the box filter, 1 =
    the pixel itself (the pixel-averaged silhouette); wider boxes give silhouette gradients
    farther from the edges (coarse-to-fine fitting). The coverage is that of one piece per
    pixel (the hit one, or the near-miss one): where a tube's edge lies in front of another
    tube it reports the front tube's partial coverage, and such edges carry no gradient.
    """
    from .methods import get_method
    from .render import render_raster, shade

    if selection not in ("trace", "raster"):
        raise ValueError(f"selection must be 'trace' or 'raster', got {selection!r}")
    if coverage_width is not None and not coverage_width > 0:
        raise ValueError(f"coverage_width must be > 0 pixels (or None), got {coverage_width}")
    m = get_method(method)
    dtype = jnp.result_type(tubes.position)
    o_np, d_np = camera.rays(np.dtype(dtype))
    check_shapes(o_np, d_np, tubes)
    h, w = camera.height, camera.width
    r = h * w
    pieces = 2 if m.control_points == 3 else 1
    opts = dict(iterations=iterations, split_constant=split_constant, method=method)

    def margin(tb):
        """COVERAGE_MARGIN times the filter's widest reach in world units: the coverage is 0
        beyond c = width (|dc/dcol| + |dc/drow|) / 2 <= width sqrt(2) / 2 x (the pixel's size
        at the farthest point of the tubes), c being 1-Lipschitz in the ray."""
        from .camera import bounding_sphere

        c, rad = bounding_sphere(tb)
        reach = np.linalg.norm(c - np.asarray(camera.eye, np.float64)) + rad
        pixel = 2 * np.tan(np.radians(camera.fov_y) / 2) / camera.height
        return COVERAGE_MARGIN * 0.5 * coverage_width * np.sqrt(2.0) * pixel * reach

    def search(o, d, tb):
        if selection == "trace":
            from ._trace import trace

            res = trace(o, d, tb, near=camera.near, **opts)
            return res.hit, res.distance, res.segment, res.t, np.asarray(res.normal)
        img = render_raster(tb, camera, **opts)
        hit = img.segment.ravel() >= 0
        # No normals from the rasterizer: its shaded colour rides in their place.
        return hit, np.where(hit, img.depth.ravel(), 0.0), img.segment.ravel(), img.t.ravel(), img.color.reshape(r, 3)

    def run(o, d, tb):
        hit, dist, seg, t, normal = search(o, d, tb)
        out = [hit, dist, seg, t, normal]
        if coverage_width is not None:
            wide = eqx.tree_at(lambda x: x.radius, tb, tb.radius + np.asarray(margin(tb), tb.radius.dtype))
            out.append(np.where(hit, seg, search(o, d, wide)[2]))
        return tuple(np.asarray(a, s.dtype) for a, s in zip(out, shapes))

    shapes = [jax.ShapeDtypeStruct((r,), jnp.bool_), jax.ShapeDtypeStruct((r,), dtype), jax.ShapeDtypeStruct((r,), jnp.int32), jax.ShapeDtypeStruct((r,), dtype), jax.ShapeDtypeStruct((r, 3), dtype)]
    if coverage_width is not None:
        shapes.append(jax.ShapeDtypeStruct((r,), jnp.int32))
    sel = _callback(run, tuple(shapes), o_np, d_np, tubes)
    hit, dist, seg, t, normal = sel[:5]
    found = TraceResult(hit=hit, distance=dist, segment=seg, t=t, normal=normal, color=jnp.zeros((r, 3), dtype))
    res = recompute_hits(o_np, d_np, tubes, found, method=method, split_constant=split_constant, keep_normal=selection == "trace")
    albedo = res.color if tubes.color is not None else jnp.full((r, 3), DEFAULT_ALBEDO, dtype)
    color = jnp.where(hit[:, None], shade(albedo, res.normal, jnp.asarray(d_np)), jnp.asarray(BACKGROUND, dtype))
    if selection == "raster":  # the rasterizer's colour, with the recomputation's derivative
        color = keep(normal, color, jnp.ones(r, bool))
    coverage = None
    if coverage_width is not None:
        near_seg = sel[5]
        control, radius, _ = _pieces(tubes, m.control_points, jnp.asarray(split_constant, dtype))
        # The candidate's piece: the hit one, else the halves of the segment passed closest
        # (both halves for the split: the dilated search reports a segment parameter).
        steps = [jnp.asarray(s, dtype) for s in _pixel_steps(camera, d_np.astype(np.float64))]
        idx, _ = _local(near_seg, jnp.where(hit, t, 0.0), pieces)
        has = near_seg >= 0
        o, d = jnp.asarray(o_np), jnp.asarray(d_np)
        coverage = _coverage(o, d, steps, control[idx], radius[idx], has, coverage_width)
        if pieces == 2:
            other = jnp.where(idx % 2 == 0, idx + 1, idx - 1)
            coverage = jnp.maximum(coverage, _coverage(o, d, steps, control[other], radius[other], has, coverage_width))
        coverage = coverage.reshape(h, w)
    depth = jnp.where(hit, res.distance, jnp.inf)
    grid = lambda a: a.reshape((h, w) + a.shape[1:])  # noqa: E731
    return DiffImage(hit=grid(hit), depth=grid(depth), t=grid(res.t), segment=grid(seg), normal=grid(res.normal), color=grid(color), coverage=coverage)


def render_raster_differentiable(tubes: Tubes, camera: Camera, *, iterations=None, split_constant=SPLIT_CONSTANT, method=DEFAULT_METHOD):
    """`render_raster` on traced tubes: its `Image` (same values), with derivatives."""
    from .render import Image

    img = render_diff(tubes, camera, method=method, iterations=iterations, split_constant=split_constant, selection="raster", coverage_width=None)
    return Image(color=img.color.astype(jnp.float32), depth=img.depth, t=img.t, segment=img.segment)
