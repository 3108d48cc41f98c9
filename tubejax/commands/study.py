"""`tubejax study roots [CASES]`: check the paper's root-count claims (Sect. 3.2) at scale.

Two modes:

- a study run: `tubejax study roots --count 1e8 --distribution all --seed 0 --out DIR`
  samples (ray, sub-segment) cases, counts the roots of f', f'', f''' per g > 0 interval
  (JAX checker, certified recounts where it is unsure), appends one line per chunk to
  DIR/chunks.jsonl and writes DIR/report.json (or --json PATH) and
  DIR/counterexamples.npz. Resumable: run the same command again (it says how many chunks
  it found); the files in DIR are rewritten by every run of that folder. `--workers 2`
  runs chunks in two processes (on a 2-core CPU about twice as fast, same results);
- given cases: `tubejax study roots CASES.npz --json OUT.json` reads quadratic
  sub-segments and rays (`control (M,3,3)`, `control_radius (M,3)`, `origin (M,3)`,
  `direction (M,3)`, ray i with sub-segment i) and writes, per case, every maximal
  interval of [0, 1] where g > 0 with the certified number of stationary points of
  f = h - sqrt(g) in it: {"cases": [{"intervals": [{"t0", "t1", "stationary_points"}]}]}.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from ._args import COUNT, SEED, UsageError, add_common, add_folder, add_input, check_output_path, number, progress_enabled, use_compilation_cache


def register(sub) -> None:
    p = sub.add_parser("study", help="numerical studies of the method (root counts of f)", description=__doc__)
    studies = p.add_subparsers(dest="study", metavar="STUDY", parser_class=type(p))
    r = studies.add_parser("roots", help="root counts of f', f'', f''' per g>0 interval", description=__doc__)
    add_input(r, "cases", nargs="?", metavar="CASES", formats=(".npz",), what="case file", help="case file to count exactly instead of sampling")
    add_input(r, "--cases", dest="cases_option", metavar="CASES", formats=(".npz",), what="case file", help=argparse.SUPPRESS)  # older spelling
    r.add_argument("--json", help="output JSON (cases mode: required; study mode: default OUT/report.json)")
    r.add_argument("--detail", action="store_true", help="cases mode: also f'', f''' and the back branch, with root kinds")
    r.add_argument("--count", type=number(1, 1e12), default=1e6, help="number of sampled cases, rounded up to whole chunks")
    r.add_argument("--distribution", action="append", help="distribution name, comma list or 'all' (repeatable; default: all)")
    r.add_argument("--seed", type=SEED, default=0, help="random seed")
    add_folder(r, "--out", help="study folder for chunks.jsonl, report.json, counterexamples.npz (created; reused to resume)")
    r.add_argument("--chunk", type=COUNT, default=65536, help="cases per chunk, one JSON line each")
    r.add_argument("--max-chunks", type=COUNT, default=None, help="stop after this many new chunks (resume later)")
    r.add_argument("--workers", type=number(1, 256, integer=True), default=1, help="worker processes running chunks in parallel (one per CPU core; the results are the same)")
    r.add_argument("--no-progress", action="store_true", help=argparse.SUPPRESS)  # older spelling of --progress off
    add_common(r)
    r.set_defaults(func=run, check=check)
    p.set_defaults(func=lambda args: (p.print_help(), 2)[1])


def _distributions(values):
    from ..study import DISTRIBUTIONS

    if not values:
        return tuple(DISTRIBUTIONS)
    names = [n.strip() for v in values for n in v.split(",") if n.strip()]
    if "all" in names:
        return tuple(DISTRIBUTIONS)
    unknown = [n for n in names if n not in DISTRIBUTIONS]
    if unknown or not names:
        raise UsageError(f"argument --distribution: unknown distribution(s) {', '.join(unknown) or repr(values)}; known: all, {', '.join(DISTRIBUTIONS)}")
    return tuple(dict.fromkeys(names))


def check(args) -> None:
    if args.cases_option is not None:
        if args.cases is not None:
            raise UsageError("give the case file once (positional CASES; --cases is its old spelling)")
        args.cases, args.cases_option = args.cases_option, None
    if args.cases:
        if not args.json:
            raise UsageError("a case file needs --json OUT.json")
        check_output_path(args.json, "--json", force=args.force, formats=(".json",), what="report")
    elif not args.out:
        raise UsageError("a study run needs --out DIR (or give a case file CASES.npz and --json OUT.json)")
    else:
        args.distributions = _distributions(args.distribution)


def run(args: argparse.Namespace) -> int:
    if args.cases:
        return _count_cases(args)
    import jax

    jax.config.update("jax_enable_x64", True)  # the study is float64 throughout
    use_compilation_cache(args)  # worker processes share it
    from ..io import atomic_write
    from ..study import StudyConfig, chunks_on_file, provenance, run_study

    config = StudyConfig(cases=int(-(-args.count // 1)), distributions=args.distributions, seed=args.seed, chunk=args.chunk)
    out = Path(args.out)
    resuming = (out / "config.json").exists()
    path = args.json or str(out / "report.json")
    if args.json:  # replaced by a run that resumes this folder, else kept unless --force
        check_output_path(args.json, "--json", force=args.force or resuming, formats=(".json",), what="report")
    found = chunks_on_file(config, out) if resuming else 0
    if found:
        print(f"resuming {out}: {found} of {config.n_chunks} chunks on file", file=sys.stderr)
    args.on_interrupt = lambda: (
        f"{chunks_on_file(config, out)} of {config.n_chunks} chunks saved in {out / 'chunks.jsonl'}; run the same command again to resume"
    )
    report = run_study(config, out, progress=progress_enabled(args) and not args.no_progress, max_chunks=args.max_chunks, workers=args.workers)
    report["provenance"] = provenance()
    with atomic_write(path, "w") as fh:
        json.dump(report, fh, indent=1)
    false = report["claims_false"]
    print(f"{report['chunks_done']}/{report['chunks_total']} chunks, {report['cases']} cases; claims false: {', '.join(false) or 'none'}; report {path}")
    return 0


def _count_cases(args) -> int:
    import jax

    jax.config.update("jax_enable_x64", True)  # the study is float64 throughout
    from ..io import atomic_write
    from ..study import count_case_file

    doc = count_case_file(args.cases, detail=args.detail)
    with atomic_write(args.json, "w") as fh:
        json.dump(doc, fh, indent=1)
    n_int = sum(len(c["intervals"]) for c in doc["cases"])
    most = max((iv["stationary_points"] if "stationary_points" in iv else iv["front1"] for c in doc["cases"] for iv in c["intervals"]), default=0)
    print(f"wrote {args.json}: {len(doc['cases'])} cases, {n_int} intervals, at most {most} stationary points in one interval")
    return 0
