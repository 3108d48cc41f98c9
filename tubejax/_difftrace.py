"""`trace` and images under `jax.grad` / `jit` / `vmap`: a search without derivatives chooses,
`tubejax.reevaluate` differentiates.

`tubejax.trace` and `render_raster` are host-side searches (validation, re-centring, BVH,
chunks of numpy). Called on traced inputs (inside `jax.grad`, `jax.jit`, `eqx.filter_grad`,
`jax.jvp`, `jax.vmap`) they come here instead:

1. `find` chooses, per ray, the segment, its parameter t* and the distance (hence the branch),
   on stop-gradient inputs, so no derivative passes through it. Where those values are known
   (eager `grad` / `jvp` / `vjp`: the primal values are concrete) it runs the host
   `tubejax.trace` on them, BVH included. Inside `jit` or `vmap` they are abstract, and it
   runs `select`: the brute-force search of `tubejax._trace` written in JAX with static shapes
   (Morton-ordered pieces in chunks culled by bounding spheres, candidate pairs compacted into
   kernel batches, `lax.map` over ray chunks, a `while_loop` for the exits of rays that start
   inside). (Not a host callback: JAX called back from inside a running JAX program can
   deadlock on CPU.)
2. `recompute_hits`: the chosen pieces are rebuilt from the traced `Tubes` (`split` or
   `segment_pieces`, differentiable), and `tubejax.reevaluate` puts the derivatives of the
   exact hit on the kernel's values.

So forward values are the kernel's for the pairs the search chose (the host `trace`'s, up to
the rounding of a differently compiled program), and derivatives flow to every `Tubes` field
and to the rays. `render_diff` adds a soft coverage for silhouettes: per ray the `clearance` c
of the piece it hits, or, for a miss, of the piece it passes near (chosen by a second search on
tubes dilated by the filter's reach), linearised across the pixel with its pixel gradient
(taken without derivative), and the exact area of the pixel inside that straight edge
(`box_coverage`). That is the pixel-averaged image wherever the silhouette is straight across
a pixel, so the coverage's derivative is the pixel average's.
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


def check_values(origins, tubes: Tubes, directions):
    """`origins`, guarded by `eqx.error_if` checks of the values that `validate` and
    `check_rays` check on the host (under jit they raise when the program runs)."""
    n = tubes.position.shape[0]
    fields = ["position", "radius", "tangent", "radius_tangent"] + (["color", "color_tangent"] if tubes.color is not None else [])
    bad = [~jnp.all(jnp.isfinite(getattr(tubes, k))) for k in fields]
    msgs = [f"{k} of a node is not finite (NaN or inf); tubejax.validate(tubes) names it" for k in fields]
    seg = tubes.segments
    bad += [jnp.any(tubes.radius < 0), jnp.any((seg < 0) | (seg >= n)), jnp.any(seg[:, 0] == seg[:, 1])]
    msgs += ["a node radius is negative", f"a segment has a node index out of range [0, {n})", "a segment goes from a node to itself"]
    bad += [~jnp.all(jnp.isfinite(origins)), ~jnp.all(jnp.isfinite(directions)), jnp.any(jnp.all(directions == 0, axis=-1))]
    msgs += ["an origin of a ray is not finite", "a direction of a ray is not finite", "a direction of a ray is zero"]
    bad = jnp.stack([sg(b) for b in bad])
    return eqx.branched_error_if(origins, jnp.any(bad), jnp.argmax(bad), msgs)


def _pieces(tubes: Tubes, control_points: int, split_constant):
    """`(control, radius, color)` of every piece, differentiable in `tubes`: 2 quadratic halves
    per segment (`split`) or 1 cubic Bezier segment (`segment_pieces`)."""
    from ._split import split
    from .methods.cubic import segment_pieces

    subs = split(tubes, split_constant) if control_points == 3 else segment_pieces(tubes)
    return subs.control, subs.control_radius, subs.control_color


def _spread_bits(v):
    """The 10 low bits of `v` (uint32) spread to every third bit (Morton interleaving)."""
    v = v & 0x3FF
    for shift, mask in ((16, 0x030000FF), (8, 0x0300F00F), (4, 0x030C30C3), (2, 0x09249249)):
        v = (v | (v << shift)) & mask
    return v


def _morton_order(points):
    """Permutation sorting `points (S, 3)` along a Z-order curve of their bounding box (jax.numpy)."""
    lo, hi = jnp.min(points, 0), jnp.max(points, 0)
    q = ((points - lo) / jnp.maximum(hi - lo, 1e-30) * 1023).astype(jnp.uint32)
    code = _spread_bits(q[:, 0]) | (_spread_bits(q[:, 1]) << 1) | (_spread_bits(q[:, 2]) << 2)
    return jnp.argsort(code, stable=True)


def select(origins, directions, tubes: Tubes, *, method=DEFAULT_METHOD, iterations=None, split_constant=SPLIT_CONSTANT, near=0.0, ray_chunk=1024, seg_chunk=256, capacity=8192, **_) -> TraceResult:
    """`tubejax.trace`'s search in JAX itself, on stop-gradient inputs: jit-able, vmappable,
    no derivatives. The same steps as the host `trace` (Morton-ordered pieces in chunks culled
    by bounding spheres, candidate pairs compacted into batches of `capacity` for the kernel,
    rays that start inside followed exit by exit), with static shapes: the rays run in chunks
    of `ray_chunk` (`lax.map`), the exits in a `while_loop`. A search inside the traced program,
    not a host callback: JAX code called back from a running JAX program can deadlock."""
    from ._constants import FAR
    from ._split import split
    from ._trace import _pad, _trace_chunk
    from .methods import get_method
    from .methods.cubic import segment_pieces

    m = get_method(method)
    it = jnp.int32(m.default_iterations if iterations is None else iterations)
    tubes = jax.tree_util.tree_map(sg, tubes)
    dtype = jnp.result_type(tubes.position)
    o = sg(jnp.asarray(origins, dtype))
    d = sg(jnp.asarray(directions, dtype))
    d = d / jnp.linalg.norm(d, axis=-1, keepdims=True)
    subs = split(tubes, jnp.asarray(split_constant, dtype)) if m.control_points == 3 else segment_pieces(tubes)
    nsub = subs.control.shape[0]
    # Boxes of the control hulls widened by the largest radius (the host uses tight boxes;
    # both hold the tube, which is all `holds_start` needs) and the pieces' own ids.
    reach = jnp.max(jnp.abs(subs.control_radius), axis=1)[:, None]
    bounds = (jnp.min(subs.control, axis=1) - reach, jnp.max(subs.control, axis=1) + reach, jnp.arange(nsub, dtype=jnp.int32))
    order = _morton_order(jnp.mean(subs.control, axis=1))
    subs, bounds = jax.tree_util.tree_map(lambda a: a[order], (subs, bounds))
    seg_chunk = int(min(seg_chunk, nsub))
    subs, bounds = jax.tree_util.tree_map(lambda a: _pad(a, -(-nsub // seg_chunk) * seg_chunk), (subs, bounds))
    r = o.shape[0]
    size = int(min(ray_chunk or 1024, r))
    chunks = -(-r // size)

    def run(near_r):
        """(entry, exit) records of every ray, exit distances positive (FAR: none)."""
        cut = lambda a: _pad(a, chunks * size).reshape((chunks, size) + a.shape[1:])  # noqa: E731
        one = lambda x: _trace_chunk(*x, subs, bounds, nsub, it, seg_chunk, capacity, m.intersect)  # noqa: E731
        entry, exit_ = jax.lax.map(one, (cut(o), cut(d), cut(near_r)))
        entry, exit_ = (tuple(a.reshape((chunks * size,) + a.shape[2:])[:r] for a in rec) for rec in (entry, exit_))
        return entry, (jnp.where(exit_[0] < FAR, -exit_[0], FAR),) + exit_[1:]

    def pick(mask, a, b):
        return tuple(jnp.where(mask.reshape(mask.shape + (1,) * (x.ndim - 1)), y, x) for x, y in zip(a, b))

    entry, exit_ = run(jnp.full(r, near, dtype))
    inside = exit_[0] < FAR
    result = pick(inside, entry, exit_)
    eps = 64 * jnp.finfo(dtype).eps

    def follow(state):
        """One more exit for the rays still inside (the host loop of `trace`)."""
        k, inside, result = state
        cur = result[0]
        _, more = run(jnp.where(inside, cur + jnp.maximum(jnp.abs(cur), 1.0) * eps, FAR))
        go = inside & (more[0] < FAR) & (more[0] > cur)
        return k + 1, go, pick(go, result, more)

    _, _, (dist, sub, tloc, normal, color) = jax.lax.while_loop(lambda st: (st[0] < 64) & jnp.any(st[1]), follow, (0, inside, result))
    hit = dist < FAR
    pieces = 2 if m.control_points == 3 else 1
    s = jnp.maximum(sub, 0)  # the piece id: pieces * segment + half (`tube_pieces`' order)
    return TraceResult(
        hit=hit,
        distance=jnp.where(hit, dist, jnp.inf),
        segment=jnp.where(hit, s // pieces, -1).astype(jnp.int32),
        t=jnp.where(hit, (s % pieces + tloc) / pieces, 0.0).astype(dtype),
        normal=normal,
        color=color,
    )


def _local(segment, t, pieces):
    """Piece index and the piece's own parameter from a segment and its parameter t*.

    With two halves, t* = (half + t_local) / 2; t* = 1/2 is the joint, the end of either half
    (the same sphere), taken as half 0 at t_local = 1 so that the end stays exact."""
    s = jnp.maximum(segment, 0)
    if pieces == 1:
        return s, t
    half = (t > 0.5).astype(s.dtype)
    return 2 * s + half, 2.0 * t - half.astype(t.dtype)


def recompute_hits(origins, directions, tubes: Tubes, found: TraceResult, *, method=DEFAULT_METHOD, split_constant=SPLIT_CONSTANT):
    """`found` (a trace's answer) with the derivatives of the exact hits, in the traced
    `tubes` and rays."""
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
        normal=keep(found.normal, normal, h),
        color=keep(found.color, col, h),
    )


#: `recompute_hits` compiled once per shape (eager `grad` would otherwise run it op by op).
_recompute_hits = eqx.filter_jit(recompute_hits)


def find(origins, directions, tubes: Tubes, *, accel="bvh", stats=None, progress=False, **options) -> TraceResult:
    """The search, on stop-gradient inputs. Where their values are known (eager `jax.grad`,
    `jax.vjp`, `jax.jvp`, `eqx.filter_grad` outside `jit`) it is the host `tubejax.trace`
    itself, through `accel` (the BVH by default; `ValueError` naming bad input); inside `jit`
    or `vmap` it is `select`, the brute-force search in the program (a BVH is built on the
    host, so `accel` and `stats` do not apply there). Both give the same hits."""
    from ._trace import trace

    o, d, tb = jax.tree_util.tree_map(sg, (origins, directions, tubes))
    if traced(o, d, tb):
        check_shapes(origins, directions, tubes)
        o = check_values(jnp.asarray(o, jnp.result_type(tb.position)), tb, d)
        return select(o, d, tb, **options)
    found = trace(o, d, tb, accel=accel, stats=stats, progress=progress, **options)
    return jax.tree_util.tree_map(jnp.asarray, found)


def trace_differentiable(origins, directions, tubes: Tubes, *, method=DEFAULT_METHOD, split_constant=SPLIT_CONSTANT, **options) -> TraceResult:
    """`tubejax.trace` on traced inputs: `find` then `recompute_hits` (module docstring).
    Shape errors and (outside `jit`) bad values raise `ValueError`; inside `jit`, bad values
    (`check_values`) raise equinox's runtime error naming the kind of problem."""
    found = find(origins, directions, tubes, method=method, split_constant=split_constant, **options)
    return _recompute_hits(origins, directions, tubes, found, method=method, split_constant=split_constant)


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
    coverage_width: float | None = 1.0,
) -> DiffImage:
    """Render buffers of `tubes` seen by `camera`, differentiable in `tubes` (jit-able).

    Each pixel's hit is chosen by `find` (the search of `tubejax.trace`, without derivatives),
    its values are the kernel's and carry `reevaluate`'s derivatives. `coverage_width`
    (pixels; None skips it): side of the box filter of the silhouette coverage, 1 = the pixel
    itself (the pixel-averaged silhouette); wider boxes give silhouette gradients farther from
    the edges (coarse-to-fine fitting). The coverage is that of one piece per pixel (the hit
    one, or the one passed near): where a tube's edge lies in front of another tube it reports
    the front tube's partial coverage, and such edges carry no gradient.
    """
    from .methods import get_method
    from .render import shade

    if coverage_width is not None and not coverage_width > 0:
        raise ValueError(f"coverage_width must be > 0 pixels (or None), got {coverage_width}")
    m = get_method(method)
    dtype = jnp.result_type(tubes.position)
    o_np, d_np = camera.rays(np.dtype(dtype))
    check_shapes(o_np, d_np, tubes)
    h, w = camera.height, camera.width
    r = h * w
    opts = dict(method=method, iterations=iterations, split_constant=split_constant, near=camera.near)
    o, d = jnp.asarray(o_np), jnp.asarray(d_np)
    found = find(o, d, tubes, **opts)
    res = _recompute_hits(o, d, tubes, found, method=method, split_constant=split_constant)
    hit = found.hit
    albedo = res.color if tubes.color is not None else jnp.full((r, 3), DEFAULT_ALBEDO, dtype)
    color = jnp.where(hit[:, None], shade(albedo, res.normal, d), jnp.asarray(BACKGROUND, dtype))
    coverage = None
    if coverage_width is not None:
        # Rays within the filter's reach of a tube hit the tubes dilated by COVERAGE_MARGIN
        # times that reach: width sqrt(2)/2 pixels at the farthest point of the tubes (c is
        # 1-Lipschitz, so |dc/dcol| + |dc/drow| <= sqrt(2) x the pixel's size there).
        p, rad = sg(tubes.position), sg(jnp.abs(tubes.radius))
        centre = 0.5 * (jnp.min(p - rad[:, None], 0) + jnp.max(p + rad[:, None], 0))
        reach = jnp.linalg.norm(centre - jnp.asarray(camera.eye, dtype)) + jnp.max(jnp.linalg.norm(p - centre, axis=1) + rad)
        pixel = 2 * np.tan(np.radians(camera.fov_y) / 2) / camera.height
        wide = eqx.tree_at(lambda x: x.radius, tubes, sg(tubes.radius) + COVERAGE_MARGIN * 0.5 * coverage_width * np.sqrt(2.0) * pixel * reach)
        near_seg = jnp.where(hit, found.segment, find(o, d, wide, **opts).segment)
        control, radius, _ = _pieces(tubes, m.control_points, jnp.asarray(split_constant, dtype))
        steps = [jnp.asarray(x, dtype) for x in _pixel_steps(camera, d_np.astype(np.float64))]
        has = near_seg >= 0
        if m.control_points == 3:  # both halves of the segment (the union's clearance)
            first = 2 * jnp.maximum(near_seg, 0)
            coverage = jnp.maximum(*(_coverage(o, d, steps, control[k], radius[k], has, coverage_width) for k in (first, first + 1)))
        else:
            k = jnp.maximum(near_seg, 0)
            coverage = _coverage(o, d, steps, control[k], radius[k], has, coverage_width)
        coverage = coverage.reshape(h, w)
    depth = jnp.where(hit, res.distance, jnp.inf)
    grid = lambda a: a.reshape((h, w) + a.shape[1:])  # noqa: E731
    return DiffImage(hit=grid(hit), depth=grid(depth), t=grid(res.t), segment=grid(found.segment), normal=grid(res.normal), color=grid(color), coverage=coverage)


def render_raster_differentiable(tubes: Tubes, camera: Camera, *, iterations=None, split_constant=SPLIT_CONSTANT, method=DEFAULT_METHOD):
    """`render_raster` on traced tubes: the same `Image` buffers, each pixel's hit chosen by
    `find` (the nearest hit, as the rasterizer's depth test keeps it), with derivatives."""
    from .render import Image

    img = render_diff(tubes, camera, method=method, iterations=iterations, split_constant=split_constant, coverage_width=None)
    return Image(color=img.color.astype(jnp.float32), depth=img.depth, t=img.t, segment=img.segment)
