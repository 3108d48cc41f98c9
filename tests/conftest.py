import os
import sys

# Import this checkout's tubejax (also from a git worktree), not an installed copy.
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

# One persistent compilation cache for the run: the CLI and notebook tests' subprocesses and
# the pytest workers compile the same kernels, and a second run starts warm.
os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", os.path.join(os.path.expanduser("~"), ".cache", "tubejax", "jax-tests"))
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0.2")

import jax  # noqa: E402
import pytest  # noqa: E402

jax.config.update("jax_enable_x64", True)


@pytest.fixture(scope="module")
def gl():
    """`tubejax.gl` with a working context, or the test is skipped naming why (GL tests)."""
    from tubejax import gl

    try:
        gl.default_context()
    except RuntimeError as exc:
        pytest.skip(f"no OpenGL 4.3 context: {exc}")
    return gl
