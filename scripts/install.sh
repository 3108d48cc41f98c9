#!/usr/bin/env bash
# Install tubejax (editable) into its Python environment (scripts/_env.sh: the active venv
# or conda env, else a project venv .venv in this checkout) and, where missing, the system
# libraries it needs: Mesa's EGL/OpenGL (headless GLSL rendering) and, with --test, Xvfb
# (viewer test). Afterwards `.venv/bin/tubejax` runs the command.
# Usage: bash scripts/install.sh [--test]      (PYTHON=/path/to/python3 to choose the Python)
set -euo pipefail
cd "$(dirname "$0")/.."
need=()
ldconfig -p | grep -q 'libEGL.so.1' || need+=(libegl1 libegl-mesa0)
ldconfig -p | grep -q 'libGL.so.1' || need+=(libgl1)
[ -e /usr/lib/x86_64-linux-gnu/dri/swrast_dri.so ] || [ -n "$(ls /usr/lib/*/dri/swrast_dri.so 2>/dev/null)" ] || need+=(libgl1-mesa-dri)
if [ "${1:-}" = "--test" ]; then
  command -v Xvfb >/dev/null || need+=(xvfb)
fi
if [ ${#need[@]} -gt 0 ]; then
  echo "installing system packages: ${need[*]}"
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  $SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${need[@]}" >/dev/null
fi
source scripts/_env.sh
extras=""
[ "${1:-}" = "--test" ] && extras="[test,view]"
if ! "$PY" -m pip --version >/dev/null 2>&1; then
  echo "error: $ENV_DIR has no pip (conda: conda install pip)" >&2
  exit 1
fi
"$PY" -m pip install -q --disable-pip-version-check -e ".${extras}"
echo "tubejax installed in $ENV_DIR: run .venv/bin/tubejax (or activate the environment and run tubejax)"
