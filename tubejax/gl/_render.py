"""Offscreen GLSL renderer (the paper's pipeline) and its frame timer.

One indexed line-list draw call for the whole set: pass-through vertex shader, geometry
shader that splits each segment and emits a box per quadratic (or, for the `cubic` method,
one box per cubic segment), fragment shader that casts the ray (glsl/tubes.{vert,geom,frag}). Buffers are read back into a `tubejax.render.Image`.
"""

from __future__ import annotations

import time

import numpy as np

from .._constants import BACKGROUND, DEFAULT_METHOD, SPLIT_CONSTANT
from .._model import Tubes
from ..camera import Camera
from ..render import Image
from ._buffers import pack_nodes, pack_segments, read_image
from ._compute import _check_iterations, method_uniforms, program
from ._context import default_context

#: Segment ids travel as float32 in the data buffer: exact below 2^24.
MAX_SEGMENTS = 1 << 24
MODES = ("shade", "empty")


def camera_uniforms(camera: Camera, width: int, height: int) -> dict:
    """Uniform values that make the fragment shader build `camera.rays()`'s pixel rays."""
    right, up, fwd = camera.basis()
    vp = camera.projection_matrix() @ camera.view_matrix()
    return {
        "u_view_projection": tuple(vp.T.astype(np.float32).ravel()),  # GLSL is column-major
        "u_eye": tuple(np.asarray(camera.eye, np.float64)),
        "u_right": tuple(right),
        "u_up": tuple(up),
        "u_forward": tuple(fwd),
        "u_tan_half": float(np.tan(np.radians(camera.fov_y) / 2)),
        "u_aspect": width / height,
        "u_viewport": (float(width), float(height)),
        "u_near": float(camera.near),
        "u_far": float(camera.far),
    }


def _set(prog, values: dict):
    for k, v in values.items():
        if k in prog:  # the compiler drops unused uniforms (e.g. in the empty fragment shader)
            prog[k].value = v


class TubeRenderer:
    """Draws one tube set with the GLSL pipeline; keeps its buffers and programs on the GPU.

    `draw` renders into the framebuffer in use (the viewer's window); `render` into an
    offscreen float framebuffer read back as an `Image`; `time_frames` times frames.
    """

    def __init__(self, tubes: Tubes, *, ctx=None, split_constant: float = SPLIT_CONSTANT, method: str = DEFAULT_METHOD):
        if tubes.num_segments >= MAX_SEGMENTS:
            raise ValueError(f"at most {MAX_SEGMENTS - 1} segments can be rendered, got {tubes.num_segments}")
        import moderngl

        from ..methods import get_method, glsl_method_defines

        defines = glsl_method_defines(method)  # ValueError before any GL work
        self.method = get_method(method).name
        #: An adaptive count's uniforms (`tubejax.methods.adaptive(...)`; u_iterations its upper limit).
        self._method_uniforms = method_uniforms(method)
        #: Root-finder iterations where a call gives none (the method's default).
        self.iterations = get_method(method).default_iterations
        self.ctx = ctx or default_context()
        self.tubes = tubes
        self.split_constant = float(split_constant)
        self.num_segments = tubes.num_segments
        self.has_color = tubes.color is not None
        ctx = self.ctx
        self.vbo = ctx.buffer(pack_nodes(tubes).tobytes())
        self.ibo = ctx.buffer(pack_segments(tubes).tobytes())
        stages = dict(vertex_shader="tubes.vert", geometry_shader="tubes.geom")
        self.programs = {
            "shade": program(ctx, "tubes", defines, fragment_shader="tubes.frag", **stages),
            "empty": program(ctx, "tubes-empty", defines, fragment_shader="empty.frag", **stages),
            "box": program(ctx, "tubes-box", defines, fragment_shader="box.frag", **stages),
        }
        layout = [(self.vbo, "4f 4f 4f 4f", "in_position_radius", "in_tangent_radius", "in_color", "in_color_tangent")]
        # skip_errors: the empty and box programs do not use every attribute.
        self.vaos = {k: ctx.vertex_array(p, layout, self.ibo, index_element_size=4, skip_errors=True) for k, p in self.programs.items()}
        self._mgl = moderngl
        self._fbo = None

    def draw(self, camera: Camera, *, iterations: int | None = None, mode: str = "shade", boxes: bool = False, size=None, box_color=(0.1, 0.1, 0.1)):
        """Issue the draw call into the framebuffer in use (viewport `size`, default the camera's)."""
        if mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
        iterations = _check_iterations(self.iterations if iterations is None else iterations)
        w, h = size or (camera.width, camera.height)
        ctx, mgl = self.ctx, self._mgl
        uni = camera_uniforms(camera, w, h)
        uni.update(u_iterations=iterations, u_split_constant=self.split_constant, u_has_color=self.has_color, **self._method_uniforms)
        if self.num_segments == 0:
            return
        ctx.enable(mgl.DEPTH_TEST | mgl.CULL_FACE)
        ctx.depth_func = "<"
        ctx.front_face = "ccw"
        ctx.cull_face = "back"  # the strip's triangles face inward: keep the box's far side
        _set(self.programs[mode], uni)
        self.vaos[mode].render(mgl.LINES)
        if boxes:
            ctx.disable(mgl.DEPTH_TEST | mgl.CULL_FACE)
            ctx.wireframe = True
            _set(self.programs["box"], {**uni, "u_box_color": tuple(box_color)})
            self.vaos["box"].render(mgl.LINES)
            ctx.wireframe = False

    def _framebuffer(self, w, h):
        if self._fbo is None or self._fbo.size != (w, h):
            if self._fbo is not None:
                for a in self._fbo.color_attachments:
                    a.release()
                self._fbo.depth_attachment.release()
                self._fbo.release()
            ctx = self.ctx
            self._fbo = ctx.framebuffer(
                color_attachments=[ctx.texture((w, h), 4, dtype="f4"), ctx.texture((w, h), 4, dtype="f4")],
                depth_attachment=ctx.depth_texture((w, h)),
            )
        return self._fbo

    def _begin(self, camera):
        fbo = self._framebuffer(camera.width, camera.height)
        fbo.use()
        # Alpha 0 marks a miss in the data buffer (both attachments get the same clear value).
        fbo.clear(*BACKGROUND, 0.0, depth=1.0)
        return fbo

    def render(self, camera: Camera, *, iterations: int | None = None, mode: str = "shade") -> Image:
        """Render offscreen; colour, depth (ray distance, inf on misses), t, segment id (-1)."""
        fbo = self._begin(camera)
        self.draw(camera, iterations=iterations, mode=mode)
        return read_image(*fbo.color_attachments, camera.width, camera.height)

    def time_frames(self, cameras, *, iterations: int | None = None, mode: str = "shade") -> np.ndarray:
        """Seconds per frame (draw + glFinish) for each camera, offscreen; one warm-up frame first."""
        cameras = list(cameras)
        times = []
        for k, cam in enumerate([cameras[0]] + cameras):
            t0 = time.perf_counter()
            self._begin(cam)
            self.draw(cam, iterations=iterations, mode=mode)
            self.ctx.finish()
            if k:
                times.append(time.perf_counter() - t0)
        return np.asarray(times)

    def release(self):
        for v in self.vaos.values():
            v.release()
        self.vbo.release()
        self.ibo.release()
        if self._fbo is not None:
            for a in self._fbo.color_attachments:
                a.release()
            self._fbo.depth_attachment.release()
            self._fbo.release()
            self._fbo = None


def render_gl(
    tubes: Tubes, camera: Camera, *, iterations: int | None = None, split_constant: float = SPLIT_CONSTANT, method: str = DEFAULT_METHOD, ctx=None
) -> Image:
    """Render `tubes` seen by `camera` with the GLSL pipeline (headless EGL) into an `Image`.

    `method`: one of `tubejax.methods.GLSL_METHODS` (or an `adaptive(...)` method of one:
    the count per fragment from the box's projected size, glsl/adaptive.glsl); `cubic` draws one box per segment and
    intersects the whole cubic segment, the others two per segment (the split)."""
    r = TubeRenderer(tubes, ctx=ctx, split_constant=split_constant, method=method)
    try:
        return r.render(camera, iterations=iterations)
    finally:
        r.release()
