"""The device stages of one study chunk: jitted once per shape, sharded over every device.

1. `check_chunk` samples the chunk's cases, finds the g > 0 intervals (`g_roots`,
   `real_intervals`), then runs the checker's `interval_check` on the occupied interval
   slots only (compacted on the host) in blocks of `BLOCK` rows per device;
2. `kernel_check` compares the kernel (`KERNEL_CHECKS`) with the dense float64 reference
   on chosen cases, in blocks of `KERNEL_BLOCK` cases per device.

Every block has a fixed shape (the last one padded), so each stage compiles once per run.
Inside a block each device maps the one-case kernel over pieces of `MAP_BATCH` cases
(`lax.map` under `shard_map`): the same float operations as one `vmap` over the block, so
the same bits, with a working set that stays in cache (the checker's de Casteljau pieces
of a 16,384-row vmap are 14 MB an array; in pieces it runs 2.2 times faster).
"""

from __future__ import annotations

import jax
import numpy as np
from jax.sharding import NamedSharding, PartitionSpec

from .._intersect import chord_extremes, g_coefficients, g_roots, intersect, ray_space, real_intervals
from .._paper_scheme import paper_extremes
from ._cases import Cases
from ._checker import G_ITERATIONS, interval_check
from ._config import StudyConfig
from ._distributions import sample
from ._reference import reference_case

#: Interval rows per device and call of the checker stage.
BLOCK = 8192
#: Cases per device and call of the kernel-versus-reference stage.
KERNEL_BLOCK = 256
#: Cases per vectorised piece inside a block, per stage (sized to the stage's working set).
MAP_BATCH = {"checker": 1024, "kernel": 32}

#: Kernel settings compared with the dense reference: (label, bisection iterations,
#: distance tolerance relative to the segment's ray-space scale beyond which a hit counts
#: as wrong, dtype): the renderer's setting, a fine one that leaves only structural
#: misses, and the renderer's setting in float32 (the precision of the GLSL twin).
KERNEL_CHECKS = (("iterations_10", 10, 1e-3, "float64"), ("iterations_40", 40, 1e-6, "float64"), ("float32_iterations_10", 10, 1e-3, "float32"))

_JITTED: dict = {}


def _mesh():
    """One mesh axis over every device; "Auto" so plain sharding constraints apply."""
    return jax.make_mesh((jax.device_count(),), ("cases",), axis_types=(jax.sharding.AxisType.Auto,))


def host(x) -> np.ndarray:
    """A (possibly multi-process sharded) array as one numpy array on every process."""
    if jax.process_count() > 1:  # pragma: no cover - needs several processes
        from jax.experimental import multihost_utils

        return np.asarray(multihost_utils.process_allgather(x, tiled=True))
    return np.asarray(x)


def _per_device(one, stage: str, mesh):
    """`one` (a one-case function) over a block sharded on "cases": each device maps it over
    its part in pieces of `MAP_BATCH[stage]` cases."""
    spec = PartitionSpec("cases")
    local = lambda *xs: jax.lax.map(lambda x: one(*x), xs, batch_size=MAP_BATCH[stage])  # noqa: E731
    return jax.shard_map(local, mesh=mesh, in_specs=spec, out_specs=spec)


def _cached(key, build):
    """The jitted stage `key` on the current devices, built on first use."""
    key = (*key, jax.device_count())
    if key not in _JITTED:
        _JITTED[key] = build(_mesh())
    return _JITTED[key]


def _interval_fn(dist: str, n: int):
    """Jitted: key -> (cases, (h, g, a, b, a_open, b_open, ok)), sharded over the cases."""

    def one(o, d, c, r):
        q, rr, _, _, _ = ray_space(o, d, c, r)
        h, g = g_coefficients(q, rr)
        roots, valid = g_roots(g, G_ITERATIONS)
        a, b, ao, bo, ok = real_intervals(g, roots, valid)
        return h, g, a, b, ao & ok, bo & ok, ok

    def build(mesh):
        shard = NamedSharding(mesh, PartitionSpec("cases"))

        # One vmap fused with the sampler (cheap: 3 us a case); mapped in pieces, XLA
        # rounds ray_space differently, and h, g are to stay those of earlier runs.
        def fn(key):
            cases = jax.lax.with_sharding_constraint(sample(dist, key, n), shard)
            return cases, jax.vmap(one)(cases.origin, cases.direction, cases.control, cases.control_radius)

        return jax.jit(fn, out_shardings=shard)

    return _cached(("intervals", dist, n), build)


def _checker_fn(grid: int, depth: int):
    """Jitted: interval rows (h, g, a, b, a_open, b_open) -> `interval_check` outputs."""

    def build(mesh):
        shard = NamedSharding(mesh, PartitionSpec("cases"))
        per = _per_device(lambda h, g, a, b, ao, bo: interval_check(h, g, a, b, ao, bo, grid, depth), "checker", mesh)
        return jax.jit(per, in_shardings=shard, out_shardings=shard), shard

    return _cached(("checker", grid, depth), build)


#: The minimum strategies compared with the dense reference (`tubejax.intersect`'s
#: `extremes`): the kernel's, and the paper's scheme under the same pipeline.
STRATEGIES = {"kernel": chord_extremes, "paper": paper_extremes}


def _kernel_fn():
    """Jitted: cases -> kernel distances for `KERNEL_CHECKS` and the dense reference."""

    def one(o, d, c, r):
        hits, fixed = [], []
        for _, it, _, dtype in KERNEL_CHECKS:
            args = [x.astype(dtype) for x in (o, d, c, r)]
            for out, extremes in ((hits, STRATEGIES["kernel"]), (fixed, STRATEGIES["paper"])):
                k = intersect(*args, iterations=it, extremes=extremes)
                out.append((k.hit, k.distance.astype(o.dtype)))
        ref_hit, ref_dist, scale = reference_case(o, d, c, r)
        return hits, fixed, ref_hit, ref_dist, scale

    def build(mesh):
        shard = NamedSharding(mesh, PartitionSpec("cases"))
        return jax.jit(_per_device(one, "kernel", mesh), in_shardings=shard, out_shardings=shard), shard

    return _cached(("kernel",), build)


def _blocks(fn, shard, inputs, block: int) -> list:
    """`fn` over the rows of `inputs` (numpy, equal length) in blocks of `block` rows per
    device, the last block padded with copies of the first row; outputs cut to length."""
    n = len(inputs[0])
    step = block * jax.device_count()
    m = -(-n // step) * step
    padded = [np.concatenate([x, np.repeat(x[:1], m - n, axis=0)]) for x in inputs]
    parts = []
    for lo in range(0, m, step):
        parts.append(jax.tree_util.tree_map(host, fn(*(jax.device_put(x[lo : lo + step], shard) for x in padded))))
    return jax.tree_util.tree_map(lambda *xs: np.concatenate(xs)[:n], *parts)


class SlotCheck:
    """Checker output scattered back to (case, slot) arrays, like `_checker.Check`."""

    def __init__(self, ok, a_open, b_open, n):
        self.ok = ok
        self.a_open = a_open
        self.b_open = b_open
        self.lower = np.zeros((n, 3, 5), np.int64)
        self.upper = np.zeros((n, 3, 3), np.int64)
        self.rising = np.zeros((n, 3, 2), np.int64)
        self.start_positive = np.zeros((n, 3, 2), bool)
        self.certain = np.ones((n, 3), bool)


def check_chunk(config: StudyConfig, index: int):
    """Device part of chunk `index`: (distribution, host `Cases`, h, g, `SlotCheck`)."""
    dist = config.distribution(index)
    key = jax.random.fold_in(jax.random.key(config.seed), index)
    cases, slots = _interval_fn(dist, config.chunk)(key)
    cases = Cases(*(host(x) for x in (cases.origin, cases.direction, cases.control, cases.control_radius)))
    h, g, a, b, ao, bo, ok = (host(x) for x in slots)
    ci, si = np.nonzero(ok)
    out = SlotCheck(ok, ao, bo, config.chunk)
    if len(ci):
        fn, shard = _checker_fn(config.grid, config.depth)
        rows = [h[ci], g[ci], a[ci, si], b[ci, si], ao[ci, si], bo[ci, si]]
        lower, upper, rising, start, certain = _blocks(fn, shard, rows, BLOCK)
        out.lower[ci, si], out.upper[ci, si], out.rising[ci, si] = lower, upper, rising
        out.start_positive[ci, si], out.certain[ci, si] = start, certain
    return dist, cases, h, g, out


def kernel_check(cases: Cases, ids) -> dict:
    """Kernel hits versus the dense reference on cases `ids`: per (strategy, label of
    `KERNEL_CHECKS`), the relative errors (inf where hit and miss disagree)."""
    ids = np.asarray(ids, np.int64)
    if not len(ids):
        return {(name, label): np.zeros(0) for label, *_ in KERNEL_CHECKS for name in ("kernel", "paper")}
    fn, shard = _kernel_fn()
    inputs = [np.asarray(getattr(cases, f))[ids] for f in ("origin", "direction", "control", "control_radius")]
    kern, fixed, ref_hit, ref_dist, scale = _blocks(fn, shard, inputs, KERNEL_BLOCK)
    out = {}
    for (label, *_), (k_hit, k_dist), (p_hit, p_dist) in zip(KERNEL_CHECKS, kern, fixed):
        for name, hit, dist in (("kernel", k_hit, k_dist), ("paper", p_hit, p_dist)):
            out[(name, label)] = np.where(hit & ref_hit, np.abs(dist - ref_dist) / scale, np.where(hit == ref_hit, 0.0, np.inf))
    return out
