"""The study report: chunk records (in chunk order) -> tallies, claims and verdicts.

`build_report` sums the chunk records per distribution and in total, gives each claim of
the paper its verdict (`_claims`), keeps a bounded set of counterexamples and the worst
cases; `write_outputs` writes `report.json` and the counterexamples as a case file. The
report depends on the records alone, so a resumed run reports what an uninterrupted one
does (`deterministic` drops the timing).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..io import atomic_write
from ._cases import Cases, save_cases
from ._config import StudyConfig
from ._tally import KINDS, empty_tally, merge

REPORT_FILE = "report.json"
COUNTEREXAMPLES_FILE = "counterexamples.npz"


def _claims(tally: dict) -> dict:
    """Each claim of the paper with its verdict on the counted intervals."""

    def viol(names, kinds=KINDS):
        return {k: sum(tally["violations"][k][n] for n in names) for k in kinds}

    intervals = {k: sum(tally["hist"][k]["front1"]) for k in KINDS}
    out = {}
    spec = {
        "a_third_derivative_at_most_1_root": (["front3"], "f''' has at most one root per g>0 interval (the kernel's f''' search assumes it)"),
        "a_second_derivative_at_most_2_roots": (["front2", "back2"], "f'' has at most two roots per interval (front and back branch)"),
        "b_first_derivative_at_most_3_roots": (["front1", "back1"], "f' has at most three roots per interval (front and back branch)"),
    }
    for key, (names, text) in spec.items():
        v = viol(names)
        out[key] = {"claim": text, "holds": sum(v.values()) == 0, "holds_by_kind": {k: v[k] == 0 for k in KINDS}, "violating_intervals": v, "intervals": intervals}
    mm = {k: tally["middle_min"][k]["front"] + tally["middle_min"][k]["back"] for k in KINDS}
    three = {k: tally["three_roots"][k]["front"] + tally["three_roots"][k]["back"] for k in KINDS}
    out["c_middle_of_three_is_maximum"] = {
        "claim": "where f' has three roots in an interval, the middle one is a local maximum of f",
        "holds": sum(mm.values()) == 0,
        "holds_by_kind": {k: mm[k] == 0 for k in KINDS},
        "violating_intervals": mm,
        "intervals_with_three_roots": three,
    }
    return out


def _worst_searches(tally):
    out = {}
    for branch in ("front", "back"):
        best = 0
        for k in KINDS:
            h = tally["searches"][k][branch]
            nz = [i for i, c in enumerate(h) if c]
            best = max(best, nz[-1] if nz else 0)
        out[branch] = best
    return out


def _merge_kernel(a, b):
    """Sum of two kernel-check summaries (counts add, maximum errors take the maximum)."""
    if a is None:
        return json.loads(json.dumps(b))
    out = {}
    for k, v in a.items():
        if isinstance(v, dict):
            out[k] = _merge_kernel(v, b[k])
        elif k == "max_finite_error":
            out[k] = max(v, b[k])
        elif k == "tolerance":
            out[k] = v
        else:
            out[k] = v + b[k]
    return out


def _merge_checker(a: dict, b: dict) -> dict:
    """Sum of two checker summaries (the mismatch examples: the first 8)."""
    return {k: (a.get(k, []) + v)[:8] if k == "mismatch_examples" else a.get(k, 0) + v for k, v in b.items()}


def _kept_examples(records: list, per_kind: int) -> list:
    """Counterexamples of all records, the first `per_kind` per (why, distribution)."""
    kept, seen = [], {}
    for rec in records:
        for exs in rec["examples"].values():
            for ex in exs:
                key = (ex["why"], ex["distribution"])
                if seen.get(key, 0) < per_kind:
                    kept.append(ex)
                    seen[key] = seen.get(key, 0) + 1
    return kept


KERNEL_NOTE = (
    "tubejax.intersect with the kernel's minimum strategy ('kernel', chord_extremes) and with the paper's scheme "
    "('paper', extremes=paper_extremes), float64 and float32, "
    "against a dense float64 reference minimum of f; 'risk': every case where a claim fails, 'sample': "
    "config.kernel_sample random cases per chunk; error relative to the segment's ray-space scale"
)


def build_report(config: StudyConfig, records: list) -> dict:
    """Aggregate chunk records (in chunk order) into the study report."""
    per, checker, kernel = {}, {}, {}
    worst, samples = {}, {}
    for rec in records:
        d = rec["distribution"]
        kernel[d] = _merge_kernel(kernel.get(d), rec["kernel"])
        per[d] = merge(per[d], rec["tally"]) if d in per else rec["tally"]
        checker[d] = _merge_checker(checker.get(d, {}), rec["checker"])
        for name, w in rec["worst"].items():
            if name not in worst or w["value"] > worst[name]["value"]:
                worst[name] = w
        for name, s in rec["samples"].items():
            samples.setdefault(name, s)
    total = None
    for t in per.values():
        total = t if total is None else merge(total, t)
    total = total or empty_tally()
    ck_total = {}
    for c in checker.values():
        ck_total = _merge_checker(ck_total, c)
    claims = _claims(total)
    kernel_total = None
    for k in kernel.values():
        kernel_total = _merge_kernel(kernel_total, k)
    kernel_total = (kernel_total or {}) | {"note": KERNEL_NOTE}
    wall = sum(r.get("wall_s", 0.0) for r in records)
    return {
        "study": "root counts of f = h - sqrt(g) per g>0 interval (paper Sect. 3.2)",
        "config": config.as_dict(),
        "chunks_done": len(records),
        "chunks_total": config.n_chunks,
        "cases": total["cases"],
        "claims": claims,
        "claims_false": [k for k, v in claims.items() if not v["holds"]],
        "paper_searches": {
            "g_claimed_worst": 7,
            "per_interval_claimed_worst": 5,
            "per_interval_worst_observed": _worst_searches(total),
            "definition": "per interval: roots of f''' + roots of f'' + minima among the roots of f' (front: f = h - sqrt(g); back: -h - sqrt(g))",
        },
        "total": total,
        "kernel": kernel_total,
        "per_distribution": {d: {"tally": per[d], "claims": _claims(per[d]), "checker": checker[d], "kernel": kernel[d]} for d in per},
        "checker": ck_total,
        "worst": worst,
        "counterexamples": _kept_examples(records, max(config.examples, 1)),
        "samples": samples,
        # Summed over the chunks: with workers it exceeds the elapsed time (`run` adds that).
        "timing": {"chunk_s": wall, "cases_per_chunk_s": total["cases"] / max(wall, 1e-9)},
    }


def counterexample_cases(report: dict):
    """All counterexamples of a report as `Cases` plus their labels."""
    exs = report["counterexamples"]
    if not exs:
        return None, []
    cases = Cases(*(np.array([e["case"][f] for e in exs], np.float64) for f in ("origin", "direction", "control", "control_radius")))
    labels = [f'{e["why"]} | {e["distribution"]} | chunk {e["chunk"]} case {e["case_index"]}' for e in exs]
    return cases, labels


def write_outputs(report: dict, out) -> None:
    """`report.json` and `counterexamples.npz` in folder `out` (atomic writes)."""
    out = Path(out)
    with atomic_write(out / REPORT_FILE, "w") as fh:
        json.dump(report, fh, indent=1)
    cases, labels = counterexample_cases(report)
    if cases is not None:
        save_cases(out / COUNTEREXAMPLES_FILE, cases, label=np.array(labels))


def deterministic(report: dict) -> dict:
    """The report without its timing: what must not depend on interruptions or devices."""
    return {k: v for k, v in report.items() if k != "timing"}
