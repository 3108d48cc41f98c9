"""Whole-frame compute-shader ray caster: one invocation per pixel through the BVH.

The alternative to the rasterised proxies for large sets (the paper: the geometry stages
dominate for very large data): its cost follows the pixels and the BVH's depth, not the
segment count. glsl/render.comp casts the same pixel rays as tubes.frag, traverses
glsl/bvh.glsl nearest first, shades with shade.glsl and writes the raster path's buffers,
read back into the same `tubejax.render.Image`. The image options (`tubejax.Style`) are
the raster path's: the shader casts the style's sample image (4x MSAA at the driver's sample
positions, which `TubeRenderer` measures; supersampling on the regular grid), the host
finishes it; a minimum footprint rebuilds the nodes, pieces and BVH for each camera.
"""

from __future__ import annotations

import time

import numpy as np

from .._bvh import BVH
from .._constants import DEFAULT_METHOD, SPLIT_CONSTANT
from .._footprint import min_footprint
from .._model import Tubes
from .._recentre import scene_offset, shift_camera, shift_tubes
from .._style import Style
from ..camera import Camera
from ..render import Image
from ._buffers import pack_nodes, pack_segments, read_image
from ._compute import (
    GL_CAPSULES,
    LOCAL_SIZE,
    MAX_DISPATCH,
    PIECE_CHUNK,
    _check_iterations,
    _set_uniforms,
    _trace_pieces,
    bvh_defines,
    gl_bvh,
    method_uniforms,
    pack_bvh,
    pack_piece_bounds,
    piece_count,
    program,
    trace_uniforms,
)
from ._context import default_context
from ._render import MAX_SEGMENTS, camera_uniforms

#: Work group of glsl/render.comp (local_size_x, local_size_y).
TILE = 8
#: Length of glsl/render.comp's u_cell_offset (the largest k x k: 4x4 supersampling).
MAX_CELLS = 16
#: Samples glsl/render.comp's list of spent searches holds to begin with (16 bytes each;
#: grown to what a frame needs, which redraws that frame once).
SPENT_CAPACITY = 4096


def cell_offsets(style: Style) -> np.ndarray:
    """u_cell_offset for `style`: its sample positions as GL reads them, (x, y) from the
    pixel's bottom-left corner, padded to `MAX_CELLS`, float32 `(MAX_CELLS, 2)`."""
    s = style.samples
    out = np.zeros((MAX_CELLS, 2), np.float32)
    out[: len(s)] = np.stack([s[:, 0], 1.0 - s[:, 1]], 1)
    return out


class ComputeRenderer:
    """Renders one tube set by ray casting in a compute shader; keeps its buffers (nodes,
    segments, BVH) and program on the GPU. Same `render` / `time_frames` / `release` as
    `TubeRenderer`. `accel`: "bvh" (built here) or a prebuilt float32 `BVH`
    (`tubejax.tube_bvh(tubes, method, split_constant, dtype=np.float32)`); `build_seconds`
    is the time the build took here (0 for a prebuilt one). `style`: the `tubejax.Style` of
    `render` when it is given none (a footprint rebuilds the BVH for each camera, here).
    `capsules`: test each leaf piece's chord capsules before its kernel (glsl/bvh.glsl).
    Where the driver caps an invocation's loop rounds (llvmpipe, docs/kernel.md), a sample
    whose search ran out of them is traced again over every piece in ranges that fit (as
    `trace_gl` does), so a frame is never cut short; `ValueError` where one piece needs more."""

    def __init__(
        self, tubes: Tubes, *, ctx=None, split_constant: float = SPLIT_CONSTANT, method: str = DEFAULT_METHOD, accel="bvh", style: Style = Style(), capsules: bool = GL_CAPSULES
    ):
        from ..methods import get_method, glsl_method_defines

        if tubes.num_segments >= MAX_SEGMENTS:
            raise ValueError(f"at most {MAX_SEGMENTS - 1} segments can be rendered, got {tubes.num_segments}")
        if not isinstance(style, Style):
            raise ValueError(f"style must be a tubejax.Style, got {type(style).__name__}")
        self.style = style
        defines = glsl_method_defines(method)  # ValueError before any GL work
        self._defines = defines
        self.offset = scene_offset(tubes)  # float64 re-centring before any float32 work
        tubes = shift_tubes(tubes, self.offset)
        m = get_method(method)
        self.method = m.name
        self.iterations = m.default_iterations
        self._method_uniforms = method_uniforms(m)
        self.split_constant = float(split_constant)
        self.has_color = tubes.color is not None
        self.ctx = ctx or default_context()
        nodes, segs = pack_nodes(tubes), pack_segments(tubes)
        t0 = time.perf_counter()
        self.bvh: BVH = gl_bvh(tubes, m, split_constant, accel)
        self.build_seconds = 0.0 if isinstance(accel, BVH) else time.perf_counter() - t0
        self.tubes, self._method = tubes, m
        self.capsules = bool(capsules)
        # Storage buffers by binding; a footprint replaces the geometry's (all but 1).
        self.buffers = {1: self.ctx.buffer(segs.tobytes()), **self._geometry_buffers(tubes, self.bvh)}
        self._own = dict(self.buffers)
        self._footprint_key = None
        self._use_bvh(self.bvh)
        self._images = None
        self._spent_capacity = 0
        self._spent = None

    def _geometry_buffers(self, tubes: Tubes, bvh: BVH) -> dict:
        """Nodes (binding 0), BVH (4), piece spheres (5) and chord capsules (9, where tested)
        on the GPU."""
        spheres, capsules = pack_piece_bounds(tubes, self._method, self.split_constant, self.capsules)
        arrays = {0: pack_nodes(tubes), 4: pack_bvh(bvh), 5: spheres, 9: capsules}
        return {k: self.ctx.buffer(a.tobytes()) for k, a in arrays.items() if a is not None}

    def _use_bvh(self, bvh):
        self._bvh_defines = {**self._defines, **bvh_defines(bvh, self.capsules)}
        self.shader = program(self.ctx, "render-compute", self._bvh_defines, compute_shader="render.comp")

    def _geometry(self, camera: Camera, footprint: float):
        """Nodes, pieces and BVH for a minimum `footprint` seen from `camera` (re-centred):
        the tubes' own for 0, rebuilt for the raised radii otherwise (`tubejax.min_footprint`)."""
        key = None if footprint == 0 else (camera, float(footprint))
        if key == self._footprint_key:
            return
        self._release_footprint()
        if key is not None:
            tubes = min_footprint(self.tubes, camera, footprint)
            bvh = gl_bvh(tubes, self._method, self.split_constant, "bvh")
            self.buffers.update(self._geometry_buffers(tubes, bvh))
            self._use_bvh(bvh)
        self._footprint_key = key

    def _release_footprint(self):
        if self._footprint_key is not None:
            for k, b in self._own.items():
                if self.buffers[k] is not b:
                    self.buffers[k].release()
                    self.buffers[k] = b
            self._use_bvh(self.bvh)
            self._footprint_key = None

    def _targets(self, w, h):
        if self._images is None or self._images[0].size != (w, h):
            self._release_images()
            self._images = [self.ctx.texture((w, h), 4, dtype="f4") for _ in range(2)]
        return self._images

    def _release_images(self):
        if self._images is not None:
            for t in self._images:
                t.release()
            self._images = None

    def draw(self, camera: Camera, *, iterations: int | None = None, style: Style | None = None):
        """Dispatch the frame into the renderer's colour and data images: the sample image of
        `style` (default: the renderer's)."""
        style = self.style if style is None else style
        iterations = _check_iterations(self.iterations if iterations is None else iterations)
        w, h, k = camera.width, camera.height, style.factor
        camera = shift_camera(camera, self.offset)
        self._geometry(camera, style.footprint)
        color, data = self._targets(k * w, k * h)
        for binding, b in self.buffers.items():
            b.bind_to_storage_buffer(binding)
        color.bind_to_image(0, read=False, write=True)
        data.bind_to_image(1, read=False, write=True)
        uni = camera_uniforms(camera, w, h)
        uni.update(u_iterations=iterations, u_split_constant=self.split_constant, u_has_color=self.has_color, u_factor=k, u_budget_probe=2, **self._method_uniforms)
        del uni["u_view_projection"]
        _set_uniforms(self.shader, uni)
        self.shader["u_cell_offset"].write(cell_offsets(style).tobytes())
        spent = self._spent_capacity + 1
        while spent > self._spent_capacity:  # a list too short: grown, the frame drawn again
            self._grow_spent(spent)
            self._spent.write(np.zeros(1, np.uint32).tobytes())
            self.shader["u_spent_capacity"].value = self._spent_capacity
            self.shader.run(group_x=-(-k * w // TILE), group_y=-(-k * h // TILE))
            spent = int(np.frombuffer(self._spent.read(4), np.uint32)[0])
        if spent:
            self._redo_spent(spent, uni)

    def _grow_spent(self, count: int):
        if count > self._spent_capacity:
            if self._spent is not None:
                self._spent.release()
            self._spent_capacity = max(SPENT_CAPACITY, count)
            self._spent = self.ctx.buffer(reserve=16 * (1 + self._spent_capacity))
        self._spent.bind_to_storage_buffer(8)

    def _redo_spent(self, count: int, uni: dict):
        """The `count` samples whose BVH search ran out of the driver's loop budget (listed by
        glsl/render.comp): their rays traced again over every piece in ranges that fit it
        (`trace_gl`'s brute force), their records stored by render.comp's FINISH pass."""
        ctx, m = self.ctx, self._method
        d = np.frombuffer(self._spent.read(16 * count, offset=16), np.float32).reshape(count, 4)[:, :3]
        o = np.broadcast_to(np.asarray(uni["u_eye"], np.float32), d.shape)
        n = self.tubes.num_segments
        uniforms = trace_uniforms(m, n, uni["u_iterations"], uni["u_near"], self.has_color, self.split_constant)
        brute = program(ctx, "trace", self._defines, compute_shader="trace.comp")
        records = _trace_pieces(ctx, brute, uniforms, o, d, piece_count(m, n), PIECE_CHUNK, MAX_DISPATCH, m.name)
        buf = ctx.buffer(records.tobytes())
        try:
            buf.bind_to_storage_buffer(3)
            self._spent.bind_to_storage_buffer(8)
            finish = program(ctx, "render-compute", {**self._bvh_defines, "FINISH": 1}, compute_shader="render.comp")
            _set_uniforms(finish, {**uni, "u_count": count})
            finish.run(group_x=-(-count // LOCAL_SIZE))
        finally:
            buf.release()

    def render(self, camera: Camera, *, iterations: int | None = None, style: Style | None = None) -> Image:
        """Colour, depth (ray distance, inf on misses), t, segment id (-1), alpha of one
        frame, finished as `style` (default: the renderer's) says."""
        style = self.style if style is None else style
        self.draw(camera, iterations=iterations, style=style)
        w, h = self._images[0].size
        return read_image(*self._images, w, h, style, camera.pixel_angle())

    def time_frames(self, cameras, *, iterations: int | None = None, style: Style | None = None) -> np.ndarray:
        """Seconds per frame (dispatch + glFinish, the sample image of `style`, default the
        renderer's; no read-back) for each camera; one warm-up frame first."""
        cameras = list(cameras)
        times = []
        for k, cam in enumerate([cameras[0]] + cameras):
            t0 = time.perf_counter()
            self.draw(cam, iterations=iterations, style=style)
            self.ctx.finish()
            if k:
                times.append(time.perf_counter() - t0)
        return np.asarray(times)

    def release(self):
        self._release_footprint()
        for b in self.buffers.values():
            b.release()
        self.buffers = {}
        self._release_images()
        if self._spent is not None:
            self._spent.release()
            self._spent, self._spent_capacity = None, 0


def render_compute(
    tubes: Tubes,
    camera: Camera,
    *,
    iterations: int | None = None,
    split_constant: float = SPLIT_CONSTANT,
    method: str = DEFAULT_METHOD,
    accel="bvh",
    ctx=None,
    style: Style = Style(),
    capsules: bool = GL_CAPSULES,
) -> Image:
    """Render `tubes` seen by `camera` with the compute-shader BVH ray caster into an `Image`
    (the same buffers as `render_gl`, and its image options: `style`; `capsules` as in
    `ComputeRenderer`)."""
    r = ComputeRenderer(tubes, ctx=ctx, split_constant=split_constant, method=method, accel=accel, style=style, capsules=capsules)
    try:
        return r.render(camera, iterations=iterations)
    finally:
        r.release()
