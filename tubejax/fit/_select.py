"""Node selection for many tubes at once: top-down splitting, then merging (vectorised numpy).

A tube's nodes sit at some of its input points; for a node set the chain is the
`_linear.fit_chains` fit (a pure function of the node set), and its per-point errors
(`_linear.errors`: distance to the curve point at the point's parameter in its own span,
an upper bound of the distance to the curve) decide:

1. **Split** (`top_down`): start from the two end points; every span (input points between
   consecutive nodes) holding a point above `margin` tolerances is cut at its middle point;
   refit the tubes that changed; repeat. Midpoints keep the nodes on a dyadic grid of the
   input points, so neighbouring spans stay of similar length, which is what a chain of
   shared node tangents fits well (one tangent serves both sides of a node).
2. **Merge** (`merge`): remove interior nodes whose two spans are both well within
   tolerance (below `merge_below`), never two neighbours in one round; refit; a removal
   whose merged span fails is undone (and not tried again); a tube that still fails is
   restored whole. A few rounds.

A tube whose bad span has no point left to split at, or that runs out of rounds, is
flagged (`failed`): the caller falls back to Catmull-Rom through every point. The errors
used here are the fitter's own; the caller measures the result independently
(`tubejax.fit.measure` definitions) before returning it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import _linear


@dataclass(frozen=True)
class FitConfig:
    """Settings of the node selection and the chain fit."""

    iterations: int = 5  # Gauss-Newton steps per chain fit
    beta: tuple = (0.3, 0.1)  # tangential residual weight per step (the last repeats): stable early, tight late
    ridge: float = 1e-3  # ridge towards the start, relative to the mean data weight
    project_steps: int = 2  # Newton steps of the parameter projection per fit step
    margin: float = 0.98  # accept a span when its errors are below this many tolerances
    merge_below: float = 0.7  # merge candidates: both spans below this many tolerances
    merge_rounds: int = 3
    max_rounds: int = 24  # splitting rounds before a tube is given up


class Batch:
    """Flat data of many tubes: `x (P, 4)` (x, y, z, radius), `weight (P,)` (1 / tolerance,
    floored), `tau (P,)` (tolerance), `start (T + 1,)` tube offsets."""

    def __init__(self, x, weight, tau, start):
        self.x, self.weight, self.tau, self.start = x, weight, tau, np.asarray(start)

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

    def __init__(self, batch: Batch, tubes: np.ndarray, node: np.ndarray, config: FitConfig):
        sub, self.rows = batch.subset(tubes)
        self.tubes = tubes
        self.lay = lay = _linear.Layout(sub.x, sub.start, node[self.rows])
        self.value, self.tangent, self.t = _linear.fit_chains(
            sub.x, sub.weight, lay, iterations=config.iterations, project_steps=config.project_steps, ridge=config.ridge, beta=config.beta
        )
        dist, rerr = _linear.errors(self.value, self.tangent, lay, sub.x, self.t)
        self.ratio = _ratio(np.maximum(dist, rerr), sub.tau)
        self.span = span_max(lay, self.ratio)
        self.margin = config.margin

    def bad_spans(self) -> np.ndarray:
        return np.flatnonzero(self.span > self.margin)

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


def top_down(batch: Batch, state: State, tubes: np.ndarray, config: FitConfig) -> tuple[np.ndarray, int]:
    """Split spans above tolerance until every span of `tubes` is within (see the module
    docstring). Returns (failed flags, one per tube of `tubes`; rounds)."""
    failed = np.zeros(len(batch.start) - 1, bool)
    active = np.asarray(tubes)
    rounds = 0
    while len(active) and rounds < config.max_rounds:
        rounds += 1
        fit = _Fit(batch, active, state.node, config)
        fit.store(state)
        bad = fit.bad_spans()
        a, b = fit.rows[fit.lay.node_point[bad]], fit.rows[fit.lay.node_point[bad + 1]]
        split = b - a >= 2
        state.node[(a + b)[split] // 2] = True
        again = np.zeros(len(active), bool)
        again[fit.lay.tube[fit.lay.node_point[bad]]] = True
        stuck = np.zeros(len(active), bool)
        stuck[fit.lay.tube[fit.lay.node_point[bad[~split]]]] = True
        failed[active[stuck]] = True
        active = active[again & ~stuck]
    failed[active] = True  # out of rounds
    return failed[tubes], rounds


def _alternate(cand: np.ndarray) -> np.ndarray:
    """Every second element of each run of consecutive True values (the first, third, ...)."""
    idx = np.arange(len(cand))
    run_start = cand & ~np.r_[False, cand[:-1]]
    first = np.maximum.accumulate(np.where(run_start, idx, 0))
    return cand & ((idx - first) % 2 == 0)


def merge(batch: Batch, state: State, tubes: np.ndarray, config: FitConfig) -> tuple[int, int]:
    """Remove nodes whose spans are well within tolerance (module docstring). Returns
    (rounds, nodes removed)."""
    tried = np.zeros(len(batch.x), bool)
    active = np.asarray(tubes)
    removed = rounds = 0
    while len(active) and rounds < config.merge_rounds:
        rows = batch.rows(active)
        lay = _linear.Layout(batch.x[rows], np.r_[0, np.cumsum(batch.counts[active])], state.node[rows])
        sm = span_max(lay, state.ratio[rows])
        interior = ~lay.is_last_node
        interior[lay.node_start] = False
        local = np.zeros(len(sm))
        local[1:] = np.maximum(sm[:-1], sm[1:])
        cand = interior & (local < config.merge_below) & ~tried[rows[lay.node_point]]
        pick = rows[lay.node_point[_alternate(cand)]]
        if not len(pick):
            break
        rounds += 1
        tried[pick] = True
        owner = np.searchsorted(batch.start, pick, side="right") - 1
        touched = np.unique(owner)
        trial = state.node.copy()
        trial[pick] = False
        fit = _Fit(batch, touched, trial, config)
        # Undo the removals whose merged span fails; refit the tubes that had one.
        merged_span = fit.lay.span[np.searchsorted(fit.rows, pick)]
        undo = fit.span[merged_span] > config.margin
        trial[pick[undo]] = True
        redo = np.unique(owner[undo])
        ok = fit.tube_ok() & ~np.isin(touched, redo)
        fit.store(state, ok)
        accepted = touched[ok]
        if len(redo):
            fit2 = _Fit(batch, redo, trial, config)
            ok2 = fit2.tube_ok()
            fit2.store(state, ok2)
            accepted = np.r_[accepted, redo[ok2]]
        removed += int(np.sum(np.isin(owner, accepted) & ~state.node[pick]))
        active = accepted
    return rounds, removed
