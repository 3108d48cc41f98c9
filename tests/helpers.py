"""Independent references for the tests (plain numpy float64, sharing no kernel code)."""

from __future__ import annotations

import numpy as np
from scipy.optimize import minimize_scalar


def bezier2(ctrl, t):
    t = np.asarray(t, np.float64)[..., None] if np.ndim(ctrl) > 1 else np.asarray(t, np.float64)
    s = 1 - t
    return s * s * ctrl[0] + 2 * s * t * ctrl[1] + t * t * ctrl[2]


def sphere_entry(o, d, centre, radius):
    """Front entry distance of the ray into each sphere (inf where missed); d unit."""
    w = np.asarray(centre) - o
    proj = w @ d
    disc = radius**2 - (np.sum(w * w, -1) - proj**2)
    return np.where(disc >= 0, proj - np.sqrt(np.maximum(disc, 0)), np.inf)


def clearance(o, d, ctrl, rad, n=4001):
    """min over t of (distance of the ray's line to p(t)) - |r(t)|: < 0 where the line enters."""
    t = np.linspace(0, 1, n)
    p = bezier2(ctrl, t)
    r = np.abs(bezier2(rad, t))
    w = p - o
    perp = w - np.outer(w @ d, d)
    return float(np.min(np.linalg.norm(perp, axis=1) - r))


def quadratic_tube_entry(o, d, ctrl, rad, n=4001):
    """Nearest front entry (distance, t) of a ray starting outside the quadratic tube.

    Dense sampling of t, then bounded scalar minimisation around the best sample; both
    ends are kept as candidates (end spheres).
    """
    o, d = np.asarray(o, np.float64), np.asarray(d, np.float64)
    d = d / np.linalg.norm(d)
    t = np.linspace(0, 1, n)
    f = sphere_entry(o, d, bezier2(ctrl, t), np.abs(bezier2(rad, t)))
    if not np.isfinite(f).any():
        return np.inf, np.nan
    k = int(np.argmin(f))
    fun = lambda s: float(sphere_entry(o, d, bezier2(ctrl, s)[None], np.abs(bezier2(rad, s)))[0])  # noqa: E731
    lo, hi = t[max(k - 1, 0)], t[min(k + 1, n - 1)]
    res = minimize_scalar(fun, bounds=(lo, hi), method="bounded", options={"xatol": 1e-13})
    best = min([(f[k], t[k]), (res.fun, res.x), (fun(0.0), 0.0), (fun(1.0), 1.0)])
    return best


def random_quadratics(rng, n, curved=1.0):
    ctrl = rng.normal(0, 1, (n, 3, 3))
    ctrl[:, 1] = 0.5 * (ctrl[:, 0] + ctrl[:, 2]) + curved * (ctrl[:, 1] - 0.5 * (ctrl[:, 0] + ctrl[:, 2]))
    rad = rng.uniform(0.1, 0.5, (n, 3))
    return ctrl, rad


def rays_at(rng, ctrl, rad, spread=0.4, dist=6.0):
    """One ray per quadratic, from `dist` away, aimed near a random curve point."""
    n = ctrl.shape[0]
    t = rng.uniform(0, 1, n)
    target = np.stack([bezier2(ctrl[i], t[i]) for i in range(n)]) + rng.normal(0, spread, (n, 3))
    d = rng.normal(0, 1, (n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return target - dist * d, d


def directional_differences(fn, args, k, v, h, smooth_tol=1e-2):
    """Central difference of `fn(*args) (n, m)` along `v` in argument `k`, and which of the n
    rows are smooth at the step h: their forward and backward differences agree to
    `smooth_tol` of their size (a jump of the winner or a hit flipping within +-h fails it)."""
    plus, minus = list(args), list(args)
    plus[k], minus[k] = args[k] + h * v, args[k] - h * v
    f0, fp, fm = (np.asarray(fn(*a), np.float64) for a in (args, plus, minus))
    fwd, bwd = (fp - f0) / h, (f0 - fm) / h
    central = (fp - fm) / (2 * h)
    size = np.abs(central) + 1e-3 * np.median(np.abs(central)) + 1e-12
    return central, np.all(np.abs(fwd - bwd) <= smooth_tol * size, axis=1)


def relative_errors(a, b):
    """Per row: |a - b| / max(|b|, 1e-3 median |b|) over the row's components (norms)."""
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    nb = np.linalg.norm(b, axis=1)
    floor = 1e-3 * np.median(nb) + 1e-300
    return np.linalg.norm(a - b, axis=1) / np.maximum(nb, floor)
