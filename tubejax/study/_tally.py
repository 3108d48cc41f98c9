"""Per-interval rows of root counts, and their tallies (histograms, claims, searches).

Rows come from the JAX checker (where its bounds agree) or from the certified counter;
either way one row is one maximal g > 0 interval with the counts of front f', f'', f'''
and back f', f'' (`FUNCTIONS`), the number of minima among the f' roots, and whether the
middle of three f' roots is a minimum (against the paper's claim (c)). Tallies are plain
dicts of lists of ints, so they add up across chunks and go to JSON as they are.
"""

from __future__ import annotations

import numpy as np

from ._certified import FUNCTIONS, IDENTICALLY_ZERO, CaseCount

NAMES = tuple(f"{b}{o}" for b, o in FUNCTIONS)  # front1 front2 front3 back1 back2
#: Histogram bins 0..MAX_COUNT; larger counts go to the last bin (P2 has degree 12).
MAX_COUNT = 12
#: Histogram bins of the searches per interval.
MAX_SEARCHES = 24
#: Interval kinds by their number of closed ends (t = 0 or t = 1 with g > 0 there):
#: "open" (both ends are roots of g), "half_open" (one closed end), "closed" (g > 0 on
#: all of [0, 1]: every sphere of the sub-segment meets the ray's line).
KINDS = ("open", "half_open", "closed")

#: The paper's claims as bounds per interval, for both branches (the kernel uses both).
BOUNDS = {"front1": 3, "front2": 2, "front3": 1, "back1": 3, "back2": 2}


class Rows:
    """Interval rows as arrays: `case` (index in its batch), `closed` (number of closed
    ends, 0-2: the index into `KINDS`), `counts` (n, 5), `rising` (n, 2: front/back minima
    among the f' roots), `middle_min` (n, 2)."""

    def __init__(self, case, closed, counts, rising, middle_min):
        self.case = np.asarray(case, np.int64).reshape(-1)
        self.closed = np.asarray(closed, np.int64).reshape(-1)
        self.counts = np.asarray(counts, np.int64).reshape(-1, 5)
        self.rising = np.asarray(rising, np.int64).reshape(-1, 2)
        self.middle_min = np.asarray(middle_min, bool).reshape(-1, 2)

    def __len__(self):
        return len(self.case)

    def select(self, mask) -> Rows:
        return Rows(self.case[mask], self.closed[mask], self.counts[mask], self.rising[mask], self.middle_min[mask])

    @staticmethod
    def concat(parts) -> Rows:
        parts = [p for p in parts if len(p)]
        if not parts:
            return Rows([], [], np.zeros((0, 5)), np.zeros((0, 2)), np.zeros((0, 2), bool))
        return Rows(*(np.concatenate([getattr(p, f) for p in parts]) for f in ("case", "closed", "counts", "rising", "middle_min")))


def rows_from_exact(case_ids, results) -> Rows:
    """Rows of certified `CaseCount`s (one per case id)."""
    case, closed, counts, rising, middle = [], [], [], [], []
    for cid, res in zip(case_ids, results):
        for iv in res.intervals:
            case.append(cid)
            closed.append(int(not iv.open0) + int(not iv.open1))
            counts.append([iv.count(b, o) for b, o in FUNCTIONS])
            r, m = [], []
            for branch in ("front", "back"):
                kinds = iv.kinds(branch, 1)
                r.append(0 if kinds is None else kinds.count("rise"))
                m.append(kinds is not None and len(kinds) == 3 and kinds[1] == "rise")
            rising.append(r)
            middle.append(m)
    if not case:
        return Rows.concat([])
    return Rows(case, closed, counts, rising, middle)


def rows_from_check(case_ids, check) -> Rows:
    """Rows of checker output (numpy views of a `Check` over a batch) for the given cases."""
    ok = np.asarray(check.ok)[case_ids]
    ci, si = np.nonzero(ok)
    lower = np.asarray(check.lower)[case_ids][ci, si]
    closed = (~np.asarray(check.a_open)[case_ids][ci, si]).astype(np.int64) + (~np.asarray(check.b_open)[case_ids][ci, si]).astype(np.int64)
    rising = np.asarray(check.rising)[case_ids][ci, si]
    start = np.asarray(check.start_positive)[case_ids][ci, si]
    middle = start & (lower[:, [0, 3]] == 3)
    return Rows(np.asarray(case_ids)[ci], closed, lower, rising, middle)


def empty_tally() -> dict:
    z = lambda n: [0] * n  # noqa: E731
    return {
        "cases": 0,
        "intervals_per_case": z(4),
        "hist": {k: {n: z(MAX_COUNT + 1) for n in NAMES} for k in KINDS},
        "identically_zero": {n: 0 for n in NAMES},
        "violations": {k: {n: 0 for n in NAMES} for k in KINDS},
        "three_roots": {k: {"front": 0, "back": 0} for k in KINDS},
        "middle_min": {k: {"front": 0, "back": 0} for k in KINDS},
        "searches": {k: {"front": z(MAX_SEARCHES + 1), "back": z(MAX_SEARCHES + 1)} for k in KINDS},
    }


def searches(rows: Rows):
    """Root searches per interval the paper's scheme makes to reach every minimum of f:
    one per root of f''' and of f'' (to bracket the next order) plus one per minimum
    among the roots of f' (maxima skipped): front and back columns (claimed worst: 5)."""
    c = np.maximum(rows.counts, 0)
    front = c[:, 2] + c[:, 1] + rows.rising[:, 0]
    back = c[:, 2] + c[:, 4] + rows.rising[:, 1]
    return front, back


def add_rows(tally: dict, rows: Rows) -> None:
    """Add interval rows to a tally (in place)."""
    if not len(rows):
        return
    front_s, back_s = searches(rows)
    for ki, kind in enumerate(KINDS):
        sel = rows.closed == ki
        c = rows.counts[sel]
        for j, name in enumerate(NAMES):
            col = c[:, j]
            tally["identically_zero"][name] += int(np.sum(col == IDENTICALLY_ZERO))
            col = col[col != IDENTICALLY_ZERO]
            h = np.bincount(np.minimum(col, MAX_COUNT), minlength=MAX_COUNT + 1)
            tally["hist"][kind][name] = [a + int(b) for a, b in zip(tally["hist"][kind][name], h)]
            tally["violations"][kind][name] += int(np.sum(col > BOUNDS[name]))
        for bi, branch in enumerate(("front", "back")):
            col = 0 if branch == "front" else 3
            tally["three_roots"][kind][branch] += int(np.sum(c[:, col] == 3))
            tally["middle_min"][kind][branch] += int(np.sum(rows.middle_min[sel][:, bi]))
            s = (front_s if branch == "front" else back_s)[sel]
            h = np.bincount(np.minimum(s, MAX_SEARCHES), minlength=MAX_SEARCHES + 1)
            tally["searches"][kind][branch] = [a + int(b) for a, b in zip(tally["searches"][kind][branch], h)]


def add_cases(tally: dict, n_cases: int, intervals_per_case) -> None:
    tally["cases"] += int(n_cases)
    h = np.bincount(np.asarray(intervals_per_case, np.int64), minlength=4)[:4]
    tally["intervals_per_case"] = [a + int(b) for a, b in zip(tally["intervals_per_case"], h)]


def merge(a: dict, b: dict) -> dict:
    """Sum of two tallies (nested dicts / lists / ints of the same layout)."""
    if isinstance(a, dict):
        return {k: merge(a[k], b[k]) for k in a}
    if isinstance(a, list):
        return [x + y for x, y in zip(a, b)]
    return a + b


def violation_mask(rows: Rows) -> dict:
    """Boolean masks over rows, one per violated claim (see `BOUNDS`, plus middle minima)."""
    out = {}
    for j, name in enumerate(NAMES):
        out[f"{name}>{BOUNDS[name]}"] = rows.counts[:, j] > BOUNDS[name]
    out["front_middle_min"] = rows.middle_min[:, 0]
    out["back_middle_min"] = rows.middle_min[:, 1]
    return out


def interval_json(iv) -> dict:
    """The `--cases` JSON entry of one interval (the interface fixed by the issue)."""
    return {"t0": iv.t0, "t1": iv.t1, "stationary_points": iv.count("front", 1)}


def case_json(res: CaseCount, detail: bool = False) -> dict:
    if detail:
        return res.as_dict()
    return {"intervals": [interval_json(iv) for iv in res.intervals]}
