"""`tubejax fit INPUT --tol X --out OUT.npz`: fit Hermite tubes with few nodes to polylines.

INPUT is any polyline file (`.csv`, `.trk`, `.tck`; `.npz` / `.bezdat` tube files give
their node chains). Every input point ends within `--tol` of the fitted centre curve and
radius (absolute, or a fraction of the point's radius with `--relative`). Prints one summary
line with node counts and errors; exits with status 3 if some points could not be brought
within tolerance (the summary then says how many). `tubejax render OUT.npz` renders it.
"""

from __future__ import annotations

import argparse
import json
import time


def register(sub) -> None:
    p = sub.add_parser("fit", help="fit Hermite tubes with few nodes to polylines under an error bound", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("input", help="polyline file (.csv, .trk, .tck, .npz, .bezdat)")
    p.add_argument("--tol", type=float, required=True, help="error bound per point (units of the data, or fraction of the radius with --relative)")
    p.add_argument("--relative", action="store_true", help="tolerance relative to each point's radius")
    p.add_argument("--out", required=True, help="output tube file (.npz or .bezdat)")
    p.add_argument("--report", default=None, help="also write counts and errors as JSON here")
    p.add_argument("--no-prune", action="store_true", help="skip the node-removal pass (faster, more nodes)")
    p.add_argument("--progress", choices=("auto", "on", "off"), default="auto", help="progress bar (auto: inputs over 2,000 points)")
    p.add_argument("--no-cache", action="store_true", help="do not use the persistent JAX compilation cache")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..fit import enable_compilation_cache, fit
    from ..io import SAVERS, atomic_write, load_polylines, save

    from pathlib import Path

    if Path(args.out).suffix.lower() not in SAVERS:
        raise ValueError(f"cannot write {args.out}: tube formats are {', '.join(sorted(SAVERS))}")
    if not args.no_cache:
        enable_compilation_cache()
    t0 = time.perf_counter()
    polylines = load_polylines(args.input)
    progress = args.progress == "on" or (args.progress == "auto" and polylines.num_points > 2000)
    result = fit(polylines, args.tol, relative=args.relative, prune=not args.no_prune, progress=progress)
    save(args.out, result.tubes)
    print(f"{args.input} -> {args.out}: {result.summary()} (total {time.perf_counter() - t0:.2f} s incl. loading and compilation)")
    if args.report:
        rep = dict(
            input=str(args.input),
            output=str(args.out),
            tolerance=args.tol,
            relative=args.relative,
            tubes=len(polylines),
            input_points=result.input_points,
            output_nodes=result.num_nodes,
            output_segments=result.num_segments,
            max_distance=result.max_distance,
            rms_distance=result.rms_distance,
            max_radius_error=result.max_radius_error,
            rms_radius_error=result.rms_radius_error,
            points_above_tolerance=result.points_above,
            tubes_above_tolerance=result.tubes_above,
            seconds=result.seconds,
            info=result.info,
        )
        with atomic_write(args.report, "w") as fh:
            json.dump(rep, fh, indent=2)
    return 0 if result.within_tolerance else 3
