"""Experiment: are the paper's root-count claims (Sect. 3.2) true? At scale, with certainty.

    python experiments/root_claims.py --workers 2   # 1e8 cases, resumable
    python experiments/root_claims.py --quick    # 2 chunks of 4096 cases per distribution
    python experiments/root_claims.py --figures-only   # redraw paper_figs/ from the JSON
    python experiments/root_claims.py --from-report DIR/report.json   # JSON + figures from a run made elsewhere

Runs the adversarial search (cached in root_claims[_quick]_adversarial.json; alone:
`--adversarial-only`), then `tubejax.study.run_study` (the same as `tubejax study roots
--count 1e8 --seed 0 --out experiments/out/root_claims/run`) in
experiments/out/root_claims[_quick]/run/ (interrupt and rerun: it resumes), and writes experiments/out/root_claims[_quick].json (config, seed,
git revision, versions, the study report, the adversarial runs) and the counterexamples
as case files beside it. Figures are drawn from that JSON by paper_figs/root_claims_figs.py.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "paper_figs"))
sys.path.insert(0, str(HERE))

from _docs import block, count, table  # noqa: E402

FULL = {"cases": 100_000_000, "chunk": 65536, "adversarial_seeds": 8, "adversarial_steps": 200}
QUICK = {"cases": 2 * 10 * 4096, "chunk": 4096, "adversarial_seeds": 1, "adversarial_steps": 30}


def paths(quick: bool, out=None):
    name = "root_claims_quick" if quick else "root_claims"
    out = Path(out) if out else HERE / "out" / f"{name}.json"
    return out, HERE / "out" / name / "run"


def run_adversarial(*, seed: int = 0, quick: bool = False, out=None) -> dict:
    """The adversarial search, cached in <json>_adversarial.json (+ .npz case file)."""
    import jax

    jax.config.update("jax_enable_x64", True)
    import numpy as np

    from tubejax.io import atomic_write
    from tubejax.study import adversarial_search, provenance, save_cases

    size = QUICK if quick else FULL
    json_path, _ = paths(quick, out)
    cache = json_path.with_name(json_path.stem + "_adversarial.json")
    key = {"seed": seed, "seeds_per_distribution": size["adversarial_seeds"], "max_steps": size["adversarial_steps"]}
    if cache.exists():
        doc = json.loads(cache.read_text())
        if doc.get("key") == key:
            return doc
    adv = adversarial_search(seed=seed, seeds_per_distribution=size["adversarial_seeds"], max_steps=size["adversarial_steps"])
    save_cases(cache.with_suffix(".npz"), adv["cases"], label=np.array(adv["labels"]))
    doc = {"key": key, "provenance": provenance(), "runs": adv["runs"]}
    with atomic_write(cache, "w") as fh:
        json.dump(doc, fh, indent=1)
    return doc


def main(*, seed: int = 0, quick: bool = False, out=None, progress: bool = True, adversarial: bool = True, report=None, workers: int = 1) -> dict:
    """The experiment; `report` (a study report.json path) skips the study and uses that
    report instead (a run done elsewhere, or a partial one: its chunks_done says so)."""
    import jax

    jax.config.update("jax_enable_x64", True)
    import numpy as np

    from tubejax.io import atomic_write
    from tubejax.study import StudyConfig, counterexample_cases, provenance, run_study, save_cases

    size = QUICK if quick else FULL
    json_path, run_dir = paths(quick, out)
    if adversarial:
        doc_adv = run_adversarial(seed=seed, quick=quick, out=out)
    if report is None:
        config = StudyConfig(cases=size["cases"], chunk=size["chunk"], seed=seed).as_dict()
        report = run_study(StudyConfig(**config), run_dir, progress=progress, workers=workers)
    else:
        report = json.loads(Path(report).read_text())
        config = report["config"]
    doc = {"experiment": "root_claims", "seed": config["seed"], "quick": quick, "config": config, "provenance": provenance(), "study": report}
    if adversarial:
        doc["adversarial"] = doc_adv["runs"]
    cases, labels = counterexample_cases(report)
    if cases is not None:
        save_cases(json_path.with_name(json_path.stem + "_counterexamples.npz"), cases, label=np.array(labels))
    with atomic_write(json_path, "w") as fh:
        json.dump(doc, fh, indent=1)
    import root_claims_figs

    root_claims_figs.draw(json_path, ROOT / "paper_figs")
    return doc


KINDS = ("open", "half_open", "closed")


def claims_table(study: dict) -> str:
    """Each claim: holds?, violating intervals and intervals by kind of interval."""
    rows = []
    for name, c in study["claims"].items():
        n = c.get("intervals", c.get("intervals_with_three_roots"))
        rows.append([name, c["holds"], " / ".join(count(c["violating_intervals"][k]) for k in KINDS), " / ".join(count(n[k]) for k in KINDS)])
    return table(["claim", "holds", "violating intervals (open / half-open / closed)", "intervals (open / half-open / closed)"], rows)


def checker_line(study: dict) -> str:
    ck = study["checker"]
    if ck["violations_confirmed"] != ck["violations_recounted"]:
        return f"{count(ck['intervals'])} intervals; violations confirmed exactly: only {count(ck['violations_confirmed'])} of {count(ck['violations_recounted'])}"
    return (
        f"{count(ck['intervals'])} intervals, {count(ck['uncertain_intervals'])} unsure and recounted exactly; {count(ck['verified_cases'])} sure cases "
        f"verified exactly with {ck['verify_mismatches']} mismatches; every violation confirmed exactly ({count(ck['violations_confirmed'])}/{count(ck['violations_recounted'])})"
    )


@block("claims", data="root_claims_1e8_report")
def doc_claims(study: dict) -> str:
    """The claims table and the counts after it, from the 1e8 report."""
    worst, ps = study["worst"], study["paper_searches"]
    ran = f"all {len(study['config']['distributions'])} distributions, {count(study['cases'])} cases = {study['chunks_done']}/{study['chunks_total']} chunks"
    roots = ", ".join(f"{n} {worst[n]['value']}" for n in ("front1", "front2", "front3", "back1", "back2"))
    seen = ps["per_interval_worst_observed"]
    return (
        f"**The run** (`tubejax study roots --count 1e8 --seed {study['config']['seed']}`, {ran}; its report is\n"
        "`docs/data/root_claims_1e8_report.json`, and `python experiments/root_claims.py --summary\n"
        "docs/data/root_claims_1e8_report.json` prints every table):\n\n"
        f"{claims_table(study)}\n\n"
        f"Most roots seen per interval: {roots}. Searches the paper's scheme needs per interval\n"
        "(roots of f''' + roots of f'' + minima among the roots of f'), worst observed: "
        f"front {seen['front']}, back {seen['back']} (the paper budgets {ps['per_interval_claimed_worst']}).\n"
        f"Checker: {checker_line(study)}."
    )


@block("kernel", data="root_claims_1e8_report")
def doc_kernel(study: dict) -> str:
    """The report's kernel columns: wrong hits against the dense float64 reference."""
    k = study["kernel"]

    def cell(group, key):
        v = k[group][key]
        return count(v["wrong_hits"]) + (f" ({count(v['hit_miss_disagreements'])} hit/miss)" if v["hit_miss_disagreements"] else "")

    cols = [("kernel_iterations_40", "kernel, float64 at 40"), ("paper_iterations_40", "paper's scheme, float64 at 40"), ("kernel_iterations_10", "kernel, float64 at 10"), ("kernel_float32_iterations_10", "kernel, float32 at 10")]
    what = {"risk": "risk cases (every case where a claim fails, and near-violations)", "sample": "random sample cases"}
    rows = [[f"{count(k[g]['cases'])} {what[g]}", *(cell(g, c) for c, _ in cols)] for g in ("risk", "sample")]
    return table(["cases", *(h for _, h in cols)], rows)


def summary(study: dict) -> str:
    """Markdown summary of a study report (the figures quoted in the README)."""
    kinds = KINDS
    lines = [f"{study['cases']:,} cases ({study['chunks_done']}/{study['chunks_total']} chunks), seed {study['config']['seed']}", ""]
    lines.append(claims_table(study))
    t = study["total"]
    lines.append("")
    lines.append("| roots per interval | " + " | ".join(str(i) for i in range(6)) + " |")
    lines.append("|---|" + "---|" * 6)
    for kind in kinds:
        for name in ("front1", "front2", "front3", "back1", "back2"):
            h = t["hist"][kind][name]
            lines.append(f"| {kind} {name} | " + " | ".join(f"{x:,}" for x in h[:6]) + " |")
    k = study["kernel"]
    lines.append("")
    lines.append("| kernel check | cases | " + " | ".join(x for x in k["risk"] if x != "cases") + " |")
    lines.append("|---|---|" + "---|" * (len(k["risk"]) - 1))
    for group in ("risk", "sample"):
        row = [f"{v['wrong_hits']} ({v['hit_miss_disagreements']} hit/miss), max {v['max_finite_error']:.2g}" for x, v in k[group].items() if x != "cases"]
        lines.append(f"| {group} | {k[group]['cases']:,} | " + " | ".join(row) + " |")
    ck = study["checker"]
    lines.append("")
    lines.append(
        f"checker: {ck['intervals']:,} intervals, {ck['uncertain_intervals']:,} unsure (recounted exactly: {ck['recounted_cases']:,} cases); "
        f"{ck['verified_cases']:,} sure cases verified exactly, {ck['verify_mismatches']} mismatches; violations confirmed exactly "
        f"{ck['violations_confirmed']:,}/{ck['violations_recounted']:,}"
    )
    ps = study["paper_searches"]["per_interval_worst_observed"]
    lines.append(f"searches per interval, worst observed: front {ps['front']}, back {ps['back']} (paper: 5); max counts: " + ", ".join(f"{n} {w['value']}" for n, w in study["worst"].items()))
    tm = study["timing"]
    if "run_wall_s" in tm:
        lines.append(f"wall time {tm['run_wall_s'] / 3600:.2f} h ({tm['chunks_run']} chunks, {tm['workers']} worker(s)), {tm['cases_per_s']:,.0f} cases/s")
    else:  # a report from before `run` recorded its elapsed time: the chunks' summed time
        lines.append(f"wall time {tm['wall_s'] / 3600:.2f} h, {tm['cases_per_s']:,.0f} cases/s")
    return "\n".join(lines)


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--quick", action="store_true", help="small sizes (CI)")
    ap.add_argument("--out", help="output JSON (default experiments/out/root_claims[_quick].json)")
    ap.add_argument("--no-progress", action="store_true")
    ap.add_argument("--workers", type=int, default=1, help="processes running the study's chunks (one per CPU core)")
    ap.add_argument("--no-adversarial", action="store_true")
    ap.add_argument("--adversarial-only", action="store_true", help="only the (cached) adversarial search")
    ap.add_argument("--figures-only", action="store_true", help="redraw the figures from an existing JSON")
    ap.add_argument("--from-report", help="write the JSON and figures from this study report.json (no new chunks)")
    ap.add_argument("--summary", help="print the markdown summary of a study report JSON (report.json or the experiment's JSON)")
    a = ap.parse_args()
    if a.summary:
        doc = json.loads(Path(a.summary).read_text())
        print(summary(doc["study"] if "experiment" in doc else doc))
    elif a.adversarial_only:
        for r in run_adversarial(seed=a.seed, quick=a.quick, out=a.out)["runs"]:
            print({k: v for k, v in r.items() if k != "best"})
    elif a.figures_only:
        import root_claims_figs

        root_claims_figs.draw(paths(a.quick, a.out)[0], ROOT / "paper_figs")
    else:
        doc = main(seed=a.seed, quick=a.quick, out=a.out, progress=not a.no_progress, adversarial=not a.no_adversarial, report=a.from_report, workers=a.workers)
        print("claims false:", ", ".join(doc["study"]["claims_false"]) or "none")
