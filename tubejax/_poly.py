"""Polynomials as ascending coefficient arrays: the algebra under the intersection kernel.

numpy.polynomial's conventions (ascending coefficients, short verbs), for JAX arrays whose
*leading* axis holds the coefficients and whose trailing axes are anything (one curve axis,
the three axes of a curve, a stack of pieces), so one function serves every use. Degrees
are static (array shapes); everything is jit-able and vmappable.

- `bezier_to_monomial`: Bezier control points of any degree -> monomial coefficients.
- `poly_eval`: Horner evaluation.
- `poly_derivative`: coefficients of the derivative.
- `poly_mul`: product of two polynomials.
- `g_value`, `p1_value`: the kernel's g = r^2 - y^2 - z^2 and P1 = 4 x'^2 g - g'^2 of a
  curve, evaluated from its coordinates rather than from their expanded coefficients.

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


def g_value(qm: Float[Array, "K 3"], rm: Float[Array, "K"], t):
    """g(t) = r(t)^2 - y(t)^2 - z(t)^2 of the curve with monomial coefficients `qm`, `rm`,
    from the coordinates at t (any shape). g's expanded coefficients are as large as the
    piece while g is as small as r^2 on the tube, so they lose float32 digits (thin tubes);
    the coordinates do not. (Axis by axis: a trailing axis of 3 runs several times slower
    in XLA on the CPU.)"""
    y, z, rr = poly_eval(qm[:, 1], t), poly_eval(qm[:, 2], t), poly_eval(rm, t)
    return rr * rr - y * y - z * z


def p1_value(qm: Float[Array, "K 3"], rm: Float[Array, "K"], t):
    """P1(t) = 4 x'^2 g - g'^2 (`tubejax._intersect.p1_coefficients`) from the coordinates
    and their derivatives at t, g' = 2 (r r' - y y' - z z'). Next to a root of g P1 is
    flattened by the factor g (P1 = 4 g f' e'), so its expanded coefficients (up to ~1e4
    for ordinary pieces) leave its roots there to float32 noise; this form keeps them."""
    dq, dr = poly_derivative(qm), poly_derivative(rm)
    y, z, dx, dy, dz = (poly_eval(c, t) for c in (qm[:, 1], qm[:, 2], dq[:, 0], dq[:, 1], dq[:, 2]))
    r, drt = poly_eval(rm, t), poly_eval(dr, t)
    g = r * r - y * y - z * z
    half_dg = r * drt - y * dy - z * dz
    return 4.0 * (dx * dx * g - half_dg * half_dg)
