"""The GLSL backend on moderngl: headless EGL context, shader loader, compute harness, renderer.

- `create_context`: the one function that makes the standalone EGL context (clear
  `RuntimeError` naming the missing libraries when it cannot); `default_context` caches one.
- `load_source`, `compile_program`, `ShaderCompileError`: shader files from `glsl/` with
  `#include`, the `tubejax._constants` `#define`s, and errors naming file and line.
- `intersect_pairs`, `trace_gl`, `split_obb_gl`: the GLSL kernel on arbitrary batches;
  `adaptive_iterations_gl`: the GLSL adaptive count (glsl/adaptive.glsl).
- `TubeRenderer`, `render_gl`: the rasterizer pipelines (the paper's boxes, or culled
  billboards: the default), read back into an `Image`; `_culling`: the host-side culling.
- `ComputeRenderer`, `render_compute`: a whole-frame compute-shader ray caster through the
  BVH (glsl/render.comp, glsl/bvh.glsl), the same `Image` buffers.
"""

from ._compute import adaptive_iterations_gl as adaptive_iterations_gl, intersect_pairs as intersect_pairs, split_obb_gl as split_obb_gl, trace_gl as trace_gl
from ._context import create_context as create_context, default_context as default_context
from ._raycast import ComputeRenderer as ComputeRenderer, render_compute as render_compute
from ._render import TubeRenderer as TubeRenderer, camera_uniforms as camera_uniforms, render_gl as render_gl
from ._shaders import ShaderCompileError as ShaderCompileError, compile_program as compile_program, load_source as load_source, shader_dirs as shader_dirs
