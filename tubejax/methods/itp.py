"""`itp`: the ITP method (Oliveira and Takahashi 2020) on the kernel's brackets.

Interpolate (regula falsi), Truncate (towards the midpoint by k1 w^k2) and Project (into a
ball around the midpoint that shrinks like bisection's). With a budget of N evaluations
it is never worse than N - n0 halvings (n0 = 1 here), and superlinear on smooth roots.
Every search of the pipeline is on a polynomial (g, P1 and their derivatives), so the end
values it interpolates are finite. GLSL twin: glsl/itp.glsl.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from .._constants import ITERATIONS, ITP_K1, ITP_K2, ITP_N0
from .._intersect import intersect as _intersect

#: ITP hyper-parameters (`tubejax._constants`, shared with the GLSL): k1 = K1 / (initial
#: width), k2, and the slack n0 over bisection.
K1, K2, N0 = ITP_K1, ITP_K2, ITP_N0


def itp_secant(a, b, ya, yb):
    """Regula falsi point of [a, b] where ya < 0 < yb (both finite), else the midpoint."""
    good = (ya < 0) & (yb > 0) & jnp.isfinite(ya) & jnp.isfinite(yb)
    xf = (yb * a - ya * b) / jnp.where(good, yb - ya, 1.0)
    return jnp.where(good & (xf >= a) & (xf <= b), xf, 0.5 * (a + b))


def itp_root(fun, lo, hi, lo_positive, iterations):
    """Root of `fun` in [lo, hi] (sign change, fun(lo) > 0 iff `lo_positive`) after
    `iterations` ITP steps; returns the regula falsi point of the final bracket."""
    flip = jnp.where(lo_positive, -1.0, 1.0).astype(lo.dtype)  # makes y(lo) < 0 < y(hi)
    width0 = hi - lo
    n = jnp.asarray(iterations, lo.dtype)
    eps = width0 * jnp.exp2(-(n - N0 + 1.0))  # 2 eps * 2^(n - n0) = width0
    k1 = K1 / jnp.where(width0 > 0, width0, 1.0)

    def body(j, carry):
        a, b, ya, yb = carry
        xh = 0.5 * (a + b)
        rad = eps * jnp.exp2(n - j.astype(lo.dtype)) - 0.5 * (b - a)
        delta = k1 * (b - a) ** K2
        xf = itp_secant(a, b, ya, yb)
        sigma = jnp.sign(xh - xf)
        xt = jnp.where(delta <= jnp.abs(xh - xf), xf + sigma * delta, xh)
        x = jnp.where(jnp.abs(xt - xh) <= rad, xt, xh - sigma * rad)
        y = flip * fun(x)
        a2 = jnp.where(y < 0, x, jnp.where(y > 0, a, x))
        b2 = jnp.where(y > 0, x, jnp.where(y < 0, b, x))
        return a2, b2, jnp.where(y < 0, y, jnp.where(y > 0, ya, y)), jnp.where(y > 0, y, jnp.where(y < 0, yb, y))

    ya, yb = flip * fun(lo), flip * fun(hi)
    a, b, ya, yb = jax.lax.fori_loop(0, iterations, body, (lo, hi, ya, yb))
    return jnp.where(b > a, itp_secant(a, b, ya, yb), a)


def intersect(origin, direction, control, control_radius, control_color=None, *, iterations=ITERATIONS, near=0.0):
    """`tubejax.intersect` with ITP in place of bisection (same inputs/outputs)."""
    return _intersect(origin, direction, control, control_radius, control_color, iterations=iterations, near=near, find_root=itp_root)
