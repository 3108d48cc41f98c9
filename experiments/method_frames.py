"""GLSL frame times of every intersection method at its default count, and of the adaptive
count, on furball orbits (`tubejax.bench.bench_render`, as `tubejax bench render` runs it),
as a JSON and the two frame-time tables of docs/methods.md.

    python experiments/method_frames.py [--quick] [--record]

Two runs of `bench_render` in one process, GLSL only (`jax_frames=0`): the methods in
`METHODS` (bisection first and again last, so the load's drift shows), then bisection and
cubic at their default counts and adaptive (`tubejax.methods.adaptive`, a bound of
`ADAPTIVE` px, 30 halvings at most). Furball of 10,000 segments, 512 x 512, 8 frames per far
and close orbit (`--quick`: 1,000 segments, 128 x 128, 2 frames).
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

METHODS = ("bisection", "newton", "itp", "quartic", "cubic", "sphere_tracing", "bisection")
ADAPTIVE_METHODS = ("bisection", "cubic")
ADAPTIVE = 0.5


def main(*, seed: int = 0, quick: bool = False, out=None) -> dict:
    from tubejax.bench import bench_render

    cfg = dict(n=128 * 128, segments=1_000, frames=2) if quick else dict(n=512 * 512, segments=10_000, frames=8)
    res = metadata({"quick": quick, **cfg, "jax_frames": 0, "methods": METHODS, "adaptive_methods": ADAPTIVE_METHODS, "adaptive": ADAPTIVE}, seed)
    res["load_average_start"] = os.getloadavg()
    res["methods"] = bench_render(**cfg, jax_frames=0, methods=METHODS)
    res["adaptive"] = bench_render(**cfg, jax_frames=0, methods=ADAPTIVE_METHODS, adaptive=ADAPTIVE)
    res["load_average_end"] = os.getloadavg()
    print("wrote", write_json("method_frames", res, out))
    return res


def _runs(rows: list[dict]) -> list[dict]:
    """The shaded GLSL rows as runs in order: {method, iterations, far, close} (ms per frame);
    a method timed twice gives two runs."""
    runs = []
    for r in rows:
        if r["renderer"] != "glsl" or r["mode"] != "shade":
            continue
        if not runs or runs[-1]["method"] != r["method"] or r["view"] in runs[-1]:
            runs.append({"method": r["method"], "iterations": r["iterations"]})
        runs[-1][r["view"]] = r["mean_ms"]
    return runs


def _scene(res: dict) -> str:
    c = res["config"]
    side = int(round(c["n"] ** 0.5))
    return f"furball of {count(c['segments'])} segments, {side}x{side}, mean of {c['frames']} frames per far / close orbit"


@block("methods")
def doc_methods(res: dict) -> str:
    """Far and close ms per frame of each method at its default count, and the drift between
    the first and the last run of the repeated method."""
    runs = _runs(res["methods"])
    rows = []
    for i, r in enumerate(runs):
        label = f"{r['method']} ({r['iterations']})"
        if i and r["method"] == runs[0]["method"]:
            label += " again, at the end"
        rows.append([label, num(r["far"], 3), num(r["close"], 3)])
    first, last = runs[0], runs[-1]
    drift = ""
    if last is not first and last["method"] == first["method"]:
        d = [100 * abs(last[v] / first[v] - 1) for v in ("far", "close")]
        drift = f"\n\nThe two {first['method']} runs differ by {d[0]:.0f}% (far) and {d[1]:.0f}% (close): the load's drift over the run."
    head = f"`{res['command']}`: GLSL on llvmpipe, each method at its default count (in brackets), {_scene(res)}; 2 shared cores, load average {load_range(res)}:\n\n"
    return head + table(["method", "far ms", "close ms"], rows) + drift


@block("adaptive")
def doc_adaptive(res: dict) -> str:
    """Far and close ms per frame at the default count and adaptive, per method, with the ratio."""
    runs = _runs(res["adaptive"])
    fixed = {r["method"]: r for r in runs if "+adaptive" not in r["method"]}
    rows = []
    for r in runs:
        if "+adaptive" not in r["method"]:
            continue
        base = fixed[r["method"].split("+")[0]]
        rows.append([f"{base['method']} ({base['iterations']})", num(base["far"], 3), num(base["close"], 3),
                     num(r["far"], 3), num(r["close"], 3), f"{r['far'] / base['far']:.2f} / {r['close'] / base['close']:.2f}"])
    head = (f"`{res['command']}`: GLSL on llvmpipe, {_scene(res)}, adaptive bound {res['config']['adaptive']:g} px (at most 30 halvings); "
            f"2 shared cores, load average {load_range(res)}:\n\n")
    return head + table(["method (default count)", "default far ms", "default close ms", "adaptive far ms", "adaptive close ms", "adaptive / default, far / close"], rows)


if __name__ == "__main__":
    ap = parser(__doc__, record=True)
    args = ap.parse_args()
    main(seed=args.seed, quick=args.quick, out=out_path(args, "method_frames"))
