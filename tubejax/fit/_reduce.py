"""Data reduction under an error bound: few Hermite nodes per polyline, every point within tolerance.

`fit(polylines, tol)`:

1. **Tolerance** per input point: `tau_k = tol` (absolute) or `tol * r_k` (`relative=True`,
   relative to the point's radius). A point is within tolerance when its distance to the
   fitted centre curve and its radius error are both `<= tau_k` (definitions in
   `tubejax.fit._measure`).
2. **Nodes** (`_select`, vectorised over all tubes of a chunk): split spans above tolerance
   at their middle point, then merge nodes that are not needed; every node set is fitted
   by `_linear.fit_chains` (Gauss-Newton on tangent-distance residuals, block-tridiagonal
   normal equations).
3. **Never above tolerance silently**: a tube that does not reach the tolerance within
   `max_rounds` falls back to Catmull-Rom through every point (exact at the points). The
   result is measured on the tubes as stored (`dtype`) by `tubejax.fit.measure`'s kernel
   (`_measure`); a tube then above tolerance gets the offending spans split and is refitted
   (`REPAIR_ROUNDS`), then falls back; whatever is
   still above (a tolerance below the storage precision) is counted in `points_above` and
   flagged in `summary()` and by a warning.

Large inputs are processed in chunks of about `CHUNK_POINTS` points (`fit_chunks` yields
one `Reduction` per chunk; the command line streams files through it).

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
from .._polylines import Polylines
from ._measure import chain_segments, measure_many
from ._noise import NOISE_FACTOR, noise_sigma
from ._noise import smooth as smooth_polylines
from ._result import Reduction
from ._select import Batch, FitConfig, State, balance, top_down

#: Weights use tolerances no smaller than this fraction of the tube's median tolerance
#: (a zero radius with a relative tolerance must not give an infinite weight).
WEIGHT_FLOOR = 1e-3

#: Input points per chunk of work (bounds the memory of one fit; every array is linear in it).
CHUNK_POINTS = 200_000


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


def noise_message(noisy: np.ndarray, taus, sigma: np.ndarray) -> str:
    med = np.array([float(np.median(t)) for t in taus])
    return (
        f"tolerance below {NOISE_FACTOR:g}x the estimated noise in {int(noisy.sum())} of {len(med)} polylines "
        f"(noise sigma median {float(np.median(sigma[noisy])):.3g}, tolerance median {float(np.median(med[noisy])):.3g}): "
        "the fit follows the noise, with many nodes; smooth first (--smooth) or raise the tolerance"
    )


def check_noise(taus, sigma: np.ndarray, smoothed: bool, warn: bool = True, stacklevel: int = 3) -> np.ndarray:
    """Polylines whose median tolerance is below `NOISE_FACTOR` times their noise estimate;
    warns (`NoiseWarning`) when they are at least `NOISY_FRACTION` of all, the input is not
    smoothed and `warn`."""
    med = np.array([float(np.median(t)) for t in taus])
    noisy = (med > 0) & (med < NOISE_FACTOR * sigma)  # a zero tolerance asks for the points exactly, noise or not
    if noisy.mean() >= NOISY_FRACTION and not smoothed and warn:
        warnings.warn(noise_message(noisy, taus, sigma), NoiseWarning, stacklevel=stacklevel)
    return noisy


def _batch(polylines: Polylines, radii, taus) -> Batch:
    x = np.concatenate([np.c_[p, r] for p, r in zip(polylines.points, radii)])
    tau = np.concatenate(taus)
    start = np.r_[0, np.cumsum(polylines.counts)]
    med = np.array([float(np.median(t[t > 0])) if np.any(t > 0) else 1.0 for t in taus])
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


def measure_chains(polylines: Polylines, radii, chains: dict, dtype) -> list[dict]:
    """Per tube: `distance`, `radius_error`, `segment`, `t` of every input point against the
    chains as stored in `dtype` (`_measure`, float64)."""
    stored = {k: np.asarray(chains[k], dtype).astype(np.float64) for k in ("position", "tangent", "radius", "radius_tangent")}
    starts = np.r_[0, np.cumsum(chains["counts"])]
    probs = []
    for k, (p, r) in enumerate(zip(polylines.points, radii)):
        sl = slice(starts[k], starts[k + 1])
        probs.append(dict(segments=chain_segments(*(stored[key][sl] for key in ("position", "tangent", "radius", "radius_tangent"))), points=p, radii=r))
    return measure_many(probs)


def _colors(polylines: Polylines, counts: np.ndarray, meas: list[dict], value_range=None) -> np.ndarray | None:
    """Least-squares Hermite colour `(nodes, 2, 3)` (value, tangent) of every chain at the
    points' measured parameters; values normalised over `value_range` (default: the
    polylines' own range)."""
    cols = polylines.colors() if value_range is None else polylines.colors(vmin=value_range[0], vmax=value_range[1])
    if cols is None:
        return None
    from types import SimpleNamespace

    from ._linear import fit_attribute

    node_start = np.r_[0, np.cumsum(counts)[:-1]]
    tube = np.repeat(np.arange(len(counts)), polylines.counts)
    span = node_start[tube] + np.concatenate([m["segment"] for m in meas])
    lay = SimpleNamespace(span=span, tube=tube, node_tube=np.repeat(np.arange(len(counts)), counts), node_start=node_start, node_count=counts)
    n = int(counts.sum())
    value, tangent = fit_attribute(lay, np.concatenate([m["t"] for m in meas]), np.concatenate(cols), np.ones(len(span)), np.zeros((n, 3)), np.zeros((n, 3)), ridge=1e-6)
    return np.stack([value, tangent], axis=1)


def _assemble(polylines, radii, chains, meas, taus, dtype, method, seconds, value_range=None) -> Reduction:
    counts = chains["counts"]
    starts = np.r_[0, np.cumsum(counts)[:-1]]
    segs = np.concatenate([np.stack([s + np.arange(n - 1), s + np.arange(1, n)], axis=1) for s, n in zip(starts, counts)])
    colors = _colors(polylines, counts, meas, value_range)
    col = ctan = None
    if colors is not None:
        col, ctan = colors[:, 0], colors[:, 1]
    tubes = Tubes.from_arrays(chains["position"], chains["radius"], chains["tangent"], chains["radius_tangent"], segs, col, ctan, dtype=dtype)
    return Reduction.measured(tubes, counts - 1, counts, meas, taus, method=method, seconds=seconds)


def _above(meas, taus) -> np.ndarray:
    return np.array([bool(((m["distance"] > t) | (m["radius_error"] > t)).any()) for m, t in zip(meas, taus)])


def fit_chunk(polylines: Polylines, taus, *, prune: bool = True, config: FitConfig = FitConfig(), dtype=np.float32, value_range=None) -> Reduction:
    """`fit` of one chunk of polylines with given per-point tolerances `taus` (no noise
    check, no smoothing); colours from values over `value_range` (default: the chunk's)."""
    t_start = time.perf_counter()
    radii = polylines.radii()
    batch = _batch(polylines, radii, taus)
    state = State(batch)
    trivial = (batch.counts <= 2) | np.array([not np.any(t > 0) for t in taus])  # exact, or only exact will do
    todo = np.flatnonzero(~trivial)
    left, rounds = balance(batch, state, todo, config, prune)
    failed, more = top_down(batch, state, left, replace(config, max_rounds=config.max_rounds - rounds))
    rounds += more
    fallback = trivial.copy()
    fallback[left[failed]] = True
    chains = _chains(batch, state, fallback)
    seconds = time.perf_counter() - t_start
    meas = measure_chains(polylines, radii, chains, dtype)
    # Repair: a tube above tolerance as measured (the fitter's own errors are taken in each
    # point's span only) gets its offending spans split and is refitted; after
    # `REPAIR_ROUNDS` it falls back to Catmull-Rom through every point.
    repaired = np.zeros(len(polylines), bool)
    for attempt in range(REPAIR_ROUNDS + 1):
        bad = _above(meas, taus) & ~fallback
        if not bad.any():
            break
        repaired |= bad
        if attempt < REPAIR_ROUNDS:
            _split_measured(batch, state, meas, taus, np.flatnonzero(bad))
            again, _ = top_down(batch, state, np.flatnonzero(bad), config)
            fallback[np.flatnonzero(bad)[again]] = True
        else:
            fallback |= bad
        chains = _chains(batch, state, fallback)
        fixed = measure_chains(polylines.subset(np.flatnonzero(bad)), [radii[k] for k in np.flatnonzero(bad)], _subset_chains(chains, bad), dtype)
        for k, m in zip(np.flatnonzero(bad), fixed):
            meas[k] = m
    result = _assemble(polylines, radii, chains, meas, taus, dtype, "fit", seconds, value_range)
    result.info.update(rounds=rounds, fallback_tubes=int(fallback.sum()), repaired_tubes=int(repaired.sum()))
    return result


#: Split-and-refit rounds for tubes the final measurement finds above tolerance.
REPAIR_ROUNDS = 2


def _split_measured(batch: Batch, state: State, meas: list[dict], taus, tubes: np.ndarray) -> None:
    """Add the middle point of every span holding a measured point above tolerance."""
    for k in tubes:
        rows = np.arange(batch.start[k], batch.start[k + 1])
        above = (meas[k]["distance"] > taus[k]) | (meas[k]["radius_error"] > taus[k])
        nodes = rows[state.node[rows]]
        span = np.searchsorted(nodes, rows[above], side="right") - 1
        span = np.unique(np.minimum(span, len(nodes) - 2))
        a, b = nodes[span], nodes[span + 1]
        ok = b - a >= 2
        state.node[(a + b)[ok] // 2] = True


def _subset_chains(chains: dict, which: np.ndarray) -> dict:
    starts = np.r_[0, np.cumsum(chains["counts"])]
    rows = np.concatenate([np.arange(starts[k], starts[k + 1]) for k in np.flatnonzero(which)])
    out = {k: chains[k][rows] for k in ("position", "tangent", "radius", "radius_tangent")}
    out["counts"] = chains["counts"][which]
    return out


def chunks(polylines: Polylines, points: int = CHUNK_POINTS) -> Iterator[np.ndarray]:
    """Consecutive tube index ranges of about `points` input points each."""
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
    tubes = [p.tubes for p in parts]
    offs = np.cumsum([0] + [t.num_nodes for t in tubes[:-1]])
    cat = lambda name: None if getattr(tubes[0], name) is None else np.concatenate([np.asarray(getattr(t, name)) for t in tubes])  # noqa: E731
    seg = np.concatenate([np.asarray(t.segments) + o for t, o in zip(tubes, offs)])
    out = Tubes.from_arrays(cat("position"), cat("radius"), cat("tangent"), cat("radius_tangent"), seg, cat("color"), cat("color_tangent"), dtype=np.asarray(tubes[0].position).dtype)
    info = {}
    for p in parts:
        for k, v in p.info.items():
            if isinstance(v, (int, np.integer)) and not isinstance(v, bool):
                info[k] = info.get(k, 0) + int(v)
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
