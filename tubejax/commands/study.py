"""`tubejax study roots`: check the paper's root-count claims (Sect. 3.2) at scale.

Two modes:

- a study run: `tubejax study roots --count 1e8 --distribution all --seed 0 --out DIR`
  samples (ray, sub-segment) cases, counts the roots of f', f'', f''' per g > 0 interval
  (JAX checker, certified recounts where it is unsure), appends one line per chunk to
  DIR/chunks.jsonl (resumable: run the same command again) and writes DIR/report.json
  (or --json PATH) and DIR/counterexamples.npz;
- given cases: `tubejax study roots --cases C.npz --json OUT.json` reads quadratic
  sub-segments and rays (`control (M,3,3)`, `control_radius (M,3)`, `origin (M,3)`,
  `direction (M,3)`, ray i with sub-segment i) and writes, per case, every maximal
  interval of [0, 1] where g > 0 with the certified number of stationary points of
  f = h - sqrt(g) in it: {"cases": [{"intervals": [{"t0", "t1", "stationary_points"}]}]}.
"""

from __future__ import annotations

import argparse
import json


def register(sub) -> None:
    p = sub.add_parser("study", help="numerical studies of the method (root counts of f)", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    studies = p.add_subparsers(dest="study", metavar="STUDY")
    r = studies.add_parser("roots", help="root counts of f', f'', f''' per g>0 interval", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    r.add_argument("--cases", help="case file (.npz) to count exactly instead of sampling")
    r.add_argument("--json", help="output JSON (cases mode: required; study mode: default OUT/report.json)")
    r.add_argument("--detail", action="store_true", help="cases mode: also f'', f''' and the back branch, with root kinds")
    r.add_argument("--count", type=float, default=1e6, help="number of sampled cases (rounded up to whole chunks; default 1e6)")
    r.add_argument("--distribution", action="append", help="distribution name, comma list or 'all' (repeatable; default all)")
    r.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    r.add_argument("--out", help="study folder for chunks.jsonl, report.json, counterexamples.npz")
    r.add_argument("--chunk", type=int, default=65536, help="cases per chunk, one JSON line each (default 65536)")
    r.add_argument("--max-chunks", type=int, default=None, help="stop after this many new chunks (resume later)")
    r.add_argument("--no-progress", action="store_true", help="no progress bar")
    r.set_defaults(func=run)
    p.set_defaults(func=lambda args: (p.print_help(), 2)[1])


def _distributions(values):
    from ..study import DISTRIBUTIONS

    if not values:
        return tuple(DISTRIBUTIONS)
    names = [n.strip() for v in values for n in v.split(",") if n.strip()]
    if "all" in names:
        return tuple(DISTRIBUTIONS)
    unknown = [n for n in names if n not in DISTRIBUTIONS]
    if unknown:
        raise ValueError(f"unknown distribution(s) {', '.join(unknown)}; known: all, {', '.join(DISTRIBUTIONS)}")
    return tuple(dict.fromkeys(names))


def run(args: argparse.Namespace) -> int:
    import jax

    jax.config.update("jax_enable_x64", True)  # the study is float64 throughout
    from ..io import atomic_write
    from ..study import StudyConfig, count_case_file, provenance, run_study

    if args.cases:
        if not args.json:
            raise ValueError("--cases needs --json OUT.json")
        doc = count_case_file(args.cases, detail=args.detail)
        with atomic_write(args.json, "w") as fh:
            json.dump(doc, fh, indent=1)
        n_int = sum(len(c["intervals"]) for c in doc["cases"])
        most = max((iv["stationary_points"] if "stationary_points" in iv else iv["front1"] for c in doc["cases"] for iv in c["intervals"]), default=0)
        print(f"wrote {args.json}: {len(doc['cases'])} cases, {n_int} intervals, at most {most} stationary points in one interval")
        return 0

    if not args.out:
        raise ValueError("a study run needs --out DIR (or give --cases C.npz --json OUT.json)")
    if not args.count >= 1:
        raise ValueError(f"--count must be at least 1, got {args.count}")
    config = StudyConfig(cases=int(args.count), distributions=_distributions(args.distribution), seed=args.seed, chunk=args.chunk)
    report = run_study(config, args.out, progress=not args.no_progress, max_chunks=args.max_chunks)
    report["provenance"] = provenance()
    path = args.json or f"{args.out}/report.json"
    with atomic_write(path, "w") as fh:
        json.dump(report, fh, indent=1)
    false = report["claims_false"]
    print(f"{report['chunks_done']}/{report['chunks_total']} chunks, {report['cases']} cases; claims false: {', '.join(false) or 'none'}; report {path}")
    return 0
