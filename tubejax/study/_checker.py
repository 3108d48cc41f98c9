"""A vmappable JAX checker: bracketed root counts of f', f'', f''' per g > 0 interval.

For each of the (at most 3) maximal intervals [a, b] of [0, 1] where g > 0 (found with the
kernel's own `g_roots` and `real_intervals`, at float64 resolution) h and g are moved to
the interval (t = a + (b - a) u, u in [0, 1]) and the checker returns two counts per
function:

- a **lower** bound: sign changes of f^(k) on a grid clustered towards both ends
  (`u = (1 - cos(pi j / N)) / 2`), evaluated through the numerators A_k S - B_k of
  `_conditions` so that nothing is singular at an open end;
- an **upper** bound: sign variations of the Bernstein coefficients of P_k (which holds the
  roots of the front and back branch together, and B3 for f''') on 2**depth equal pieces
  of [a, b] (Descartes' rule of signs in the Bernstein basis, zeros counted as positive).

Where front + back lower bounds equal the upper bound for every order, every sign used is
larger than a bound on its rounding error (`conditions_abs`), the signs at open ends are
the known limits and the counts obey Rolle's theorem, the interval is `certain`: its
counts are then exact unless the float64 roots of g are off. Intervals that are not go to
the certified counter (`_certified`), which is exact; the runner does that on the host.
One case in, fixed-shape arrays out: jit, vmap and sharding apply unchanged.
"""

from __future__ import annotations

import functools
import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int

from .._intersect import g_coefficients, g_roots, ray_space, real_intervals
from .._poly import poly_eval
from ._conditions import conditions, conditions_abs

#: Grid cells per interval for the sign-change (lower) counts.
GRID = 32
#: Bisection depth of the Bernstein (upper) counts: 2**DEPTH pieces per interval.
DEPTH = 3
#: Bisection iterations for the roots of g and g' (float64 resolution).
G_ITERATIONS = 64
#: Multiple of machine epsilon in the rounding-error bounds below which a sign is not
#: trusted (generous: the evaluations take a few dozen operations).
TRUST = 64

#: Column order of `lower`: front f', f'', f''' and back f', f'' (f''' is shared).
LOWER_COLUMNS = ("front1", "front2", "front3", "back1", "back2")
#: Column order of `upper`: P1 (f' of both branches), P2 (f''), B3 (f''').
UPPER_COLUMNS = ("p1", "p2", "p3")


class Check(eqx.Module):
    """Checker output for one case (leading batch axes under vmap); 3 interval slots.

    `ok[i]`: slot i holds an interval [a[i], b[i]] (`a_open`/`b_open`: the end is a root of
    g). `lower[i, c]` / `upper[i, c]`: see `LOWER_COLUMNS` and `UPPER_COLUMNS`.
    `rising[i, 0|1]`: front/back f' sign changes from - to + (minima of f among the roots).
    `start_positive[i, 0|1]`: front/back f' > 0 at the first grid point (with 3 roots, the
    middle one is then a minimum, against the paper's claim (c)). `certain[i]`: the lower
    and upper bounds agree for every order.
    """

    ok: Bool[Array, "3"]
    a: Float[Array, "3"]
    b: Float[Array, "3"]
    a_open: Bool[Array, "3"]
    b_open: Bool[Array, "3"]
    lower: Int[Array, "3 5"]
    upper: Int[Array, "3 3"]
    rising: Int[Array, "3 2"]
    start_positive: Bool[Array, "3 2"]
    certain: Bool[Array, "3"]


def _to_bernstein(n: int) -> np.ndarray:
    """Matrix: ascending monomial coefficients on [0, 1] -> Bernstein coefficients (degree n)."""
    return np.array([[math.comb(i, k) / math.comb(n, k) if k <= i else 0.0 for k in range(n + 1)] for i in range(n + 1)])


def de_casteljau(beta: Float[Array, "... n1"], s) -> tuple:
    """Split Bernstein coefficients (last axis) at parameter s: (left, right) pieces."""
    left, right = [beta[..., 0]], [beta[..., -1]]
    cur = beta
    s = jnp.asarray(s)[..., None]
    for _ in range(beta.shape[-1] - 1):
        cur = (1.0 - s) * cur[..., :-1] + s * cur[..., 1:]
        left.append(cur[..., 0])
        right.append(cur[..., -1])
    return jnp.stack(left, axis=-1), jnp.stack(right[::-1], axis=-1)


def _pieces(beta, a, b, depth):
    """Bernstein coefficients on [0, 1] -> on the 2**depth equal pieces of [a, b]."""
    n = beta.shape[-1] - 1
    _, beta = de_casteljau(beta, a)
    rel = jnp.where(a < 1.0, (b - a) / jnp.where(a < 1.0, 1.0 - a, 1.0), 0.0)
    beta, _ = de_casteljau(beta, jnp.clip(rel, 0.0, 1.0))
    beta = beta[None]
    for _ in range(depth):
        left, right = de_casteljau(beta, 0.5)
        beta = jnp.stack([left, right], axis=1).reshape((-1, n + 1))
    return beta


def bernstein_variations(c: Float[Array, " n1"], a, b, depth: int = DEPTH, c_err=None):
    """Upper bound on the number of distinct roots of the polynomial `c` in (a, b).

    Bernstein coefficients on [0, 1], cut to [a, b] by two de Casteljau splits (stable:
    convex combinations only), then halved `depth` times; the bound is the sum over the
    2**depth pieces of their sign variations (zeros counted as positive, which can only
    add variations) plus exact zeros at the inner piece boundaries.

    With `c_err` (nonnegative coefficients bounding the error of c's coefficients) it also
    returns whether every sign is trusted: each Bernstein coefficient exceeds the same
    construction applied to c_err (all weights are positive, so that bounds its error), plus
    the rounding of the construction itself.
    """
    n = c.shape[0] - 1
    to_bern = jnp.asarray(_to_bernstein(n), c.dtype)
    beta = _pieces(to_bern @ c, a, b, depth)
    pos = beta >= 0
    var = jnp.sum(pos[:, 1:] != pos[:, :-1])
    inner_zero = jnp.sum(beta[1:, 0] == 0)
    count = (var + inner_zero).astype(jnp.int32)
    if c_err is None:
        return count
    bound = _pieces(to_bern @ c_err, a, b, depth)
    rounding = jnp.finfo(c.dtype).eps * 4 * (n + 1) * (depth + 2) * _pieces(to_bern @ jnp.abs(c), a, b, depth)
    return count, jnp.all(jnp.abs(beta) > bound + rounding)


def _sign_changes(v):
    pos = v > 0
    return jnp.sum(pos[1:] != pos[:-1]).astype(jnp.int32), jnp.sum(~pos[:-1] & pos[1:]).astype(jnp.int32), pos[0]


#: Signs of (front f', f'', f''', back f', f'') next to an open left / right end (limits).
_LEFT_SIGNS = jnp.array([False, True, False, False, True])
_RIGHT_SIGNS = jnp.array([True, True, True, True, True])


def taylor_shift(c, a, w):
    """Coefficients of c(a + w u) in u (ascending), for a low degree (a binomial matrix)."""
    n = c.shape[0] - 1
    binom = np.array([[math.comb(j, k) if j >= k else 0 for k in range(n + 1)] for j in range(n + 1)], dtype=np.float64)
    expo = np.array([[max(j - k, 0) for k in range(n + 1)] for j in range(n + 1)])
    apow = jnp.cumprod(jnp.concatenate([jnp.ones(1, c.dtype), jnp.full(n, a, c.dtype)]))  # a^0 .. a^n
    wpow = jnp.cumprod(jnp.concatenate([jnp.ones(1, c.dtype), jnp.full(n, w, c.dtype)]))
    m = jnp.asarray(binom, c.dtype) * apow[expo]  # [j, k]: C(j, k) a^(j-k)
    return wpow * (c @ m)


def _error_bound(cabs0, cabsd, gamma):
    """Coefficients bounding the error of the condition polynomials (see `interval_check`)."""
    return jax.tree_util.tree_map(lambda x0, xd: gamma * xd + (xd - x0), cabs0, cabsd)


def interval_check(h, g, a, b, a_open=False, b_open=False, grid: int = GRID, depth: int = DEPTH, diagnose: bool = False):
    """Lower and upper counts on one interval [a, b] (see the module docstring).

    The polynomials are first moved to the interval, u in [0, 1] for t = a + (b - a) u
    (a positive factor per derivative, so no count changes), which keeps their relative
    precision where g is small compared with its coefficients (thin tubes, grazing rays).
    `certain` needs, besides lower == upper for every order: every sign the counts use above
    a bound on its error, the signs at open ends equal to the known limits, and the lower
    counts consistent with Rolle's theorem (n_{k+1} >= n_k - 1). The error bound is
    `gamma * C(|hl| + dh, |gl| + dg) + (C(|hl| + dh, |gl| + dg) - C(|hl|, |gl|))` with C the
    all-plus `conditions_abs`, dh, dg bounds on the errors of the moved coefficients and
    gamma = `TRUST` machine epsilons: rounding, plus first-order propagation of dh, dg.
    """
    eps = jnp.finfo(g.dtype).eps
    w = b - a
    hl, gl = taylor_shift(h, a, w), taylor_shift(g, a, w)
    dh = 8 * eps * taylor_shift(jnp.abs(h), jnp.abs(a), w)
    dgl = 8 * eps * taylor_shift(jnp.abs(g), jnp.abs(a), w)
    cond = conditions(hl, gl)
    cabs0 = conditions_abs(hl, gl)
    cabsd = conditions_abs(jnp.abs(hl) + dh, jnp.abs(gl) + dgl)
    gamma = eps * TRUST
    err = _error_bound(cabs0, cabsd, gamma)
    j = jnp.arange(grid + 1, dtype=g.dtype)
    u = 0.5 * (1.0 - jnp.cos(jnp.pi * j / grid))
    gv = poly_eval(gl, u)
    s = jnp.sqrt(jnp.maximum(gv, 0.0))
    dg = gamma * poly_eval(jnp.abs(gl), u) + poly_eval(dgl, u)  # bounds the error of g(u)
    ds = jnp.minimum(jnp.sqrt(dg), dg / jnp.maximum(s, 1e-300))  # and so that of s = sqrt(g)
    a1, b1 = poly_eval(cond.a1, u), poly_eval(cond.b1, u)
    a2, b2 = poly_eval(cond.a2, u), poly_eval(cond.b2, u)
    b3 = poly_eval(cond.b3, u)
    A1, A2 = poly_eval(cabsd.a1, u), poly_eval(cabsd.a2, u)
    numerators = (a1 * s - b1, a2 * s - b2, -b3, -a1 * s - b1, -a2 * s - b2)
    err1 = poly_eval(err.a1, u) * s + poly_eval(err.b1, u) + A1 * ds
    err2 = poly_eval(err.a2, u) * s + poly_eval(err.b2, u) + A2 * ds
    errors = (err1, err2, poly_eval(err.b3, u), err1, err2)
    grid_trusted = jnp.all(jnp.stack([jnp.all(jnp.abs(v) > e) for v, e in zip(numerators, errors)]))
    counts = [_sign_changes(v) for v in numerators]
    lower = jnp.stack([c[0] for c in counts])
    rising = jnp.stack([counts[0][1], counts[3][1]])
    start_positive = jnp.stack([counts[0][2], counts[3][2]])
    ups = [bernstein_variations(p, 0.0, 1.0, depth, pe) for p, pe in ((cond.p1, err.p1), (cond.p2, err.p2), (cond.b3, err.b3))]
    upper = jnp.stack([x[0] for x in ups])
    bern_trusted = jnp.stack([x[1] for x in ups])
    first = jnp.stack([v[0] > 0 for v in numerators])
    last = jnp.stack([v[-1] > 0 for v in numerators])
    ends = jnp.all(jnp.where(a_open, first == _LEFT_SIGNS, True)) & jnp.all(jnp.where(b_open, last == _RIGHT_SIGNS, True))
    rolle = (lower[1] >= lower[0] - 1) & (lower[2] >= lower[1] - 1) & (lower[4] >= lower[3] - 1) & (lower[2] >= lower[4] - 1)
    agree = (lower[0] + lower[3] == upper[0]) & (lower[1] + lower[4] == upper[1]) & (lower[2] == upper[2])
    certain = agree & grid_trusted & jnp.all(bern_trusted) & ends & rolle
    if diagnose:  # which test made an interval uncertain
        return {"agree": agree, "grid_trusted": grid_trusted, "bernstein_trusted": bern_trusted, "ends": ends, "rolle": rolle}
    return lower, upper, rising, start_positive, certain


def check_polys(h: Float[Array, "3"], g: Float[Array, "5"], grid: int = GRID, depth: int = DEPTH, iterations: int = G_ITERATIONS) -> Check:
    """Checker for one case given h and g (ray space, ascending coefficients)."""
    roots, valid = g_roots(g, iterations)
    a, b, a_open, b_open, ok = real_intervals(g, roots, valid)
    per = jax.vmap(lambda aa, bb, ao, bo: interval_check(h, g, aa, bb, ao, bo, grid, depth))
    lower, upper, rising, start_positive, certain = per(a, b, a_open, b_open)
    zero = jnp.zeros_like
    lower = jnp.where(ok[:, None], lower, zero(lower))
    upper = jnp.where(ok[:, None], upper, zero(upper))
    rising = jnp.where(ok[:, None], rising, zero(rising))
    return Check(ok=ok, a=a, b=b, a_open=a_open & ok, b_open=b_open & ok, lower=lower, upper=upper, rising=rising, start_positive=start_positive & ok[:, None], certain=certain | ~ok)


def check_case(origin: Float[Array, "3"], direction: Float[Array, "3"], control: Float[Array, "3 3"], control_radius: Float[Array, "3"], grid: int = GRID, depth: int = DEPTH, iterations: int = G_ITERATIONS) -> Check:
    """Checker for one (ray, quadratic sub-segment) case, through the kernel's `ray_space`."""
    q, r, _, _, _ = ray_space(origin, direction, control, control_radius)
    h, g = g_coefficients(q, r)
    return check_polys(h, g, grid, depth, iterations)


@functools.partial(jax.jit, static_argnames=("grid", "depth", "iterations"))
def check_batch(origin, direction, control, control_radius, grid: int = GRID, depth: int = DEPTH, iterations: int = G_ITERATIONS) -> Check:
    """`check_case` over a batch (leading axis), jitted."""
    return jax.vmap(lambda o, d, c, r: check_case(o, d, c, r, grid, depth, iterations))(origin, direction, control, control_radius)


def check_cases(cases, grid: int = GRID, depth: int = DEPTH, iterations: int = G_ITERATIONS) -> Check:
    """`check_case` over a batch of `Cases`."""
    return check_batch(jnp.asarray(cases.origin), jnp.asarray(cases.direction), jnp.asarray(cases.control), jnp.asarray(cases.control_radius), grid=grid, depth=depth, iterations=iterations)
