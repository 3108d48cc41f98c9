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

from ._args import POSITIVE, add_common, add_input, add_output, progress_enabled, use_compilation_cache


def register(sub) -> None:
    from ..io import POLYLINE_LOADERS, SAVERS

    p = sub.add_parser("fit", help="fit Hermite tubes with few nodes to polylines under an error bound", description=__doc__)
    add_input(p, "input", metavar="INPUT", formats=POLYLINE_LOADERS, what="polyline file", help="polyline file")
    p.add_argument("--tol", type=POSITIVE, required=True, help="error bound per point, > 0 (units of the data, or fraction of the radius with --relative)")
    p.add_argument("--relative", action="store_true", help="tolerance relative to each point's radius")
    add_output(p, "--out", required=True, formats=SAVERS, what="tube file", help="output tube file")
    add_output(p, "--report", default=None, formats=(".json",), what="report", help="also write counts and errors as JSON here (written together with --out, or neither)")
    p.add_argument("--no-prune", action="store_true", help="skip the node-removal pass (faster, more nodes)")
    add_common(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..fit import fit
    from ..io import atomic_group, atomic_write, load_polylines, save

    use_compilation_cache(args)
    t0 = time.perf_counter()
    polylines = load_polylines(args.input)
    result = fit(polylines, args.tol, relative=args.relative, prune=not args.no_prune, progress=progress_enabled(args))
    with atomic_group():  # the tubes and the report land together, or neither
        save(args.out, result.tubes)
        if args.report:
            with atomic_write(args.report, "w") as fh:
                json.dump(_report(args, polylines, result), fh, indent=2)
    print(f"{args.input} -> {args.out}: {result.summary()} (total {time.perf_counter() - t0:.2f} s incl. loading and compilation)")
    return 0 if result.within_tolerance else 3


def _report(args, polylines, result) -> dict:
    """The --report JSON: counts and errors of the fit."""
    return dict(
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
