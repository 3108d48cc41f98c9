"""Experiment: are the paper's root-count claims (Sect. 3.2) true? At scale, with certainty.

    python experiments/root_claims.py            # 1e8 cases (about 2 h on 2 cores), resumable
    python experiments/root_claims.py --quick    # 2 chunks of 4096 cases per distribution
    python experiments/root_claims.py --figures-only   # redraw paper_figs/ from the JSON

Runs `tubejax.study.run_study` (the same as `tubejax study roots`) in
experiments/out/root_claims[_quick]/run/ (interrupt and rerun: it resumes), then the
adversarial search, and writes experiments/out/root_claims[_quick].json (config, seed,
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

FULL = {"cases": 100_000_000, "chunk": 65536, "adversarial_seeds": 8, "adversarial_steps": 200}
QUICK = {"cases": 2 * 10 * 4096, "chunk": 4096, "adversarial_seeds": 1, "adversarial_steps": 30}


def paths(quick: bool, out=None):
    name = "root_claims_quick" if quick else "root_claims"
    out = Path(out) if out else HERE / "out" / f"{name}.json"
    return out, HERE / "out" / name / "run"


def main(*, seed: int = 0, quick: bool = False, out=None, progress: bool = True, adversarial: bool = True) -> dict:
    import jax

    jax.config.update("jax_enable_x64", True)
    import numpy as np

    from tubejax.io import atomic_write
    from tubejax.study import StudyConfig, provenance, run_study, save_cases
    from tubejax.study._adversarial import adversarial_search
    from tubejax.study._runner import counterexample_cases

    size = QUICK if quick else FULL
    json_path, run_dir = paths(quick, out)
    config = StudyConfig(cases=size["cases"], chunk=size["chunk"], seed=seed)
    report = run_study(config, run_dir, progress=progress)
    doc = {"experiment": "root_claims", "seed": seed, "quick": quick, "config": config.as_dict(), "provenance": provenance(), "study": report}
    if adversarial:
        adv = adversarial_search(seed=seed, seeds_per_distribution=size["adversarial_seeds"], max_steps=size["adversarial_steps"])
        doc["adversarial"] = adv["runs"]
        save_cases(json_path.with_name(json_path.stem + "_adversarial.npz"), adv["cases"], label=np.array(adv["labels"]))
    cases, labels = counterexample_cases(report)
    if cases is not None:
        save_cases(json_path.with_name(json_path.stem + "_counterexamples.npz"), cases, label=np.array(labels))
    with atomic_write(json_path, "w") as fh:
        json.dump(doc, fh, indent=1)
    import root_claims_figs

    root_claims_figs.draw(json_path, ROOT / "paper_figs")
    return doc


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--quick", action="store_true", help="small sizes (CI)")
    ap.add_argument("--out", help="output JSON (default experiments/out/root_claims[_quick].json)")
    ap.add_argument("--no-progress", action="store_true")
    ap.add_argument("--no-adversarial", action="store_true")
    ap.add_argument("--figures-only", action="store_true", help="redraw the figures from an existing JSON")
    a = ap.parse_args()
    if a.figures_only:
        import root_claims_figs

        root_claims_figs.draw(paths(a.quick, a.out)[0], ROOT / "paper_figs")
    else:
        doc = main(seed=a.seed, quick=a.quick, out=a.out, progress=not a.no_progress, adversarial=not a.no_adversarial)
        print("claims false:", ", ".join(doc["study"]["claims_false"]) or "none")
