"""Host-side batching: group ragged tubes into padded, bucketed batches for the measuring kernel.

Shapes are rounded up to powers of two (nodes, points, segments) and batches to a fixed
size, so a whole data set compiles a handful of kernels, not one per tube. Padding points
carry weight 0; padding nodes and segments are never evaluated.
"""

from __future__ import annotations

from collections import defaultdict

import jax
import jax.numpy as jnp
import numpy as np

from ._measure import Segments, measure_tubes

#: Tubes per kernel call (the last call of a group is padded): one batch shape per kernel.
BATCH = 16
#: Smallest node / point / segment buckets. Nodes and segments grow in powers of two (the
#: dense solve is cubic in the node count); all polylines of a call share one point bucket
#: in powers of four (cost is linear in the points; every bucket is one more compilation).
MIN_NODES, MIN_POINTS, MIN_SEGMENTS = 4, 32, 4
POINT_STEP = 2
#: Elements (points x curve samples) one measuring call may hold.
MEASURE_BUDGET = 1 << 24


def bucket(n: int, minimum: int, step: int = 1) -> int:
    """Smallest `minimum * 2^(step j)` >= n (powers of two for `step=1`, of four for `step=2`)."""
    b = int(minimum)
    while b < n:
        b <<= step
    return b


def points_bucket(problems) -> int:
    """One point bucket for a whole call (the largest polyline's): fewer compilations for a
    little padding, since the cost is linear in the points."""
    return bucket(max(len(p["points"]) for p in problems), MIN_POINTS, POINT_STEP)


def _pad_rows(a: np.ndarray, n: int) -> np.ndarray:
    """Pad axis 0 to `n` rows by repeating the last row."""
    return np.concatenate([a, np.repeat(a[-1:], n - len(a), axis=0)]) if len(a) < n else a


def _chunks(idx, size):
    for i in range(0, len(idx), size):
        yield idx[i : i + size]


def measure_many(problems: list[dict], dtype, samples: int = 32) -> list[dict]:
    """Measure many tubes (see `_measure`). Each problem: `segments` (dict of arrays in the
    `Segments` layout with S rows), `points (K,3)`, `radii (K,)`. Returns per problem a dict
    with `distance`, `radius_error`, `segment`, `t` (each `(K,)`)."""
    chunk = 32
    groups = defaultdict(list)
    kb = points_bucket(problems)
    for i, pr in enumerate(problems):
        groups[(bucket(len(pr["segments"]["position"]), MIN_SEGMENTS), kb)].append(i)
    out = [None] * len(problems)
    for (sb, kb), idx in sorted(groups.items()):
        per_tube = chunk * sb * (samples + 1)
        size = max(1, min(BATCH, 1 << max(0, (MEASURE_BUDGET // per_tube).bit_length() - 1)))
        for part in _chunks(idx, size):
            sel = part + [part[-1]] * (size - len(part))
            stack = lambda f: np.stack([f(problems[i]) for i in sel])  # noqa: E731
            seg = Segments(*(jnp.asarray(stack(lambda p, key=key: _pad_rows(p["segments"][key], sb)), dtype) for key in ("position", "tangent", "radius", "radius_tangent")))
            n_seg = jnp.asarray([len(problems[i]["segments"]["position"]) for i in sel], jnp.int32)
            pts = jnp.asarray(stack(lambda p: _pad_rows(p["points"], kb)), dtype)
            rad = jnp.asarray(stack(lambda p: _pad_rows(p["radii"], kb)), dtype)
            d, e, s, t = (np.asarray(a) for a in measure_tubes(seg, n_seg, pts, rad, samples=samples))
            for b, i in enumerate(part):
                k = len(problems[i]["points"])
                out[i] = dict(distance=d[b, :k].astype(np.float64), radius_error=e[b, :k].astype(np.float64), segment=s[b, :k], t=t[b, :k].astype(np.float64))
    return out


def enable_compilation_cache(path=None) -> str:
    """Switch on JAX's persistent compilation cache (default `~/.cache/tubejax/jax`), so later
    processes reuse the fitter's compiled kernels. For command-line entry points; a library
    import never changes JAX's configuration by itself."""
    import os

    path = str(path or os.path.join(os.path.expanduser("~"), ".cache", "tubejax", "jax"))
    os.makedirs(path, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", path)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
    return path
