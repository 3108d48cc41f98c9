"""Polynomials as ascending coefficient arrays: the algebra under the intersection kernel.

numpy.polynomial's conventions (ascending coefficients, short verbs), for JAX arrays whose
*leading* axis holds the coefficients and whose trailing axes are anything (one curve axis,
the three axes of a curve, a stack of pieces), so one function serves every use. Degrees
are static (array shapes); everything is jit-able and vmappable.

- `bezier_to_monomial`: Bezier control points of any degree -> monomial coefficients.
- `poly_eval`: Horner evaluation.
- `poly_derivative`: coefficients of the derivative.
- `poly_mul`: product of two polynomials.

GLSL twin: glsl/poly.glsl (same functions, same order).
"""

from __future__ import annotations

import math

import jax.numpy as jnp
from jaxtyping import Array, Float


def bezier_to_monomial(b: Float[Array, "K ..."]) -> Float[Array, "K ..."]:
    """Bezier control points (degree K - 1, leading axis) -> ascending monomial coefficients.

    Coefficient k is C(n, k) sum_i (-1)^(k-i) C(k, i) b_i (the forward difference of order k),
    e.g. for a quadratic [b0, 2 (b1 - b0), b0 - 2 b1 + b2].
    """
    n = b.shape[0] - 1
    out = []
    for k in range(n + 1):
        acc = (-1) ** k * b[0]
        for i in range(1, k + 1):
            acc = acc + ((-1) ** (k - i) * math.comb(k, i)) * b[i]
        out.append(math.comb(n, k) * acc)
    return jnp.stack(out)


def poly_eval(c: Float[Array, "N ..."], t):
    """Horner evaluation of ascending coefficients `c` (leading axis) at `t` (broadcast)."""
    acc = c[-1] + 0.0 * t
    for k in range(c.shape[0] - 2, -1, -1):
        acc = acc * t + c[k]
    return acc


def poly_derivative(c: Float[Array, "N ..."]) -> Float[Array, "N-1 ..."]:
    """Ascending coefficients of the derivative."""
    return jnp.stack([k * c[k] for k in range(1, c.shape[0])])


def poly_mul(a: Float[Array, "N ..."], b: Float[Array, "M ..."]) -> Float[Array, "N+M-1 ..."]:
    """Product of two polynomials (ascending coefficients, leading axis; terms summed in
    ascending order of the first factor's index, as the GLSL twin does)."""
    out = []
    for k in range(a.shape[0] + b.shape[0] - 1):
        terms = [a[i] * b[k - i] for i in range(a.shape[0]) if 0 <= k - i < b.shape[0]]
        acc = terms[0]
        for term in terms[1:]:
            acc = acc + term
        out.append(acc)
    return jnp.stack(out)
