#!/usr/bin/env bash
# GPU check for the GLSL backend, in one short call (a few minutes) on a machine with an
# NVIDIA GPU: which OpenGL driver EGL gives, the GLSL validation tests on that driver, and
# the render benchmark (GLSL frame times next to the JAX reference, same run).
# Usage: bash experiments/gpu_check.sh [OUTDIR]     (OUTDIR default: $OUT or experiments/out)
#        QUICK=1 bash experiments/gpu_check.sh       (small benchmark sizes: a dry run on llvmpipe)
# Prints everything; also writes OUTDIR/gpu_check.log. Record the figures, with the card's
# name, in README.md ("GPU figures").
set -uo pipefail
cd "$(dirname "$0")/.."
out="${1:-${OUT:-experiments/out}}"
mkdir -p "$out"
exec > >(tee "$out/gpu_check.log") 2>&1
export PYTHONPATH="$PWD${PYTHONPATH:+:$PYTHONPATH}"
PY=${PYTHON:-python3}
echo "== git $(git rev-parse --short HEAD 2>/dev/null || echo '?'), $(date -u +%FT%TZ)"
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv,noheader 2>/dev/null || echo "nvidia-smi: not available"

if ! $PY -c "import moderngl, glcontext, jax, numpy, skimage, pytest" 2>/dev/null; then
  echo "missing Python packages; run 'bash scripts/install.sh --test' first (needs network)"
  $PY -c "import moderngl, glcontext, jax, numpy, skimage, pytest"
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
if "llvmpipe" in info["GL_RENDERER"].lower():
    print("WARNING: EGL gave Mesa llvmpipe, not the GPU (is libEGL_nvidia.so.0 / "
          "/usr/share/glvnd/egl_vendor.d/10_nvidia.json present in this container?)")
PYEOF

echo "== GLSL validation tests (compute harness vs JAX, images vs the JAX reference, errors)"
timeout 300 $PY -m pytest tests/test_gl_intersect.py tests/test_gl_render.py tests/test_gl_errors.py -q -s -p no:cacheprovider 2>&1 | grep -vE "^\s*$"
echo "tests exit code: ${PIPESTATUS[0]}"

if [ "${QUICK:-0}" = 1 ]; then big="--segments 2000 --rays 16384 --frames 2"; else big="--segments 100000 --rays 2073600 --frames 16 --jax-frames 1"; fi
echo "== render benchmark: $big (full: furball 100,000 segments, 1440x1440 px ~ 1920x1080 pixels)"
timeout 240 $PY -m tubejax.bench render $big
echo "bench exit code: $?"
echo "== render benchmark: furball 10,000 segments, 316x316 px (the setting of the llvmpipe figures)"
timeout 120 $PY -m tubejax.bench render --segments 10000 --rays 100000 --frames 8
echo "bench exit code: $?"
