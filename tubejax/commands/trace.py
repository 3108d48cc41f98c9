"""`tubejax trace`: nearest hits of rays over a tube set, written to an .npz."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np


def register(sub) -> None:
    p = sub.add_parser("trace", help="nearest hit per ray over a tube set", description=__doc__)
    p.add_argument("--tubes", required=True, help="tube file (.npz or another known format)")
    p.add_argument("--rays", required=True, help="rays .npz with origin (R,3) and direction (R,3)")
    p.add_argument("--out", required=True, help="output .npz with hit, distance, segment, t, normal")
    p.add_argument("--iterations", type=int, default=None, help="root-finder iterations (default: the method's, 8 for cubic, 10 for bisection)")
    p.add_argument("--near", type=float, default=0.0, help="ignore hits closer than this")
    p.add_argument("--method", default=None, help="intersection method: cubic (default), bisection (the paper's), newton, itp, quartic, sphere_tracing")
    p.add_argument("--backend", choices=("jax", "glsl"), default="jax", help="intersection backend: JAX or the GLSL compute harness (float32)")
    p.set_defaults(func=run)


def load_rays(path):
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"no such ray file: {path}")
    try:
        with np.load(path, allow_pickle=False) as data:
            missing = [k for k in ("origin", "direction") if k not in data.files]
            if missing:
                raise ValueError(f"{path}: missing key(s) {', '.join(missing)}; expected origin (R,3) and direction (R,3)")
            return data["origin"], data["direction"]
    except (OSError, EOFError) as exc:
        raise ValueError(f"{path}: not a readable .npz file ({exc})") from exc


def run(args: argparse.Namespace) -> int:
    from .. import load, trace
    from .._constants import DEFAULT_METHOD
    from ..io import save_npz

    tubes = load(args.tubes)
    o, d = load_rays(args.rays)
    from ..methods import get_method

    if args.method is None:
        args.method = DEFAULT_METHOD
    iterations = get_method(args.method).default_iterations if args.iterations is None else args.iterations
    if args.backend == "glsl":
        from ..gl import trace_gl

        from ..methods import glsl_method_defines

        glsl_method_defines(args.method)  # ValueError naming the GLSL methods, before any GL work
        res = trace_gl(o, d, tubes, iterations=iterations, near=args.near, method=args.method)
    else:
        res = trace(o, d, tubes, iterations=iterations, near=args.near, method=args.method, progress=len(o) > 100_000)
    save_npz(
        args.out,
        {"hit": np.asarray(res.hit), "distance": np.asarray(res.distance), "segment": np.asarray(res.segment), "t": np.asarray(res.t), "normal": np.asarray(res.normal)},
    )
    print(f"wrote {args.out}: {int(np.sum(res.hit))} of {len(o)} rays hit")
    return 0
