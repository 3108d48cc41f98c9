"""`newton`: safeguarded Newton on the kernel's brackets.

Every root search of the pipeline (the roots of g and of P1 in the derivative cascade)
keeps its isolating bracket, but steps by Newton from the bracket's midpoint; a step that
leaves the bracket (or is not finite) is replaced by bisection, and the bracket shrinks with
the sign of every evaluation (Numerical Recipes' `rtsafe`). The derivative comes from
`jax.jvp` of the same function, so one iteration costs about two evaluations. Convergence
is quadratic once in range: N = 4..6 reaches float32 precision where bisection needs ~24
halvings. GLSL twin: glsl/newton.glsl.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from .._constants import ITERATIONS, NEWTON_CONVERGED
from .._intersect import intersect as _intersect


def newton_root(fun, lo, hi, lo_positive, iterations):
    """Root of `fun` in [lo, hi] (sign change, fun(lo) > 0 iff `lo_positive`) by `iterations`
    safeguarded Newton steps from the midpoint; only interior points are evaluated.

    An iterate whose Newton correction is below NEWTON_CONVERGED ulps of it is the root to
    working precision and stays: there the sign of fun is rounding noise, and shrinking the
    bracket by it could leave the root outside (the later steps would then walk away)."""
    tiny = NEWTON_CONVERGED * jnp.finfo(lo.dtype).eps

    def body(_, carry):
        lo, hi, x = carry
        fx, dfx = jax.jvp(fun, (x,), (jnp.ones_like(x),))
        done = jnp.abs(fx) <= tiny * jnp.abs(x * dfx)
        same = (fx > 0) == lo_positive
        lo, hi = jnp.where(same & ~done, x, lo), jnp.where(same | done, hi, x)
        step = x - fx / jnp.where(dfx == 0, jnp.ones_like(dfx), dfx)
        ok = (dfx != 0) & jnp.isfinite(step) & (step >= lo) & (step <= hi)
        return lo, hi, jnp.where(done, x, jnp.where(ok, step, 0.5 * (lo + hi)))

    x0 = 0.5 * (lo + hi)
    _, _, x = jax.lax.fori_loop(0, iterations, body, (lo, hi, x0))
    return x


def intersect(origin, direction, control, control_radius, control_color=None, *, iterations=ITERATIONS, near=0.0):
    """`tubejax.intersect` with safeguarded Newton in place of bisection (same inputs/outputs)."""
    return _intersect(origin, direction, control, control_radius, control_color, iterations=iterations, near=near, find_root=newton_root)
