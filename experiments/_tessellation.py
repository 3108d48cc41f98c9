"""Tessellated tubes as a peer: swept circles as triangles, rays by Moller-Trumbore (JAX).

The paper's baseline (Sect. 4) tessellates *swept circles*: rings of `ring_vertices`
(6 at the base level, up to 30) perpendicular to the curve, and up to 5 extra rings along
each segment. `swept_circle_mesh` builds that surface for one segment per pair: rings at
`intervals + 1` equally spaced t, each a regular polygon inscribed in the circle of radius
r(t) around p(t) in the plane normal to p'(t), oriented by a rotation-minimising frame
(double reflection, Wang et al. 2008; `tubejax.mesh.rotation_minimising_frames`) so the
quads do not twist. An isolated segment of
the reference ends in the balls at its nodes; the mesh closes its ends with tessellated
hemispheres (`ring_vertices // 4` latitude bands, at least 1) so the same rays count;
`triangles(...)["swept"]` is what one segment inside a long tube costs, without caps.

Vertex normals are the analytic ones of the swept circle / cap sphere and are blended
with the barycentric coordinates of the hit (smooth shading, as a renderer would), so the
normal error is not the facets'. The ray test is the Moller-Trumbore algorithm, two-sided,
vectorised over a segment's triangles and vmapped over pairs, jit-compiled like the
intersection methods it is charted against.
"""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np

from tubejax.mesh import any_normal as _any_normal
from tubejax.mesh import rotation_minimising_frames as _rmf

#: Tessellation levels charted: (vertices per ring, intervals per segment). The paper's
#: range (6..30 vertices, 1 + up to 5 extra rings), then two finer ones to show the limit.
LEVELS: tuple[tuple[int, int], ...] = ((6, 1), (8, 2), (12, 3), (16, 4), (24, 5), (30, 6), (48, 12), (64, 24))


def _grid_triangles(points, normals, params):
    """Triangles of a (n, A, B) grid of points, periodic in B: `(n, 2 (A-1) B, 3, 3)` for
    points, normals and `(n, ., 3)` for the per-vertex parameter."""
    a, b = points.shape[1], points.shape[2]
    i = np.arange(a - 1)[:, None]
    j = np.arange(b)[None, :]
    jn = (j + 1) % b
    quads = [(i, j), (i + 1, j), (i + 1, jn), (i, jn)]
    tri_idx = [(0, 1, 2), (0, 2, 3)]
    out = []
    for arr in (points, normals, params):
        corner = [arr[:, ii, jj] for ii, jj in quads]  # each (n, A-1, B, ...)
        tris = [np.stack([corner[k] for k in t], axis=3) for t in tri_idx]  # (n, A-1, B, 3, ...)
        out.append(np.stack(tris, axis=3).reshape((arr.shape[0], -1, 3) + arr.shape[3:]))
    return out


def _hermite_d(seg, t, order):
    """`order`-th t-derivative (1 or 2) of position `(n,S,3)` and radius `(n,S)` at `t (S,)`."""
    if order == 1:
        basis = (6 * t * t - 6 * t, 3 * t * t - 4 * t + 1, -6 * t * t + 6 * t, 3 * t * t - 2 * t)
    else:
        basis = (12 * t - 6, 6 * t - 4, -12 * t + 6, 6 * t - 2)
    pos = sum(b[None, :, None] * v[:, None] for b, v in zip(basis, (seg.p0, seg.m0, seg.p1, seg.m1)))
    rad = sum(b[None, :] * v[:, None] for b, v in zip(basis, (seg.r0, seg.dr0, seg.r1, seg.dr1)))
    return pos, rad


def swept_rings(seg, ring_vertices: int, intervals: int):
    """Rings of each segment's swept-circle tube at `intervals + 1` equally spaced t:
    points and unit vertex normals `(n, S, V, 3)`, and `(ts, centre, radius, ring, tan)`.

    Vertex normals are exact for the swept circle S(t, a) = p + r e(a) with e in the
    rotation-minimising frame (de/dt = -(e.T') T): n ~ (|p'| - r e.T') e - r' T."""
    if ring_vertices < 3 or intervals < 1:
        raise ValueError(f"need at least 3 vertices per ring and 1 interval, got {ring_vertices}, {intervals}")
    ts = np.linspace(0.0, 1.0, intervals + 1)
    grid = np.broadcast_to(ts, (len(seg), ts.size))
    centre, radius = seg.position(grid), seg.radius(grid)  # (n,S,3), (n,S)
    dp, dr = _hermite_d(seg, ts, 1)
    ddp, _ = _hermite_d(seg, ts, 2)
    speed = np.linalg.norm(dp, axis=-1, keepdims=True)
    tan = dp / speed
    dtan = (ddp - np.sum(ddp * tan, -1, keepdims=True) * tan) / speed  # T'
    u, v = _rmf(centre, tan, _any_normal(tan[:, 0]))
    theta = 2 * np.pi * np.arange(ring_vertices) / ring_vertices
    cs, sn = np.cos(theta), np.sin(theta)
    ring = cs[None, None, :, None] * u[:, :, None] + sn[None, None, :, None] * v[:, :, None]  # e: (n,S,V,3)
    pts = centre[:, :, None] + radius[:, :, None, None] * ring
    a = speed[:, :, None] - radius[:, :, None, None] * np.sum(ring * dtan[:, :, None], -1, keepdims=True)
    nrm = a * ring - dr[:, :, None, None] * tan[:, :, None]
    nrm /= np.linalg.norm(nrm, axis=-1, keepdims=True)
    return pts, nrm, (ts, centre, radius, ring, tan)


def swept_circle_mesh(seg, ring_vertices: int, intervals: int, caps: bool = True):
    """Triangles of each segment's swept-circle tube: `(tri (n,T,3,3), normal (n,T,3,3),
    t (n,T,3))` in float64, the swept part first, then the two hemisphere caps
    (`swept_rings` gives the rings and their normals)."""
    pts, nrm, (ts, centre, radius, ring, tan) = swept_rings(seg, ring_vertices, intervals)
    par = np.broadcast_to(ts[None, :, None], pts.shape[:3])
    parts = [_grid_triangles(pts, nrm, par)]
    if caps:
        bands = max(1, ring_vertices // 4)
        phi = np.linspace(0.0, 0.5 * np.pi, bands + 1)[:-1]  # the pole is added as a fan
        for end, sign in ((0, -1.0), (-1, 1.0)):
            axis = sign * tan[:, end]  # outward along the curve
            rim = ring[:, end]  # (n,V,3)
            dirs = np.cos(phi)[None, :, None, None] * rim[:, None] + np.sin(phi)[None, :, None, None] * axis[:, None, None]
            c, r = centre[:, end], radius[:, end]
            p = c[:, None, None] + r[:, None, None, None] * dirs
            tv = np.full(p.shape[:3], ts[end])
            parts.append(_grid_triangles(p, dirs, tv))
            # Fan from the last band to the pole.
            pole_d = np.broadcast_to(axis[:, None], rim.shape)
            last_d = dirs[:, -1]
            nxt = np.roll(last_d, -1, axis=1)
            fan_d = np.stack([last_d, nxt, pole_d], axis=2)  # (n,V,3,3)
            fan_p = c[:, None, None] + r[:, None, None, None] * fan_d
            parts.append((fan_p, fan_d, np.full(fan_p.shape[:3], ts[end])))
    return tuple(np.concatenate([p[k] for p in parts], axis=1) for k in range(3))


def triangles(ring_vertices: int, intervals: int) -> dict:
    """Triangle counts per segment: `swept` (inside a tube) and `with_caps` (isolated)."""
    swept = 2 * ring_vertices * intervals
    bands = max(1, ring_vertices // 4)
    cap = 2 * ring_vertices * (bands - 1) + ring_vertices
    return {"swept": swept, "with_caps": swept + 2 * cap}


def moller_trumbore(origin, direction, tri, normal, param, near=0.0):
    """Nearest two-sided hit of one ray with triangles `tri (T,3,3)`: `(hit, distance,
    t (blended), unit normal (blended))`; JAX, vmappable."""
    import jax.numpy as jnp

    v0, e1, e2 = tri[:, 0], tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    p = jnp.cross(direction, e2)
    det = jnp.sum(e1 * p, -1)
    ok = jnp.abs(det) > 0
    inv = 1.0 / jnp.where(ok, det, 1.0)
    s = origin - v0
    a = jnp.sum(s * p, -1) * inv
    q = jnp.cross(s, e1)
    b = jnp.sum(direction * q, -1) * inv
    dist = jnp.sum(e2 * q, -1) * inv
    ok = ok & (a >= 0) & (b >= 0) & (a + b <= 1) & (dist > near)
    dist = jnp.where(ok, dist, jnp.inf)
    k = jnp.argmin(dist)
    w = jnp.stack([1.0 - a[k] - b[k], a[k], b[k]])
    n = w @ normal[k]
    n = n / jnp.maximum(jnp.linalg.norm(n), 1e-30)
    return jnp.isfinite(dist[k]), dist[k], w @ param[k], n


@functools.lru_cache(maxsize=None)
def _pairs_fn():
    import jax

    return jax.jit(jax.vmap(moller_trumbore))


def intersect_pairs(origins, directions, mesh, dtype=np.float32, chunk: int = 512, repeat: int = 1):
    """Ray k against the triangles of segment k (`swept_circle_mesh` output), in `dtype`,
    in chunks of `chunk` pairs (fixed shape: one compile per level, done before timing).
    Returns numpy `(hit, distance (inf on a miss), t, normal)` and the seconds the kernel
    calls took (summed over chunks, best of `repeat`)."""
    import time

    import jax.numpy as jnp

    fn = _pairs_fn()
    n = origins.shape[0]
    tri, nrm, par = mesh
    chunks = []
    for s0 in range(0, n, chunk):
        sl = slice(s0, min(s0 + chunk, n))
        pad = chunk - (sl.stop - sl.start)
        chunks.append((sl, [jnp.asarray(np.concatenate([a[sl], np.repeat(a[sl][-1:], pad, axis=0)]), dtype) for a in (origins, directions, tri, nrm, par)]))
    fn(*chunks[0][1])[1].block_until_ready()  # compile
    best = np.inf
    for _ in range(repeat):
        outs, seconds = [], 0.0
        for sl, args in chunks:
            t0 = time.perf_counter()
            res = fn(*args)
            res[1].block_until_ready()
            seconds += time.perf_counter() - t0
            outs.append([np.asarray(x)[: sl.stop - sl.start] for x in res])
        best = min(best, seconds)
    seconds = best
    hit, dist, t, normal = (np.concatenate([o[k] for o in outs]) for k in range(4))
    return hit, np.where(hit, dist.astype(np.float64), np.inf), t.astype(np.float64), normal.astype(np.float64), seconds


def level_for_view(tubes, camera, quantile: float = 0.9) -> tuple[int, int]:
    """A tessellation level `(vertices per ring, intervals)` for one view, as a dynamic
    tessellator would choose it, held for the whole orbit: ring edges of about 2 px at the
    `quantile` of the projected tube radius, about 8 px per interval along the segments, in
    the paper's range (6..30 vertices, 1..6 intervals)."""
    p = np.asarray(tubes.position, np.float64)
    seg = np.asarray(tubes.segments)
    right, up, fwd = camera.basis()
    depth = (p - np.asarray(camera.eye)) @ fwd
    front = depth > camera.near
    if not front.any():
        return 6, 1
    px = camera.height / (2 * np.tan(np.radians(camera.fov_y) / 2))  # pixels per unit at depth 1
    r_px = np.quantile(np.asarray(tubes.radius)[front] * px / depth[front], quantile)
    length = np.linalg.norm(p[seg[:, 1]] - p[seg[:, 0]], axis=1)
    d_seg = np.maximum(0.5 * (depth[seg[:, 0]] + depth[seg[:, 1]]), camera.near)
    l_px = np.quantile((length * px / d_seg)[front[seg[:, 0]]], quantile) if front[seg[:, 0]].any() else 1.0
    return int(np.clip(np.ceil(np.pi * r_px), 6, 30)), int(np.clip(np.ceil(l_px / 8), 1, 6))


class GLTessellation:
    """The tessellation baseline in an OpenGL context: a static indexed mesh of swept-circle
    rings (`swept_rings`, no caps: tubes are open at their ends) with analytic vertex normals
    and the colour spline per vertex, drawn with depth test and back-face culling and shaded
    per pixel with the ray caster's Blinn-Phong. Built in chunks of segments; vertex 20
    bytes (position float32, normal and colour as bytes)."""

    def __init__(self, tubes, ring_vertices: int, intervals: int, ctx=None, chunk: int = 20_000):
        from tubejax.constants import DEFAULT_ALBEDO
        from tubejax.gl import compile_program, default_context
        from tubejax.gl import shader_dirs
        from tubejax.reference import Segments, hermite

        self.ctx = ctx or default_context()
        self.ring_vertices, self.intervals = int(ring_vertices), int(intervals)
        m = tubes.num_segments
        s, v = self.intervals + 1, self.ring_vertices
        self.triangles = 2 * v * self.intervals * m
        per_vertex = 20
        self.vbo = self.ctx.buffer(reserve=m * s * v * per_vertex)
        self.ibo = self.ctx.buffer(reserve=self.triangles * 12)
        # Grid indices of one segment: quads (j, i) (j+1, i) (j+1, i+1) (j, i+1).
        j, i = np.meshgrid(np.arange(self.intervals), np.arange(v), indexing="ij")
        a, b, c, d = j * v + i, (j + 1) * v + i, (j + 1) * v + (i + 1) % v, j * v + (i + 1) % v
        local = np.stack([a, b, c, a, c, d], -1).reshape(-1).astype(np.uint32)
        seg_idx = np.asarray(tubes.segments)
        col = None if tubes.color is None else (np.asarray(tubes.color, np.float64), np.asarray(tubes.color_tangent, np.float64))
        for k0 in range(0, m, chunk):
            k1 = min(m, k0 + chunk)
            sg = Segments.from_tubes(tubes, np.arange(k0, k1))
            pts, nrm, (ts, *_) = swept_rings(sg, v, self.intervals)
            if col is None:
                rgb = np.full(pts.shape[:2] + (3,), DEFAULT_ALBEDO)
            else:
                ci, cj = seg_idx[k0:k1, 0], seg_idx[k0:k1, 1]
                rgb = hermite(col[0][ci], col[1][ci], col[0][cj], col[1][cj], np.broadcast_to(ts, (k1 - k0, s)))
            vert = np.zeros((k1 - k0, s, v, per_vertex), np.uint8)
            vert[..., :12] = pts.astype(np.float32).view(np.uint8).reshape(pts.shape[:3] + (12,))
            vert[..., 12:15] = np.clip(np.rint((nrm * 0.5 + 0.5) * 255), 0, 255)
            vert[..., 16:19] = np.clip(np.rint(np.clip(rgb, 0, 1) * 255), 0, 255)[:, :, None]
            self.vbo.write(vert.tobytes(), offset=k0 * s * v * per_vertex)
            idx = (local[None] + (s * v * np.arange(k0, k1, dtype=np.uint32))[:, None]).astype(np.uint32)
            self.ibo.write(idx.tobytes(), offset=k0 * local.size * 4)
        search = [Path(__file__).resolve().parent / "glsl", *shader_dirs()]
        self.prog = compile_program(self.ctx, None, search=search, vertex_shader="tessellated.vert", fragment_shader="tessellated.frag")
        self.vao = self.ctx.vertex_array(self.prog, [(self.vbo, "3f 4f1 4f1", "in_position", "in_normal", "in_color")], self.ibo, index_element_size=4)
        self._fbo = None

    def _target(self, w, h):
        if self._fbo is None or self._fbo.size != (w, h):
            if self._fbo is not None:
                self._fbo.release()
            self._fbo = self.ctx.simple_framebuffer((w, h), components=4, dtype="f4")
        return self._fbo

    def draw(self, camera):
        import moderngl

        from tubejax.constants import BACKGROUND

        fbo = self._target(camera.width, camera.height)
        fbo.use()
        fbo.clear(*BACKGROUND, 0.0, depth=1.0)
        ctx = self.ctx
        ctx.enable(moderngl.DEPTH_TEST | moderngl.CULL_FACE)
        ctx.depth_func = "<"
        ctx.front_face = "cw"  # the rings' triangles are wound clockwise seen from outside
        ctx.cull_face = "back"
        vp = camera.projection_matrix() @ camera.view_matrix()
        self.prog["u_view_projection"].value = tuple(vp.T.astype(np.float32).ravel())
        self.prog["u_eye"].value = tuple(np.asarray(camera.eye, np.float64))
        self.vao.render(moderngl.TRIANGLES)
        ctx.front_face = "ccw"
        return fbo

    def render(self, camera) -> np.ndarray:
        """Colour image `(H, W, 3)`, row 0 at the top."""
        fbo = self.draw(camera)
        return np.frombuffer(fbo.read(components=3, dtype="f4"), np.float32).reshape(camera.height, camera.width, 3)[::-1]

    def release(self):
        for o in (self.vao, self.vbo, self.ibo, self.prog, self._fbo):
            if o is not None:
                o.release()
