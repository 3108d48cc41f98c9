"""Node selection for many tubes at once: span counts from a density guess, then splitting (vectorised numpy).

A tube's nodes sit at some of its input points; for a node set the chain is the
`_linear.fit_chains` fit (a pure function of the node set), and its per-point errors
(`_linear.errors`: distance to the curve point at the point's parameter in its own span,
an upper bound of the distance to the curve) decide:

1. **Balance** (`balance`): the span count of every tube from the free-cubic node density
   (`_density`), nodes placed by equidistributing it; each round fits the active tubes
   for their placed nodes and moves the count by what the worst error predicts (a cubic's
   error grows as the fourth power of its span length): up, by at least one span, for a
   tube above tolerance; down, with `prune`, for one well within it, never to a count
   known to fail. A fit that is close and still improving is continued instead of refitted.
2. **Split** (`top_down`, for the tubes `balance` leaves above tolerance and the repair):
   every span holding a point above `margin` tolerances is cut at its middle point; refit
   the tubes that changed; repeat, continuing close fits as above.

A tube whose bad span has no point left to split at, or that runs out of rounds, is
flagged (`failed`): the caller falls back to Catmull-Rom through every point. The errors
used here are the fitter's own; the caller measures the result independently
(`tubejax.fit.measure` definitions) before returning it.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from . import _density, _linear


@dataclass(frozen=True)
class FitConfig:
    """Settings of the node selection and the chain fit."""

    iterations: int = 5  # Gauss-Newton steps per chain fit
    beta: tuple = (0.1,)  # tangential residual weight per step (the last repeats)
    ridge: float = 1e-3  # ridge towards the start, relative to the mean data weight
    project_steps: int = 2  # Newton steps of the parameter projection per fit step
    margin: float = 0.98  # accept a span when its errors are below this many tolerances
    max_rounds: int = 24  # fitting rounds before a tube is given up
    early_iterations: int = 2  # steps after which a fresh fit far above tolerance is split at once
    early_split: float = 64.0  # "far above": worst ratio above this after the early steps (lower splits exact inputs too soon)
    continue_below: float = 2.0  # a fit this close (worst ratio) and still improving is continued, not split
    max_continue: int = 3
    density_tree: float = 1.0  # the density guess cuts free cubics above this many tolerances (`_density.leaves`)
    density_target: float = 3.0  # spans per tube: the density's count for spans of this free-cubic ratio (the chain fits better)
    down_target: float = 0.9  # a tube within tolerance is tried with the spans its worst ratio predicts for this ratio
    up_target: float = 0.8  # and a tube above with those for this ratio (at least one more span)
    down_below: float = 0.5  # a tube within tolerance with its worst ratio below this is tried with one span fewer at least


#: A continued fit must at least halve the worst error each time.
CONTINUE_GAIN = 0.5


class Batch:
    """Flat data of many tubes: `x (P, 4)` (x, y, z, radius), `weight (P,)` (1 / tolerance,
    floored), `tau (P,)` (tolerance), `start (T + 1,)` tube offsets."""

    def __init__(self, x, weight, tau, start):
        self.x, self.weight, self.tau, self.start = x, weight, tau, np.asarray(start)
        self.arc = _density.arc_length(x, self.start)

    @property
    def counts(self) -> np.ndarray:
        return np.diff(self.start)

    def rows(self, tubes: np.ndarray) -> np.ndarray:
        """Point rows of the given tubes, in order."""
        c = self.counts[tubes]
        first = np.repeat(self.start[tubes] - np.r_[0, np.cumsum(c)[:-1]], c)
        return first + np.arange(int(c.sum()))

    def subset(self, tubes: np.ndarray) -> tuple["Batch", np.ndarray]:
        rows = self.rows(tubes)
        start = np.r_[0, np.cumsum(self.counts[tubes])]
        return Batch(self.x[rows], self.weight[rows], self.tau[rows], start), rows


class State:
    """Per input point of the whole batch: node flag, and the fitted chain where the point
    is a node (`value`, `tangent`, `(P, 4)`), the point's span-local parameter `t` and its
    error ratio (error / tolerance)."""

    def __init__(self, batch: Batch):
        n = len(batch.x)
        self.node = np.zeros(n, bool)
        self.node[batch.start[:-1]] = True
        self.node[batch.start[1:] - 1] = True
        self.value = np.zeros((n, 4))
        self.tangent = np.zeros((n, 4))
        self.t = np.zeros(n)
        self.ratio = np.full(n, np.inf)


def _ratio(err: np.ndarray, tau: np.ndarray) -> np.ndarray:
    safe = np.where(tau > 0, tau, 1.0)
    return np.where(tau > 0, err / safe, np.where(err > 0, np.inf, 0.0))


def span_max(lay: _linear.Layout, ratio: np.ndarray) -> np.ndarray:
    """Worst ratio per span (by its left node; 0 for a tube's last node). The points are in
    span order, and every span holds at least its left node's point."""
    out = np.zeros(len(lay.node_point))
    first = np.flatnonzero(~lay.is_last_node)
    out[first] = np.maximum.reduceat(ratio, lay.node_point[first] - 0) if len(first) else 0.0
    return out


class _Fit:
    """One `_linear.fit_chains` fit of some tubes (`tubes`, batch ids in order) for a node set."""

    def __init__(self, batch: Batch, tubes: np.ndarray, node: np.ndarray, config: FitConfig, warm=None):
        """`warm`: None (start from chord lengths); a `State` (value, tangent, t per batch
        point, node values where `node`); or `_Fit.part` of an earlier fit of these tubes for
        the same node set (in its own order) to continue from."""
        sub, self.rows = batch.subset(tubes)
        self.tubes = tubes
        self.lay = lay = _linear.Layout(sub.x, sub.start, node[self.rows])
        if isinstance(warm, State):
            warm = (warm.value[self.rows[lay.node_point]], warm.tangent[self.rows[lay.node_point]], warm.t[self.rows])
        self.value, self.tangent, self.t = _linear.fit_chains(
            sub.x, sub.weight, lay, iterations=config.iterations, project_steps=config.project_steps, ridge=config.ridge, beta=config.beta, warm=warm
        )
        dist, rerr = _linear.errors(self.value, self.tangent, lay, sub.x, self.t)
        self.ratio = _ratio(np.maximum(dist, rerr), sub.tau)
        self.span = span_max(lay, self.ratio)
        self.margin = config.margin

    def part(self, which: np.ndarray) -> tuple:
        """(values, tangents, t) of the fitted tubes flagged in `which`: a warm start for them."""
        sel = which[self.lay.tube]
        nsel = sel[self.lay.node_point]
        return self.value[nsel], self.tangent[nsel], self.t[sel]

    def bad_spans(self) -> np.ndarray:
        return np.flatnonzero(self.span > self.margin)

    def worst(self) -> np.ndarray:
        """Per fitted tube: its worst span ratio."""
        out = np.zeros(len(self.tubes))
        spans = np.flatnonzero(~self.lay.is_last_node)
        np.maximum.at(out, self.lay.tube[self.lay.node_point[spans]], self.span[spans])
        return out

    def tube_ok(self) -> np.ndarray:
        """Per fitted tube: every span within `margin`."""
        bad = np.zeros(len(self.tubes), bool)
        bad[self.lay.tube[self.lay.node_point[self.bad_spans()]]] = True
        return ~bad

    def store(self, state: State, which: np.ndarray | None = None) -> None:
        """Write the fit of the fitted tubes flagged in `which` (all by default) into `state`."""
        lay, rows = self.lay, self.rows
        sel = np.ones(len(rows), bool) if which is None else which[lay.tube]
        nsel = sel[lay.node_point]
        state.node[rows[sel]] = False
        nodes = rows[lay.node_point[nsel]]
        state.node[nodes] = True
        state.value[nodes] = self.value[nsel]
        state.tangent[nodes] = self.tangent[nsel]
        state.t[rows[sel]] = self.t[sel]
        state.ratio[rows[sel]] = self.ratio[sel]


def _fresh(batch: Batch, tubes: np.ndarray, node: np.ndarray, config: FitConfig) -> list:
    """Fresh fits of `tubes` for the node set `node`, with the early decision: after
    `early_iterations` steps a tube within tolerance, or more than `early_split` tolerances
    above it, is decided; the others get the remaining steps (warm). Returns
    [(fit, flags of its tubes decided by it)]."""
    fit = _Fit(batch, tubes, node, replace(config, iterations=config.early_iterations))
    worst = fit.worst()
    mid = (worst > config.margin) & (worst <= config.early_split)
    fits = [(fit, ~mid)]
    if mid.any():
        rest = replace(config, iterations=config.iterations - config.early_iterations)
        fits.append((_Fit(batch, tubes[mid], node, rest, warm=fit.part(mid)), np.ones(int(mid.sum()), bool)))
    return fits


def _span_count(n: np.ndarray, worst: np.ndarray, target: float) -> np.ndarray:
    """Spans for a worst ratio of about `target`, from a fit with `n` spans and worst span
    ratio `worst` (a cubic's error grows as the fourth power of its length)."""
    with np.errstate(divide="ignore"):
        return np.ceil(n * (worst / target) ** 0.25 - 1e-9).astype(int)


def balance(batch: Batch, state: State, tubes: np.ndarray, config: FitConfig, prune: bool = True) -> tuple[np.ndarray, int]:
    """Span counts per tube, nodes placed by the density guess (`_density`).

    The first count is the density's (or the tree's own leaves, where they are fewer);
    every round fits the active tubes fresh for their placed nodes (`_fresh`) or continues
    a fit that is close and improving (as `top_down` does). A tube within tolerance is
    stored; with `prune` it is tried again with the count its worst ratio predicts for
    `down_target` tolerances, when that is fewer spans and more than a count known to fail.
    A tube above tolerance is tried with the count its worst ratio predicts for
    `up_target` (at least one more), below any count known to pass. At most `max_rounds`
    rounds. Returns (the tubes never within tolerance, their last node sets in `state.node`;
    rounds)."""
    tubes = np.asarray(tubes)
    if not len(tubes):
        return tubes, 0
    leaf = _density.leaves(batch.x, batch.tau, batch.start, batch.arc, config.density_tree, tubes)
    owner = np.searchsorted(batch.start, leaf[0], side="right") - 1
    need = np.bincount(owner, weights=leaf[2], minlength=len(batch.counts))
    limit = batch.counts - 1  # spans a tube can have
    n = np.clip(np.ceil(need / config.density_target**0.25), 1, limit).astype(int)
    # Where the tree's own leaves are no more spans than the density asks for, they are the
    # first node set (exact input, e.g.: the leaves end at its knots).
    n_leaves = np.bincount(owner, minlength=len(n))
    by_leaves = np.zeros(len(n), bool)
    by_leaves[tubes] = n_leaves[tubes] <= n[tubes]
    n[by_leaves] = n_leaves[by_leaves]
    fails = np.zeros(len(n), int)  # the largest count known to fail
    passes = limit + 1  # the smallest count known to pass
    last = np.full(len(n), np.inf)  # worst ratio of the previous fit of the same node set
    continued = np.zeros(len(n), int)
    trial = state.node.copy()
    trial[batch.rows(tubes)] = False
    trial[leaf[0][by_leaves[owner]]] = True
    trial[batch.start[tubes]] = trial[batch.start[tubes + 1] - 1] = True
    placed = np.asarray(tubes)[~by_leaves[tubes]]
    fresh, warm, warm_start, rounds = np.asarray(tubes), np.zeros(0, int), None, 0
    while (len(fresh) or len(warm)) and rounds < config.max_rounds:
        rounds += 1
        if len(placed):
            trial[batch.rows(placed)] = False
            trial[batch.start[placed]] = trial[batch.start[placed + 1] - 1] = True
            trial[_density.place(batch.start, batch.arc, leaf, n[placed], placed)] = True
        fits = _fresh(batch, fresh, trial, config) if len(fresh) else []
        if len(warm):
            fits.append((_Fit(batch, warm, trial, config, warm=warm_start), np.ones(len(warm), bool)))
        next_fresh, next_warm, parts = [], [], []
        for fit, mine in fits:
            ids, worst, ok = fit.tubes, fit.worst(), fit.tube_ok()
            good, bad = mine & ok, mine & ~ok
            fit.store(state, good)
            passes[ids[good]] = n[ids[good]]
            fails[ids[bad]] = np.maximum(fails[ids[bad]], n[ids[bad]])
            go_on = bad & (worst < config.continue_below) & (worst < CONTINUE_GAIN * last[ids]) & (continued[ids] < config.max_continue)
            last[ids[mine]] = np.where(go_on, worst, np.inf)[mine]
            continued[ids[mine]] = np.where(go_on, continued[ids] + 1, 0)[mine]
            next_warm.append(ids[go_on])
            parts.append(fit.part(go_on))
            down = np.minimum(_span_count(n[ids], worst, config.down_target), n[ids] - (worst < config.down_below)) if prune else n[ids]
            up = np.maximum(n[ids] + 1, _span_count(n[ids], worst, config.up_target))
            new = np.where(good, np.maximum(down, fails[ids] + 1), np.minimum(up, passes[ids] - 1))
            new = np.minimum(new, limit[ids])
            move = (good & (new < n[ids])) | (bad & ~go_on & (new > n[ids]))
            n[ids[move]] = new[move]
            next_fresh.append(ids[move])
        fresh, warm = np.concatenate(next_fresh), np.concatenate(next_warm)
        warm_start = tuple(np.concatenate(v) for v in zip(*parts)) if len(warm) else None
        placed = fresh
    left = np.asarray(tubes)[passes[tubes] > limit[tubes]]
    rows = batch.rows(left)
    state.node[rows] = trial[rows]
    return left, rounds


def top_down(batch: Batch, state: State, tubes: np.ndarray, config: FitConfig) -> tuple[np.ndarray, int]:
    """Split spans above tolerance until every span of `tubes` is within (see the module
    docstring). Returns (failed flags, one per tube of `tubes`; rounds)."""
    n_tubes = len(batch.start) - 1
    failed = np.zeros(n_tubes, bool)
    last = np.full(n_tubes, np.inf)  # worst ratio of the previous fit of the same node set
    continued = np.zeros(n_tubes, int)
    fresh, warm = np.asarray(tubes), np.zeros(0, int)
    rounds = 0
    while (len(fresh) or len(warm)) and rounds < config.max_rounds:
        rounds += 1
        fits = []  # (fit, flags of the fitted tubes decided by it)
        if len(fresh):
            for fit, mine in _fresh(batch, fresh, state.node, config):
                fit.store(state)
                fits.append((fit, mine))
        if len(warm):
            fit = _Fit(batch, warm, state.node, config, warm=state)
            fit.store(state)
            fits.append((fit, np.ones(len(warm), bool)))
        fresh_next, warm_next = [], []
        for fit, mine in fits:
            active = fit.tubes
            bad = fit.bad_spans()
            bad = bad[mine[fit.lay.tube[fit.lay.node_point[bad]]]]
            worst = np.zeros(len(active))
            np.maximum.at(worst, fit.lay.tube[fit.lay.node_point[bad]], fit.span[bad])
            has_bad = worst > 0
            # Still converging (close, and the worst error at least halved since the previous
            # fit of this node set): continue the fit before adding nodes.
            go_on = has_bad & (worst < config.continue_below) & (worst < CONTINUE_GAIN * last[active]) & (continued[active] < config.max_continue)
            last[active] = np.where(mine, np.where(go_on, worst, np.inf), last[active])
            continued[active] = np.where(mine, np.where(go_on, continued[active] + 1, 0), continued[active])
            split_span = bad[~go_on[fit.lay.tube[fit.lay.node_point[bad]]]]
            a, b = fit.rows[fit.lay.node_point[split_span]], fit.rows[fit.lay.node_point[split_span + 1]]
            ok = b - a >= 2
            state.node[(a + b)[ok] // 2] = True
            stuck = np.zeros(len(active), bool)
            stuck[fit.lay.tube[fit.lay.node_point[split_span[~ok]]]] = True
            failed[active[stuck]] = True
            warm_next.append(active[go_on & ~stuck])
            fresh_next.append(active[has_bad & ~go_on & ~stuck])
        fresh, warm = np.concatenate(fresh_next), np.concatenate(warm_next)
    failed[fresh] = True  # out of rounds
    failed[warm] = True
    return failed[tubes], rounds
