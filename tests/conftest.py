import os
import sys

# Import this checkout's tubejax (also from a git worktree), not an installed copy.
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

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
