"""The polynomial conditions for the roots of f', f'', f''' (JAX, float, vmappable).

With S = sqrt(g) and the front branch f = h - S (see `_certified` for the derivation):

    sign f'   = sign(A1 S - B1),  A1 = 2 h',      B1 = g'
    sign f''  = sign(A2 S - B2),  A2 = 4 h'' g,   B2 = 2 g g'' - g'^2
    sign f''' = sign(-B3),        B3 = 4 g^2 g''' - 6 g g' g'' + 3 g'^3

and the back branch f_b = -h - S has -A_k in place of A_k. Where g > 0 the roots of both
branches' f^(k) together are the roots of P_k = A_k^2 g - B_k^2 (for k = 3: of B3).
Coefficients are ascending arrays, as in `tubejax._intersect`.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float

from .._poly import poly_derivative


def poly_mul(a: Float[Array, " n"], b: Float[Array, " m"]) -> Float[Array, " n+m-1"]:
    """Product of two polynomials (ascending coefficients).

    Written as shifted sums, not `jnp.convolve`: a vmapped convolution is lowered to a
    batched convolution that mixes the batch axis (memory quadratic in the batch).
    """
    n, m = a.shape[0], b.shape[0]
    out = jnp.zeros(n + m - 1, jnp.result_type(a, b))
    for i in range(n):
        out = out.at[i : i + m].add(a[i] * b)
    return out


def poly_add(a, b):
    """Sum of two polynomials of possibly different lengths."""
    n = max(a.shape[0], b.shape[0])
    return jnp.pad(a, (0, n - a.shape[0])) + jnp.pad(b, (0, n - b.shape[0]))


class Conditions(eqx.Module):
    """A_k, B_k (front branch) and P_k for k = 1, 2, 3 of one case (see module docstring)."""

    a1: Float[Array, "2"]
    b1: Float[Array, "4"]
    a2: Float[Array, "5"]
    b2: Float[Array, "7"]
    b3: Float[Array, "10"]
    p1: Float[Array, "7"]
    p2: Float[Array, "13"]


def conditions(h: Float[Array, "3"], g: Float[Array, "5"]) -> Conditions:
    """The condition polynomials of f = h - sqrt(g) for one case."""
    g1 = poly_derivative(g)
    g2 = poly_derivative(g1)
    g3 = poly_derivative(g2)
    h1 = poly_derivative(h)
    a1 = 2.0 * h1
    b1 = g1
    a2 = 4.0 * (2.0 * h[2]) * g
    b2 = poly_add(2.0 * poly_mul(g, g2), -poly_mul(g1, g1))
    gg = poly_mul(g, g)
    b3 = poly_add(poly_add(4.0 * poly_mul(gg, g3), -6.0 * poly_mul(poly_mul(g, g1), g2)), 3.0 * poly_mul(poly_mul(g1, g1), g1))
    p1 = poly_add(poly_mul(poly_mul(a1, a1), g), -poly_mul(b1, b1))
    p2 = poly_add(poly_mul(poly_mul(a2, a2), g), -poly_mul(b2, b2))
    return Conditions(a1=a1, b1=b1, a2=a2, b2=b2, b3=b3, p1=p1, p2=p2)


def conditions_abs(h: Float[Array, "3"], g: Float[Array, "5"]) -> Conditions:
    """The same polynomials built from |coefficients| with every minus turned into a plus.

    On t in [0, 1] each bounds the magnitude of every term summed in the float evaluation
    of its counterpart (coefficients, then Horner), so a small multiple of machine epsilon
    times it bounds the rounding error: the checker trusts a sign only above that.
    """
    h, g = jnp.abs(h), jnp.abs(g)
    g1 = poly_derivative(g)
    g2 = poly_derivative(g1)
    g3 = poly_derivative(g2)
    a1 = 2.0 * poly_derivative(h)
    b1 = g1
    a2 = 8.0 * h[2] * g
    b2 = poly_add(2.0 * poly_mul(g, g2), poly_mul(g1, g1))
    gg = poly_mul(g, g)
    b3 = poly_add(poly_add(4.0 * poly_mul(gg, g3), 6.0 * poly_mul(poly_mul(g, g1), g2)), 3.0 * poly_mul(poly_mul(g1, g1), g1))
    p1 = poly_add(poly_mul(poly_mul(a1, a1), g), poly_mul(b1, b1))
    p2 = poly_add(poly_mul(poly_mul(a2, a2), g), poly_mul(b2, b2))
    return Conditions(a1=a1, b1=b1, a2=a2, b2=b2, b3=b3, p1=p1, p2=p2)
