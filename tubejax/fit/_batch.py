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

#: Smallest point / segment buckets; both grow in powers of two, per tube (every bucket is
#: one more compilation; the persistent cache keeps them).
MIN_POINTS, MIN_SEGMENTS = 32, 4
#: Elements (points x curve samples) one measuring call may hold; tubes per call are a power
#: of two up to `MAX_BATCH`.
MEASURE_BUDGET = 1 << 22
MAX_BATCH = 256


def bucket(n: int, minimum: int) -> int:
    """Smallest `minimum * 2^j` >= n."""
    b = int(minimum)
    while b < n:
        b <<= 1
    return b


def _pad_rows(a: np.ndarray, n: int) -> np.ndarray:
    """Pad axis 0 to `n` rows by repeating the last row."""
    return np.concatenate([a, np.repeat(a[-1:], n - len(a), axis=0)]) if len(a) < n else a


def measure_many(problems: list[dict], dtype, samples: int = 32) -> list[dict]:
    """Measure many tubes (see `_measure`). Each problem: `segments` (dict of arrays in the
    `Segments` layout with S rows), `points (K,3)`, `radii (K,)`. Returns per problem a dict
    with `distance`, `radius_error`, `segment`, `t` (each `(K,)`).

    Tubes are grouped by (segment bucket, point bucket) and measured in batches of a power
    of two tubes (the last batch of a group padded to the next power of two)."""
    groups = defaultdict(list)
    for i, pr in enumerate(problems):
        groups[(bucket(len(pr["segments"]["position"]), MIN_SEGMENTS), bucket(len(pr["points"]), MIN_POINTS))].append(i)
    out = [None] * len(problems)
    for (sb, kb), idx in sorted(groups.items()):
        size = max(1, min(MAX_BATCH, 1 << max(0, (MEASURE_BUDGET // (kb * sb * (samples + 1))).bit_length() - 1)))
        for lo in range(0, len(idx), size):
            part = idx[lo : lo + size]
            sel = part + [part[-1]] * (min(size, bucket(len(part), 1)) - len(part))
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
