# Sourced by install.sh and test.sh: choose the Python environment tubejax lives in.
#
# - the active virtual environment or conda environment, if `$PYTHON` (default python3)
#   runs in one: tubejax is installed there, and `.venv` in the checkout becomes a link to
#   it (unless `.venv` is a venv of its own), so `.venv/bin/tubejax` names the command;
# - otherwise (a system or pyenv Python, e.g. Debian's, which refuses pip: PEP 668) a
#   project venv `.venv` in the checkout, created on first use.
#
# Sets ENV_DIR (the environment's prefix) and PY (its python). Needs Python >= 3.11.
PYTHON="${PYTHON:-python3}"
if ! command -v "$PYTHON" >/dev/null 2>&1; then
  echo "error: no $PYTHON on PATH; install Python >= 3.11 or set PYTHON=/path/to/python3" >&2
  exit 1
fi
if ! "$PYTHON" -c 'import sys; sys.exit(sys.version_info < (3, 11))'; then
  echo "error: tubejax needs Python >= 3.11; $PYTHON is $("$PYTHON" -c 'import platform; print(platform.python_version())'); set PYTHON=/path/to/python3.11" >&2
  exit 1
fi
# An environment of its own: a venv (prefix differs from the base) or conda (conda-meta/).
ENV_DIR="$("$PYTHON" -c 'import os, sys; p = sys.prefix; print(p if p != sys.base_prefix or os.path.isdir(os.path.join(p, "conda-meta")) else "")')"
if [ -z "$ENV_DIR" ]; then
  ENV_DIR="$PWD/.venv"
  if [ ! -x "$ENV_DIR/bin/python" ]; then
    if ! "$PYTHON" -c 'import ensurepip, venv' >/dev/null 2>&1; then
      # Debian/Ubuntu ship venv support separately.
      pkg="python3-venv"
      echo "installing system package: $pkg (venv support for $PYTHON)"
      SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
      $SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "$pkg" >/dev/null
    fi
    echo "creating the project venv $ENV_DIR (with $PYTHON)"
    rm -rf "$ENV_DIR"  # a broken or dangling one
    "$PYTHON" -m venv "$ENV_DIR"
  fi
elif [ "$ENV_DIR" != "$PWD/.venv" ]; then
  if [ -L .venv ] || [ ! -e .venv ]; then
    ln -sfn "$ENV_DIR" .venv
  else
    echo "note: using the active environment $ENV_DIR; the separate .venv in this checkout is left as it is" >&2
  fi
fi
PY="$ENV_DIR/bin/python"
