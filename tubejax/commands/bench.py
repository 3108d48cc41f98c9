"""`tubejax bench NAME`: run a benchmark and print its figures (see `tubejax.bench`)."""

from __future__ import annotations


def register(sub) -> None:
    from ..bench import BENCHES

    p = sub.add_parser("bench", help="run a benchmark and print its figures", description=__doc__)
    p.add_argument("name", choices=sorted(BENCHES), help="which benchmark")
    p.add_argument("--pairs", type=int, default=None, help="problem size (default: the benchmark's own)")
    p.set_defaults(func=run)


def run(args) -> int:
    from ..bench import main

    return main([args.name] + ([] if args.pairs is None else ["--pairs", str(args.pairs)]))
