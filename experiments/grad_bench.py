"""The gradient of `tubejax.trace` against its forward pass (`tubejax.bench.bench_grad`, as
`tubejax bench grad` runs it), as a JSON and the cost table of docs/gradients.md.

    python experiments/grad_bench.py [--quick] [--rays N] [--segments N] [--method LIST] [--record]

Camera rays (the close orbit view) at a furball, float32: the host `trace` (BVH), the eager
`eqx.filter_grad` of a loss of every output (the host `trace` chooses, then the
re-evaluation and its reverse pass) and its `eqx.filter_jit` (the in-program brute-force
search chooses); compiled first, then alternating, best of 3. Default 20,000 rays and 2,000
segments (`bench grad`'s own default, 1e5 rays and 1e4 segments, takes beyond 14 minutes
jitted on 2 shared cores); `--quick`: 2,000 rays, 200 segments.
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


def main(*, seed: int = 0, quick: bool = False, rays: int | None = None, segments: int | None = None, methods=("cubic",), out=None) -> dict:
    from tubejax.bench import bench_grad

    cfg = dict(n=rays or (2_000 if quick else 20_000), segments=segments or (200 if quick else 2_000), methods=tuple(methods))
    res = metadata({"quick": quick, **cfg}, seed)
    res["load_average_start"] = os.getloadavg()
    res["rows"] = bench_grad(**cfg)
    res["load_average_end"] = os.getloadavg()
    print("wrote", write_json("grad_bench", res, out))
    return res


@block("cost")
def doc_cost(res: dict) -> str:
    """Seconds of the forward pass, the eager gradient and the jitted gradient, and their ratios."""
    out = []
    for r in res["rows"]:
        same = f"tubejax bench grad --rays {r['rays']} --segments {res['config']['segments']} --method {r['method']}"
        out += [f"`{res['command']}` (the same as `{same}`): {count(r['rays'])} rays, furball of {count(r['segments'])} segments, `{r['method']}`, "
                f"{100 * r['hit_fraction']:.0f}% of the rays hit; 2 shared cores, load average {load_range(res)}:", ""]
        out.append(table(["", "seconds", "/ forward"], [
            ["forward: host `trace` (BVH)", num(r["forward_s"], 3), "1"],
            ["`eqx.filter_grad`, eager: host `trace` chooses, re-evaluation + reverse pass", num(r["gradient_s"], 3), num(r["ratio"], 3)],
            ["`eqx.filter_jit(eqx.filter_grad)`: the in-program brute-force search chooses", num(r["jit_gradient_s"], 3), num(r["jit_ratio"], 3)],
        ]))
        out.append("")
    return "\n".join(out)


if __name__ == "__main__":
    ap = parser(__doc__, record=True)
    ap.add_argument("--rays", type=int, default=None, help="camera rays (default 20,000; --quick: 2,000)")
    ap.add_argument("--segments", type=int, default=None, help="furball segments (default 2,000; --quick: 200)")
    ap.add_argument("--method", default="cubic", help="comma-separated intersection methods")
    args = ap.parse_args()
    main(seed=args.seed, quick=args.quick, rays=args.rays, segments=args.segments, methods=args.method.split(","), out=out_path(args, "grad_bench"))
