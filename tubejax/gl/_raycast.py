"""Whole-frame compute-shader ray caster: one invocation per pixel through the BVH.

The alternative to the rasterised proxies for large sets (the paper: the geometry stages
dominate for very large data): its cost follows the pixels and the BVH's depth, not the
segment count. glsl/render.comp casts the same pixel rays as tubes.frag, traverses
glsl/bvh.glsl nearest first, shades with shade.glsl and writes the raster path's buffers,
read back into the same `tubejax.render.Image`.
"""

from __future__ import annotations

import time

import numpy as np

from .._bvh import BVH
from .._constants import DEFAULT_METHOD, SPLIT_CONSTANT
from .._model import Tubes
from .._recentre import scene_offset, shift_camera, shift_tubes
from ..camera import Camera
from ..render import Image
from ._buffers import pack_nodes, pack_segments, read_image
from ._compute import _check_iterations, _set_uniforms, bvh_defines, gl_bvh, method_uniforms, pack_bvh, pack_spheres, program
from ._context import default_context
from ._render import MAX_SEGMENTS, camera_uniforms

#: Work group of glsl/render.comp (local_size_x, local_size_y).
TILE = 8


class ComputeRenderer:
    """Renders one tube set by ray casting in a compute shader; keeps its buffers (nodes,
    segments, BVH) and program on the GPU. Same `render` / `time_frames` / `release` as
    `TubeRenderer`. `accel`: "bvh" (built here) or a prebuilt float32 `BVH`
    (`tubejax.tube_bvh(tubes, method, split_constant, dtype=np.float32)`); `build_seconds`
    is the time the build took here (0 for a prebuilt one)."""

    def __init__(self, tubes: Tubes, *, ctx=None, split_constant: float = SPLIT_CONSTANT, method: str = DEFAULT_METHOD, accel="bvh"):
        from ..methods import get_method, glsl_method_defines

        if tubes.num_segments >= MAX_SEGMENTS:
            raise ValueError(f"at most {MAX_SEGMENTS - 1} segments can be rendered, got {tubes.num_segments}")
        defines = glsl_method_defines(method)  # ValueError before any GL work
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
        self.shader = program(self.ctx, "render-compute", {**defines, **bvh_defines(self.bvh)}, compute_shader="render.comp")
        ctx = self.ctx
        spheres = pack_spheres(tubes, m, split_constant)
        self.buffers = [ctx.buffer(nodes.tobytes()), ctx.buffer(segs.tobytes()), None, None, ctx.buffer(pack_bvh(self.bvh).tobytes()), ctx.buffer(spheres.tobytes())]
        self._images = None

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

    def draw(self, camera: Camera, *, iterations: int | None = None):
        """Dispatch the frame into the renderer's colour and data images."""
        iterations = _check_iterations(self.iterations if iterations is None else iterations)
        w, h = camera.width, camera.height
        camera = shift_camera(camera, self.offset)
        color, data = self._targets(w, h)
        for k, b in enumerate(self.buffers):
            if b is not None:
                b.bind_to_storage_buffer(k)
        color.bind_to_image(0, read=False, write=True)
        data.bind_to_image(1, read=False, write=True)
        uni = camera_uniforms(camera, w, h)
        uni.update(u_iterations=iterations, u_split_constant=self.split_constant, u_has_color=self.has_color, **self._method_uniforms)
        _set_uniforms(self.shader, {k: v for k, v in uni.items() if k != "u_view_projection"})
        self.shader.run(group_x=-(-w // TILE), group_y=-(-h // TILE))

    def render(self, camera: Camera, *, iterations: int | None = None) -> Image:
        """Colour, depth (ray distance, inf on misses), t, segment id (-1) of one frame."""
        self.draw(camera, iterations=iterations)
        return read_image(*self._images, camera.width, camera.height)

    def time_frames(self, cameras, *, iterations: int | None = None) -> np.ndarray:
        """Seconds per frame (dispatch + glFinish) for each camera; one warm-up frame first."""
        cameras = list(cameras)
        times = []
        for k, cam in enumerate([cameras[0]] + cameras):
            t0 = time.perf_counter()
            self.draw(cam, iterations=iterations)
            self.ctx.finish()
            if k:
                times.append(time.perf_counter() - t0)
        return np.asarray(times)

    def release(self):
        for b in self.buffers:
            if b is not None:
                b.release()
        self.buffers = []
        self._release_images()


def render_compute(tubes: Tubes, camera: Camera, *, iterations: int | None = None, split_constant: float = SPLIT_CONSTANT, method: str = DEFAULT_METHOD, accel="bvh", ctx=None) -> Image:
    """Render `tubes` seen by `camera` with the compute-shader BVH ray caster into an `Image`
    (the same buffers as `render_gl`)."""
    r = ComputeRenderer(tubes, ctx=ctx, split_constant=split_constant, method=method, accel=accel)
    try:
        return r.render(camera, iterations=iterations)
    finally:
        r.release()
