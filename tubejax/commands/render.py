"""`tubejax render`: render a tube file (or the embedded default scene) to a PNG.

With no arguments it renders the embedded default scene with the GLSL renderer (headless
EGL) and prints where it wrote the PNG. Backends: `glsl` (the paper's rasterizer pipeline on
moderngl), `jax` (the JAX reference emulating that pipeline: boxes -> fragments -> depth
test), `jax-trace` (every pixel against every segment; small scenes only).
"""

from __future__ import annotations

import argparse
import time

BACKENDS = ("glsl", "jax", "jax-trace")


def register(sub) -> None:
    p = sub.add_parser("render", help="render tubes to a PNG (default: the embedded scene, GLSL)", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("tubes", nargs="?", help="tube file (.npz or another known format); default: embedded scene")
    p.add_argument("--out", default="tubejax_render.png", help="output PNG (default: %(default)s)")
    p.add_argument("--buffers", default=None, metavar="NPZ", help="also write depth, t, segment and colour buffers to this .npz")
    p.add_argument("--size", type=int, nargs=2, default=(512, 512), metavar=("W", "H"), help="image size")
    p.add_argument("--view", choices=("far", "close"), default="far", help="orbit distance (paper's far/close)")
    p.add_argument("--angle", type=float, default=30.0, help="orbit angle in degrees")
    p.add_argument("--elevation", type=float, default=20.0, help="orbit elevation in degrees")
    p.add_argument("--fov", type=float, default=45.0, help="vertical field of view in degrees")
    p.add_argument("--backend", choices=BACKENDS, default="glsl", help="renderer (default: %(default)s)")
    p.add_argument("--iterations", type=int, default=None, help="root-finder iterations (default: the method's, 8 for cubic, 10 for bisection)")
    p.add_argument("--method", default=None, help="intersection method (tubejax.methods; default: cubic; the GLSL backend has every method)")
    p.add_argument("--adaptive", type=float, default=None, metavar="FRACTION",
                   help="adaptive iteration count (tubejax.methods.adaptive): halvings per fragment so the parameter error stays below FRACTION of a pixel; --iterations is then the upper limit (default 30)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from .. import datasets, load
    from .._constants import DEFAULT_METHOD
    from ..camera import orbit_camera
    from ..io import save_npz
    from ..methods import get_method, glsl_method_defines
    from ..render import render_raster, render_trace, save_png

    if args.method is None:
        args.method = DEFAULT_METHOD
    get_method(args.method)  # ValueError naming the choices
    if args.backend == "glsl":
        glsl_method_defines(args.method)  # ValueError naming the GLSL methods

    w, h = args.size
    if w < 1 or h < 1:
        raise ValueError(f"image size must be positive, got {w}x{h}")
    if args.adaptive is not None and not args.adaptive > 0:
        raise ValueError(f"--adaptive must be a positive pixel fraction, got {args.adaptive}")
    iterations = get_method(args.method).default_iterations if args.iterations is None else args.iterations
    if args.adaptive is not None and args.iterations is None:
        iterations = 30
    if iterations < 1:
        raise ValueError(f"--iterations must be >= 1, got {iterations}")
    tubes = datasets.default_scene() if args.tubes is None else load(args.tubes)
    if tubes.num_segments == 0:
        raise ValueError(f"{args.tubes}: no segments to render")
    cam = orbit_camera(tubes, angle=args.angle, view=args.view, elevation=args.elevation, width=w, height=h, fov_y=args.fov)
    method = args.method
    if args.adaptive is not None:
        from ..methods import adaptive

        method = adaptive(args.method, pixel_angle=2 * np.tan(np.radians(cam.fov_y) / 2) / h, fraction=args.adaptive)
    t0 = time.perf_counter()
    if args.backend == "glsl":
        from ..gl import render_gl

        img = render_gl(tubes, cam, iterations=iterations, method=method)
    elif args.backend == "jax":
        img = render_raster(tubes, cam, iterations=iterations, method=method, progress=w * h > 1e6)
    else:
        img = render_trace(tubes, cam, iterations=iterations, method=method, progress=w * h * tubes.num_segments > 5e7)
    dt = time.perf_counter() - t0
    path = save_png(args.out, img.color)
    if args.buffers:
        save_npz(args.buffers, {"color": img.color, "depth": img.depth, "t": img.t, "segment": img.segment})
    name = "embedded default scene" if args.tubes is None else args.tubes
    print(f"wrote {path.resolve()} ({name}: {w}x{h}, {tubes.num_segments} segments, {np.mean(img.hit):.1%} pixels hit, {dt:.2f} s, backend {args.backend}, method {get_method(method).name})")
    return 0
