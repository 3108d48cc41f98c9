"""GLSL frame times of every intersection method at its default count, and of the adaptive
count, on furball orbits (`tubejax.bench.bench_render`, as `tubejax bench render` runs it),
as a JSON and the two frame-time tables of docs/methods.md.

    python experiments/method_frames.py [--quick] [--rounds N] [--record]

GLSL only (`jax_frames=0`), furball of 10,000 segments, 512 x 512, 8 frames per far and
close orbit (`--quick`: 1,000 segments, 128 x 128, 2 frames). Each round runs
`bench_render` once per method of `METHODS` (`tubejax bench render --method M`), those of
`ADAPTIVE_METHODS` also adaptive (`tubejax.methods.adaptive`, a bound of `ADAPTIVE` px, 30
halvings at most); the rounds interleave the methods, and a table gives each method's best
round (the median frame of an orbit, lowest over the rounds): llvmpipe's frame time doubles
while another job holds one of the two cores, which a single pass cannot tell from the
method's cost.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE))

from _common import metadata, out_path, parser, write_json  # noqa: E402
from _docs import block, count, load_range, num, table  # noqa: E402

METHODS = ("bisection", "newton", "itp", "quartic", "cubic", "sphere_tracing")
ADAPTIVE_METHODS = ("bisection", "cubic")
ADAPTIVE = 0.5
ROUNDS = 5


def main(*, seed: int = 0, quick: bool = False, rounds: int = ROUNDS, out=None) -> dict:
    from tubejax.bench import bench_render

    cfg = dict(n=128 * 128, segments=1_000, frames=2) if quick else dict(n=512 * 512, segments=10_000, frames=8)
    res = metadata({"quick": quick, **cfg, "jax_frames": 0, "methods": METHODS, "adaptive_methods": ADAPTIVE_METHODS, "adaptive": ADAPTIVE, "rounds": rounds}, seed)
    res["load_average_start"] = os.getloadavg()
    res["rounds"] = []
    for _ in range(rounds):
        rows = []
        for m in METHODS:
            rows += bench_render(**cfg, jax_frames=0, methods=(m,), adaptive=ADAPTIVE if m in ADAPTIVE_METHODS else None)
        res["rounds"].append(rows)
    res["load_average_end"] = os.getloadavg()
    print("wrote", write_json("method_frames", res, out))
    return res


def _best(res: dict) -> dict:
    """{method: {iterations, far, close, spread}}: the median GLSL frame (shaded) per view,
    lowest over the rounds, in the order of the first round; spread: the largest ratio of a
    view's slowest round to its fastest."""
    seen: dict = {}
    for rows in res["rounds"]:
        for r in rows:
            if r["renderer"] == "glsl" and r["mode"] == "shade":
                seen.setdefault(r["method"], {"iterations": r["iterations"]}).setdefault(r["view"], []).append(r["median_ms"])
    return {m: {"iterations": v["iterations"], **{w: min(v[w]) for w in ("far", "close")}, "spread": max(max(v[w]) / min(v[w]) for w in ("far", "close"))} for m, v in seen.items()}


def _scene(res: dict) -> str:
    c = res["config"]
    side = int(round(c["n"] ** 0.5))
    return (f"furball of {count(c['segments'])} segments, {side}x{side}, `--frames {c['frames']} --jax-frames 0`: the median of {c['frames']} frames per far / close orbit, "
            f"best of {c['rounds']} interleaved rounds")


@block("methods")
def doc_methods(res: dict) -> str:
    """Far and close ms per frame of each method at its default count, over the first
    method's, and the rounds' spread (the noise of this table)."""
    best = _best(res)
    fixed = [m for m in best if "+adaptive" not in m]
    first = best[fixed[0]]
    rows = [[f"{m} ({best[m]['iterations']})", num(best[m]["far"], 3), num(best[m]["close"], 3), f"{best[m]['far'] / first['far']:.2f} / {best[m]['close'] / first['close']:.2f}"] for m in fixed]
    spread = max(best[m]["spread"] for m in fixed)
    head = f"`{res['command']}`: GLSL on llvmpipe, each method at its default count (in brackets), {_scene(res)}; 2 shared cores, load average {load_range(res)}:\n\n"
    tail = f"\n\nA method's rounds differ by up to {spread:.2f}x (slowest over fastest round of a view): the noise under which the table ranks the methods."
    return head + table(["method", "far ms", "close ms", f"/ {fixed[0]}, far / close"], rows) + tail


@block("adaptive")
def doc_adaptive(res: dict) -> str:
    """Far and close ms per frame at the default count and adaptive, per method, with the ratio."""
    best = _best(res)
    rows = []
    for m, r in best.items():
        if "+adaptive" not in m:
            continue
        base = best[m.split("+")[0]]
        rows.append([f"{m.split('+')[0]} ({base['iterations']})", num(base["far"], 3), num(base["close"], 3),
                     num(r["far"], 3), num(r["close"], 3), f"{r['far'] / base['far']:.2f} / {r['close'] / base['close']:.2f}"])
    head = (f"`{res['command']}` (the same rounds): GLSL on llvmpipe, {_scene(res)}, adaptive bound {res['config']['adaptive']:g} px (at most 30 halvings); "
            f"2 shared cores, load average {load_range(res)}:\n\n")
    return head + table(["method (default count)", "default far ms", "default close ms", "adaptive far ms", "adaptive close ms", "adaptive / default, far / close"], rows)


if __name__ == "__main__":
    ap = parser(__doc__, record=True)
    ap.add_argument("--rounds", type=int, default=ROUNDS, help="interleaved rounds; each figure is its best")
    args = ap.parse_args()
    main(seed=args.seed, quick=args.quick, rounds=args.rounds, out=out_path(args, "method_frames"))
