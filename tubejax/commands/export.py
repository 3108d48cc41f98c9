"""`tubejax export INPUT --out OUT`: tubes in another format, in the input's space.

INPUT is any tube or polyline file (polylines become Catmull-Rom tubes through every
point; a `.trk` written by tubejax gives back its exact tubes). OUT's extension picks the
format:

- `.npz`: the native layout (every field, per-node scalars, the input's header);
- `.trk` / `.tck`: streamlines in the input's space and header; each tube's centre curve is
  resampled (every node kept, points at most `--step` apart along the curve, or within
  `--chord-error` of it); a `.trk` also holds radius, every scalar and the exact nodes;
- `.ply` (binary), `.obj`, `.vtp` (VTK XML PolyData): a closed triangle mesh of the tube
  surface within `--chord-error`, with normals, colours and scalars per vertex (OBJ: no
  scalars);
- `.bezdat`: OnTubeVis' cubic Bezier text format (positions, radii, colours).

Details of every format: docs/formats.md. Prints what was written.
"""

from __future__ import annotations

import argparse

from ._args import POSITIVE, UsageError, add_common, add_input, add_output

#: Output formats each resampling option applies to.
STEP_FORMATS = (".trk", ".tck")
CHORD_FORMATS = (".trk", ".tck", ".ply", ".obj", ".vtp")


def add_save_options(p) -> None:
    """`--step` and `--chord-error` (the `tubejax.save` options), shared with `fit`."""
    g = p.add_argument_group("output resampling")
    g.add_argument("--step", type=POSITIVE, default=None, help=f"{'/'.join(STEP_FORMATS)} output: largest distance between points along the curve, in units of the data (default for fit: the input's mean point spacing; for export: as --chord-error asks)")
    g.add_argument("--chord-error", type=POSITIVE, default=None, help=f"{'/'.join(CHORD_FORMATS)} output: largest distance of the written polyline or mesh from the tube (default: 5%% of the median radius)")


def check_save_options(args, out_name: str = "--out") -> None:
    """`UsageError` for a resampling option the output's format does not take."""
    from pathlib import Path

    ext = Path(args.out).suffix.lower()
    if args.step is not None and ext not in STEP_FORMATS:
        raise UsageError(f"argument --step: applies to {', '.join(STEP_FORMATS)} output, not {ext} ({out_name} {args.out})")
    if args.chord_error is not None and ext not in CHORD_FORMATS:
        raise UsageError(f"argument --chord-error: applies to {', '.join(CHORD_FORMATS)} output, not {ext} ({out_name} {args.out})")
    if args.step is not None and args.chord_error is not None:
        raise UsageError("arguments --step and --chord-error: give one of them (a step places the points; a chord error chooses how many)")


def register(sub) -> None:
    from ..io import LOADERS, SAVERS

    p = sub.add_parser("export", help="write tubes as .trk/.tck streamlines, a PLY/OBJ/VTP mesh or another tube format", description=__doc__)
    add_input(p, "input", metavar="INPUT", formats=LOADERS, what="tube or polyline file", help="tube or polyline file")
    add_output(p, "--out", required=True, formats=SAVERS, what="output file", help="output file")
    add_save_options(p)
    add_common(p, jax=False, progress=False)
    p.set_defaults(func=run, check=check_save_options)


def run(args: argparse.Namespace) -> int:
    import time
    from pathlib import Path

    from ..io import load, save
    from ..mesh import WRITERS, save_mesh

    t0 = time.perf_counter()
    tubes = load(args.input)
    out = Path(args.out)
    what = f"{tubes.num_nodes} nodes / {tubes.num_segments} segments"
    if tubes.value_names:
        what += f", values {', '.join(tubes.value_names)}"
    if out.suffix.lower() in WRITERS:
        mesh = save_mesh(out, tubes, args.chord_error)
        done = f"{len(mesh.vertices)} vertices / {len(mesh.faces)} triangles, chord error {mesh.chord_error:.3g}"
    else:
        save(out, tubes, step=args.step, chord_error=args.chord_error)
        done = f"{out.stat().st_size / 2**20:.2f} MiB"
    print(f"{args.input} ({what}) -> {out}: {done} ({time.perf_counter() - t0:.2f} s)")
    return 0
