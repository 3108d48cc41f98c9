"""Node selection for many tubes at once: top-down splitting, then merging (vectorised numpy).

A tube's nodes sit at some of its input points; for a node set the chain is the
`_linear.fit_chains` fit (a pure function of the node set), and its per-point errors
(`_linear.errors`: distance to the curve point at the point's parameter in its own span,
an upper bound of the distance to the curve) decide:

1. **Split** (`top_down`): start from the two end points; every span (input points between
   consecutive nodes) holding a point above `margin` tolerances is cut at its middle point;
   refit the tubes that changed; repeat. Midpoints keep the nodes on a dyadic grid of the
   input points, so neighbouring spans stay of similar length, which is what a chain of
   shared node tangents fits well (one tangent serves both sides of a node). A fresh fit
   takes `early_iterations` steps first: a tube then within tolerance, or more than
   `early_split` tolerances above it, is decided; the others get the remaining steps. A fit
   that is close (below `continue_below`) and still improving (worst error at least halved)
   is continued from where it stopped, up to `max_continue` times, before nodes are added.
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

from dataclasses import dataclass, replace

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
    max_rounds: int = 24  # fitting rounds before a tube is given up
    early_iterations: int = 2  # steps after which a fresh fit far above tolerance is split at once
    early_split: float = 64.0  # "far above": worst ratio above this after the early steps (lower splits exact inputs too soon)
    continue_below: float = 2.0  # a fit this close (worst ratio) and still improving is continued, not split
    max_continue: int = 3


#: A continued fit must at least halve the worst error each time.
CONTINUE_GAIN = 0.5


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

    def __init__(self, batch: Batch, tubes: np.ndarray, node: np.ndarray, config: FitConfig, warm=None):
        """`warm`: None (start from chord lengths), or a `State` / (value, tangent, t) per
        batch point to continue from (node values where `node`)."""
        sub, self.rows = batch.subset(tubes)
        self.tubes = tubes
        self.lay = lay = _linear.Layout(sub.x, sub.start, node[self.rows])
        if isinstance(warm, State):
            warm = (warm.value, warm.tangent, warm.t)
        start = None if warm is None else (warm[0][self.rows[lay.node_point]], warm[1][self.rows[lay.node_point]], warm[2][self.rows])
        self.value, self.tangent, self.t = _linear.fit_chains(
            sub.x, sub.weight, lay, iterations=config.iterations, project_steps=config.project_steps, ridge=config.ridge, beta=config.beta, warm=start
        )
        dist, rerr = _linear.errors(self.value, self.tangent, lay, sub.x, self.t)
        self.ratio = _ratio(np.maximum(dist, rerr), sub.tau)
        self.span = span_max(lay, self.ratio)
        self.margin = config.margin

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


def top_down(batch: Batch, state: State, tubes: np.ndarray, config: FitConfig) -> tuple[np.ndarray, int]:
    """Split spans above tolerance until every span of `tubes` is within (see the module
    docstring). Returns (failed flags, one per tube of `tubes`; rounds)."""
    n_tubes = len(batch.start) - 1
    failed = np.zeros(n_tubes, bool)
    last = np.full(n_tubes, np.inf)  # worst ratio of the previous fit of the same node set
    continued = np.zeros(n_tubes, int)
    fresh, warm = np.asarray(tubes), np.zeros(0, int)
    rounds = 0
    early = replace(config, iterations=config.early_iterations)
    rest = replace(config, iterations=config.iterations - config.early_iterations)
    while (len(fresh) or len(warm)) and rounds < config.max_rounds:
        rounds += 1
        fits = []  # (fit, flags of the fitted tubes decided by it)
        if len(fresh):
            # A few steps first: tubes already within tolerance, or far above it (they will
            # be split whatever the remaining steps do), are decided; the others go on.
            fit = _Fit(batch, fresh, state.node, early)
            fit.store(state)
            worst = fit.worst()
            mid = (worst > config.margin) & (worst <= config.early_split)
            fits.append((fit, ~mid))
            if mid.any():
                fit2 = _Fit(batch, fresh[mid], state.node, rest, warm=state)
                fit2.store(state)
                fits.append((fit2, np.ones(int(mid.sum()), bool)))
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
        fit = _Fit(batch, touched, trial, config, warm=_merged_start(state, lay, rows, _alternate(cand)))
        # Undo the removals whose merged span fails; refit the tubes that had one.
        merged_span = fit.lay.span[np.searchsorted(fit.rows, pick)]
        undo = fit.span[merged_span] > config.margin
        trial[pick[undo]] = True
        redo = np.unique(owner[undo])
        ok = fit.tube_ok() & ~np.isin(touched, redo)
        fit.store(state, ok)
        accepted = touched[ok]
        if len(redo):
            fit2 = _Fit(batch, redo, trial, config, warm=_merged_start(state, lay, rows, _alternate(cand) & ~trial[rows[lay.node_point]]))
            ok2 = fit2.tube_ok()
            fit2.store(state, ok2)
            accepted = np.r_[accepted, redo[ok2]]
        removed += int(np.sum(np.isin(owner, accepted) & ~state.node[pick]))
        active = accepted
    return rounds, removed


def _merged_start(state: State, lay: _linear.Layout, rows: np.ndarray, removed: np.ndarray):
    """Warm start for a chain without the nodes flagged in `removed` (over `lay`'s nodes; never
    two neighbours, never a tube's end): the kept nodes' values, their tangents scaled to the
    merged spans (x2 across both spans of a removed node, exact where the finer chain had
    subdivided a span at its middle; x1.5 for a node that keeps one unmerged span, whose
    tangent it shares), and the points' parameters mapped onto the merged spans."""
    value, tangent, t = state.value.copy(), state.tangent.copy(), state.t.copy()
    g = np.flatnonzero(removed)
    merged_sides = np.zeros(len(removed), int)
    np.add.at(merged_sides, g - 1, 1)
    np.add.at(merged_sides, g + 1, 1)
    end = lay.is_last_node.copy()
    end[lay.node_start] = True
    scale = np.where(end, np.where(merged_sides > 0, 2.0, 1.0), 1.0 + 0.5 * merged_sides)
    nodes = rows[lay.node_point]
    tangent[nodes] *= scale[:, None]
    # Points of the span left of a removed node take the first half of the merged span.
    left = np.isin(lay.span, g - 1)
    right = np.isin(lay.span, g)
    pt = t[rows]
    pt = np.where(left, 0.5 * pt, np.where(right, 0.5 + 0.5 * pt, pt))
    # A removed node's own point sits at the middle of the merged span.
    pt[lay.node_point[g]] = 0.5
    t[rows] = pt
    return value, tangent, t
