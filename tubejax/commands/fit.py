"""`tubejax fit INPUT --tol X --out OUT`: fit Hermite tubes with few nodes to polylines.

INPUT is any polyline file (`.csv`, `.trk`, `.tck`; `.npz` / `.bezdat` tube files give
their node chains). Every input point ends within `--tol` of the fitted centre curve and
radius (absolute, or a fraction of the point's radius with `--relative`). `.trk` / `.tck`
files are read lazily, `--chunk` streamlines at a time; each fitted chunk is written to a
work folder (`OUT.parts`, or `--work`) with a manifest, so an interrupted run resumes where
it stopped when started again with the same arguments. Prints one summary line with node
counts, errors and peak memory; exits with status 3 if some points could not be brought
within tolerance (the summary then says how many). A tolerance below about three times
the input's estimated noise gets a warning; `--smooth` smooths the polylines first
(penalised least squares within the noise) and the tolerance then holds for the smoothed
points. `tubejax render OUT.npz` renders the result.

Every per-point scalar of the input (e.g. `fa` in a `.trk`) is fitted as a spline at the
fitted nodes (its largest error is in the summary line) and the input's header (affine,
dimensions, voxel sizes and order) is kept. OUT's extension picks the format, as in
`tubejax export`: `.npz` (everything), `.trk` / `.tck` (the fitted curves resampled at the
input's mean point spacing or `--step`, in the input's space; a `.trk` also keeps radius,
scalars and the exact nodes), `.ply` / `.obj` / `.vtp` (a closed surface mesh within
`--chord-error`), `.bezdat`. Details: docs/formats.md.
"""

from __future__ import annotations

import argparse
import json
import time
import warnings

from ._args import COUNT, POSITIVE, add_common, add_input, add_output, progress_enabled, use_compilation_cache
from .export import add_save_options, check_save_options


def register(sub) -> None:
    from ..io import POLYLINE_LOADERS, SAVERS

    p = sub.add_parser("fit", help="fit Hermite tubes with few nodes to polylines under an error bound", description=__doc__)
    add_input(p, "input", metavar="INPUT", formats=POLYLINE_LOADERS, what="polyline file", help="polyline file")
    p.add_argument("--tol", type=POSITIVE, required=True, help="error bound per point, > 0 (units of the data, or fraction of the radius with --relative)")
    p.add_argument("--relative", action="store_true", help="tolerance relative to each point's radius")
    add_output(p, "--out", required=True, formats=SAVERS, what="tube file", help="output tube file")
    add_output(p, "--report", default=None, formats=(".json",), what="report", help="also write counts and errors as JSON here")
    add_save_options(p)
    p.add_argument("--smooth", action="store_true", help="smooth the polylines within their estimated noise before fitting (the tolerance then holds for the smoothed points)")
    p.add_argument("--no-prune", action="store_true", help="keep the first node count found within tolerance, without trying fewer (faster, more nodes)")
    p.add_argument("--chunk", type=COUNT, default=10_000, help="streamlines per chunk (memory and resume granularity)")
    p.add_argument("--work", default=None, help="work folder for the chunk files and manifest (default: OUT.parts)")
    p.add_argument("--keep-work", action="store_true", help="keep the work folder after the output is written")
    p.add_argument("--workers", type=COUNT, default=None, help="processes fitting chunks in parallel (default: the CPUs available)")
    add_common(p)
    p.set_defaults(func=run, check=check_save_options)


def run(args: argparse.Namespace) -> int:
    import sys

    from ..fit import NoiseWarning, fit_file
    from ..fit._stream import default_workers
    from ..io import atomic_write

    use_compilation_cache(args)
    t0 = time.perf_counter()

    def write_report(totals):  # with the tubes, in one atomic group: both land or neither
        if args.report:
            with atomic_write(args.report, "w") as fh:
                json.dump(_report(args, totals, time.perf_counter() - t0), fh, indent=2)

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", NoiseWarning)
        totals = fit_file(
            args.input, args.out, args.tol, work=args.work, relative=args.relative, smooth=args.smooth, prune=not args.no_prune, chunk=args.chunk,
            progress=progress_enabled(args), keep_work=args.keep_work, workers=args.workers or default_workers(),
            save_options=dict(step=args.step, chord_error=args.chord_error), on_output=write_report,
        )

    for w in caught:
        print(f"warning: {w.message}", file=sys.stderr)
    wall = time.perf_counter() - t0
    print(f"{args.input} -> {args.out}: {totals.summary()} (total {wall:.2f} s incl. reading and writing; {totals.input_points / max(wall, 1e-9):.3g} points/s; peak memory {totals.info['peak_rss_mib']:.0f} MiB)")
    return 0 if totals.within_tolerance else 3


def _report(args, totals, wall) -> dict:
    """The --report JSON: counts, errors and costs of the fit."""
    return dict(
        input=str(args.input),
        output=str(args.out),
        tolerance=args.tol,
        relative=args.relative,
        smoothed=args.smooth,
        tubes=totals.tubes,
        input_points=totals.input_points,
        output_nodes=totals.nodes,
        output_segments=totals.segments,
        max_distance=totals.max_distance,
        rms_distance=totals.rms_distance,
        max_radius_error=totals.max_radius_error,
        max_value_error=totals.value_max_error,
        points_above_tolerance=totals.points_above,
        tubes_above_tolerance=totals.tubes_above,
        noisy_tubes=totals.noisy_tubes,
        fallback_tubes=totals.fallback_tubes,
        seconds_fitting=totals.seconds,
        seconds_total=wall,
        points_per_second=totals.input_points / max(wall, 1e-9),
        peak_rss_mib=totals.info["peak_rss_mib"],
        chunks=totals.chunks,
    )
