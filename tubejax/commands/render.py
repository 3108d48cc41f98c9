"""`tubejax render [TUBES]`: render a tube file (or the embedded default scene) to an image.

With no arguments it renders the embedded default scene with the GLSL renderer (headless
EGL) to tubejax_render.png (replaced by each such run) and prints the image's path. The
image format follows the extension of --out (PNG, JPEG, TIFF, BMP). Backends: `glsl` (the
paper's rasterizer pipeline on moderngl), `jax` (the JAX reference emulating that
pipeline: boxes -> fragments -> depth test), `jax-trace` (every pixel against every
segment; small scenes only). --buffers also writes the depth (ray distance, inf on misses),
t, segment (-1 on misses) and colour buffers; the image and the buffers are written
together or not at all.
"""

from __future__ import annotations

import time

from ._args import ELEVATION, FINITE, FOV, POSITIVE, UsageError, add_common, add_input, add_output, check_image_size, number, progress_enabled, use_compilation_cache
from ._method import add_method_options, method_and_iterations

BACKENDS = ("glsl", "jax", "jax-trace")
#: Default output: a scratch file that each run without --out replaces.
DEFAULT_OUT = "tubejax_render.png"


def register(sub) -> None:
    from ..io import IMAGE_FORMATS, LOADERS

    p = sub.add_parser("render", help="render tubes to an image (default: the embedded scene, GLSL)", description=__doc__)
    add_input(p, "tubes", nargs="?", metavar="TUBES", formats=LOADERS, what="tube file", help="tube file (default: the embedded default scene)")
    add_output(p, "--out", default=DEFAULT_OUT, formats=IMAGE_FORMATS, what="image", scratch=True, help="output image, format from the extension; an existing file is kept unless --force (the default file is replaced)")
    add_output(p, "--buffers", metavar="NPZ", formats=(".npz",), what="buffer file", help="also write the depth, t, segment and colour buffers here")
    p.add_argument("--size", type=number(1, 1 << 20, integer=True), nargs=2, default=(512, 512), metavar=("W", "H"), help="image size in pixels (default: 512 512)")
    p.add_argument("--view", choices=("far", "close"), default="far", help="orbit distance (the paper's far / close)")
    p.add_argument("--angle", type=FINITE, default=30.0, help="orbit angle in degrees")
    p.add_argument("--elevation", type=ELEVATION, default=20.0, help="orbit elevation in degrees")
    p.add_argument("--fov", type=FOV, default=45.0, help="vertical field of view in degrees, in [0.01, 180)")
    p.add_argument("--backend", choices=BACKENDS, default="glsl", help="renderer")
    add_method_options(p)
    p.add_argument("--adaptive", type=POSITIVE, default=None, metavar="FRACTION",
                   help="adaptive iteration count (tubejax.methods.adaptive): halvings per fragment so the parameter error stays below FRACTION of a pixel; --iterations is then the upper limit (default 30)")
    add_common(p)
    p.set_defaults(func=run, check=check)


def check(args) -> None:
    method, _ = method_and_iterations(args, glsl=args.backend == "glsl")
    if args.adaptive is not None:
        _adaptive(method, 1.0, args.adaptive)
    check_image_size(*args.size, args.backend)


def _adaptive(method, pixel_angle, fraction):
    from ..methods import adaptive

    try:
        return adaptive(method, pixel_angle=pixel_angle, fraction=fraction)
    except ValueError as exc:
        raise UsageError(f"argument --adaptive: {exc}") from None


def run(args) -> int:
    import numpy as np

    from .. import datasets, load
    from ..camera import orbit_camera
    from ..io import atomic_group, save_image, save_npz
    from ..methods import get_method
    from ..render import render_raster, render_trace

    method, iterations = method_and_iterations(args, glsl=args.backend == "glsl", adaptive_limit=30 if args.adaptive is not None else None)
    w, h = args.size
    tubes = datasets.default_scene() if args.tubes is None else load(args.tubes)
    cam = orbit_camera(tubes, angle=args.angle, view=args.view, elevation=args.elevation, width=w, height=h, fov_y=args.fov)
    if args.adaptive is not None:
        method = _adaptive(method, 2 * np.tan(np.radians(cam.fov_y) / 2) / h, args.adaptive)
    if args.backend != "glsl":
        use_compilation_cache(args)
    t0 = time.perf_counter()
    from ._progress import ticker

    with ticker(f"render ({args.backend}, {w}x{h}, {tubes.num_segments} segments)", progress_enabled(args)):
        if args.backend == "glsl":
            from ..gl import render_gl

            img = render_gl(tubes, cam, iterations=iterations, method=method)
        elif args.backend == "jax":
            img = render_raster(tubes, cam, iterations=iterations, method=method)
        else:
            img = render_trace(tubes, cam, iterations=iterations, method=method)
    dt = time.perf_counter() - t0
    with atomic_group():
        path = save_image(args.out, img.color)
        if args.buffers:
            save_npz(args.buffers, {"color": img.color, "depth": img.depth, "t": img.t, "segment": img.segment})
    name = "embedded default scene" if args.tubes is None else args.tubes
    extra = f" and {args.buffers}" if args.buffers else ""
    print(f"wrote {path.resolve()}{extra} ({name}: {w}x{h}, {tubes.num_segments} segments, {np.mean(img.hit):.1%} pixels hit, {dt:.2f} s, backend {args.backend}, method {get_method(method).name})")
    return 0
