"""Data reduction under an error bound: few Hermite nodes per polyline, every point within tolerance.

`fit(polylines, tol)`:

1. **Tolerance** per input point: `tau_k = tol` (absolute) or `tol * r_k` (`relative=True`,
   relative to the point's radius). A point is within tolerance when its distance to the
   fitted centre curve and its radius error are both `<= tau_k` (definitions in
   `tubejax.fit._measure`).
2. **Nodes** (`_select`, vectorised over all tubes of a piece): span counts from a node
   density guess, adjusted by what each fit's worst error predicts, then spans still
   above tolerance split at their middle point; every node set is fitted by
   `_linear.fit_chains` (Gauss-Newton on tangent-distance residuals, banded normal
   equations).
3. **Never above tolerance silently**: a tube that does not reach the tolerance within
   `max_rounds` falls back to Catmull-Rom through every point (exact at the points). The
   result is measured on the tubes as stored (`dtype`) by `tubejax.fit.measure`'s kernel
   (`_measure`); a tube then above tolerance gets the offending spans split and is refitted
   (`REPAIR_ROUNDS`), then falls back; whatever is
   still above (a tolerance below the storage precision) is counted in `points_above` and
   flagged in `summary()` and by a warning.

Large inputs are fitted in pieces of about `CHUNK_POINTS` points (`chunks`, `fit_chunk`;
the pieces' arrays stay in cache); the command line streams files through `fit_chunk`,
and `_stream` spreads the chunks over worker processes.

Consecutive segments of a tube share their node, so node counts are honest: a tube of `n`
nodes has `n - 1` segments.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import replace
from typing import Iterable, Iterator

import numpy as np

from .._model import Tubes, catmull_rom_tangents
from .._model import concatenate as concatenate_tubes
from .._polylines import Polylines
from ._measure import KEYS, measure_flat, power
from ._noise import NOISE_FACTOR, grouped_median, noise_sigma
from ._noise import smooth as smooth_polylines
from ._result import Reduction
from ._scalars import carry
from ._select import Batch, FitConfig, State, balance, top_down

#: Weights use tolerances no smaller than this fraction of the tube's median tolerance
#: (a zero radius with a relative tolerance must not give an infinite weight).
WEIGHT_FLOOR = 1e-3

#: Input points per piece of work: every array of a fit is linear in it, and pieces of this
#: size keep the fitter's arrays in cache (a 310,000-point chunk fitted whole ran 1.6x slower).
CHUNK_POINTS = 50_000


def tolerances(polylines: Polylines, tol: float, relative: bool = False) -> tuple:
    """Per-point tolerance arrays: `tol`, or `tol * radius` when `relative`."""
    if not np.isfinite(tol) or tol < 0:
        raise ValueError(f"tolerance must be finite and >= 0, got {tol}")
    if relative:
        return tuple(tol * r for r in polylines.radii())
    return tuple(np.full(len(p), float(tol)) for p in polylines.points)


class NoiseWarning(UserWarning):
    """The tolerance is below a few times the estimated noise of the input."""


#: Warn when at least this fraction of the polylines is noisy (a short streamline's noise
#: estimate scatters: a few of thousands above the bar are no reason to warn).
NOISY_FRACTION = 0.01


def _median_tolerance(taus) -> np.ndarray:
    """Median tolerance of each polyline (one sort for all)."""
    counts = np.array([len(t) for t in taus])
    return grouped_median(np.concatenate(taus), np.repeat(np.arange(len(taus)), counts), len(taus))


def noise_message(noisy: np.ndarray, taus, sigma: np.ndarray) -> str:
    med = _median_tolerance(taus)
    return (
        f"tolerance below {NOISE_FACTOR:g}x the estimated noise in {int(noisy.sum())} of {len(med)} polylines "
        f"(noise sigma median {float(np.median(sigma[noisy])):.3g}, tolerance median {float(np.median(med[noisy])):.3g}): "
        "the fit follows the noise, with many nodes; smooth first (--smooth) or raise the tolerance"
    )


def check_noise(taus, sigma: np.ndarray, smoothed: bool, warn: bool = True, stacklevel: int = 3) -> np.ndarray:
    """Polylines whose median tolerance is below `NOISE_FACTOR` times their noise estimate;
    warns (`NoiseWarning`) when they are at least `NOISY_FRACTION` of all, the input is not
    smoothed and `warn`."""
    med = _median_tolerance(taus)
    noisy = (med > 0) & (med < NOISE_FACTOR * sigma)  # a zero tolerance asks for the points exactly, noise or not
    if noisy.mean() >= NOISY_FRACTION and not smoothed and warn:
        warnings.warn(noise_message(noisy, taus, sigma), NoiseWarning, stacklevel=stacklevel)
    return noisy


def _batch(polylines: Polylines, radii, taus) -> Batch:
    x = np.column_stack([np.concatenate(polylines.points), np.concatenate(radii)]).astype(np.float64)
    tau = np.concatenate(taus)
    start = np.r_[0, np.cumsum(polylines.counts)]
    owner = np.repeat(np.arange(len(polylines)), polylines.counts)
    positive = tau > 0
    med = grouped_median(tau[positive], owner[positive], len(polylines))
    med = np.where(np.bincount(owner[positive], minlength=len(polylines)) > 0, med, 1.0)
    floor = np.repeat(np.maximum(WEIGHT_FLOOR * med, 1e-12), polylines.counts)
    return Batch(x, 1.0 / np.maximum(tau, floor), tau, start)


def _chains(batch: Batch, state: State, fallback: np.ndarray) -> dict:
    """Node arrays (concatenated, tube order) of the fitted tubes, Catmull-Rom through every
    point for the `fallback` tubes. Returns dict of position, tangent, radius,
    radius_tangent and `counts` (nodes per tube)."""
    node = state.node.copy()
    value, tangent = state.value.copy(), state.tangent.copy()
    for k in np.flatnonzero(fallback):
        rows = slice(batch.start[k], batch.start[k + 1])
        node[rows] = True
        value[rows] = batch.x[rows]
        tangent[rows] = catmull_rom_tangents(batch.x[rows])
    rows = np.flatnonzero(node)
    counts = np.add.reduceat(node, batch.start[:-1]).astype(int)
    v, d = value[rows], tangent[rows]
    return dict(position=v[:, :3], tangent=d[:, :3], radius=np.maximum(v[:, 3], 0.0), radius_tangent=d[:, 3], counts=counts)


def measure_chains(batch: Batch, chains: dict, dtype, tubes: np.ndarray) -> dict:
    """`distance`, `radius_error`, `segment`, `t` (flat, the points of `tubes` in order) of
    the batch's points against the chains as stored in `dtype` (`_measure`, float64)."""
    stored = {k: np.asarray(chains[k], dtype).astype(np.float64) for k in KEYS}
    counts = chains["counts"]
    node_start = np.r_[0, np.cumsum(counts)[:-1]]
    n_seg = counts[tubes] - 1
    first = np.repeat(node_start[tubes] - np.r_[0, np.cumsum(n_seg)[:-1]], n_seg) + np.arange(int(n_seg.sum()))  # left node of each segment
    ends = lambda k: (stored[k][first], stored[k][first + 1])  # noqa: E731
    cpos = power(ends("position")[0], ends("tangent")[0], ends("position")[1], ends("tangent")[1])
    crad = power(ends("radius")[0], ends("radius_tangent")[0], ends("radius")[1], ends("radius_tangent")[1])
    rows = batch.rows(tubes)
    return measure_flat(cpos, crad, np.r_[0, np.cumsum(n_seg)[:-1]], n_seg, batch.x[rows, :3], batch.x[rows, 3], batch.counts[tubes])


def _colors(polylines: Polylines, counts: np.ndarray, meas: dict, value_range=None) -> np.ndarray | None:
    """Least-squares Hermite colour `(nodes, 2, 3)` (value, tangent) of every chain at the
    points' measured parameters; values normalised over `value_range` (default: the
    polylines' own range)."""
    if polylines.value is None:
        return None
    # One colour-map call for all points (a polyline set of one line holding every value).
    every = Polylines((np.zeros((polylines.num_points, 3)),), None, (np.concatenate(polylines.value),))
    lo, hi = value_range if value_range is not None else (None, None)
    cols = every.colors(vmin=lo, vmax=hi)[0]
    from ._scalars import fit_node_attribute

    value, tangent = fit_node_attribute(counts, polylines.counts, meas, cols)
    return np.stack([value, tangent], axis=1)


def _assemble(polylines, chains, meas, taus, dtype, method, seconds, value_range=None) -> Reduction:
    counts = chains["counts"]
    nodes = np.arange(int(counts.sum()))
    is_last = np.zeros(len(nodes), bool)
    is_last[np.cumsum(counts) - 1] = True
    segs = np.stack([nodes[~is_last], nodes[~is_last] + 1], axis=1)
    colors = _colors(polylines, counts, meas, value_range)
    col = ctan = None
    if colors is not None:
        col, ctan = colors[:, 0], colors[:, 1]
    tubes = Tubes.from_arrays(chains["position"], chains["radius"], chains["tangent"], chains["radius_tangent"], segs, col, ctan, dtype=dtype)
    cut = np.cumsum(polylines.counts)[:-1]
    return Reduction(tubes, counts - 1, counts, tuple(np.split(meas["distance"], cut)), tuple(np.split(meas["radius_error"], cut)), tuple(taus), method=method, seconds=seconds)


def _above(batch: Batch, meas: dict) -> np.ndarray:
    """Per point: above its tolerance by the measurement."""
    return (meas["distance"] > batch.tau) | (meas["radius_error"] > batch.tau)


def fit_chunk(polylines: Polylines, taus, *, prune: bool = True, config: FitConfig = FitConfig(), dtype=np.float32, value_range=None) -> Reduction:
    """`fit` of one chunk of polylines with given per-point tolerances `taus` (no noise
    check, no smoothing); colours from values over `value_range` (default: the chunk's).
    Fitted in pieces of about `CHUNK_POINTS` points (the tubes are independent; smaller
    arrays stay in cache)."""
    t_start = time.perf_counter()
    parts = [_fit_piece(polylines.subset(idx), tuple(taus[k] for k in idx), prune=prune, config=config, dtype=dtype, value_range=value_range) for idx in chunks(polylines)]
    return concatenate(parts, method="fit", seconds=time.perf_counter() - t_start)


def _fit_piece(polylines: Polylines, taus, *, prune: bool, config: FitConfig, dtype, value_range) -> Reduction:
    """`fit_chunk` of one piece."""
    t_start = time.perf_counter()
    batch = _batch(polylines, polylines.radii(), taus)
    state = State(batch)
    owner = np.repeat(np.arange(len(polylines)), batch.counts)
    some_tolerance = np.bincount(owner, weights=batch.tau > 0, minlength=len(polylines)) > 0
    trivial = (batch.counts <= 2) | ~some_tolerance  # exact, or only exact will do
    todo = np.flatnonzero(~trivial)
    left, rounds = balance(batch, state, todo, config, prune)
    failed, more = top_down(batch, state, left, replace(config, max_rounds=config.max_rounds - rounds))
    rounds += more
    fallback = trivial.copy()
    fallback[left[failed]] = True
    chains = _chains(batch, state, fallback)
    seconds = time.perf_counter() - t_start
    everything = np.arange(len(polylines))
    meas = measure_chains(batch, chains, dtype, everything)
    # Repair: a tube above tolerance as measured (the fitter's own errors are taken in each
    # point's span only) gets its offending spans split and is refitted; after
    # `REPAIR_ROUNDS` it falls back to Catmull-Rom through every point.
    repaired = np.zeros(len(polylines), bool)
    for attempt in range(REPAIR_ROUNDS + 1):
        above = _above(batch, meas)
        bad = (np.bincount(owner, weights=above, minlength=len(polylines)) > 0) & ~fallback
        if not bad.any():
            break
        repaired |= bad
        tubes = np.flatnonzero(bad)
        if attempt < REPAIR_ROUNDS:
            _split_measured(batch, state, above & bad[owner])
            again, _ = top_down(batch, state, tubes, config)
            fallback[tubes[again]] = True
        else:
            fallback |= bad
        chains = _chains(batch, state, fallback)
        fixed = measure_chains(batch, chains, dtype, tubes)
        rows = batch.rows(tubes)
        for key, value in fixed.items():
            meas[key][rows] = value
    result = carry(_assemble(polylines, chains, meas, taus, dtype, "fit", seconds, value_range), polylines, meas)  # scalars and header
    result.info.update(rounds=rounds, fallback_tubes=int(fallback.sum()), repaired_tubes=int(repaired.sum()))
    return result


#: Split-and-refit rounds for tubes the final measurement finds above tolerance.
REPAIR_ROUNDS = 2


def _split_measured(batch: Batch, state: State, above: np.ndarray) -> None:
    """Add the middle point of every span holding a point flagged `above` (a tube's last
    point belongs to its last span)."""
    node_rows = np.flatnonzero(state.node)
    rows = np.flatnonzero(above)
    left = np.searchsorted(node_rows, rows, side="right") - 1
    left -= np.isin(rows, batch.start[1:] - 1)  # a tube's last point: its last span
    left = np.unique(left)
    a, b = node_rows[left], node_rows[left + 1]
    ok = b - a >= 2
    state.node[(a + b)[ok] // 2] = True


def chunks(polylines: Polylines, points: int | None = None) -> Iterator[np.ndarray]:
    """Consecutive tube index ranges of about `points` (default `CHUNK_POINTS`) input points each."""
    points = CHUNK_POINTS if points is None else points
    ends = np.cumsum(polylines.counts)
    first = 0
    while first < len(polylines):
        last = int(np.searchsorted(ends, (ends[first - 1] if first else 0) + points, side="left"))
        last = min(max(last, first) + 1, len(polylines))
        yield np.arange(first, last)
        first = last


def concatenate(parts: Iterable[Reduction], *, method: str, seconds: float) -> Reduction:
    """One `Reduction` from per-chunk ones (tubes renumbered, in order)."""
    parts = list(parts)
    if len(parts) == 1:
        r = parts[0]
        r.method, r.seconds = method, seconds
        return r
    out = concatenate_tubes([p.tubes for p in parts])
    info = {}
    for p in parts:
        for k, v in p.info.items():
            if isinstance(v, (int, np.integer)) and not isinstance(v, bool):
                info[k] = info.get(k, 0) + int(v)
            elif k == "value_max_error":
                info[k] = {n: max(e, info.get(k, {}).get(n, 0.0)) for n, e in v.items()}
    join = lambda name: tuple(a for p in parts for a in getattr(p, name))  # noqa: E731
    return Reduction(
        tubes=out,
        segments_per_tube=np.concatenate([p.segments_per_tube for p in parts]),
        nodes_per_tube=np.concatenate([p.nodes_per_tube for p in parts]),
        distance=join("distance"),
        radius_error=join("radius_error"),
        tolerance=join("tolerance"),
        method=method,
        seconds=seconds,
        info=info,
    )


def fit(
    polylines: Polylines,
    tol: float,
    *,
    relative: bool = False,
    prune: bool = True,
    max_rounds: int | None = None,
    config: FitConfig = FitConfig(),
    progress: bool = False,
    dtype=np.float32,
    smooth: bool = False,
) -> Reduction:
    """Fit Hermite tubes with few nodes to `polylines`, every point within `tol`.

    `tol` is absolute (units of the points) or, with `relative=True`, a fraction of each
    point's radius. Returns a `Reduction` (tubes in `dtype`, counts, per-point errors
    measured on the returned tubes); check `within_tolerance` / `summary()`.
    `max_rounds` overrides `config.max_rounds` (splitting rounds before a tube falls back).

    Noise: each polyline's noise is estimated (`noise_sigma`); where the tolerance is below
    `NOISE_FACTOR` times it, a `NoiseWarning` says so (the fit then follows the noise, with
    many nodes). `smooth=True` first smooths the polylines (`_noise.smooth`, a penalised
    least-squares fit within the noise); the tolerance then holds for the smoothed points,
    which the `Reduction` measures against (`info["raw_max_distance"]`: the largest
    distance of an input point as given).
    """
    from dataclasses import replace

    t_start = time.perf_counter()
    taus = tolerances(polylines, tol, relative)
    sigma = noise_sigma(polylines)
    noisy = check_noise(taus, sigma, smooth)
    if polylines.radius is None:  # one default radius for the whole set, not one per piece
        polylines = replace(polylines, radius=polylines.radii())
    raw = polylines
    if smooth:
        polylines, _ = smooth_polylines(polylines, sigma)
    if max_rounds is not None:
        config = replace(config, max_rounds=int(max_rounds))
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=polylines.num_points, desc="fit", unit="pt", unit_scale=True, leave=False)
    parts = []
    value_range = None
    if polylines.value is not None:
        allv = np.concatenate(polylines.value)
        value_range = (float(allv.min()), float(allv.max()))
    for idx in chunks(polylines):
        part = fit_chunk(polylines.subset(idx), tuple(taus[k] for k in idx), prune=prune, config=config, dtype=dtype, value_range=value_range)
        parts.append(part)
        if bar is not None:
            bar.update(part.input_points)
            bar.set_postfix(reduction=f"{sum(p.input_points for p in parts) / max(sum(p.num_nodes for p in parts), 1):.1f}x", max_err=f"{max(p.max_distance for p in parts):.3g}")
    if bar is not None:
        bar.close()
    result = concatenate(parts, method="fit", seconds=time.perf_counter() - t_start)
    result.info.update(tolerance=float(tol), relative=bool(relative), noise_sigma_median=float(np.median(sigma)), noisy_tubes=int(noisy.sum()), smoothed=bool(smooth))
    if smooth:
        from ._baselines import measure

        result.info["raw_max_distance"] = measure(result.tubes, raw).max_distance
    if not result.within_tolerance:
        warnings.warn(result.summary(), RuntimeWarning, stacklevel=2)
    return result
