"""Noise of polylines: a robust per-streamline estimate, and a penalised smoother.

**Estimate** (`noise_sigma`). Tracking noise is white from point to point; the shape is
smooth. The filter `r_k = -x_{k-2}/2 + 2 x_{k-1} - 3 x_k + 2 x_{k+1} - x_{k+2}/2` (the second
difference minus the mean of its two neighbours) is zero on every cubic, so on a smooth
curve sampled at a step much below its radius of curvature it keeps only the noise: for
white noise of standard deviation `sigma` per coordinate, `r` has standard deviation
`sqrt(17.5) sigma`. The estimate is `1.4826 median|r| / sqrt(17.5)` over all coordinates
of a streamline's interior points (the median ignores the few points at sharp turns).
Streamlines of fewer than 5 points get 0.

**Smoother** (`smooth`). Whittaker-Henderson: per streamline and coordinate,
`y = argmin |x - y|^2 + lam |D2 y|^2` (D2 second differences), a banded linear system
(all streamlines of a set in one `scipy.linalg.solve_banded` call, no penalty across
streamlines). `lam` per streamline is the largest of `LAMBDAS` whose residual stays within
the noise (RMS of `x - y` per coordinate at most `sigma`): the discrepancy principle, so a
clean streamline is left (nearly) as it is.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .._polylines import Polylines

#: Standard deviation of the filter output per unit of white noise: sqrt(1/4 + 4 + 9 + 4 + 1/4).
FILTER_GAIN = float(np.sqrt(17.5))
MAD_TO_SIGMA = 1.4826
#: The fit follows the noise when the tolerance is below this many noise standard deviations
#: (a noisy point lies about sqrt(2) sigma from the true curve, the farthest of a few hundred
#: about 3.5 sigma).
NOISE_FACTOR = 3.0
#: Smoothing weights tried per streamline (the equivalent kernel spans about lam^(1/4) points each side).
LAMBDAS = (0.25, 1.0, 4.0, 16.0, 64.0, 256.0, 1024.0)


def _flat(polylines: Polylines):
    x = np.concatenate(polylines.points)
    start = np.r_[0, np.cumsum(polylines.counts)]
    return x, start


def noise_sigma(polylines: Polylines) -> np.ndarray:
    """Robust noise standard deviation per coordinate, one per polyline `(T,)`."""
    x, start = _flat(polylines)
    n = len(x)
    tube = np.repeat(np.arange(len(polylines)), polylines.counts)
    k = np.arange(n)
    inner = (k - start[tube] >= 2) & (start[tube + 1] - 1 - k >= 2)
    c = np.flatnonzero(inner)
    r = -0.5 * x[c - 2] + 2 * x[c - 1] - 3 * x[c] + 2 * x[c + 1] - 0.5 * x[c + 2]
    vals = np.abs(r).reshape(-1)
    owner = np.repeat(tube[c], 3)
    return MAD_TO_SIGMA * grouped_median(vals, owner, len(polylines)) / FILTER_GAIN


def grouped_median(values: np.ndarray, owner: np.ndarray, n_groups: int) -> np.ndarray:
    """Median of `values` per group `owner` (ids in [0, n_groups)), 0 for an empty group:
    one sort for all groups (by group, then value: one float key, the values scaled into
    [0, 1/2) so that groups never mix)."""
    out = np.zeros(n_groups)
    if not len(values):
        return out
    lo, span = float(values.min()), float(values.max() - values.min())
    key = owner + (0.5 * (values - lo) / span if span > 0 else 0.0)
    order = np.argsort(key)
    values, owner = values[order], owner[order]
    first = np.searchsorted(owner, np.arange(n_groups), side="left")
    count = np.searchsorted(owner, np.arange(n_groups), side="right") - first
    has = count > 0
    lo_i = np.minimum(first + (count - 1) // 2, len(values) - 1)
    hi_i = np.minimum(first + count // 2, len(values) - 1)
    out[has] = 0.5 * (values[lo_i] + values[hi_i])[has]
    return out


def _whittaker(x: np.ndarray, start: np.ndarray, lam: np.ndarray) -> np.ndarray:
    """Solve (I + lam D2^T D2) y = x for every streamline at once (per-point `lam`, banded)."""
    from scipy.linalg import solve_banded

    n = len(x)
    tube = np.repeat(np.arange(len(start) - 1), np.diff(start))
    k = np.arange(n)
    # Rows j of D2 (x_{j-1} - 2 x_j + x_{j+1}) exist for interior points of each streamline.
    row = (k - start[tube] >= 1) & (start[tube + 1] - 1 - k >= 1)
    w = np.r_[0.0, np.where(row, lam, 0.0), 0.0]  # weight of the D2 row centred at each point, padded
    # Row j contributes w_j (1, -2, 1)^T (1, -2, 1) at (j-1, j, j+1).
    diag = 1.0 + w[:-2] + 4 * w[1:-1] + w[2:]
    off1 = -2.0 * (w[1:-1] + w[2:])  # (i, i+1)
    off2 = w[2:]  # (i, i+2)
    ab = np.zeros((5, n))
    ab[2] = diag
    ab[1, 1:] = off1[:-1]
    ab[0, 2:] = off2[:-2]
    ab[3, :-1] = off1[:-1]
    ab[4, :-2] = off2[:-2]
    return solve_banded((2, 2), ab, x)


def smooth(polylines: Polylines, sigma: np.ndarray | None = None) -> tuple[Polylines, np.ndarray]:
    """Whittaker-smoothed polylines (positions only; radius and value kept) and the weight
    `lam` chosen per polyline (0 where the noise estimate is 0). See the module docstring."""
    sigma = noise_sigma(polylines) if sigma is None else np.asarray(sigma, np.float64)
    x, start = _flat(polylines)
    counts = polylines.counts
    tube = np.repeat(np.arange(len(polylines)), counts)
    best = x.copy()
    chosen = np.zeros(len(polylines))
    for lam in LAMBDAS:
        y = _whittaker(x, start, np.full(len(x), lam))
        rms = np.sqrt(np.bincount(tube, weights=((x - y) ** 2).sum(1), minlength=len(polylines)) / (3 * counts))
        ok = (sigma > 0) & (rms <= sigma)
        take = ok[tube]
        best[take] = y[take]
        chosen[ok] = lam
    pts = tuple(best[start[k] : start[k + 1]] for k in range(len(polylines)))
    return dataclasses.replace(polylines, points=pts), chosen  # radius, scalars and header kept
