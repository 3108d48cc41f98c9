"""`tubejax trace TUBES --rays R.npz --out H.npz`: nearest hits of rays over a tube set.

R.npz holds `origin (R,3)` and `direction (R,3)` (any nonzero length; distances are along
the unit direction). H.npz gets, per ray, `hit (R,)`, `distance (R,)` (inf on a miss),
`segment (R,)` (-1 on a miss), `t (R,)` (the cubic segment's parameter, 0 on a miss) and
`normal (R,3)`: the fields of `tubejax.TraceResult`.
"""

from __future__ import annotations

import argparse

import numpy as np

from ._args import NON_NEGATIVE, UsageError, add_common, add_input, add_output, progress_enabled, use_compilation_cache
from ._method import add_method_options, method_and_iterations

RAY_KEYS = ("origin", "direction")


def register(sub) -> None:
    from ..io import LOADERS

    p = sub.add_parser("trace", help="nearest hit per ray over a tube set", description=__doc__)
    add_input(p, "tubes", nargs="?", metavar="TUBES", formats=LOADERS, what="tube file", help="tube file")
    add_input(p, "--tubes", dest="tubes_option", metavar="TUBES", formats=LOADERS, what="tube file", help=argparse.SUPPRESS)  # deprecated spelling
    add_input(p, "--rays", required=True, formats=(".npz",), what="ray file", help="rays: origin (R,3), direction (R,3)")
    add_output(p, "--out", required=True, formats=(".npz",), what="hit file", help="output: hit, distance (inf on misses), segment, t, normal")
    add_method_options(p)
    p.add_argument("--near", type=NON_NEGATIVE, default=0.0, help="ignore hits closer than this along the ray (>= 0)")
    p.add_argument("--backend", choices=("jax", "glsl"), default="jax", help="intersection backend: JAX, or the GLSL compute harness (float32)")
    add_common(p)
    p.set_defaults(func=run, check=check)


def load_rays(path):
    """`origin`, `direction` `(R,3)` float64 arrays from a ray file; `ValueError` naming the
    file and the key or ray at fault (missing keys, shapes, no rays, NaN, zero direction)."""
    from .._trace import check_rays
    from ..io import read_npz

    data = read_npz(path)
    missing = [k for k in RAY_KEYS if k not in data]
    if missing:
        raise ValueError(f"{path}: missing key(s) {', '.join(missing)}; a ray file holds origin (R,3) and direction (R,3)")
    arrays = {}
    for k in RAY_KEYS:
        a = data[k]
        if a.dtype.kind not in "iuf" or a.ndim != 2 or a.shape[1] != 3:
            raise ValueError(f"{path}: {k} must be a numeric array of shape (R, 3), got {a.dtype} {a.shape}")
        arrays[k] = a.astype(np.float64)
    o, d = arrays["origin"], arrays["direction"]
    if len(o) != len(d):
        raise ValueError(f"{path}: origin has {len(o)} rays, direction {len(d)}")
    if len(o) == 0:
        raise ValueError(f"{path}: no rays (origin and direction have shape (0, 3))")
    try:
        check_rays(o, d, np.float64)
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None
    return o, d


def _check_gl_buffers(tubes, nrays) -> None:
    """The GLSL harness binds the rays and the nodes as single storage buffers."""
    from ..gl import default_context

    limit = default_context().info["GL_MAX_SHADER_STORAGE_BLOCK_SIZE"]
    for what, size in (("rays", nrays * 32), ("nodes", tubes.num_nodes * 64), ("hit records", nrays * 48)):
        if size > limit:
            raise UsageError(f"argument --backend: glsl: the {what} need {size / 2**20:.0f} MiB in one storage buffer; the GL driver allows {limit / 2**20:.0f} MiB (use --backend jax or fewer rays)")


def check(args) -> None:
    if args.tubes_option is not None:
        if args.tubes is not None:
            raise UsageError("give the tube file once (positional TUBES; --tubes is its old spelling)")
        args.tubes, args.tubes_option = args.tubes_option, None
    if args.tubes is None:
        raise UsageError("the following argument is required: TUBES")
    method_and_iterations(args, glsl=args.backend == "glsl")


def run(args) -> int:
    from .. import load, trace
    from ..io import save_npz

    method, iterations = method_and_iterations(args, glsl=args.backend == "glsl")
    tubes = load(args.tubes)
    o, d = load_rays(args.rays)
    from ._progress import ticker

    with ticker(f"trace ({args.backend}, {len(o)} rays, {tubes.num_segments} segments)", progress_enabled(args)):
        if args.backend == "glsl":
            from ..gl import trace_gl

            _check_gl_buffers(tubes, len(o))
            res = trace_gl(o, d, tubes, iterations=iterations, near=args.near, method=method)
        else:
            use_compilation_cache(args)  # and a bar over the ray chunks
            res = trace(o, d, tubes, iterations=iterations, near=args.near, method=method, progress=progress_enabled(args))
    hit = np.asarray(res.hit)
    save_npz(args.out, {"hit": hit, "distance": np.asarray(res.distance), "segment": np.asarray(res.segment), "t": np.asarray(res.t), "normal": np.asarray(res.normal)})
    print(f"wrote {args.out}: {int(np.sum(hit))} of {len(o)} rays hit")
    return 0
