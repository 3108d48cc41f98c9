"""`tubejax render`: render a tube file (or the embedded default scene) to a PNG."""

from __future__ import annotations

import argparse
import time


def register(sub) -> None:
    p = sub.add_parser("render", help="render tubes to a PNG (default: the embedded scene)", description=__doc__)
    p.add_argument("tubes", nargs="?", help="tube file (.npz or another known format); default: embedded scene")
    p.add_argument("--out", default="tubejax_render.png", help="output PNG (default: %(default)s)")
    p.add_argument("--size", type=int, nargs=2, default=(512, 512), metavar=("W", "H"), help="image size")
    p.add_argument("--view", choices=("far", "close"), default="far", help="orbit distance (paper's far/close)")
    p.add_argument("--angle", type=float, default=30.0, help="orbit angle in degrees")
    p.add_argument("--elevation", type=float, default=20.0, help="orbit elevation in degrees")
    p.add_argument("--backend", choices=("jax",), default="jax", help="renderer")
    p.add_argument("--iterations", type=int, default=None, help="bisection iterations (default: 10)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from .. import datasets, load
    from .._constants import ITERATIONS
    from ..camera import orbit_camera
    from ..render import render_trace, save_png

    tubes = datasets.default_scene() if args.tubes is None else load(args.tubes)
    w, h = args.size
    cam = orbit_camera(tubes, angle=args.angle, view=args.view, elevation=args.elevation, width=w, height=h)
    t0 = time.perf_counter()
    img = render_trace(tubes, cam, iterations=args.iterations or ITERATIONS, progress=w * h * tubes.num_segments > 5e7)
    dt = time.perf_counter() - t0
    path = save_png(args.out, img.color)
    print(f"wrote {path} ({w}x{h}, {tubes.num_segments} segments, {img.hit.mean():.1%} pixels hit, {dt:.2f} s, backend {args.backend})")
    return 0
