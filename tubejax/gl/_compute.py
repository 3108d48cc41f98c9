"""Compute-shader harness: the GLSL `intersect` on (ray, sub-segment) pairs and on whole sets.

The same intersection source the renderer's fragment shader uses, on arbitrary batches, so
the shader can be checked number for number against the JAX kernel (`tubejax.intersect`,
`tubejax.trace`), and `tubejax trace --backend glsl` can use it.
"""

from __future__ import annotations

import numpy as np

from .._bvh import BVH, piece_capsules
from .._constants import BVH_WIDTH, DEFAULT_METHOD, FAR, ITERATIONS, SPLIT_CONSTANT
from ..methods import get_method, glsl_method_defines
from .._intersect import Hit
from .._model import Tubes
from .._recentre import scene_offset, shift_points, shift_tubes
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


def _method_defines(method):
    """`(Method, defines)` for a method name; `ValueError` for one without a GLSL twin."""
    m = get_method(method)
    return m, glsl_method_defines(m)


def method_uniforms(method) -> dict:
    """Uniforms a shader built for `method` needs beyond the fixed ones: an adaptive count's
    parameters (`tubejax.methods.adaptive`, glsl/adaptive.glsl), else none."""
    m = get_method(method)
    return {} if m.adaptive is None else m.adaptive.uniforms()


def _set_uniforms(prog, values: dict):
    for k, v in values.items():
        if k in prog:  # the compiler drops unused uniforms
            prog[k].value = v


def intersect_pairs(
    origins,
    directions,
    control,
    control_radius,
    control_color=None,
    *,
    iterations=ITERATIONS,
    near=0.0,
    method: str = "bisection",
    ctx=None,
    chunk=1 << 20,
) -> Hit:
    """`tubejax.methods.get_method(method).intersect` on pairs `(origins[i], directions[i],
    control[i], ...)` in GLSL (float32); `bisection` is `tubejax.intersect`. `method` may be an
    `adaptive(...)` method: the count is then chosen per pair (see `adaptive_iterations_gl`),
    `iterations` its upper limit.

    Shapes: origins, directions `(P,3)`, control `(P,K,3)`, control_radius `(P,K)`,
    control_color `(P,K,3)` (default ones), K = 3 (quadratic sub-segments) or 4 for `cubic`
    (cubic Bezier segments). Returns a `Hit` of numpy arrays.
    """
    out = _run_pairs(origins, directions, control, control_radius, control_color, iterations=iterations, near=near, method=method, ctx=ctx, chunk=chunk)
    return Hit(hit=out[:, 0, 0] > 0.5, distance=out[:, 0, 1], t=out[:, 0, 2], normal=out[:, 1, :3], color=out[:, 2, :3])


def adaptive_iterations_gl(origins, control, control_radius, method, *, iterations=30, ctx=None) -> np.ndarray:
    """The iteration count glsl/adaptive.glsl chooses for each `(origins[i], control[i],
    control_radius[i])` under the `adaptive(...)` method `method`, with `iterations` the upper
    limit (int32 `(P,)`): the GLSL twin of `tubejax.methods.adaptive_iterations`."""
    m = get_method(method)
    if m.adaptive is None:
        raise ValueError(f"method {m.name!r} has no adaptive count; make one with tubejax.methods.adaptive(...)")
    o = np.asarray(origins, np.float32)
    d = np.zeros_like(o)
    if d.size:
        d[:, 0] = 1.0  # the count does not depend on the direction
    out = _run_pairs(o, d, control, control_radius, None, iterations=iterations, near=0.0, method=m, ctx=ctx)
    return np.rint(out[:, 0, 3]).astype(np.int32)


def _run_pairs(origins, directions, control, control_radius, control_color, *, iterations, near, method, ctx=None, chunk=1 << 20):
    """pairs.comp on the pairs: raw results `(P, 3, 4)` (hit, distance, t, iterations used;
    normal; colour)."""
    m, defines = _method_defines(method)
    k = m.control_points
    o, d = check_rays(origins, directions, np.float32)
    p = o.shape[0]
    c = np.asarray(control, np.float32)
    r = np.asarray(control_radius, np.float32)
    col = np.ones_like(c) if control_color is None else np.asarray(control_color, np.float32)
    if c.shape != (p, k, 3) or r.shape != (p, k) or col.shape != (p, k, 3):
        raise ValueError(
            f"method {m.name!r}: for {p} rays need control (P,{k},3), control_radius (P,{k}), control_color (P,{k},3); got {c.shape}, {r.shape}, {col.shape}"
        )
    if not (np.isfinite(c).all() and np.isfinite(r).all() and np.isfinite(col).all()):
        raise ValueError("control points, radii and colours must be finite")
    iterations = _check_iterations(iterations)
    if p == 0:
        return np.zeros((0, 3, 4), np.float32)
    ctx = ctx or default_context()
    shader = program(ctx, "pairs", defines, compute_shader="pairs.comp")
    data = np.zeros((p, 2 + 2 * k, 4), np.float32)
    data[:, 0, :3], data[:, 1, :3] = o, d
    data[:, 2 : 2 + k, :3], data[:, 2 : 2 + k, 3] = c, r
    data[:, 2 + k :, :3] = col
    src = ctx.buffer(data.tobytes())
    dst = ctx.buffer(reserve=p * 12 * 4)
    try:
        src.bind_to_storage_buffer(0)
        dst.bind_to_storage_buffer(1)
        shader["u_count"].value = p
        shader["u_iterations"].value = iterations
        shader["u_near"].value = float(near)
        _set_uniforms(shader, method_uniforms(m))
        _dispatch(shader, p, min(chunk, MAX_DISPATCH))
        return read_array(dst, np.float32, (p, 3, 4))
    finally:
        src.release()
        dst.release()


def pack_bvh(bvh: BVH) -> np.ndarray:
    """BVH buffer for glsl/bvh.glsl (`BvhSlot`, std430): per node and child slot 8 words,
    lower (3 float32), child code (int32), upper (3 float32), 0; as bytes-ready int32."""
    lo = np.asarray(bvh.lower, np.float32)
    hi = np.asarray(bvh.upper, np.float32)
    n, w = lo.shape[:2]
    out = np.zeros((n, w, 8), np.int32)
    out[:, :, 0:3] = lo.view(np.int32)
    out[:, :, 3] = np.asarray(bvh.child, np.int32)
    out[:, :, 4:7] = hi.view(np.int32)
    return out.reshape(-1, 8)


def pack_piece_bounds(tubes: Tubes, method, split_constant, capsules: bool = True) -> tuple:
    """Per piece, for glsl/bvh.glsl: its bounding sphere (centre, radius) `(S, 4)`
    (`tubejax._trace.bounding_spheres`) and, with `capsules` (else None), its
    `CAPSULES_PER_PIECE` chord capsules (`tubejax._bvh.piece_capsules`), two rows each,
    (start, reach) and (chord, 0): `(S * C * 2, 4)`; float32."""
    from .._trace import bounding_spheres, tube_pieces

    pieces = tube_pieces(tubes, method, split_constant)
    c, r = bounding_spheres(pieces)
    spheres = np.concatenate([np.asarray(c, np.float32), np.asarray(r, np.float32)[:, None]], 1)
    if not capsules:
        return spheres, None
    start, chord, reach = piece_capsules(np.asarray(pieces.control), np.asarray(pieces.control_radius))
    out = np.zeros(start.shape[:2] + (2, 4), np.float32)
    out[..., 0, :3], out[..., 0, 3], out[..., 1, :3] = start, reach, chord
    return spheres, out.reshape(-1, 4)


#: Whether the GLSL traversal tests the chord capsules of a leaf piece before its kernel
#: (the default of `ComputeRenderer(capsules=)`, and `trace_gl`'s). Off: on llvmpipe they
#: cost about as much as the kernel calls they save (docs/scale.md, "Chord capsules").
GL_CAPSULES = False


def bvh_defines(bvh: BVH, capsules: bool = GL_CAPSULES) -> dict:
    """`#define`s a shader including bvh.glsl needs for `bvh`: its traversal stack size, and
    CHORD_CAPSULES where the leaf pieces' chord capsules are tested (buffer 9)."""
    if bvh.width != BVH_WIDTH:
        raise ValueError(f"the GLSL traversal takes BVHs of width {BVH_WIDTH}, got {bvh.width}")
    out = {"BVH_STACK": bvh.depth * (bvh.width - 1) + 1}
    if capsules:
        out["CHORD_CAPSULES"] = 1
    return out


def gl_bvh(tubes: Tubes, method, split_constant, accel):
    """The float32 BVH a GLSL path traverses: `accel` itself, or built (`accel="bvh"`)."""
    from .._trace import tube_bvh

    if isinstance(accel, BVH):
        return accel
    if accel != "bvh":
        raise ValueError(f"accel must be 'bvh', 'none' or a BVH (tubejax.tube_bvh), got {accel!r}")
    return tube_bvh(tubes, method, split_constant, dtype=np.float32)


#: Pieces per dispatch of `trace_gl(accel="none")` to start with: a range fits llvmpipe's
#: loop budget (one loop holds 240 to 300 cubic pieces at the default iterations,
#: docs/kernel.md) with room to spare; a range that does not is redone in halves.
PIECE_CHUNK = 128


def piece_count(method, num_segments: int) -> int:
    """Pieces the GLSL kernel of `method` (a `Method`) intersects: the segments themselves
    (`cubic`) or the split's two halves of each."""
    return num_segments * (1 if method.control_points == 4 else 2)


def trace_uniforms(method, num_segments: int, iterations: int, near: float, has_color: bool, split_constant: float) -> dict:
    """Uniforms of glsl/trace.comp for `method` (a `Method`) on a set of `num_segments`."""
    out = {"u_num_segments": num_segments, "u_iterations": iterations, "u_near": float(near), "u_has_color": has_color, "u_budget_probe": 2, **method_uniforms(method)}
    if method.control_points != 4:  # the cubic kernel does not split (no such uniform)
        out["u_split_constant"] = float(split_constant)
    return out


def trace_gl(
    origins,
    directions,
    tubes: Tubes,
    *,
    iterations: int | None = None,
    split_constant: float = SPLIT_CONSTANT,
    near: float = 0.0,
    method: str = DEFAULT_METHOD,
    accel="bvh",
    ctx=None,
    ray_chunk: int = 1 << 16,
    piece_chunk: int = PIECE_CHUNK,
) -> TraceResult:
    """`tubejax.trace` in GLSL: the nearest hit beyond `near` per ray over all segments (float32).

    Same outputs as `tubejax.trace` (numpy arrays): hit, distance, segment (-1 on a miss),
    t of the cubic segment, normal, colour (ones without a colour spline). `method` names
    the kernel (`tubejax.methods.GLSL_METHODS`, or an `adaptive(...)` method of one); `cubic`
    intersects whole segments, the others the two quadratic sub-segments of the split (`split_constant`).
    `accel`: "bvh" (default: built here, `tubejax.tube_bvh`, traversed per ray in
    glsl/bvh.glsl), a prebuilt float32 `BVH` for the same tubes, method and split, or "none"
    (every piece for every ray, `piece_chunk` pieces per dispatch). Unlike `trace`, a ray
    that starts inside a tube gets the nearest hit (its exit), without following the union.

    Drivers that cap the loop rounds of one invocation (Mesa llvmpipe, docs/kernel.md) would
    silently cut a long search short; the shader reports it, and the pieces of such a
    dispatch are redone in smaller ranges (rays through the BVH: by the brute force).
    `ValueError` where a single piece needs more than the cap.
    """
    m, defines = _method_defines(method)
    iterations = m.default_iterations if iterations is None else iterations
    offset = scene_offset(tubes)  # float64 re-centring before any float32 work
    tubes, origins = shift_tubes(tubes, offset), shift_points(origins, offset)
    nodes = pack_nodes(tubes)
    segs = pack_segments(tubes)
    o, d = check_rays(origins, directions, np.float32)
    iterations = _check_iterations(iterations)
    if not (isinstance(accel, BVH) or accel in ("bvh", "none")):
        raise ValueError(f"accel must be 'bvh', 'none' or a BVH (tubejax.tube_bvh), got {accel!r}")
    if int(piece_chunk) != piece_chunk or piece_chunk < 1:
        raise ValueError(f"piece_chunk must be an integer >= 1, got {piece_chunk}")
    nrays = o.shape[0]
    if nrays == 0 or segs.shape[0] == 0:
        z3 = np.zeros((nrays, 3), np.float32)
        return TraceResult(
            hit=np.zeros(nrays, bool), distance=np.full(nrays, np.inf, np.float32), segment=np.full(nrays, -1, np.int32), t=np.zeros(nrays, np.float32), normal=z3, color=z3
        )
    ctx = ctx or default_context()
    uniforms = trace_uniforms(m, segs.shape[0], iterations, near, tubes.color is not None, split_constant)
    pieces = piece_count(m, segs.shape[0])
    chunk = min(ray_chunk, MAX_DISPATCH)
    bufs = [ctx.buffer(nodes.tobytes()), ctx.buffer(segs.tobytes())]
    try:
        for k, b in enumerate(bufs):
            b.bind_to_storage_buffer(k)
        if accel == "none":
            out = _trace_pieces(ctx, program(ctx, "trace", defines, compute_shader="trace.comp"), uniforms, o, d, pieces, int(piece_chunk), chunk, m.name)
        else:
            bvh = gl_bvh(tubes, m, split_constant, accel)
            shader = program(ctx, "trace", {**defines, **bvh_defines(bvh)}, compute_shader="trace.comp")
            arrays = (pack_bvh(bvh), *pack_piece_bounds(tubes, m, split_constant, GL_CAPSULES))
            extra = {k: ctx.buffer(a.tobytes()) for k, a in zip((4, 5, 9), arrays) if a is not None}
            try:
                for k, b in extra.items():
                    b.bind_to_storage_buffer(k)
                out = _trace_dispatch(ctx, shader, uniforms, o, d, None, chunk)[0]
            finally:
                for b in extra.values():
                    b.release()
            cut = np.flatnonzero(out[:, 1, 3] > 0.5)
            if cut.size:  # the traversal ran out of the loop budget on these rays
                brute = program(ctx, "trace", defines, compute_shader="trace.comp")
                out[cut] = _trace_pieces(ctx, brute, uniforms, o[cut], d[cut], pieces, int(piece_chunk), chunk, m.name)
    finally:
        for b in bufs:
            b.release()
    hit = out[:, 0, 0] > 0.5
    seg = np.where(hit, out[:, 0, 3], -1).astype(np.int32)
    return TraceResult(hit=hit, distance=np.where(hit, out[:, 0, 1], np.inf).astype(np.float32), segment=seg, t=out[:, 0, 2], normal=out[:, 1, :3], color=out[:, 2, :3])


def _trace_dispatch(ctx, shader, uniforms, o, d, previous, chunk, pieces=None):
    """One pass of trace.comp over the rays (nodes and segments bound at 0, 1; the BVH at
    4, 5 for a BVH shader): raw records `(R, 3, 4)` and whether any invocation ran out of
    the loop budget. The brute force folds the pieces `pieces = (begin, end)` into
    `previous` (records of the earlier pieces, None: all misses)."""
    n = o.shape[0]
    rays = np.zeros((n, 2, 4), np.float32)
    rays[:, 0, :3], rays[:, 1, :3] = o, d
    bufs = [ctx.buffer(rays.tobytes()), ctx.buffer(reserve=n * 12 * 4), ctx.buffer(np.zeros((n, 3, 4), np.float32).tobytes() if previous is None else previous.tobytes()), ctx.buffer(np.zeros(1, np.uint32).tobytes())]
    try:
        for k, b in zip((2, 3, 6, 7), bufs):
            b.bind_to_storage_buffer(k)
        _set_uniforms(shader, {**uniforms, "u_count": n})
        if pieces is not None:
            shader["u_piece_begin"].value, shader["u_piece_end"].value = pieces
        _dispatch(shader, n, chunk)
        return read_array(bufs[1], np.float32, (n, 3, 4)), bool(read_array(bufs[3], np.uint32, (1,))[0])
    finally:
        for b in bufs:
            b.release()


def _trace_pieces(ctx, shader, uniforms, o, d, pieces, piece_chunk, chunk, method_name):
    """trace.comp's brute force over the pieces `[0, pieces)` in ranges of at most
    `piece_chunk`, in order, each dispatch folding into the records of the ranges before it;
    a range that ran out of the loop budget is dropped and redone in halves."""
    records, begin = None, 0
    while begin < pieces:
        end = min(pieces, begin + piece_chunk)
        out, spent = _trace_dispatch(ctx, shader, uniforms, o, d, records, chunk, (begin, end))
        if not spent:
            records, begin = out, end
            continue
        if end - begin == 1:
            raise ValueError(
                f"method {method_name!r} with iterations={uniforms['u_iterations']} needs more loop rounds on one piece than the GL driver allows one invocation (llvmpipe: 65,535); use fewer iterations"
            )
        piece_chunk = (end - begin) // 2
    return records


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
