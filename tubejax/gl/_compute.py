"""Compute-shader harness: the GLSL `intersect` on (ray, sub-segment) pairs and on whole sets.

The same intersection source the renderer's fragment shader uses, on arbitrary batches, so
the shader can be checked number for number against the JAX kernel (`tubejax.intersect`,
`tubejax.trace`), and `tubejax trace --backend glsl` can use it.
"""

from __future__ import annotations

import numpy as np

from .._constants import FAR, ITERATIONS, SPLIT_CONSTANT
from .._intersect import Hit
from .._model import Tubes
from .._trace import TraceResult, check_rays
from ._buffers import pack_nodes, pack_segments, read_array
from ._context import default_context
from ._shaders import compile_program

LOCAL_SIZE = 64
#: Invocations per dispatch (GL guarantees 65535 work groups per dimension).
MAX_DISPATCH = 65535 * LOCAL_SIZE


def program(ctx, name: str, defines=None, **stages):
    """Compiled program `name` for `ctx`, cached in `ctx.extra`."""
    if ctx.extra is None:
        ctx.extra = {}
    key = (name, tuple(sorted((defines or {}).items())))
    cache = ctx.extra.setdefault("tubejax_programs", {})
    if key not in cache:
        cache[key] = compile_program(ctx, defines, **stages)
    return cache[key]


def _check_iterations(iterations):
    if int(iterations) != iterations or iterations < 1:
        raise ValueError(f"iterations must be an integer >= 1, got {iterations}")
    return int(iterations)


def _dispatch(shader, count, chunk):
    """Run `shader` over `count` items in dispatches of at most `chunk` invocations."""
    for start in range(0, count, chunk):
        n = min(chunk, count - start)
        shader["u_offset"].value = start
        shader.run(group_x=-(-n // LOCAL_SIZE))


def intersect_pairs(
    origins, directions, control, control_radius, control_color=None, *, iterations=ITERATIONS, near=0.0, ctx=None, chunk=1 << 20
) -> Hit:
    """`tubejax.intersect` on pairs `(origins[i], directions[i], control[i], ...)` in GLSL (float32).

    Shapes: origins, directions `(P,3)`, control `(P,3,3)`, control_radius `(P,3)`,
    control_color `(P,3,3)` (default ones). Returns a `Hit` of numpy arrays.
    """
    o, d = check_rays(origins, directions, np.float32)
    p = o.shape[0]
    c = np.asarray(control, np.float32)
    r = np.asarray(control_radius, np.float32)
    col = np.ones_like(c) if control_color is None else np.asarray(control_color, np.float32)
    if c.shape != (p, 3, 3) or r.shape != (p, 3) or col.shape != (p, 3, 3):
        raise ValueError(f"for {p} rays need control (P,3,3), control_radius (P,3), control_color (P,3,3); got {c.shape}, {r.shape}, {col.shape}")
    if not (np.isfinite(c).all() and np.isfinite(r).all() and np.isfinite(col).all()):
        raise ValueError("control points, radii and colours must be finite")
    iterations = _check_iterations(iterations)
    if p == 0:
        z = np.zeros((0, 3), np.float32)
        return Hit(hit=np.zeros(0, bool), distance=np.zeros(0, np.float32), t=np.zeros(0, np.float32), normal=z, color=z)
    ctx = ctx or default_context()
    shader = program(ctx, "pairs", compute_shader="pairs.comp")
    data = np.zeros((p, 8, 4), np.float32)
    data[:, 0, :3], data[:, 1, :3] = o, d
    data[:, 2:5, :3], data[:, 2:5, 3] = c, r
    data[:, 5:8, :3] = col
    src = ctx.buffer(data.tobytes())
    dst = ctx.buffer(reserve=p * 12 * 4)
    try:
        src.bind_to_storage_buffer(0)
        dst.bind_to_storage_buffer(1)
        shader["u_count"].value = p
        shader["u_iterations"].value = iterations
        shader["u_near"].value = float(near)
        _dispatch(shader, p, min(chunk, MAX_DISPATCH))
        out = read_array(dst, np.float32, (p, 3, 4))
    finally:
        src.release()
        dst.release()
    return Hit(hit=out[:, 0, 0] > 0.5, distance=out[:, 0, 1], t=out[:, 0, 2], normal=out[:, 1, :3], color=out[:, 2, :3])


def trace_gl(
    origins,
    directions,
    tubes: Tubes,
    *,
    iterations: int = ITERATIONS,
    split_constant: float = SPLIT_CONSTANT,
    near: float = 0.0,
    ctx=None,
    ray_chunk: int = 1 << 16,
) -> TraceResult:
    """`tubejax.trace` in GLSL: the nearest hit beyond `near` per ray over all segments (float32).

    Same outputs as `tubejax.trace` (numpy arrays): hit, distance, segment (-1 on a miss),
    t of the cubic segment, normal, colour (ones without a colour spline).
    """
    nodes = pack_nodes(tubes)
    segs = pack_segments(tubes)
    o, d = check_rays(origins, directions, np.float32)
    iterations = _check_iterations(iterations)
    nrays = o.shape[0]
    if nrays == 0 or segs.shape[0] == 0:
        z3 = np.zeros((nrays, 3), np.float32)
        return TraceResult(
            hit=np.zeros(nrays, bool), distance=np.full(nrays, FAR, np.float32), segment=np.full(nrays, -1, np.int32), t=np.zeros(nrays, np.float32), normal=z3, color=z3
        )
    ctx = ctx or default_context()
    shader = program(ctx, "trace", compute_shader="trace.comp")
    rays = np.zeros((nrays, 2, 4), np.float32)
    rays[:, 0, :3], rays[:, 1, :3] = o, d
    bufs = [ctx.buffer(nodes.tobytes()), ctx.buffer(segs.tobytes()), ctx.buffer(rays.tobytes()), ctx.buffer(reserve=nrays * 12 * 4)]
    try:
        for k, b in enumerate(bufs):
            b.bind_to_storage_buffer(k)
        shader["u_count"].value = nrays
        shader["u_num_segments"].value = segs.shape[0]
        shader["u_iterations"].value = iterations
        shader["u_near"].value = float(near)
        shader["u_split_constant"].value = float(split_constant)
        shader["u_has_color"].value = tubes.color is not None
        _dispatch(shader, nrays, min(ray_chunk, MAX_DISPATCH))
        out = read_array(bufs[3], np.float32, (nrays, 3, 4))
    finally:
        for b in bufs:
            b.release()
    hit = out[:, 0, 0] > 0.5
    seg = np.where(hit, out[:, 0, 3], -1).astype(np.int32)
    return TraceResult(hit=hit, distance=out[:, 0, 1], segment=seg, t=out[:, 0, 2], normal=out[:, 1, :3], color=out[:, 2, :3])


def split_obb_gl(tubes: Tubes, *, split_constant: float = SPLIT_CONSTANT, ctx=None) -> dict:
    """The geometry shader's split and boxes, computed by the same GLSL on every segment.

    Returns numpy arrays per sub-segment (2 per segment, in `tubejax.split` order): control
    `(S,3,3)`, control_radius `(S,3)`, control_color `(S,3,3)`, axes `(S,3,3)`, lower, upper `(S,3)`.
    """
    nodes = pack_nodes(tubes)
    segs = pack_segments(tubes)
    m = segs.shape[0]
    ctx = ctx or default_context()
    shader = program(ctx, "geometry", compute_shader="geometry.comp")
    bufs = [ctx.buffer(nodes.tobytes()), ctx.buffer(segs.tobytes()), ctx.buffer(reserve=max(1, 2 * m * 11 * 16))]
    try:
        for k, b in enumerate(bufs):
            b.bind_to_storage_buffer(k)
        shader["u_count"].value = m
        shader["u_split_constant"].value = float(split_constant)
        shader["u_has_color"].value = tubes.color is not None
        if m:
            shader.run(group_x=-(-m // LOCAL_SIZE))
        out = read_array(bufs[2], np.float32, (2 * m, 11, 4)) if m else np.zeros((0, 11, 4), np.float32)
    finally:
        for b in bufs:
            b.release()
    return {
        "control": out[:, 0:3, :3],
        "control_radius": out[:, 0:3, 3],
        "control_color": out[:, 3:6, :3],
        "axes": out[:, 6:9, :3],
        "lower": out[:, 9, :3],
        "upper": out[:, 10, :3],
    }
