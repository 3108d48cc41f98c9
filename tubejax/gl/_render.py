"""Offscreen GLSL renderer and its frame timer; two proxy pipelines, the same fragment ray cast.

- `proxy="box"`, the paper's: one indexed line-list draw call for the whole set,
  pass-through vertex shader, geometry shader that splits each segment and emits a box per
  quadratic (or, for the `cubic` method, one box per cubic segment), fragment shader that
  casts the ray (glsl/tubes.{vert,geom,frag}). Its cost grows with the whole set.
- `proxy="billboard"` (default), whose cost follows what is visible: the pieces and their
  boxes are computed once (glsl/pieces.comp) in Morton order; per frame, chunks of
  consecutive pieces are culled on the host against the view frustum, sorted front to back
  and drawn in rounds, each round's depth buffer culling the chunks it hides
  (`tubejax.gl._culling`); a compute pass (glsl/proxy.comp) turns each piece of the kept
  chunks into a 2-triangle billboard, and the fragment shader (tubes.frag with PIECES)
  skips pixels outside the box or behind the depth already there before it casts the ray.

Image options (`tubejax.Style`): the renderer draws the style's sample image (supersampling:
the frame at k x the size; 4x MSAA: a multisample frame shaded per sample, whose samples
glsl/samples.frag lays out as a 2x-size image), reads it back and finishes it on the host
(`tubejax._post.finish`), as the JAX renderers do. A minimum footprint re-uploads the nodes
with raised radii for each new camera.

Buffers are read back into a `tubejax.render.Image`; `docs/rendering.md` has the measurements.
"""

from __future__ import annotations

import time

import numpy as np

from .._constants import DEFAULT_METHOD, SPLIT_CONSTANT
from .._footprint import min_footprint
from .._model import Tubes
from .._recentre import scene_offset, shift_camera, shift_tubes
from .._style import Style
from ..camera import Camera
from ..render import Image
from . import _culling
from ._buffers import pack_nodes, pack_segments, read_array, read_image
from ._compute import LOCAL_SIZE, MAX_DISPATCH, _check_iterations, method_uniforms, program
from ._context import default_context

#: Segment ids travel as float32 in the data buffer: exact below 2^24.
MAX_SEGMENTS = 1 << 24
MODES = ("shade", "empty")
PROXIES = ("billboard", "box")
#: Pieces per culling chunk (a run of Morton-ordered pieces with one bounding box).
CHUNK = 128
#: Draw rounds of the billboard pipeline: the depth buffer after each of the first
#: OCCLUSION_ROUNDS rounds culls the chunks it hides; round k draws this fraction of the
#: chunks left (front to back), the last round the rest.
OCCLUSION_ROUNDS = 2
ROUND_FRACTION = 0.25
#: An occlusion round (a depth read-back and its pyramid, tens of ms at 1080p here) only
#: where at least this many chunks are left to cull.
OCCLUSION_MIN_CHUNKS = 256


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

    def __init__(
        self,
        tubes: Tubes,
        *,
        ctx=None,
        split_constant: float = SPLIT_CONSTANT,
        method: str = DEFAULT_METHOD,
        proxy: str = "billboard",
        cull: bool = True,
        order: bool = True,
        occlusion: int = OCCLUSION_ROUNDS,
        early_reject: bool = True,
        chunk: int = CHUNK,
        count_fragments: bool = False,
        lod: float = 0.0,
        round_fraction: float = ROUND_FRACTION,
        occlusion_min_chunks: int = OCCLUSION_MIN_CHUNKS,
        style: Style = Style(),
    ):
        """`proxy`: "billboard" (default) or "box" (the paper's pipeline; the options below
        apply to billboards only). `cull`: drop chunks outside the view frustum. `order`:
        draw chunks front to back. `occlusion`: rounds whose depth buffer culls hidden
        chunks (0: none). `early_reject`: the fragment shader discards a pixel whose box
        entry lies behind the depth already there, before the ray cast (drivers with
        GL_ARM_shader_framebuffer_fetch_depth_stencil; elsewhere the billboards' conservative
        depth lets the driver do it). `chunk`: pieces per culling chunk. `round_fraction`: the
        share of the chunks left that each occlusion round draws; `occlusion_min_chunks`: no
        occlusion round for fewer chunks left than this (a depth read-back costs more than it
        culls there). `lod` (pixels, 0: off): a piece whose polyline of at most LOD_MAX_CONES
        chords stays within `lod` pixels of it is intersected as that many round cones
        (glsl/lod.glsl) instead of exactly: cheaper, no longer exact. `count_fragments`
        (profiling): `last_stats["fragments"]` counts the frame's fragments, those inside the
        box, ray casts and hits (atomic counters in the fragment shader). `style`: the
        `tubejax.Style` of `render` (and `frame`) when they are given none."""
        if tubes.num_segments >= MAX_SEGMENTS:
            raise ValueError(f"at most {MAX_SEGMENTS - 1} segments can be rendered, got {tubes.num_segments}")
        if proxy not in PROXIES:
            raise ValueError(f"proxy must be one of {PROXIES}, got {proxy!r}")
        if int(occlusion) != occlusion or occlusion < 0:
            raise ValueError(f"occlusion must be an integer >= 0 (draw rounds that cull), got {occlusion}")
        if not (np.isfinite(lod) and lod >= 0):
            raise ValueError(f"lod must be a number of pixels >= 0, got {lod}")
        self.lod = float(lod)
        if not 0 < round_fraction <= 1:
            raise ValueError(f"round_fraction must lie in (0, 1], got {round_fraction}")
        self.round_fraction = float(round_fraction)
        self.occlusion_min_chunks = int(occlusion_min_chunks)
        if int(chunk) != chunk or chunk < 1:
            raise ValueError(f"chunk must be an integer >= 1, got {chunk}")
        self.proxy, self.cull, self.order, self.occlusion, self.early_reject, self.chunk = proxy, bool(cull), bool(order), int(occlusion), bool(early_reject), int(chunk)
        if not isinstance(style, Style):
            raise ValueError(f"style must be a tubejax.Style, got {type(style).__name__}")
        self.style = style
        #: What the last billboard frame drew: chunks in view, after occlusion culling, rounds, slots.
        self.last_stats: dict = {}
        import moderngl

        from ..methods import get_method, glsl_method_defines

        defines = glsl_method_defines(method)  # ValueError before any GL work
        if count_fragments:
            defines = {**defines, "COUNT_FRAGMENTS": 1}
        self._defines = defines
        self._counters = None
        self.method = get_method(method).name
        self._control_points = get_method(method).control_points
        #: An adaptive count's uniforms (`tubejax.methods.adaptive(...)`; u_iterations its upper limit).
        self._method_uniforms = method_uniforms(method)
        #: Root-finder iterations where a call gives none (the method's default).
        self.iterations = get_method(method).default_iterations
        self.ctx = ctx or default_context()
        #: Float64 re-centring of the scene (cameras are moved by it in `draw`).
        self.offset = scene_offset(tubes)
        self.tubes = tubes = shift_tubes(tubes, self.offset)
        #: What the node buffer holds: None (the tubes), or the (camera, footprint) it was raised for.
        self._geometry_key = None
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
        self._fbos = {}
        self._fbo = None
        self._last_factor = 1
        self._msaa = {}
        self._pieces = None
        if count_fragments:
            self._counters = ctx.buffer(reserve=16)
        if proxy == "billboard" and self.num_segments:
            self._init_pieces(defines)

    def _init_pieces(self, defines):
        """Pieces and boxes (glsl/pieces.comp) in Morton order, chunk bounds, frame buffers."""
        ctx = self.ctx
        k = self._control_points
        per_segment = 1 if k == 4 else 2
        p = np.asarray(self.tubes.position, np.float64)
        seg = np.asarray(self.tubes.segments)
        order = _culling.morton_order(0.5 * (p[seg[:, 0]] + p[seg[:, 1]])).astype(np.int32)
        n = per_segment * self.num_segments
        nchunks = -(-n // self.chunk)
        slots = nchunks * self.chunk
        bufs = {
            "order": ctx.buffer(order.tobytes()),
            "shape": ctx.buffer(reserve=n * k * 16),
            "colour": ctx.buffer(reserve=n * k * 16),
            "boxes": ctx.buffer(reserve=n * 5 * 16),
            "chunks": ctx.buffer(reserve=nchunks * 4),
            "quads": ctx.buffer(reserve=slots * 4 * 16),
            "slot_piece": ctx.buffer(reserve=slots * 4),
        }
        quad = np.array([0, 1, 2, 2, 1, 3], np.uint32)
        bufs["index"] = ctx.buffer((quad[None] + 4 * np.arange(slots, dtype=np.uint32)[:, None]).tobytes())
        stages = dict(vertex_shader="proxy.vert")
        pdef = {**defines, "PIECES": 1}
        progs = {
            "shade": program(ctx, "tubes-pieces", pdef, fragment_shader="tubes.frag", **stages),
            "empty": program(ctx, "tubes-pieces-empty", pdef, fragment_shader="empty.frag", **stages),
        }
        vaos = {m: ctx.vertex_array(pr, [(bufs["quads"], "4f", "in_position")], bufs["index"], index_element_size=4) for m, pr in progs.items()}
        self._pieces = {"n": n, "slots": slots, "bufs": bufs, "programs": progs, "vaos": vaos, "proxy": program(ctx, "proxy", defines, compute_shader="proxy.comp"),
                        "setup": program(ctx, "pieces", defines, compute_shader="pieces.comp")}
        self._compute_pieces()

    def _compute_pieces(self):
        """Pieces and boxes from the node buffer (glsl/pieces.comp), and the chunks' bounds."""
        ctx, pc = self.ctx, self._pieces
        n, bufs, setup = pc["n"], pc["bufs"], pc["setup"]
        self.vbo.bind_to_storage_buffer(0)
        self.ibo.bind_to_storage_buffer(1)
        for b, name in ((2, "order"), (3, "shape"), (4, "colour"), (5, "boxes")):
            bufs[name].bind_to_storage_buffer(b)
        setup["u_count"].value = n
        if "u_split_constant" in setup:
            setup["u_split_constant"].value = self.split_constant
        setup["u_has_color"].value = self.has_color
        for start in range(0, n, MAX_DISPATCH):
            setup["u_offset"].value = start
            setup.run(group_x=-(-min(MAX_DISPATCH, n - start) // LOCAL_SIZE))
        ctx.memory_barrier()
        box = read_array(bufs["boxes"], np.float32, (n, 5, 4)).astype(np.float64)
        corners = _culling.box_corners(box[:, :3, :3], box[:, 3, :3], box[:, 4, :3])
        self.chunk_lo, self.chunk_hi = _culling.chunk_bounds(corners.min(1), corners.max(1), self.chunk)

    def _geometry(self, camera: Camera, footprint: float):
        """Node buffer (and pieces) for a minimum `footprint` seen from `camera` (re-centred):
        the tubes' own radii for 0, raised radii otherwise (`tubejax.min_footprint`)."""
        key = None if footprint == 0 else (camera, float(footprint))
        if key == self._geometry_key or self.num_segments == 0:
            return
        tubes = self.tubes if key is None else min_footprint(self.tubes, camera, footprint)
        self.vbo.write(pack_nodes(tubes).tobytes())
        if self._pieces is not None:
            self._compute_pieces()
        self._geometry_key = key

    def _msaa_variant(self):
        """Program and vertex array with `#define MSAA` (one ray per sample), made on first use."""
        if not self._msaa:
            ctx, defines = self.ctx, {**self._defines, "MSAA": 1}
            if self._pieces is None:
                stages = dict(vertex_shader="tubes.vert", geometry_shader="tubes.geom")
                prog = program(ctx, "tubes-msaa", defines, fragment_shader="tubes.frag", **stages)
                layout = [(self.vbo, "4f 4f 4f 4f", "in_position_radius", "in_tangent_radius", "in_color", "in_color_tangent")]
                vao = ctx.vertex_array(prog, layout, self.ibo, index_element_size=4, skip_errors=True)
            else:
                bufs = self._pieces["bufs"]
                prog = program(ctx, "tubes-pieces-msaa", {**defines, "PIECES": 1}, fragment_shader="tubes.frag", vertex_shader="proxy.vert")
                vao = ctx.vertex_array(prog, [(bufs["quads"], "4f", "in_position")], bufs["index"], index_element_size=4)
            self._msaa = {"program": prog, "vao": vao}
        return self._msaa

    def draw(self, camera: Camera, *, iterations: int | None = None, mode: str = "shade", boxes: bool = False, size=None, box_color=(0.1, 0.1, 0.1), framebuffer=None, msaa: bool = False):
        """Draw into `framebuffer` (default: the context's screen; it must be the one in use),
        viewport `size` (default the camera's). Billboards with occlusion rounds read its depth.
        `msaa`: one ray per sample, for a multisample framebuffer (no occlusion rounds: a
        multisample depth buffer cannot be read back)."""
        if mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
        msaa = bool(msaa) and mode == "shade"
        iterations = _check_iterations(self.iterations if iterations is None else iterations)
        self.last_stats = {}
        w, h = size or (camera.width, camera.height)
        camera = shift_camera(camera, self.offset)
        ctx, mgl = self.ctx, self._mgl
        uni = camera_uniforms(camera, w, h)
        uni.update(u_iterations=iterations, u_split_constant=self.split_constant, u_has_color=self.has_color, **self._method_uniforms)
        if self.num_segments == 0:
            return
        ctx.enable(mgl.DEPTH_TEST | mgl.CULL_FACE)
        ctx.depth_func = "<"
        ctx.front_face = "ccw"
        ctx.cull_face = "back"  # the strip's triangles face inward: keep the box's far side
        if self._counters is not None:
            self._counters.write(bytes(16))
            self._counters.bind_to_storage_buffer(9)
        prog, vao = (self._msaa_variant()["program"], self._msaa_variant()["vao"]) if msaa else (None, None)
        if self._pieces is None:
            if not msaa:
                prog, vao = self.programs[mode], self.vaos[mode]
            _set(prog, uni)
            vao.render(mgl.LINES)
        else:
            self._draw_billboards(camera, uni, mode, (w, h), framebuffer, prog, vao)
        if self._counters is not None:
            ctx.memory_barrier()
            self.last_stats["fragments"] = read_array(self._counters, np.uint32, (4,)).tolist()
        if boxes:
            self.draw_boxes(camera, size=(w, h), box_color=box_color, shifted=True)

    def draw_boxes(self, camera: Camera, *, size=None, box_color=(0.1, 0.1, 0.1), shifted: bool = False):
        """Draw the boxes' wireframe over the framebuffer in use (no depth test); `shifted`:
        the camera is re-centred already."""
        ctx, mgl = self.ctx, self._mgl
        w, h = size or (camera.width, camera.height)
        camera = camera if shifted else shift_camera(camera, self.offset)
        uni = camera_uniforms(camera, w, h)
        uni.update(u_split_constant=self.split_constant)
        ctx.disable(mgl.DEPTH_TEST | mgl.CULL_FACE)
        ctx.wireframe = True
        _set(self.programs["box"], {**uni, "u_box_color": tuple(box_color)})
        self.vaos["box"].render(mgl.LINES)
        ctx.wireframe = False

    def _draw_billboards(self, camera, uni, mode, size, framebuffer, prog=None, vao=None):
        """Cull chunks, sort them, and draw them in rounds (see the module docstring); `prog`,
        `vao`: the MSAA variant (then no occlusion rounds)."""
        ctx, pc = self.ctx, self._pieces
        w, h = size
        vp = camera.projection_matrix() @ camera.view_matrix()
        lo, hi = self.chunk_lo, self.chunk_hi
        chunks = np.arange(lo.shape[0])
        if self.cull:
            chunks = chunks[_culling.frustum_visible(lo, hi, vp)]
        dist = _culling.box_distance(camera.eye, lo[chunks], hi[chunks])
        if self.order:
            chunks, dist = chunks[np.argsort(dist, kind="stable")], np.sort(dist, kind="stable")
        stats = {"chunks": int(lo.shape[0]), "in_view": int(chunks.size), "drawn": 0, "rounds": 0}
        msaa = prog is not None
        if not msaa:
            prog, vao = pc["programs"][mode], pc["vaos"][mode]
        proxy = pc["proxy"]
        _set(prog, {**uni, "u_early_reject": self.early_reject})
        _set(proxy, {"u_view_projection": uni["u_view_projection"], "u_eye": uni["u_eye"], "u_viewport": uni["u_viewport"], "u_far": uni["u_far"], "u_chunk": self.chunk, "u_num_pieces": pc["n"],
                     "u_lod": self.lod, "u_pixel_scale": float(2 * np.tan(np.radians(camera.fov_y) / 2) / h)})
        for name, b in (("shape", 3), ("colour", 4), ("boxes", 5), ("chunks", 6), ("quads", 7), ("slot_piece", 8)):
            pc["bufs"][name].bind_to_storage_buffer(b)
        fbo = framebuffer or ctx.screen
        # The empty fragment shader writes no depth: nothing to cull by.
        rounds = self.occlusion if mode == "shade" and not msaa else 0
        drawn = 0
        ctx.disable(self._mgl.CULL_FACE)  # billboards are single quads, wound either way
        while chunks.size:
            last = stats["rounds"] >= rounds or chunks.size < self.occlusion_min_chunks
            take = chunks.size if last else max(1, int(np.ceil(self.round_fraction * chunks.size)))
            batch, chunks = chunks[:take], chunks[take:]
            pc["bufs"]["chunks"].write(batch.astype(np.int32).tobytes(), offset=4 * drawn)
            first, stop = drawn * self.chunk, (drawn + take) * self.chunk
            proxy["u_first_slot"].value, proxy["u_last_slot"].value = first, stop
            for start in range(first, stop, MAX_DISPATCH):
                proxy["u_first_slot"].value = start
                proxy.run(group_x=-(-min(MAX_DISPATCH, stop - start) // LOCAL_SIZE))
            ctx.memory_barrier()
            vao.render(self._mgl.TRIANGLES, vertices=6 * (stop - first), first=6 * first)
            drawn += take
            stats["rounds"] += 1
            if not last and chunks.size:
                depth = np.frombuffer(fbo.read(viewport=(0, 0, w, h), components=1, attachment=-1, dtype="f4"), np.float32).reshape(h, w)
                keep = ~_culling.occluded(_culling.DepthPyramid(depth), lo[chunks], hi[chunks], camera.eye, vp, camera.far, w, h)
                chunks = chunks[keep]
        stats["drawn"] = drawn
        self.last_stats.update(stats)

    def _framebuffer(self, w, h, samples=0):
        """The offscreen target of that size (colour, data, depth; multisample if `samples`)."""
        key = (w, h, samples)
        if key not in self._fbos:
            ctx = self.ctx
            self._fbos[key] = ctx.framebuffer(
                color_attachments=[ctx.texture((w, h), 4, dtype="f4", samples=samples), ctx.texture((w, h), 4, dtype="f4", samples=samples)],
                depth_attachment=ctx.depth_texture((w, h), samples=samples),
            )
        return self._fbos[key]

    def _begin(self, camera, samples=0):
        fbo = self._framebuffer(camera.width, camera.height, samples)
        fbo.use()
        # Colour 0 where nothing is drawn: the colour is premultiplied (alpha 1 on hits), and
        # alpha 0 marks a miss in the data buffer (both attachments get the same clear value).
        fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
        return fbo

    def render(self, camera: Camera, *, iterations: int | None = None, mode: str = "shade", style: Style | None = None) -> Image:
        """Render offscreen; colour, depth (ray distance, inf on misses), t, segment id (-1),
        alpha; `style` (default: the renderer's) says how (`tubejax.Style`)."""
        style = self.style if style is None else style
        self.frame(camera, iterations=iterations, mode=mode, style=style)
        return self.read_image(camera, style=style)

    def read_image(self, camera: Camera | None = None, *, style: Style | None = None) -> Image:
        """The last offscreen frame (`render`, `frame`: its sample image) finished as `style`
        says (default: the renderer's); `camera`: the frame's (for the pixel size that
        darkening and outlines use; without it those two are left out)."""
        fbo = self._fbo
        if fbo is None:
            raise ValueError("no offscreen frame drawn yet (call render or frame first)")
        style = self.style if style is None else style
        k = self._last_factor
        if style.factor != k:
            raise ValueError(f"the last frame was drawn with {k}x{k} samples per pixel; style {style.aa!r} needs {style.factor}x{style.factor}")
        return read_image(*fbo.color_attachments[:2], *fbo.size, style, None if camera is None else camera.pixel_angle())

    def frame(self, camera: Camera, *, iterations: int | None = None, mode: str = "shade", style: Style | None = None):
        """Draw one frame offscreen without reading it back (for timing): the sample image of
        `style` (default: the renderer's); the framebuffer holding it."""
        style = self.style if style is None else style
        self._geometry(shift_camera(camera, self.offset), style.footprint)
        k = style.factor
        if style.aa == "msaa4":
            ms = self._begin(camera, samples=len(style.samples))
            self.draw(camera, iterations=iterations, mode=mode, framebuffer=ms, msaa=True)
            fbo = self._unpack_samples(ms, k)
        else:
            grid = camera.scaled(k)
            fbo = self._begin(grid)
            self.draw(grid, iterations=iterations, mode=mode, framebuffer=fbo)
        self._fbo, self._last_factor = fbo, k
        return fbo

    def _unpack_samples(self, ms, k):
        """The multisample frame `ms` laid out as a sample image k x its size (glsl/samples.frag)."""
        ctx, mgl = self.ctx, self._mgl
        w, h = ms.size
        cells = msaa_cells(ctx, k)
        prog = program(ctx, "samples", {}, vertex_shader="fullscreen.vert", fragment_shader="samples.frag")
        if "samples_vao" not in self._msaa:
            self._msaa["samples_vao"] = ctx.vertex_array(prog, [])
        fbo = self._framebuffer(k * w, k * h)
        fbo.use()
        ctx.disable(mgl.DEPTH_TEST | mgl.CULL_FACE)
        ms.color_attachments[0].use(0)
        ms.color_attachments[1].use(1)
        prog["u_color"].value, prog["u_data"].value, prog["u_factor"].value = 0, 1, k
        prog["u_cell_sample"].value = tuple(cells) + (0,) * (16 - len(cells))
        self._msaa["samples_vao"].render(mgl.TRIANGLES, vertices=3)
        return fbo

    def time_frames(self, cameras, *, iterations: int | None = None, mode: str = "shade", style: Style | None = None) -> np.ndarray:
        """Seconds per frame (draw + glFinish) for each camera, offscreen; one warm-up frame first."""
        cameras = list(cameras)
        times = []
        for k, cam in enumerate([cameras[0]] + cameras):
            t0 = time.perf_counter()
            self.frame(cam, iterations=iterations, mode=mode, style=style)
            self.ctx.finish()
            if k:
                times.append(time.perf_counter() - t0)
        return np.asarray(times)

    def release(self):
        if self._pieces is not None:
            for v in self._pieces["vaos"].values():
                v.release()
            for b in self._pieces["bufs"].values():
                b.release()
            self._pieces = None
        if self._counters is not None:
            self._counters.release()
            self._counters = None
        for v in self.vaos.values():
            v.release()
        for key in ("vao", "samples_vao"):
            if key in self._msaa:
                self._msaa[key].release()
        self._msaa = {}
        self.vbo.release()
        self.ibo.release()
        park(self.ctx)
        for fbo in self._fbos.values():
            for a in fbo.color_attachments:
                a.release()
            fbo.depth_attachment.release()
            fbo.release()
        self._fbos, self._fbo = {}, None


def park(ctx):
    """Bind the context's own 1x1 framebuffer, so that a framebuffer about to be released is
    not the bound one (moderngl rebinds the bound framebuffer after creating another, and
    binding a deleted one is GL_INVALID_OPERATION)."""
    if ctx.extra is None:
        ctx.extra = {}
    if "tubejax_park" not in ctx.extra:
        ctx.extra["tubejax_park"] = ctx.simple_framebuffer((1, 1))
    ctx.extra["tubejax_park"].use()


def msaa_positions(ctx, k: int = 2) -> np.ndarray:
    """The driver's sample positions `(k*k, 2)` of a k*k-sample target, (x, y) from the
    pixel's top-left corner, by sample id (glsl/sample_positions.frag, unpacked by
    glsl/samples.frag with sample s in cell s)."""
    import moderngl

    n = k * k
    write = program(ctx, "sample-positions", {}, vertex_shader="fullscreen.vert", fragment_shader="sample_positions.frag")
    unpack = program(ctx, "samples", {}, vertex_shader="fullscreen.vert", fragment_shader="samples.frag")
    ms_tex = ctx.texture((1, 1), 4, dtype="f4", samples=n)
    ms = ctx.framebuffer(color_attachments=[ms_tex])
    out_tex = [ctx.texture((k, k), 4, dtype="f4") for _ in range(2)]
    out = ctx.framebuffer(color_attachments=out_tex)
    vaos = [ctx.vertex_array(p, []) for p in (write, unpack)]
    try:
        ctx.disable(moderngl.DEPTH_TEST | moderngl.CULL_FACE)
        ms.use()
        ms.clear(0.0, 0.0, 0.0, 0.0)
        vaos[0].render(moderngl.TRIANGLES, vertices=3)
        out.use()
        ms_tex.use(0)
        ms_tex.use(1)
        unpack["u_color"].value, unpack["u_data"].value, unpack["u_factor"].value = 0, 1, k
        unpack["u_cell_sample"].value = tuple(range(n)) + (0,) * (16 - n)
        vaos[1].render(moderngl.TRIANGLES, vertices=3)
        v = np.frombuffer(out_tex[0].read(), np.float32).reshape(k, k, 4)[::-1].reshape(n, 4)  # by cell = by id
        pos = np.zeros((n, 2))
        pos[np.rint(v[:, 2]).astype(int)] = np.stack([v[:, 0], 1.0 - v[:, 1]], 1)
        return pos
    finally:
        park(ctx)
        for o in (*vaos, ms, ms_tex, out, *out_tex):
            o.release()


def msaa_cells(ctx, k: int = 2) -> list:
    """For each cell of a pixel's k x k block (row-major from the top), the id of the
    driver's sample that lies in it (cached per context); ValueError when the driver's
    pattern does not put one sample in each cell."""
    if ctx.extra is None:
        ctx.extra = {}
    cache = ctx.extra.setdefault("tubejax_msaa_cells", {})
    if k not in cache:
        pos = msaa_positions(ctx, k)
        cell = (np.floor(pos[:, 1] * k) * k + np.floor(pos[:, 0] * k)).astype(int)
        if sorted(cell.tolist()) != list(range(k * k)):
            raise ValueError(f"this driver's {k * k}x MSAA sample positions {pos.tolist()} do not put one sample in each cell of a {k}x{k} grid; use supersampling (aa='ssaa{k}')")
        cache[k] = [int(np.flatnonzero(cell == c)[0]) for c in range(k * k)]
    return cache[k]


def render_gl(
    tubes: Tubes, camera: Camera, *, iterations: int | None = None, split_constant: float = SPLIT_CONSTANT, method: str = DEFAULT_METHOD, ctx=None, **options
) -> Image:
    """Render `tubes` seen by `camera` with the GLSL pipeline (headless EGL) into an `Image`.

    `method`: one of `tubejax.methods.GLSL_METHODS` (or an `adaptive(...)` method of one:
    the count per fragment from the box's projected size, glsl/adaptive.glsl); `cubic` draws one box per segment and
    intersects the whole cubic segment, the others two per segment (the split). `options`:
    `TubeRenderer`'s proxy and culling options, and `style` (`tubejax.Style`)."""
    r = TubeRenderer(tubes, ctx=ctx, split_constant=split_constant, method=method, **options)
    try:
        return r.render(camera, iterations=iterations)
    finally:
        r.release()
