"""Data reduction under an error bound: few Hermite nodes per polyline, every point within tolerance.

`fit(polylines, tol)`:

1. **Tolerance** per input point: `tau_k = tol` (absolute) or `tol * r_k` (`relative=True`,
   relative to the point's radius). A point is within tolerance when its distance to the
   fitted centre curve and its radius error are both `<= tau_k` (definitions in
   `tubejax.fit._measure`).
2. **Frame**: each tube is fitted in its own frame (centred, scaled to a half-extent of 1),
   so float32 is enough and one set of solver constants serves every scale.
3. **Split and refit** (top-down): the nodes start at input points (`idx`), first the two
   end points; fit (`_lsq.fit_chain`, batched over tubes, bucketed by node and point
   counts); measure; if the fit is still converging (worst error halved since the last fit
   with as many nodes) fit again, else cut every span of input points (between consecutive
   node indices) that holds a point above tolerance into 2, 4 or 8 equal pieces
   (`refine_indices`, by the fourth root of error over tolerance) and restart from a chain
   through the input points at the nodes (`node_chain`, chord-length tangents); repeat.
   Spans by input order stay well defined however a coarse fit lies (a fit far from the
   data can fold back; a warm start would keep the fold).
4. **Prune** (bottom-up, `prune=True`): first remove every second node while the
   tolerance holds (`_coarsen`), then try removing single interior nodes, easiest first
   (lowest error on its two segments), refit, keep a removal if every point is still within
   tolerance; a tube stops after `prune_failures` failed trials in a row.
5. **Never above tolerance silently**: a tube that does not reach the tolerance within
   `max_rounds`, or would need as many nodes as points, falls back to Catmull-Rom through
   every point (exact at the points). The result is measured once more on the tubes as
   returned (stored dtype); any tube then above tolerance also falls back, and whatever is
   still above (a tolerance below the storage precision) is counted in `points_above` and
   flagged in `summary()` and by a warning.

Consecutive segments of a tube share their node, so node counts are honest: a tube of `n`
nodes has `n - 1` segments.
"""

from __future__ import annotations

import time
import warnings

import jax.numpy as jnp
import numpy as np

from .._model import Tubes, catmull_rom_tangents
from .._polylines import Polylines
from ._batch import fit_many, measure_many
from ._lsq import FitConfig
from ._measure import chain_segments
from ._result import Reduction

#: Weights use tolerances no smaller than this fraction of the tube's median tolerance
#: (a zero radius with a relative tolerance must not give an infinite weight).
WEIGHT_FLOOR = 1e-3

KEYS = ("position", "tangent", "radius", "radius_tangent")

#: A fit that cut its worst error to below this fraction of the previous fit's (same node
#: count) is still converging: it gets up to `MAX_CONTINUE` more fits before nodes are added.
CONTINUE_GAIN, MAX_CONTINUE = 0.5, 3


def tolerances(polylines: Polylines, tol: float, relative: bool = False) -> tuple:
    """Per-point tolerance arrays: `tol`, or `tol * radius` when `relative`."""
    if not np.isfinite(tol) or tol < 0:
        raise ValueError(f"tolerance must be finite and >= 0, got {tol}")
    if relative:
        return tuple(tol * r for r in polylines.radii())
    return tuple(np.full(len(p), float(tol)) for p in polylines.points)


def frame(points: np.ndarray) -> tuple[np.ndarray, float]:
    """Centre and scale of a tube's own frame (half the largest bounding-box extent)."""
    lo, hi = points.min(0), points.max(0)
    scale = 0.5 * float(np.max(hi - lo))
    return 0.5 * (lo + hi), (scale if scale > 0 else 1.0)


def catmull_rom_chain(points: np.ndarray, radii: np.ndarray) -> dict:
    """Chain with a node at every point and Catmull-Rom tangents (exact at the points)."""
    return dict(position=points.copy(), tangent=catmull_rom_tangents(points), radius=radii.copy(), radius_tangent=catmull_rom_tangents(radii[:, None])[:, 0])


def chord_tangents(points: np.ndarray, radii: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Shared node tangents (dp/du, dr/du) for a chain through `points` whose spans differ in length.

    Uniform Catmull-Rom gives a node between a short and a long span a tangent as long as
    their mean, which loops on the short side. Here the direction is the three-point
    derivative under chord-length parameters and the length is the harmonic mean of the two
    chords (at most twice the shorter); the radius tangent follows the same parameter scale.
    Equal spans give uniform Catmull-Rom.
    """
    if len(points) < 3:
        return catmull_rom_tangents(points), catmull_rom_tangents(radii[:, None])[:, 0]
    d = np.diff(points, axis=0)
    dr = np.diff(radii)
    h = np.maximum(np.linalg.norm(d, axis=1), 1e-12)  # chords
    a, b = h[:-1], h[1:]
    w = (b / (a + b))[:, None]
    direction = w * d[:-1] / a[:, None] + (1 - w) * d[1:] / b[:, None]  # dp/ds, chord length s
    rate = w[:, 0] * dr[:-1] / a + (1 - w[:, 0]) * dr[1:] / b
    length = 2 * a * b / (a + b)  # ds/du at the node
    tan = np.concatenate([d[:1], direction * length[:, None], d[-1:]])
    rtan = np.concatenate([dr[:1], rate * length, dr[-1:]])
    return tan, rtan


def node_chain(points: np.ndarray, radii: np.ndarray) -> dict:
    """Chain through `points` (a subset of the input) with `chord_tangents`: the refit's start."""
    tan, rtan = chord_tangents(points, radii)
    return dict(position=points.copy(), tangent=tan, radius=radii.copy(), radius_tangent=rtan)


def _hermite_and_derivative(a0, d0, a1, d1, t):
    t2, t3 = t * t, t * t * t
    val = (2 * t3 - 3 * t2 + 1) * a0 + (t3 - 2 * t2 + t) * d0 + (-2 * t3 + 3 * t2) * a1 + (t3 - t2) * d1
    der = (6 * t2 - 6 * t) * a0 + (3 * t2 - 4 * t + 1) * d0 + (-6 * t2 + 6 * t) * a1 + (3 * t2 - 2 * t) * d1
    return val, der


def merge_chain(chain: dict, i: int) -> dict:
    """Remove interior node `i`; its neighbours' tangents grow towards the merged segment's."""
    n = len(chain["position"])
    new = {}
    for key_v, key_d in (("position", "tangent"), ("radius", "radius_tangent")):
        v, d = chain[key_v].copy(), chain[key_d].copy()
        d[i - 1] = d[i - 1] * (2.0 if i - 1 == 0 else 1.5)
        d[i + 1] = d[i + 1] * (2.0 if i + 1 == n - 1 else 1.5)
        new[key_v] = np.delete(v, i, axis=0)
        new[key_d] = np.delete(d, i, axis=0)
    return new


#: Most pieces one refinement splits a span into.
MAX_PIECES = 8


def refine_indices(idx: np.ndarray, ratio: np.ndarray) -> np.ndarray:
    """Node indices (into the input points) with more nodes in every span above tolerance.

    Span `i` holds the points between nodes `idx[i]` and `idx[i + 1]` (by input order, so the
    spans are well defined however the fitted curve lies). A cubic's error falls like the
    fourth power of its length, so a span whose worst error is `rho` tolerances is cut into
    `rho^(1/4)` pieces rounded up to a power of two (at least 2, at most `MAX_PIECES`), of
    equal point count: a coarse start reaches the needed node count in a few rounds, and
    pruning removes any excess. Powers of two keep the nodes on a dyadic grid of the input
    points, so removing a node can restore the parent span exactly (an exactly-Hermite input
    is recovered with its own nodes). Equal pieces, not cuts at the worst point: the chain's
    nodes share one tangent, and neighbouring spans of very different lengths (5 and 15
    points, alternating) made the refit fold where equal ones did not (measured on a helix).
    """
    new = []
    for lo, hi in zip(idx[:-1], idx[1:]):
        rho = float(ratio[lo : hi + 1].max())
        if hi - lo < 2 or rho <= 1.0:
            continue
        pieces = min(MAX_PIECES, 1 << max(1, int(np.ceil(np.log2(rho) / 4))), hi - lo)
        new.extend(int(round(x)) for x in np.linspace(lo, hi, pieces + 1)[1:-1])
    if not new and ratio.max() > 1.0:  # bad points only on nodes of 1-point spans: nothing to split
        return np.arange(len(ratio))
    return np.unique(np.r_[idx, new]).astype(int)


def _uniform_chain(points, radii, n) -> dict:
    idx = np.unique(np.round(np.linspace(0, len(points) - 1, n)).astype(int))
    return catmull_rom_chain(points[idx], radii[idx])


class _Tube:
    """Working state of one tube in its own frame."""

    def __init__(self, points, radii, tau):
        self.center, self.scale = frame(points)
        self.points = (points - self.center) / self.scale
        self.radii = radii / self.scale
        self.tau = tau / self.scale
        med = float(np.median(self.tau)) if np.any(self.tau > 0) else 1.0
        self.weight = 1.0 / np.maximum(self.tau, max(WEIGHT_FLOOR * med, 1e-12))
        self.idx = np.array([0, len(points) - 1])  # input points the nodes started from
        self.chain = node_chain(self.points[self.idx], self.radii[self.idx])
        self.meas = None
        self.fallback = False
        self.last = None  # (node count, worst ratio) of the previous fit
        self.continued = 0

    def problem(self, chain=None):
        return dict(chain=self.chain if chain is None else chain, points=self.points, radii=self.radii, weight=self.weight)

    def ratio(self, meas) -> np.ndarray:
        err = np.maximum(meas["distance"], meas["radius_error"])
        safe = np.where(self.tau > 0, self.tau, 1.0)
        return np.where(self.tau > 0, err / safe, np.where(err > 0, np.inf, 0.0))

    def use_catmull_rom(self):
        self.chain = catmull_rom_chain(self.points, self.radii)
        self.fallback = True


def _measure(tubes: list[_Tube], chains: list[dict], dtype) -> list[dict]:
    probs = [dict(segments=chain_segments(*(c[k] for k in KEYS)), points=t.points, radii=t.radii) for t, c in zip(tubes, chains)]
    return measure_many(probs, dtype)


def _fit(tubes: list[_Tube], chains: list[dict], config, dtype) -> list[dict]:
    out = fit_many([t.problem(c) for t, c in zip(tubes, chains)], config, dtype)
    fitted = []
    for t, c, (ch, _) in zip(tubes, chains, out):
        if not all(np.all(np.isfinite(ch[k])) for k in KEYS):  # a failed solve: restart from Catmull-Rom
            ch = _uniform_chain(t.points, t.radii, len(c["position"]))
        fitted.append(ch)
    return fitted


def _bar(progress, total, desc):
    if not progress:
        return None
    from tqdm.auto import tqdm

    return tqdm(total=total, desc=desc, unit="tube", leave=False)


def fit(
    polylines: Polylines,
    tol: float,
    *,
    relative: bool = False,
    prune: bool = True,
    prune_failures: int = 2,
    max_rounds: int = 24,
    config: FitConfig = FitConfig(),
    progress: bool = False,
    dtype=np.float32,
) -> Reduction:
    """Fit Hermite tubes with few nodes to `polylines`, every point within `tol`.

    `tol` is absolute (units of the points) or, with `relative=True`, a fraction of each
    point's radius. Returns a `Reduction` (tubes in `dtype`, counts, per-point errors
    measured on the returned tubes); check `within_tolerance` / `summary()`.
    """
    t_start = time.perf_counter()
    compute = jnp.zeros(()).dtype  # float64 when JAX x64 is on, else float32
    taus = tolerances(polylines, tol, relative)
    tubes = [_Tube(p, r, tau) for p, r, tau in zip(polylines.points, polylines.radii(), taus)]
    pending = []
    for t in tubes:
        if len(t.points) <= 2 or not np.any(t.tau > 0):
            t.use_catmull_rom()  # two points: exact; zero tolerance: only exact will do
        else:
            pending.append(t)
    bar = _bar(progress, len(tubes), "fit")
    if bar is not None:
        bar.update(len(tubes) - len(pending))
    rounds = 0
    while pending and rounds < max_rounds:
        rounds += 1
        chains = _fit(pending, [t.chain for t in pending], config, compute)
        meas = _measure(pending, chains, compute)
        still = []
        for t, ch, m in zip(pending, chains, meas):
            t.chain, t.meas = ch, m
            ratio = t.ratio(m)
            worst = float(ratio.max())
            if worst <= 1.0:
                continue
            # Still converging (worst error down by more than `CONTINUE_GAIN` since the last fit
            # with this node count): keep iterating before adding nodes.
            n = len(ch["position"])
            if t.last is not None and t.last[0] == n and worst < CONTINUE_GAIN * t.last[1] and t.continued < MAX_CONTINUE:
                t.last, t.continued = (n, worst), t.continued + 1
                still.append(t)
                continue
            t.last, t.continued = (n, worst), 0
            grown = refine_indices(t.idx, ratio)
            if len(grown) >= len(t.points):
                t.use_catmull_rom()
                continue
            # Restart from a chain through the input points at the nodes: a fit far from
            # the data (a coarse chain on a helix) can fold, and a warm start would keep the fold.
            t.idx = grown
            t.chain = node_chain(t.points[grown], t.radii[grown])
            t.meas, t.last = None, (len(t.chain["position"]), np.inf)
            still.append(t)
        if bar is not None:
            bar.update(len(pending) - len(still))
        pending = still
    for t in pending:  # out of rounds
        t.use_catmull_rom()
    if bar is not None:
        bar.update(len(pending))
        bar.close()

    prune_rounds = prune_accepted = 0
    if prune:
        prune_rounds, prune_accepted = _prune(tubes, config, compute, prune_failures, progress)

    seconds = time.perf_counter() - t_start
    result = assemble(polylines, tubes, taus, dtype, method="fit", seconds=seconds)
    repaired = _repair(result, polylines, tubes, taus, dtype)
    result.info.update(
        rounds=rounds,
        prune_rounds=prune_rounds,
        prune_removed=prune_accepted,
        fallback_tubes=int(sum(t.fallback for t in tubes)),
        repaired_tubes=repaired,
        tolerance=float(tol),
        relative=bool(relative),
    )
    if not result.within_tolerance:
        warnings.warn(result.summary(), RuntimeWarning, stacklevel=2)
    return result


def _every_second(chain: dict) -> dict:
    """Warm start without every second interior node: the kept nodes of the fitted chain, with
    tangents scaled to the merged spans (x2 where both neighbouring spans merge; exact for a
    curve that the finer chain had subdivided at span midpoints)."""
    n = len(chain["position"])
    keep = np.unique(np.r_[np.arange(0, n, 2), n - 1])
    scale = np.full(len(keep), 2.0)
    if n % 2 == 0:  # the last span is not merged
        scale[-1], scale[-2] = 1.0, 1.5
    return {k: chain[k][keep] * (scale[:, None] if chain[k].ndim == 2 and "tangent" in k else scale if "tangent" in k else 1.0) for k in KEYS}


def _coarsen(tubes: list[_Tube], config, compute) -> tuple[int, int]:
    """Remove every second interior node at once while every point stays within tolerance.

    Undoes in one refit per level what a split into 4 or 8 pieces may have overshot (the
    refinement's nodes lie on a dyadic grid of the input points, so the kept nodes are the
    previous level's). Returns (rounds, nodes removed).
    """
    active = [t for t in tubes if not t.fallback and len(t.chain["position"]) >= 4]
    rounds = removed = 0
    while active:
        rounds += 1
        keep = [np.unique(np.r_[t.idx[::2], t.idx[-1]]) for t in active]
        trial = [_every_second(t.chain) for t in active]
        fitted = _fit(active, trial, config, compute)
        meas = _measure(active, fitted, compute)
        # Close but not yet within (a tight tolerance): one more fit, as in the refinement.
        again = [j for j, (t, m) in enumerate(zip(active, meas)) if 1.0 < t.ratio(m).max() < 8.0]
        if again:
            refit = _fit([active[j] for j in again], [fitted[j] for j in again], config, compute)
            for j, ch, m in zip(again, refit, _measure([active[j] for j in again], refit, compute)):
                fitted[j], meas[j] = ch, m
        nxt = []
        for t, k, ch, m in zip(active, keep, fitted, meas):
            if t.ratio(m).max() <= 1.0:
                removed += len(t.idx) - len(k)
                t.idx, t.chain, t.meas = k, ch, m
                if len(k) >= 4:
                    nxt.append(t)
        active = nxt
    return rounds, removed


def _prune(tubes: list[_Tube], config, compute, max_failures, progress) -> tuple[int, int]:
    """Bottom-up node removal; returns (rounds, nodes removed).

    First `_coarsen`; then one trial per tube and round: every tube proposes its easiest
    untried interior node (lowest error ratio on the two segments beside it); a tube stops
    after `max_failures` failed trials in a row.
    """
    rounds, removed = _coarsen(tubes, config, compute)
    active = [t for t in tubes if not t.fallback and len(t.chain["position"]) > 2]
    missing = [t for t in active if t.meas is None]
    if missing:
        for t, m in zip(missing, _measure(missing, [t.chain for t in missing], compute)):
            t.meas = m
    tried = {id(t): set() for t in active}
    failures = {id(t): 0 for t in active}
    bar = None
    if progress and active:
        from tqdm.auto import tqdm

        bar = tqdm(desc="prune", unit="round", leave=False)
    while active:
        proposals = []
        for t in active:
            n = len(t.chain["position"])
            ratio = t.ratio(t.meas)
            seg = t.meas["segment"]
            local = [(ratio[(seg == i - 1) | (seg == i)].max(initial=0.0), i) for i in range(1, n - 1) if i not in tried[id(t)]]
            if local:
                proposals.append((t, min(local)[1]))
        if not proposals:
            break
        rounds += 1
        trial = [merge_chain(t.chain, i) for t, i in proposals]
        fitted = _fit([t for t, _ in proposals], trial, config, compute)
        meas = _measure([t for t, _ in proposals], fitted, compute)
        for (t, i), ch, m in zip(proposals, fitted, meas):
            if t.ratio(m).max() <= 1.0:
                t.chain, t.meas = ch, m
                t.idx = np.delete(t.idx, i)
                tried[id(t)] = {j - 1 if j > i else j for j in tried[id(t)]}  # indices shift
                failures[id(t)] = 0
                removed += 1
            else:
                tried[id(t)].add(i)
                failures[id(t)] += 1
        active = [t for t in active if len(t.chain["position"]) > 2 and failures[id(t)] < max_failures]
        if bar is not None:
            bar.update(1)
            bar.set_postfix(removed=removed)
    if bar is not None:
        bar.close()
    return rounds, removed


def _colors(polylines: Polylines, tubes: list[_Tube], meas: list[dict]) -> list[np.ndarray] | None:
    """Least-squares Hermite colour per chain at the points' measured parameters (numpy)."""
    cols = polylines.colors()
    if cols is None:
        return None
    out = []
    for t, m, c in zip(tubes, meas, cols):
        n = len(t.chain["position"])
        s, tt = m["segment"], m["t"]
        t2, t3 = tt * tt, tt * tt * tt
        basis = np.stack([2 * t3 - 3 * t2 + 1, t3 - 2 * t2 + tt, -2 * t3 + 3 * t2, t3 - t2], axis=1)
        a = np.zeros((len(tt), 2 * n))
        rows = np.arange(len(tt))
        for b, col in enumerate((2 * s, 2 * s + 1, 2 * s + 2, 2 * s + 3)):
            a[rows, col] += basis[:, b]
        sol = np.linalg.lstsq(a, c, rcond=None)[0]
        out.append(sol.reshape(n, 2, 3))
    return out


def assemble(polylines: Polylines, tubes: list[_Tube], taus, dtype, *, method: str, seconds: float) -> Reduction:
    """Denormalise the chains into one `Tubes` (in `dtype`) and measure it as stored."""
    pos, tan, rad, rtan, segs = [], [], [], [], []
    offset = 0
    for t in tubes:
        c = t.chain
        n = len(c["position"])
        pos.append(c["position"] * t.scale + t.center)
        tan.append(c["tangent"] * t.scale)
        rad.append(np.maximum(c["radius"] * t.scale, 0.0))
        rtan.append(c["radius_tangent"] * t.scale)
        segs.append(np.stack([offset + np.arange(n - 1), offset + np.arange(1, n)], axis=1))
        offset += n
    cat = np.concatenate
    stored = [np.asarray(a, dtype).astype(np.float64) for a in (cat(pos), cat(tan), cat(rad), cat(rtan))]
    counts = np.array([len(t.chain["position"]) for t in tubes])
    starts = np.r_[0, np.cumsum(counts)[:-1]]
    compute = jnp.zeros(()).dtype
    # Measure the stored numbers (in each tube's frame, as the fitter sees them).
    probs = []
    for t, s0, n in zip(tubes, starts, counts):
        sl = slice(s0, s0 + n)
        ch = [(stored[0][sl] - t.center) / t.scale, stored[1][sl] / t.scale, stored[2][sl] / t.scale, stored[3][sl] / t.scale]
        probs.append(dict(segments=chain_segments(*ch), points=t.points, radii=t.radii))
    meas = measure_many(probs, compute)
    colors = _colors(polylines, tubes, meas)
    col = ctan = None
    if colors is not None:
        col, ctan = cat([c[:, 0] for c in colors]), cat([c[:, 1] for c in colors])
    tubes_out = Tubes.from_arrays(stored[0], stored[2], stored[1], stored[3], cat(segs), col, ctan, dtype=dtype)
    return Reduction(
        tubes=tubes_out,
        segments_per_tube=counts - 1,
        nodes_per_tube=counts,
        distance=tuple(m["distance"] * t.scale for m, t in zip(meas, tubes)),
        radius_error=tuple(m["radius_error"] * t.scale for m, t in zip(meas, tubes)),
        tolerance=tuple(taus),
        method=method,
        seconds=seconds,
    )


def _repair(result: Reduction, polylines, tubes, taus, dtype) -> int:
    """Tubes above tolerance as stored fall back to Catmull-Rom through every point."""
    bad = [k for k, (d, e, tau) in enumerate(zip(result.distance, result.radius_error, taus)) if ((d > tau) | (e > tau)).any() and not tubes[k].fallback]
    if not bad:
        return 0
    for k in bad:
        tubes[k].use_catmull_rom()
    fixed = assemble(polylines, tubes, taus, dtype, method=result.method, seconds=result.seconds)
    for name in ("tubes", "segments_per_tube", "nodes_per_tube", "distance", "radius_error"):
        setattr(result, name, getattr(fixed, name))
    return len(bad)
