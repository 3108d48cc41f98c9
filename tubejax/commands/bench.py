"""`tubejax bench NAME`: run a benchmark and print its figures (see `tubejax.bench`)."""

from __future__ import annotations


def register(sub) -> None:
    from ..bench import BENCHES

    p = sub.add_parser("bench", help="run a benchmark and print its figures", description=__doc__)
    p.add_argument("name", choices=sorted(BENCHES), help="which benchmark")
    p.add_argument("--pairs", type=int, default=200_000, help="intersect: (ray, sub-segment) pairs")
    p.add_argument("--points", type=int, default=15_000, help="fit: polyline points (50 per streamline)")
    p.add_argument("--tol", type=float, default=0.25, help="fit: absolute tolerance")
    p.add_argument("--rays", type=int, default=100_000, help="trace: rays; render: pixels per frame")
    p.add_argument("--segments", type=int, default=10_000, help="trace, render: segments")
    p.add_argument("--frames", type=int, default=None, help="render: frames per orbit (default 8; --protocol paper: 1 with --quick, else 16)")
    p.add_argument("--method", default="bisection,cubic", help="render: comma-separated methods, the first is the ratio's baseline")
    p.add_argument("--protocol", choices=("furball", "paper"), default="furball", help="render: 'paper' runs the paper's benchmark (experiments/render_bench.py)")
    p.add_argument("--quick", action="store_true", help="render --protocol paper: 1 frame per orbit")
    p.set_defaults(func=run)


def run(args) -> int:
    from ..bench import main

    return main([args.name, "--pairs", str(args.pairs), "--points", str(args.points), "--tol", str(args.tol), "--rays", str(args.rays), "--segments", str(args.segments), *(["--frames", str(args.frames)] if args.frames else []), "--method", args.method, "--protocol", args.protocol, *(["--quick"] if args.quick else [])])
