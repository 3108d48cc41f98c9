"""One chunk of a study run: device stages, certified recounts, and its JSON record.

`process_chunk(config, i)` is a pure function of (config, i) but for its `wall_s` field:

1. `check_chunk` (device): cases, h, g and the checker's bounds per interval slot;
2. `_recount` (host): every case with an interval whose checker bounds are not certain is
   counted exactly (`_certified`), plus `config.verify` random checker-certain cases (to
   measure the checker) and up to `config.confirm` cases where a claim fails (to confirm
   the checker's violations); each case is counted at most once (`_Certified`);
3. the tally of the rows (checker rows where certain, certified rows elsewhere);
4. `kernel_check` (device) on every case where a claim fails or that was recounted, and on
   `config.kernel_sample` random cases: wrong hits per strategy and setting;
5. examples (certified) of each violation and wrong hit, the worst case of each count, and
   the first case with 1, 2, 3 intervals.
"""

from __future__ import annotations

import time

import numpy as np

from ._cases import Cases
from ._certified import count_polys
from ._config import StudyConfig
from ._stages import KERNEL_CHECKS, check_chunk, kernel_check
from ._tally import NAMES, Rows, add_cases, add_rows, empty_tally, rows_from_check, rows_from_exact, searches, violation_mask


class _Certified:
    """Certified counts of one chunk's cases, each computed once (`count_polys`)."""

    def __init__(self, h, g):
        self.h, self.g, self._done = h, g, {}

    def __call__(self, i: int):
        if i not in self._done:
            self._done[i] = count_polys(self.h[i], self.g[i])
        return self._done[i]


def _same(mine: Rows, theirs: Rows, middle: bool = False) -> bool:
    """Do checker rows and certified rows of one case agree (counts, and middle minima)?"""
    same = len(mine) == len(theirs) and np.array_equal(mine.counts, theirs.counts)
    return bool(same and (not middle or np.array_equal(mine.middle_min, theirs.middle_min)))


def _rows(checker_rows: Rows, exact: dict) -> Rows:
    """Checker rows, with those of the exactly counted cases replaced by certified rows."""
    replaced = np.array(sorted(exact), np.int64)
    return Rows.concat([checker_rows.select(~np.isin(checker_rows.case, replaced)), rows_from_exact(list(exact), list(exact.values()))])


def _violating(rows: Rows, vmask: dict) -> np.ndarray:
    """Cases with a row that breaks a claim."""
    return np.unique(rows.case[np.any(np.stack(list(vmask.values())), axis=0)]) if len(rows) else np.zeros(0, np.int64)


def _recount(config: StudyConfig, chk, count: _Certified, rng):
    """Step 2: `(rows, exact, stats)`; `exact` maps the cases whose rows are certified (in
    the order they were counted) to their counts, `stats` is the record's "checker" part."""
    n_intervals = chk.ok.sum(axis=1)
    uncertain_cases = np.flatnonzero((~chk.certain & chk.ok).any(axis=1))
    exact = {int(i): count(int(i)) for i in uncertain_cases}

    # Checker-certain cases with intervals: verify a few exactly, chosen reproducibly.
    certain_cases = np.setdiff1d(np.flatnonzero(n_intervals > 0), uncertain_cases)
    verify = rng.choice(certain_cases, size=min(config.verify, len(certain_cases)), replace=False) if len(certain_cases) else []
    checker_rows = rows_from_check(certain_cases, chk)
    mismatch = []
    for i in sorted(int(v) for v in verify):
        mine, theirs = checker_rows.select(checker_rows.case == i), rows_from_exact([i], [count(i)])
        if not _same(mine, theirs):
            mismatch.append({"case": i, "checker": mine.counts.tolist(), "exact": theirs.counts.tolist()})
            exact[i] = count(i)

    # Cases where a claim fails: recount up to `config.confirm` of them exactly (chosen
    # reproducibly) to confirm the checker's float64-bracketed violations.
    rows = _rows(checker_rows, exact)
    flagged = _violating(rows, violation_mask(rows))
    to_confirm = np.setdiff1d(flagged, np.array(sorted(exact), np.int64))
    if len(to_confirm) > config.confirm:
        to_confirm = np.sort(rng.choice(to_confirm, size=config.confirm, replace=False))
    confirmed = 0
    for i in (int(v) for v in to_confirm):
        confirmed += _same(checker_rows.select(checker_rows.case == i), rows_from_exact([i], [count(i)]), middle=True)
        exact[i] = count(i)
    stats = {
        "intervals": int(chk.ok.sum()),
        "uncertain_intervals": int((~chk.certain & chk.ok).sum()),
        "recounted_cases": len(uncertain_cases),
        "verified_cases": len(verify),
        "verify_mismatches": len(mismatch),
        "violating_cases": len(flagged),
        "violations_recounted": len(to_confirm),
        "violations_confirmed": int(confirmed),
        "mismatch_examples": mismatch[:4],
    }
    return _rows(checker_rows, exact), exact, stats


def _case_dict(cases: Cases, i: int) -> dict:
    return {f: np.asarray(getattr(cases, f))[i].tolist() for f in ("origin", "direction", "control", "control_radius")}


def _exact_counts(res) -> list:
    return [{n: iv.count(n[:-1], int(n[-1])) for n in NAMES} | {"t0": iv.t0, "t1": iv.t1, "open0": iv.open0, "open1": iv.open1, "front1_kinds": iv.kinds("front", 1)} for iv in res.intervals]


def _kernel_summary(config: StudyConfig, cases: Cases, groups: dict, example) -> tuple:
    """Step 4: per group of cases ("risk", "sample") and (strategy, setting), the wrong hits
    against the dense reference; and certified examples of the first wrong hits."""
    ids = np.union1d(groups["risk"], groups["sample"]) if config.kernel_check else np.zeros(0, np.int64)
    errors = kernel_check(cases, ids)
    kernel, examples = {}, {}
    for group, members in groups.items():
        sel = np.isin(ids, members)
        kernel[group] = {"cases": int(sel.sum())}
        for label, _, tol, _ in KERNEL_CHECKS:
            for name in ("kernel", "paper"):
                err = errors[(name, label)][sel]
                wrong = ids[sel][err > tol]
                finite = err[np.isfinite(err)]
                kernel[group][f"{name}_{label}"] = {
                    "tolerance": tol,
                    "wrong_hits": len(wrong),
                    "hit_miss_disagreements": int(np.sum(np.isinf(err))),
                    "max_finite_error": float(finite.max()) if len(finite) else 0.0,
                }
                why = f"{name}_wrong_hit_{label}"
                for i in wrong[: config.examples]:
                    if all(e["case_index"] != int(i) for e in examples.get(why, [])):
                        examples.setdefault(why, []).append(example(int(i), why) | {"kernel_group": group})
    return kernel, examples


def _worst(rows: Rows, example) -> dict:
    """The case with the largest value of each count and of the searches per interval."""
    if not len(rows):
        return {}
    front_s, back_s = searches(rows)
    metrics = {name: rows.counts[:, j] for j, name in enumerate(NAMES)} | {"searches_front": front_s, "searches_back": back_s}
    worst = {}
    for name, col in metrics.items():
        j = int(np.argmax(col))
        worst[name] = {"value": int(col[j])} | example(int(rows.case[j]), f"max {name}")
    return worst


def process_chunk(config: StudyConfig, index: int) -> dict:
    """One chunk -> its JSON record (deterministic except the `wall_s` field)."""
    t_start = time.perf_counter()
    dist, cases, h, g, chk = check_chunk(config, index)
    n = config.chunk
    count = _Certified(h, g)
    rng = np.random.default_rng([config.seed, index])
    rows, exact, checker = _recount(config, chk, count, rng)
    vmask = violation_mask(rows)
    # Exact recounts may find a different number of intervals than the kernel's g roots.
    ipc = chk.ok.sum(axis=1)
    for i, res in exact.items():
        ipc[i] = len(res.intervals)
    tally = empty_tally()
    add_cases(tally, n, np.minimum(ipc, 3))
    add_rows(tally, rows)

    def example(i, why):
        return {"chunk": index, "case_index": int(i), "distribution": dist, "why": why, "case": _case_dict(cases, i), "exact": _exact_counts(count(i))}

    # Kernel versus the dense reference: on every case where a claim fails (the kernel's
    # search may miss the minimum there), and on a random sample of all cases (an
    # unbiased rate, including failures that have nothing to do with the claims).
    risk = np.union1d(_violating(rows, vmask), np.array(sorted(exact), np.int64)).astype(np.int64)
    sample_ids = np.sort(rng.choice(n, size=min(config.kernel_sample, n), replace=False)).astype(np.int64)
    kernel, examples = _kernel_summary(config, cases, {"risk": risk, "sample": sample_ids}, example)
    for name, mask in vmask.items():
        ids = np.unique(rows.case[mask])[: config.examples]
        if len(ids):
            examples[name] = [example(int(i), name) for i in ids]
    # A few plain cases for the figures: the first with one, two and three intervals.
    samples = {}
    for k in (1, 2, 3):
        ids = np.flatnonzero(ipc == k)
        if len(ids):
            samples[f"{k}_intervals"] = example(int(ids[0]), f"first case with {k} interval(s)")
    return {
        "chunk": index,
        "distribution": dist,
        "tally": tally,
        "checker": checker,
        "kernel": kernel,
        "examples": examples,
        "worst": _worst(rows, example),
        "samples": samples,
        "wall_s": time.perf_counter() - t_start,
    }
