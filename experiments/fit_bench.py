"""The fitter and every baseline on the fornix and `bench fit`'s synthetic tractogram, in one
process (`tubejax.bench.bench_fit`, as `tubejax bench fit` runs it), as a JSON and the
method tables of docs/fitting.md.

    python experiments/fit_bench.py [--quick] [--points N] [--tol MM] [--record]

The fornix (DIPY's bundled 300 streamlines; without dipy the tractography-like set of
`tubejax.flows`) and a synthetic tractogram of about `--points` points (default 15,000;
`--quick`: 3,000), at `--tol` mm (default 0.25). Every method is called once (its first
call) and its result measured by the same `tubejax.fit.measure` definitions.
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

DIPY = "DIPY compress_streamlines"
SPLPREP = "scipy splprep"


def main(*, seed: int = 0, quick: bool = False, points: int | None = None, tol: float = 0.25, out=None) -> dict:
    from tubejax.bench import bench_fit

    n = points or (3_000 if quick else 15_000)
    res = metadata({"quick": quick, "points": n, "tolerance": tol}, seed)
    res["load_average_start"] = os.getloadavg()
    res["sets"] = bench_fit(n=n, tol=tol, seed=seed)
    res["load_average_end"] = os.getloadavg()
    print("wrote", write_json("fit_bench", res, out))
    return res


def _method_rows(s: dict) -> list[list[str]]:
    rows = []
    for label, r in s["rows"].items():
        name, nodes = label, count(r["nodes"])
        if label == "fit":
            name = "tubejax fit"
        elif label == DIPY:
            name = f"{label} (its time alone: {num(1e3 * r['own_seconds'])} ms)"
        elif label == SPLPREP:
            nodes = f"{count(r['nodes'])} ({count(r['knots'])} knots)"
        rows.append([name, num(r["seconds"], 3), num(r["points_per_second"]), nodes, count(r["segments"]), f"{r['max_distance']:.4f}", count(r["points_above"])])
    return rows


@block("methods")
def doc_methods(res: dict) -> str:
    """Per polyline set: every method's seconds, points/s, nodes, segments and errors, and the
    fitter's nodes against DIPY's points and splprep's knots."""
    out = [f"`{res['command']}` (`tubejax.bench.bench_fit`, as `tubejax bench fit` runs it), tolerance {num(res['config']['tolerance'])} mm, "
           f"first call of each method, in one process; 2 shared cores, load average {load_range(res)}:"]
    head = ["method", "seconds", "points/s", "nodes", "segments", "max distance", "points above"]
    for name, s in res["sets"].items():
        out += ["", f"**{name[0].upper() + name[1:]}** ({count(s['streamlines'])} streamlines, {count(s['points'])} points):", "", table(head, _method_rows(s))]
        fit = s["rows"]["fit"]
        parts = []
        if "nodes_over_dipy_points" in s:
            parts.append(f"{1 / s['nodes_over_dipy_points']:.2f}x fewer nodes than DIPY's points ({s['nodes_over_dipy_points']:.3f})")
        parts.append(f"{s['nodes_over_splprep_knots']:.3f} of splprep's knots")
        within = "every point within tolerance" if all(r["points_above"] == 0 for r in s["rows"].values()) else "some points above tolerance"
        out += ["", f"The fit keeps {' and '.join(parts)}, at {num(fit['points_per_second'])} points/s; {within}."]
    out += ["", "The baselines' seconds include measuring their result; a spline's knots are its segments plus one per tube."]
    return "\n".join(out)


if __name__ == "__main__":
    ap = parser(__doc__, record=True)
    ap.add_argument("--points", type=int, default=None, help="points of the synthetic tractogram (default 15,000; --quick: 3,000)")
    ap.add_argument("--tol", type=float, default=0.25, help="tolerance in mm")
    args = ap.parse_args()
    main(seed=args.seed, quick=args.quick, points=args.points, tol=args.tol, out=out_path(args, "fit_bench"))
