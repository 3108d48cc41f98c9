"""Real roots on [0, 1]: bisection, the closed-form quadratic, the derivative cascade.

- `bisect(fun, lo, hi, lo_positive, iterations)`: bisection, the kernel's default root
  finder. Every root finder has this signature (`FindRoot`): a root of `fun` in [lo, hi]
  given that fun changes sign there and fun(lo) > 0 iff `lo_positive`; elementwise on
  arrays, `iterations` may be traced. `tubejax.methods.newton` and `.itp` give others.
- `quadratic_roots`: the real roots of a quadratic inside (0, 1).
- `poly_roots`: every real root in [0, 1] of a polynomial of degree n >= 2, and optionally
  of its first derivatives, by the paper's derivative cascade (Sect. 3.2): the quadratic
  derivative c^(n-2) in closed form, then each lower derivative searched between
  consecutive roots of the one above. By Rolle's theorem the polynomial is monotone between
  consecutive sign changes of its derivative, so each piece holds at most one root and a
  piece holds one iff its ends differ in sign: no root that changes sign is skipped. A root
  of even multiplicity (no sign change) is a sign-changing root of the next derivative, so
  the roots of c and c' together hold every real root of c.

GLSL twin: glsl/roots.glsl (same functions, same order; the GLSL dispatch on the method's
root finder is `find_root`, the name of the parameter here).
"""

from __future__ import annotations

from typing import Callable

import jax
import jax.numpy as jnp

from ._constants import LINEAR_EPS
from ._poly import poly_derivative, poly_eval
from ._xla import fence

#: `find_root(fun, lo, hi, lo_positive, iterations) -> t`: a root of `fun` in [lo, hi], given
#: that fun changes sign there and fun(lo) > 0 iff `lo_positive` (elementwise).
FindRoot = Callable


def bisect(fun, lo, hi, lo_positive, iterations):
    """Bisection on [lo, hi] given the sign at `lo` only; returns the final midpoint.

    Only midpoints are evaluated. Works elementwise on arrays; `iterations` may be traced.
    After N halvings the midpoint is within 2^-(N+1) (hi - lo) of a sign change.
    """

    def body(i, carry):
        lo, hi = carry
        mid = 0.5 * (lo + hi)
        # Fenced (by the loop index, never batched), so XLA evaluates `fun` once for both
        # ends instead of fusing it into each.
        same = fence((fun(mid) > 0) == lo_positive, i)
        return jnp.where(same, mid, lo), jnp.where(same, hi, mid)

    lo, hi = jax.lax.fori_loop(0, iterations, body, (lo, hi))
    return 0.5 * (lo + hi)


def quadratic_roots(a, b, c):
    """Real roots of a t^2 + b t + c inside (0, 1), sorted; a missing root is 1.0.

    Solved as linear where |a| <= LINEAR_EPS (|b| + |c|); the dropped root then lies far
    outside [0, 1]. The root of smaller magnitude comes from c / q (no cancellation).
    """
    one = jnp.ones_like(a)
    disc = b * b - 4.0 * a * c
    linear = jnp.abs(a) <= LINEAR_EPS * (jnp.abs(b) + jnp.abs(c))
    sq = jnp.sqrt(jnp.maximum(disc, 0.0))
    qq = -0.5 * (b + jnp.where(b >= 0, sq, -sq))
    safe_a = jnp.where(linear, one, a)
    safe_q = jnp.where(qq == 0, one, qq)
    r1 = jnp.where(linear, -c / jnp.where(b == 0, one, b), qq / safe_a)
    r2 = jnp.where(linear, one, c / safe_q)
    ok1 = jnp.where(linear, b != 0, disc >= 0)
    ok2 = ~linear & (disc >= 0) & (qq != 0)
    r1 = jnp.where(ok1 & (r1 > 0) & (r1 < 1), r1, one)
    r2 = jnp.where(ok2 & (r2 > 0) & (r2 < 1), r2, one)
    return jnp.minimum(r1, r2), jnp.maximum(r1, r2)


def poly_roots(c, iterations, find_root: FindRoot = bisect, levels: int = 1, value=None):
    """Sign-changing roots in [0, 1] of `c` (degree n >= 3, ascending, leading axis) and of
    its first `levels - 1` derivatives, by the derivative cascade (module docstring).

    Returns `(roots, valid)`: the n slots of c, then the n - 1 of c', ... (each level
    ascending). A slot without a root (its piece does not change sign) holds its piece's
    right end and `valid` False, so the slots stay sorted and serve as the knots of the
    level below. The pieces of one level are searched together, elementwise: one loop per
    level (n - 2 loops, 3 + 4 + ... + n searches; GLSL searches only the pieces that change
    sign, with the same results). `value(t)`, where given, evaluates c itself (the last
    level's sign tests and search) in a better-conditioned form than Horner on `c`.
    """
    derivs = [c]
    while derivs[-1].shape[0] > 3:
        derivs.append(poly_derivative(derivs[-1]))
    if len(derivs) < 2:
        raise ValueError(f"poly_roots needs a polynomial of degree >= 3, got {c.shape[0] - 1}")
    zero, one = jnp.zeros_like(c[0])[None], jnp.ones_like(c[0])[None]
    quad = derivs[-1]
    s1, s2 = quadratic_roots(quad[2], quad[1], quad[0])
    knots = jnp.concatenate([zero, jnp.stack([s1, s2]), one])
    found = []
    for depth, p in enumerate(derivs[-2::-1]):
        fun = value if (value is not None and depth == len(derivs) - 2) else (lambda x, p=p: poly_eval(p, x))
        a, b = knots[:-1], knots[1:]
        pa = fun(a) > 0
        change = pa != (fun(b) > 0)
        t = find_root(fun, a, b, pa, iterations)
        valid = change & (b > a)
        t = jnp.where(valid, t, b)
        found.append((t, valid))
        knots = jnp.concatenate([zero, t, one])
    keep = found[::-1][:levels]
    return jnp.concatenate([t for t, _ in keep]), jnp.concatenate([v for _, v in keep])
