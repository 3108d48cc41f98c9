"""`tubejax bench NAME`: run a benchmark and print its figures (see `tubejax.bench`).

Every option belongs to the benchmarks listed in its help; giving one to another
benchmark is an error. `python -m tubejax.bench NAME ...` is the same command line.
"""

from __future__ import annotations

from ._args import COUNT, COUNT0, POSITIVE, UsageError, add_common, comma_list, count_list, progress_enabled

#: The options of every benchmark, declared once: dest -> (flag, type, default, metavar, help).
#: A benchmark names the ones it takes in `tubejax.bench.BENCHES`.
OPTIONS = {
    "pairs": ("--pairs", COUNT, 200_000, "N", "(ray, sub-segment) pairs"),
    "points": ("--points", COUNT, 15_000, "N", "polyline points (50 per streamline)"),
    "tol": ("--tol", POSITIVE, 0.25, "X", "absolute tolerance"),
    "rays": ("--rays", COUNT, 100_000, "N", "rays (trace), pixels per frame (render)"),
    "segments": ("--segments", COUNT, 10_000, "N", "segments of the furball"),
    "frames": ("--frames", COUNT, None, "N", "frames per orbit (default 8; --protocol paper: 1 with --quick, else 16)"),
    "jax_frames": ("--jax-frames", COUNT0, 2, "N", "frames per view for the JAX reference (0: skip it)"),
    "method": ("--method", "methods", "bisection,cubic", "LIST", "comma-separated methods, the first is the ratio's baseline"),
    "adaptive": ("--adaptive", POSITIVE, None, "FRACTION", "also time each halving method with the adaptive count (pixel fraction)"),
    "protocol": ("--protocol", ("furball", "paper"), "furball", "NAME", "'paper': the paper's benchmark (experiments/render_bench.py: 1080p orbits, paper-sized sets, tessellation and Embree)"),
    "quick": ("--quick", "flag", None, None, "with --protocol paper: 1 frame per orbit"),
    "sizes": ("--sizes", count_list, (1_000, 10_000, 100_000), "LIST", "furball sizes (segments), comma-separated"),
    "frame_segments": ("--frame-segments", COUNT0, 787_327, "N", "segments of the 1920x1080 frame (0: skip it)"),
    "no_jax": ("--no-jax", "flag", None, None, "skip the JAX trace"),
    "brute": ("--brute", "flag", None, None, "also the JAX brute force on 16,384 rays per view"),
}


def register(sub) -> None:
    from ..bench import BENCHES
    from ..methods import METHODS

    p = sub.add_parser("bench", help="run a benchmark and print its figures", description=__doc__)
    p.add_argument("name", choices=tuple(BENCHES), metavar="NAME", help=f"which benchmark: {', '.join(BENCHES)}")
    for dest, (flag, kind, default, metavar, text) in OPTIONS.items():
        users = [name for name, b in BENCHES.items() if dest in b.options]
        kind = comma_list(METHODS) if kind == "methods" else kind
        shown = "" if default is None else f"; default: {default}"
        if kind == "flag":
            p.add_argument(flag, dest=dest, action="store_true", default=None, help=f"{', '.join(users)}: {text}")
        elif isinstance(kind, tuple):
            p.add_argument(flag, dest=dest, choices=kind, default=None, help=f"{', '.join(users)}: {text}{shown}")
        else:
            p.add_argument(flag, dest=dest, type=kind, default=None, metavar=metavar, help=f"{', '.join(users)}: {text}{shown}")
    add_common(p, outputs=False, jax=False)  # no compilation cache: the figures include compiling
    p.set_defaults(func=run, check=check)


def check(args) -> None:
    from ..bench import BENCHES

    bench = BENCHES[args.name]
    foreign = [OPTIONS[d][0] for d in OPTIONS if getattr(args, d) is not None and d not in bench.options]
    if foreign:
        takes = ", ".join(OPTIONS[d][0] for d in bench.options) or "no options"
        raise UsageError(f"argument {foreign[0]}: not an option of bench {args.name} (it takes {takes})")


def run(args) -> int:
    import jax

    from ..bench import BENCHES
    from ._progress import ticker

    bench = BENCHES[args.name]
    kwargs = {}
    for dest, keyword in bench.options.items():
        value = getattr(args, dest)
        kwargs[keyword] = OPTIONS[dest][2] if value is None else value
    if "method" in bench.options and isinstance(kwargs[bench.options["method"]], str):
        kwargs[bench.options["method"]] = tuple(kwargs[bench.options["method"]].split(","))
    print(f"jax {jax.__version__} on {jax.devices()[0].platform} ({jax.device_count()} device(s))")
    with ticker(f"bench {args.name}", progress_enabled(args)):
        bench.fn(**kwargs)
    return 0
