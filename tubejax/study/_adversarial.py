"""Adversarial search for counterexamples: maximise a smooth root-count surrogate.

A case is parametrised in ray space (the ray is the x axis) by the 3x3 control points q
and the 3 control radii r of the sub-segment: 12 numbers, normalised inside by their
largest magnitude (the claims are invariant under similarity transforms, so this loses
nothing). The surrogate of the number of roots of F (one of front f', f'', f''' through
their numerators `A_k S - B_k`) on [0, 1] is a soft count of sign changes between
neighbouring samples,

    sum_j w_j w_{j+1} relu(-tanh(F_j / s) tanh(F_{j+1} / s))      (a smooth relu),

with w_j = sigmoid(g(t_j) / tau) (only where g > 0) and s a small fraction of the median
|F| where g > 0 (held constant in the gradient). `kind` weights by the ends: "open" asks g < 0 at both t = 0
and t = 1 (an interval with two open ends), "half_open" at least at one, "any" neither.
optimistix's BFGS maximises it from many seeds at once (vmap); the results are then
counted exactly (`_certified`) and the kernel is checked on them (`_reference`).
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx

from .._intersect import g_coefficients, ray_space
from .._poly import poly_eval
from ._cases import Cases, ray_space_case
from ._certified import count_cases, require_x64
from ._conditions import conditions
from ._distributions import sample

#: Targets: the numerator whose sign changes are counted.
TARGETS = ("front1", "front2", "front3")
KINDS = ("any", "half_open", "open")


def _unpack(theta):
    theta = theta / jnp.max(jnp.abs(theta))
    return theta[:9].reshape(3, 3), theta[9:]


def surrogate(theta, target: str = "front3", kind: str = "any", samples: int = 96, sharpness: float = 0.05, tau: float = 1e-3):
    """Smooth count of the sign changes of `target` where g > 0 (see module docstring)."""
    q, r = _unpack(theta)
    h, g = g_coefficients(q, r)
    c = conditions(h, g)
    t = (jnp.arange(samples) + 0.5) / samples
    gv = poly_eval(g, t)
    s = jnp.sqrt(jnp.maximum(gv, 0.0))
    num = {
        "front1": poly_eval(c.a1, t) * s - poly_eval(c.b1, t),
        "front2": poly_eval(c.a2, t) * s - poly_eval(c.b2, t),
        "front3": -poly_eval(c.b3, t),
    }[target]
    gscale = jax.lax.stop_gradient(jnp.max(jnp.abs(gv)) + 1e-30)
    w = jax.nn.sigmoid(gv / (tau * gscale))
    # A robust scale (median |F| where g > 0): F is singular at the interval ends.
    scale = jax.lax.stop_gradient(jnp.nanmedian(jnp.where(w > 0.5, jnp.abs(num), jnp.nan)) + 1e-300)
    scale = jnp.where(jnp.isfinite(scale), scale, 1.0)
    v = jnp.tanh(num / (sharpness * scale))
    # Only opposite signs count: -v_j v_{j+1} through a smooth ReLU (near-zero F gives 0).
    x = -v[:-1] * v[1:]
    soft = jnp.sum(w[:-1] * w[1:] * 0.5 * (x + jnp.sqrt(x * x + 1e-4)))
    out0 = jax.nn.sigmoid(-poly_eval(g, 0.0) / (tau * gscale))
    out1 = jax.nn.sigmoid(-poly_eval(g, 1.0) / (tau * gscale))
    weight = {"any": 1.0, "half_open": out0 + out1 - out0 * out1, "open": out0 * out1}[kind]
    return soft * weight


def margin(theta, target: str = "front3", kind: str = "any", penalty: float = 10.0):
    """Distance of the nearest non-real root pair of P (P1 for f', P2 for f'', B3 for
    the third derivative) to the part of [0, 1] where g > 0: zero when two new real
    roots appear there.

    Minimising it pushes a complex-conjugate pair of P onto the real axis inside a g > 0
    interval (roots already real do not count), which is how a root count grows; `kind`
    adds a penalty unless g < 0 at both ends ("open") or at one end ("half_open").
    """
    q, r = _unpack(theta)
    h, g = g_coefficients(q, r)
    c = conditions(h, g)
    p = {"front1": c.p1, "front2": c.p2, "front3": c.b3}[target]
    p = p / jnp.max(jnp.abs(p))
    z = jnp.roots(p[::-1], strip_zeros=False)
    x, y = z.real, jnp.abs(z.imag)
    gscale = jax.lax.stop_gradient(jnp.max(jnp.abs(g)) + 1e-30)
    gx = poly_eval(g, jnp.clip(x, 0.0, 1.0)) / gscale
    relu = jax.nn.relu
    cost = y**2 + penalty * (relu(-x) ** 2 + relu(x - 1.0) ** 2 + relu(-gx) ** 2)
    cost = jnp.where(y > 1e-10, cost, jnp.inf)
    g0, g1 = poly_eval(g, 0.0) / gscale, poly_eval(g, 1.0) / gscale
    ends = {"any": 0.0, "half_open": relu(jnp.minimum(g0, g1) + 1e-3) ** 2, "open": relu(g0 + 1e-3) ** 2 + relu(g1 + 1e-3) ** 2}[kind]
    best = jnp.min(cost)
    return jnp.where(jnp.isfinite(best), best, 1e3) + penalty * ends


class SearchResult(eqx.Module):
    """Optimised parameters (ray space) per seed, their surrogate values, and solver status."""

    theta: jax.Array
    value: jax.Array
    steps: jax.Array
    ok: jax.Array


def _seeds(key, n, distributions):
    """Ray-space parameters of sampled cases of the given distributions (n per distribution)."""
    thetas = []
    for i, dist in enumerate(distributions):
        cs = sample(dist, jax.random.fold_in(key, i), n)
        q, r, _, _, _ = jax.vmap(ray_space)(cs.origin, cs.direction, cs.control, cs.control_radius)
        thetas.append(jnp.concatenate([q.reshape(n, 9), r], axis=1))
    return jnp.concatenate(thetas)


#: Relative sizes and number per size of the random probes around each optimum.
PROBES = (1e-9, 1e-6, 1e-3)
PROBES_EACH = 2

#: Continuation: BFGS runs with ever sharper sign functions (a smooth start, then a count).
SHARPNESS = (0.5, 0.15, 0.05)


def optimise(theta0, target="front3", kind="any", max_steps=300, objective="margin") -> SearchResult:
    """BFGS (optimistix) from every row of theta0 (vmapped). `objective` "margin" minimises
    `margin` (value reported: minus the margin); "count" maximises the soft count
    `surrogate`, with continuation over `SHARPNESS` (value: the sharpest soft count)."""
    solver = optx.BFGS(rtol=1e-7, atol=1e-9)

    def one(th):
        steps, ok = 0, True
        if objective == "margin":
            fn = lambda x, _: margin(x, target, kind)  # noqa: E731
            sol = optx.minimise(fn, solver, th, max_steps=max_steps, throw=False)
            ok = sol.result == optx.RESULTS.successful
            return sol.value, -margin(sol.value, target, kind), sol.stats["num_steps"], ok
        for sharp in SHARPNESS:
            fn = lambda x, _, sharp=sharp: -surrogate(x, target, kind, sharpness=sharp)  # noqa: E731
            sol = optx.minimise(fn, solver, th, max_steps=max_steps, throw=False)
            th = sol.value
            steps = steps + sol.stats["num_steps"]
            ok = ok & (sol.result == optx.RESULTS.successful)
        return th, surrogate(th, target, kind, sharpness=SHARPNESS[-1]), steps, ok

    theta, value, steps, ok = jax.jit(jax.vmap(one))(theta0)
    return SearchResult(theta=theta, value=value, steps=steps, ok=ok)


def adversarial_search(seed: int = 0, seeds_per_distribution: int = 8, distributions=("axial", "hotroom", "varying_radius", "end_spheres", "uniform"), targets=TARGETS, kinds=KINDS, max_steps=300, objective="margin") -> dict:
    """Hunt for counterexamples from many seeds; returns a JSON-ready summary.

    For each (target, kind): the surrogate before and after optimisation, and the exact
    counts of the best results (certified), with any violation of the claims on an
    interval of the requested kind. `cases` collects every optimised case (ray space,
    as world cases along +x) for case files.
    """
    require_x64()
    from ._reference import kernel_errors
    from ._tally import BOUNDS

    key = jax.random.key(seed)
    theta0 = _seeds(key, seeds_per_distribution, distributions)
    runs, all_cases, labels = [], [], []
    for target in targets:
        for kind in kinds:
            res = optimise(theta0, target, kind, max_steps, objective)
            if objective == "margin":
                before = jax.vmap(lambda th: -margin(th, target, kind))(theta0)
            else:
                before = jax.vmap(lambda th: surrogate(th, target, kind, sharpness=SHARPNESS[-1]))(theta0)
            # The margin stops at a tangency (a double root); probe around each optimum
            # with small random relative perturbations, which cross it about half the time.
            theta = np.asarray(res.theta)
            rng = np.random.default_rng([seed, len(runs)])
            probes = [theta] + [theta * (1.0 + eps * rng.standard_normal(theta.shape)) for eps in PROBES for _ in range(PROBES_EACH)]
            q, r = jax.vmap(_unpack)(jnp.asarray(np.concatenate(probes)))
            cases = ray_space_case(np.asarray(q), np.asarray(r))
            counts = count_cases(cases.origin, cases.direction, cases.control, cases.control_radius)
            errs = kernel_errors(cases, iterations=40, tol=1e-6)
            best = []
            for i in np.argsort(-np.asarray(res.value))[:2]:
                best.append({"surrogate": float(res.value[i]), "exact": counts[i].as_dict(), "kernel_error_iterations_40": float(errs["error"][i])})
            # Most roots of the target on an interval of the requested kind, over all probes.
            most, most_at = -1, 0
            for i, cc in enumerate(counts):
                for iv in cc.intervals:
                    closed = int(not iv.open0) + int(not iv.open1)
                    if (kind == "open" and closed != 0) or (kind == "half_open" and closed != 1):
                        continue
                    if iv.count(target[:-1], int(target[-1])) > most:
                        most, most_at = iv.count(target[:-1], int(target[-1])), i
            if most >= 0:
                best.append({"most_roots_on_kind": most, "exact": counts[most_at].as_dict(), "kernel_error_iterations_40": float(errs["error"][most_at])})
            viol = 0
            max_count = 0
            for cc in counts:
                for iv in cc.intervals:
                    closed = int(not iv.open0) + int(not iv.open1)
                    if kind == "open" and closed != 0 or kind == "half_open" and closed != 1:
                        continue
                    n = iv.count(target[:-1], int(target[-1]))
                    max_count = max(max_count, n)
                    viol += n > BOUNDS[target]
            runs.append(
                {
                    "target": target,
                    "kind": kind,
                    "seeds": int(theta0.shape[0]),
                    "cases_counted": len(counts),
                    "objective": objective,
                    "surrogate_before_max": float(jnp.max(before)),
                    "surrogate_after_max": float(jnp.max(res.value)),
                    "solver_successful": int(jnp.sum(res.ok)),
                    "max_exact_count_on_kind": int(max_count),
                    "bound": BOUNDS[target],
                    "violating_intervals_on_kind": int(viol),
                    "kernel_wrong_hits_iterations_40": int(np.sum(errs["wrong"])),
                    "best": best,
                }
            )
            all_cases.append(cases)
            labels += [f"adversarial {target} {kind} seed {i}" for i in range(len(cases))]
    from ._cases import concat

    return {"runs": runs, "cases": concat(all_cases), "labels": labels}


__all__ = ["surrogate", "optimise", "adversarial_search", "SearchResult", "Cases"]
