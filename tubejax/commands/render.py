"""`tubejax render [TUBES]`: render a tube file (or the embedded default scene) to an image.

With no arguments it renders the embedded default scene with the GLSL renderer (headless
EGL) to tubejax_render.png (replaced by each such run) and prints the image's path. The
image format follows the extension of --out (PNG, JPEG, TIFF, BMP). Backends: `glsl` (the
paper's rasterizer pipeline on moderngl), `jax` (the JAX reference emulating that
pipeline: boxes -> fragments -> depth test), `jax-trace` (every pixel against every
segment; small scenes only). --buffers also writes the depth (ray distance, inf on misses),
t, segment (-1 on misses) and colour buffers; the image and the buffers are written
together or not at all.

The camera orbits the set (--angle, --elevation), looks from a standard side
(--standard-view), or stands at --eye. The image options are the same for every backend
(tubejax.Style): anti-aliasing (default 2x2 supersampling), depth darkening, outlines,
background or transparency, a minimum footprint for sub-pixel tubes (default 1 pixel; 0
for an exact render); colour by direction or by a per-node scalar through a colour map,
with a colour bar. `--aa none --darkening 0 --footprint 0` is the exact, plain render.
"""

from __future__ import annotations

import time

from ._args import POSITIVE, UsageError, add_common, add_input, add_output, check_image_size, number, progress_enabled, use_compilation_cache
from ._image import add_camera_options, add_style_options, camera_from_args, check_options, color_tubes, style_from_args, with_colorbar
from ._method import add_method_options, method_and_iterations

BACKENDS = ("glsl", "jax", "jax-trace")
#: Default output: a scratch file that each run without --out replaces.
DEFAULT_OUT = "tubejax_render.png"


def register(sub) -> None:
    from ..io import IMAGE_FORMATS, LOADERS

    p = sub.add_parser("render", help="render tubes to an image (default: the embedded scene, GLSL)", description=__doc__)
    add_input(p, "tubes", nargs="?", metavar="TUBES", formats=LOADERS, what="tube file", help="tube file (default: the embedded default scene)")
    add_output(p, "--out", default=DEFAULT_OUT, formats=IMAGE_FORMATS, what="image", scratch=True, help="output image, format from the extension; an existing file is kept unless --force (the default file is replaced)")
    add_output(p, "--buffers", metavar="NPZ", formats=(".npz",), what="buffer file",
               help="also write the image's depth, t, segment and colour buffers here (with --aa those of each pixel's nearest sample, with --footprint of the raised radii: --aa none --footprint 0 for the exact render's)")
    p.add_argument("--size", type=number(1, 1 << 20, integer=True), nargs=2, default=(512, 512), metavar=("W", "H"), help="image size in pixels (default: 512 512)")
    p.add_argument("--backend", choices=BACKENDS, default="glsl", help="renderer")
    add_camera_options(p)
    add_style_options(p)
    add_method_options(p)
    p.add_argument("--adaptive", type=POSITIVE, default=None, metavar="FRACTION",
                   help="adaptive iteration count (tubejax.methods.adaptive): halvings per fragment so the parameter error stays below FRACTION of a pixel; --iterations is then the upper limit (default 30)")
    add_common(p)
    p.set_defaults(func=run, check=check)


def check(args) -> None:
    method, _ = method_and_iterations(args, glsl=args.backend == "glsl")
    if args.adaptive is not None:
        _adaptive(method, 1.0, args.adaptive)
    check_options(args, out=args.out)
    check_image_size(*args.size, args.backend, factor=style_from_args(args).factor, aa=args.aa)


def _adaptive(method, pixel_angle, fraction):
    from ..methods import adaptive

    try:
        return adaptive(method, pixel_angle=pixel_angle, fraction=fraction)
    except ValueError as exc:
        raise UsageError(f"argument --adaptive: {exc}") from None


def run(args) -> int:
    import numpy as np

    from .. import datasets, load
    from ..io import atomic_group, save_image, save_npz
    from ..methods import get_method
    from ..render import render_raster, render_trace

    method, iterations = method_and_iterations(args, glsl=args.backend == "glsl", adaptive_limit=30 if args.adaptive is not None else None)
    w, h = args.size
    tubes = datasets.default_scene() if args.tubes is None else load(args.tubes)
    tubes, bar = color_tubes(args, tubes)
    cam = camera_from_args(args, tubes, w, h)
    style = style_from_args(args)
    if args.adaptive is not None:
        method = _adaptive(method, 2 * np.tan(np.radians(cam.fov_y) / 2) / h, args.adaptive)
    if args.backend != "glsl":
        use_compilation_cache(args)
    t0 = time.perf_counter()
    from ._progress import ticker

    with ticker(f"render ({args.backend}, {w}x{h}, {tubes.num_segments} segments)", progress_enabled(args)):
        if args.backend == "glsl":
            from ..gl import render_gl

            img = render_gl(tubes, cam, iterations=iterations, method=method, style=style)
        elif args.backend == "jax":
            img = render_raster(tubes, cam, iterations=iterations, method=method, style=style)
        else:
            img = render_trace(tubes, cam, iterations=iterations, method=method, style=style)
    dt = time.perf_counter() - t0
    picture = with_colorbar(img.rgba if style.transparent else img.color, bar, style)
    with atomic_group():
        path = save_image(args.out, picture)
        if args.buffers:
            save_npz(args.buffers, {"color": img.color, "depth": img.depth, "t": img.t, "segment": img.segment})
    name = "embedded default scene" if args.tubes is None else args.tubes
    extra = f" and {args.buffers}" if args.buffers else ""
    print(f"wrote {path.resolve()}{extra} ({name}: {w}x{h}, {tubes.num_segments} segments, {np.mean(img.hit):.1%} pixels hit, {dt:.2f} s, backend {args.backend}, method {get_method(method).name}, aa {style.aa})")
    return 0
