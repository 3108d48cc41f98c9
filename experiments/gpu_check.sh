#!/usr/bin/env bash
# GPU check for the GLSL backend, in one short call on a machine with an NVIDIA GPU: which
# OpenGL driver EGL gives, the GLSL validation tests on that driver (kernel, images, every
# proxy/culling variant of the renderer), and the paper's render benchmark, quick protocol
# (experiments/render_bench.py --quick: 1920x1080, far and close orbits of 2 frames, every
# dataset; ray caster, empty fragment shader, tessellation and Embree in one run).
# Usage: bash experiments/gpu_check.sh [OUTDIR]     (OUTDIR default: $OUT or experiments/out)
#        QUICK=1 bash experiments/gpu_check.sh       (one small dataset, 1 frame: a dry run on llvmpipe)
# Prints everything; writes OUTDIR/gpu_check.log, OUTDIR/render_bench_gpu.json and the two
# figures under OUTDIR/figs/. Record the figures, with the card's name, in docs/rendering.md.
set -uo pipefail
cd "$(dirname "$0")/.."
out="${1:-${OUT:-experiments/out}}"
mkdir -p "$out/figs"
exec > >(tee "$out/gpu_check.log") 2>&1
export PYTHONPATH="$PWD${PYTHONPATH:+:$PYTHONPATH}"
PY=${PYTHON:-python3}
echo "== git $(git rev-parse --short HEAD 2>/dev/null || echo '?'), $(date -u +%FT%TZ)"
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv,noheader 2>/dev/null || echo "nvidia-smi: not available"

if ! $PY -c "import moderngl, glcontext, jax, numpy, skimage, pytest, embreex" 2>/dev/null; then
  echo "missing Python packages; run 'bash scripts/install.sh --test' and 'pip install embreex' first (needs network)"
  $PY -c "import moderngl, glcontext, jax, numpy, skimage, pytest, embreex"
  exit 2
fi

echo "== EGL context"
$PY - <<'PYEOF' || exit 3
from tubejax.gl import create_context
ctx = create_context()
info = ctx.info
print("GL_VENDOR  ", info["GL_VENDOR"])
print("GL_RENDERER", info["GL_RENDERER"])
print("GL_VERSION ", info["GL_VERSION"])
print("depth fetch (early reject in the shader):", "GL_ARM_shader_framebuffer_fetch_depth_stencil" in ctx.extensions)
if "llvmpipe" in info["GL_RENDERER"].lower():
    print("WARNING: EGL gave Mesa llvmpipe, not the GPU (is libEGL_nvidia.so.0 / "
          "/usr/share/glvnd/egl_vendor.d/10_nvidia.json present in this container?)")
PYEOF

echo "== GLSL validation tests (compute harness vs JAX, images vs the JAX reference, renderer variants, errors)"
tests="tests/test_gl_intersect.py tests/test_gl_render.py tests/test_gl_render_variants.py tests/test_gl_errors.py"
[ "${QUICK:-0}" = 1 ] && tests="tests/test_gl_render_variants.py"
timeout 300 $PY -m pytest $tests -q -s -p no:cacheprovider 2>&1 | grep -vE "^\s*$"
echo "tests exit code: ${PIPESTATUS[0]}"

if [ "${QUICK:-0}" = 1 ]; then args="--quick --frames 1 --sets Fibers-like"; else args="--quick"; fi
echo "== paper's render benchmark: experiments/render_bench.py $args"
timeout 420 $PY experiments/render_bench.py $args --out "$out/render_bench_gpu.json" --figs "$out/figs"
echo "bench exit code: $?"
