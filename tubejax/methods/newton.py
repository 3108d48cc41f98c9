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

from .._constants import ITERATIONS
from .._intersect import intersect as _intersect


def newton_root(fun, lo, hi, lo_positive, iterations):
    """Root of `fun` in [lo, hi] (sign change, fun(lo) > 0 iff `lo_positive`) by `iterations`
    safeguarded Newton steps from the midpoint; only interior points are evaluated."""

    def body(_, carry):
        lo, hi, x = carry
        fx, dfx = jax.jvp(fun, (x,), (jnp.ones_like(x),))
        same = (fx > 0) == lo_positive
        lo, hi = jnp.where(same, x, lo), jnp.where(same, hi, x)
        step = x - fx / jnp.where(dfx == 0, jnp.ones_like(dfx), dfx)
        ok = (dfx != 0) & jnp.isfinite(step) & (step >= lo) & (step <= hi)
        return lo, hi, jnp.where(ok, step, 0.5 * (lo + hi))

    x0 = 0.5 * (lo + hi)
    _, _, x = jax.lax.fori_loop(0, iterations, body, (lo, hi, x0))
    return x


def intersect(origin, direction, control, control_radius, control_color=None, *, iterations=ITERATIONS, near=0.0):
    """`tubejax.intersect` with safeguarded Newton in place of bisection (same inputs/outputs)."""
    return _intersect(origin, direction, control, control_radius, control_color, iterations=iterations, near=near, find_root=newton_root)
