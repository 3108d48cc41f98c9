"""The one place that creates the headless OpenGL context (EGL)."""

from __future__ import annotations

import functools

#: Everything here needs OpenGL 4.3 (compute shaders, SSBOs, instanced geometry shaders).
GL_REQUIRE = 430

_HELP = (
    "Headless rendering needs libEGL.so.1 with an EGL vendor driver: Mesa (Debian/Ubuntu: "
    "apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri; software rendering with llvmpipe) "
    "or NVIDIA's (libEGL_nvidia.so.0, part of the NVIDIA driver); scripts/install.sh installs Mesa's."
)


def create_context(require: int = GL_REQUIRE):
    """A new standalone OpenGL context through EGL (`moderngl.Context`).

    Mesa llvmpipe without a GPU, the NVIDIA driver on a GPU machine. Raises `RuntimeError`
    naming the missing system libraries when no context can be made (no libEGL, no driver,
    or a GL version below `require`).
    """
    try:
        import moderngl
    except ImportError as exc:  # pragma: no cover - moderngl is a dependency
        raise RuntimeError(f"the GLSL backend needs the Python package moderngl ({exc})") from exc
    try:
        return moderngl.create_standalone_context(backend="egl", require=require)
    except Exception as exc:  # glcontext raises plain Exceptions with driver messages
        raise RuntimeError(
            f"could not create a headless OpenGL {require // 100}.{require % 100 // 10} context through EGL "
            f"({type(exc).__name__}: {exc}). {_HELP}"
        ) from exc


@functools.lru_cache(maxsize=1)
def default_context():
    """A process-wide context from `create_context`, made on first use."""
    return create_context()
