"""`quartic`: the roots of g (degree 4) in closed form, then bisection for f'.

The paper considered "the quartic equation" for g and chose bisection for its cost; this
method measures that choice. Roots by Ferrari's resolvent cubic (`cubic_roots`, Cardano /
Viete), with the degree dropping to a cubic or a quadratic where the leading coefficient
vanishes relative to the others (straight segments, constant radius), each polished by
`POLISH` Newton steps on g itself (closed forms lose digits in float32 near double roots).
The resolvent's root is polished too. Spurious or double roots are removed by the signs of g between them (`sign_change_roots`).
The rest is the kernel's pipeline (`tubejax._intersect`: bisection, N halvings).
GLSL twin: glsl/quartic.glsl (constants `_constants.QUARTIC_*`).
"""

from __future__ import annotations

import jax.numpy as jnp

from .._constants import ITERATIONS, LINEAR_EPS, QUARTIC_BIQUADRATIC, QUARTIC_DEGREE_DROP, QUARTIC_POLISH, QUARTIC_POLISH_STEP
from .._intersect import intersect as _intersect
from .._poly import poly_derivative, poly_eval

#: Newton steps that polish each closed-form root on g (`_constants.QUARTIC_POLISH`).
POLISH: int = QUARTIC_POLISH

#: Leading coefficient, relative to the largest, below which the degree is taken as lower.
DEGREE_DROP: float = QUARTIC_DEGREE_DROP


def cubic_roots(a, b, c):
    """Real roots of the monic cubic x^3 + a x^2 + b x + c: `(x (3,), valid (3,))`.

    Three real roots by Viete's trigonometric form, else the one real root by Cardano.
    """
    third = 1.0 / 3.0
    qq = (a * a - 3.0 * b) / 9.0
    rr = (2.0 * a * a * a - 9.0 * a * b + 27.0 * c) / 54.0
    q3 = qq * qq * qq
    three = (rr * rr < q3) & (qq > 0)
    sq = jnp.sqrt(jnp.maximum(qq, 0.0))
    cos_arg = jnp.clip(rr / jnp.where(three, sq * sq * sq, 1.0), -1.0, 1.0)
    theta = jnp.arccos(cos_arg)
    shift = a * third
    two_pi = 2.0 * jnp.pi
    x1 = -2.0 * sq * jnp.cos(theta * third) - shift
    x2 = -2.0 * sq * jnp.cos((theta + two_pi) * third) - shift
    x3 = -2.0 * sq * jnp.cos((theta - two_pi) * third) - shift
    big = -jnp.sign(rr) * jnp.cbrt(jnp.abs(rr) + jnp.sqrt(jnp.maximum(rr * rr - q3, 0.0)))
    single = big + jnp.where(big == 0, 0.0, qq / jnp.where(big == 0, 1.0, big)) - shift
    x = jnp.where(three, jnp.stack([x1, x2, x3]), jnp.stack([single, single, single]))
    valid = jnp.stack([jnp.ones_like(three), three, three])
    return x, valid


def _quadratic_all(b, c):
    """Real roots of the monic x^2 + b x + c (not restricted to (0, 1)): `(x (2,), valid (2,))`."""
    disc = b * b - 4.0 * c
    sq = jnp.sqrt(jnp.maximum(disc, 0.0))
    qq = -0.5 * (b + jnp.where(b >= 0, sq, -sq))
    x1 = qq
    x2 = jnp.where(qq == 0, 0.0, c / jnp.where(qq == 0, 1.0, qq))
    ok = disc >= 0
    return jnp.stack([x1, x2]), jnp.stack([ok, ok])


def quartic_roots(c):
    """Real roots of the quartic with ascending coefficients `c (5,)`, by Ferrari:
    `(x (4,), valid (4,))`, unsorted, not restricted to [0, 1]."""
    a4 = c[4]
    safe = jnp.where(a4 == 0, 1.0, a4)
    bb, cc, dd, ee = c[3] / safe, c[2] / safe, c[1] / safe, c[0] / safe
    # Depressed quartic y^4 + p y^2 + q y + r, x = y - bb/4.
    p = cc - 0.375 * bb * bb
    q = dd - 0.5 * bb * cc + 0.125 * bb * bb * bb
    r = ee - 0.25 * bb * dd + 0.0625 * bb * bb * cc - 0.01171875 * bb * bb * bb * bb
    # Resolvent m^3 + p m^2 + (p^2/4 - r) m - q^2/8 = 0; its largest real root m >= 0.
    ms, mv = cubic_roots(p, 0.25 * p * p - r, -0.125 * q * q)
    m = jnp.max(jnp.where(mv, ms, -jnp.inf))
    # Cardano loses the small root to cancellation in float32: polish it on the resolvent.
    k2, k1, k0 = p, 0.25 * p * p - r, -0.125 * q * q
    for _ in range(POLISH):
        val = ((m + k2) * m + k1) * m + k0
        slope = (3.0 * m + 2.0 * k2) * m + k1
        m = jnp.where(slope != 0, m - val / jnp.where(slope != 0, slope, 1.0), m)
    s = jnp.sqrt(jnp.maximum(2.0 * m, 0.0))
    biquad = s <= QUARTIC_BIQUADRATIC * (1.0 + jnp.abs(p))
    safe_s = jnp.where(biquad, 1.0, s)
    y1, v1 = _quadratic_all(-s, 0.5 * p + m + q / (2.0 * safe_s))
    y2, v2 = _quadratic_all(s, 0.5 * p + m - q / (2.0 * safe_s))
    # q ~ 0: y^4 + p y^2 + r = 0, y = +-sqrt(z).
    z, vz = _quadratic_all(p, r)
    zr = jnp.sqrt(jnp.maximum(z, 0.0))
    yb = jnp.concatenate([zr, -zr])
    vb = jnp.concatenate([vz & (z >= 0), vz & (z >= 0)])
    y = jnp.where(biquad, yb, jnp.concatenate([y1, y2]))
    v = jnp.where(biquad, vb, jnp.concatenate([v1, v2]))
    return y - 0.25 * bb, v & (a4 != 0)


def _cubic_all(c):
    """Real roots of the cubic with ascending coefficients `c (4,)`: 3 slots."""
    safe = jnp.where(c[3] == 0, 1.0, c[3])
    x, v = cubic_roots(c[2] / safe, c[1] / safe, c[0] / safe)
    return x, v & (c[3] != 0)


def _quadratic_any(c):
    """Real roots of c2 x^2 + c1 x + c0 (any c2, linear fallback): 2 slots."""
    linear = jnp.abs(c[2]) <= LINEAR_EPS * (jnp.abs(c[1]) + jnp.abs(c[0]))
    safe = jnp.where(linear, 1.0, c[2])
    x, v = _quadratic_all(c[1] / safe, c[0] / safe)
    lin = -c[0] / jnp.where(c[1] == 0, 1.0, c[1])
    xl = jnp.stack([lin, lin])
    vl = jnp.stack([c[1] != 0, jnp.zeros_like(c[1] != 0)])
    return jnp.where(linear, xl, x), jnp.where(linear, vl, v)


def sign_change_roots(g, x, valid):
    """Sorted roots in (0, 1) where g changes sign: `(roots (n,), valid (n,))`.

    Candidates are sorted (invalid ones moved to 1); g's sign is read in the middle of each
    piece between consecutive candidates (an empty piece inherits its left neighbour's), and
    a candidate is a root where the sign differs on its two sides: double roots and
    duplicates drop out.
    """
    inside = valid & (x > 0) & (x < 1) & jnp.isfinite(x)
    x = jnp.sort(jnp.where(inside, x, 1.0))
    inside = x < 1
    n = x.shape[0]
    knots = [jnp.zeros_like(x[0])] + [x[k] for k in range(n)] + [jnp.ones_like(x[0])]
    signs = []
    for k in range(n + 1):
        s = poly_eval(g, 0.5 * (knots[k] + knots[k + 1])) > 0
        signs.append(s if k == 0 else jnp.where(knots[k + 1] > knots[k], s, signs[-1]))
    change = jnp.stack([signs[k] != signs[k + 1] for k in range(n)])
    return x, change & inside


def closed_form_g_roots(g, iterations=None):
    """Roots of g (degree <= 4) in closed form, polished: `(roots (4,), valid (4,))`."""
    big = jnp.max(jnp.abs(g))
    big = jnp.where(big > 0, big, 1.0)
    x4, v4 = quartic_roots(g)
    x3, v3 = _cubic_all(g[:4])
    x2, v2 = _quadratic_any(g[:3])
    x3 = jnp.concatenate([x3, x3[:1]])
    v3 = jnp.concatenate([v3, jnp.zeros_like(v3[:1])])
    x2 = jnp.concatenate([x2, x2])
    v2 = jnp.concatenate([v2, jnp.zeros_like(v2)])
    deg4 = jnp.abs(g[4]) > DEGREE_DROP * big
    deg3 = jnp.abs(g[3]) > DEGREE_DROP * big
    x = jnp.where(deg4, x4, jnp.where(deg3, x3, x2))
    v = jnp.where(deg4, v4, jnp.where(deg3, v3, v2))
    dg = poly_derivative(g)
    for _ in range(POLISH):
        gx, dgx = poly_eval(g, x), poly_eval(dg, x)
        step = x - gx / jnp.where(dgx == 0, 1.0, dgx)
        better = (dgx != 0) & jnp.isfinite(step) & (jnp.abs(step - x) < QUARTIC_POLISH_STEP)
        x = jnp.where(better, step, x)
    return sign_change_roots(g, x, v)


def intersect(origin, direction, control, control_radius, control_color=None, *, iterations=ITERATIONS, near=0.0):
    """`tubejax.intersect` with g's roots in closed form (same inputs/outputs)."""
    if control.shape[0] != 3:
        raise ValueError(f"the quartic method takes quadratic pieces (3 control points), got {control.shape[0]}")
    return _intersect(origin, direction, control, control_radius, control_color, iterations=iterations, near=near, g_solver=closed_form_g_roots)
