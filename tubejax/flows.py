"""Polylines to fit: streamlines of analytic flows (RK4 in JAX) and a tractography-like set.

- `rk4(field, seeds, h, steps)`: classical Runge-Kutta streamlines / pathlines, one `lax.scan`
  per seed, vmapped over seeds.
- `abc_flow`: the Arnold-Beltrami-Childress field (steady, chaotic streamlines);
  `abc_streamlines`: streamlines through it, radius from the speed.
- `double_gyre`: the time-dependent double gyre (Shadden et al. 2005);
  `double_gyre_pathlines`: pathlines drawn in (x, y, t) space, colour value = vorticity.
- `hotroom`: a HotRoom-like case (synthetic, not the paper's data set): streamlines of two
  convection rolls with a cross-flow in a 4 x 3 x 2.5 room, value = temperature of an
  analytic heater plume, radius from the speed. Default size: the paper's HotRoom, 722
  tubes / 30,948 segments.
- `tractography`: about 300 streamlines / 15,000 points in five fibre bundles (arcs,
  a C-shaped and a hooked bundle, straight projections), step about 1 mm, with tracking
  noise, value = an FA-like scalar. No radius (tractography has none).
- `tractogram_chunks`: whole-brain-sized synthetic tractograms (1e3 to 1e6 streamlines and
  more), generated chunk by chunk, vectorised: streamlines of 30 to 90 mm by default, in
  2 mm steps (about 32 points each, so 1e6 streamlines are 3.2e7 points), along the same
  five bundles, with the same cross-section offsets, wobble and tracking noise. Chunk `i` depends only on `(seed, i)`, so any chunk can be regenerated
  alone and a file of any size is written in bounded memory.

Every generator is deterministic for a given `seed` and returns `tubejax.Polylines`.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ._polylines import Polylines
from .datasets import _split_counts

HOTROOM_SIZE = (722, 30_948)
TRACTOGRAPHY_SIZE = (300, 15_000)


def rk4(field, seeds, h: float, steps: int, t0: float = 0.0):
    """Integrate `dx/dt = field(x, t)` from every seed: `(M, 3) -> (M, steps + 1, 3)`.

    `field(x (3,), t ()) -> (3,)` must be a JAX function; the step is the classical
    fourth-order Runge-Kutta one with fixed `h`.
    """

    def one(x0):
        def step(carry, _):
            x, t = carry
            k1 = field(x, t)
            k2 = field(x + 0.5 * h * k1, t + 0.5 * h)
            k3 = field(x + 0.5 * h * k2, t + 0.5 * h)
            k4 = field(x + h * k3, t + h)
            x = x + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)
            return (x, t + h), x

        _, xs = jax.lax.scan(step, (x0, jnp.asarray(t0, x0.dtype)), None, length=steps)
        return jnp.concatenate([x0[None], xs])

    return jax.jit(jax.vmap(one))(jnp.asarray(seeds))


def abc_flow(x, t=0.0, a=np.sqrt(3.0), b=np.sqrt(2.0), c=1.0):
    """ABC velocity `(A sin z + C cos y, B sin x + A cos z, C sin y + B cos x)`."""
    return jnp.stack([a * jnp.sin(x[2]) + c * jnp.cos(x[1]), b * jnp.sin(x[0]) + a * jnp.cos(x[2]), c * jnp.sin(x[1]) + b * jnp.cos(x[0])])


def abc_streamlines(n: int = 64, steps: int = 400, h: float = 0.02, radius=(0.01, 0.04), seed: int = 0) -> Polylines:
    """Streamlines of the ABC flow from random seeds in [0, 2 pi]^3; radius grows with speed, value = speed."""
    rng = np.random.default_rng(seed)
    seeds = rng.uniform(0, 2 * np.pi, (n, 3))
    xs = np.asarray(rk4(abc_flow, seeds, h, steps), np.float64)
    speed = np.linalg.norm(np.asarray(jax.vmap(jax.vmap(abc_flow))(jnp.asarray(xs))), axis=-1)
    lo, hi = speed.min(), speed.max()
    rad = radius[0] + (radius[1] - radius[0]) * (speed - lo) / max(hi - lo, 1e-12)
    return Polylines(tuple(xs), tuple(rad), tuple(speed))


def double_gyre(x, t, a=0.1, eps=0.25, omega=2 * np.pi / 10):
    """Double-gyre velocity on [0, 2] x [0, 1] in (x, y); the third component is dt/dt = 1,
    so pathlines are curves in (x, y, t) space."""
    s = eps * jnp.sin(omega * t)
    f = s * x[0] ** 2 + (1 - 2 * s) * x[0]
    df = 2 * s * x[0] + (1 - 2 * s)
    u = -jnp.pi * a * jnp.sin(jnp.pi * f) * jnp.cos(jnp.pi * x[1])
    v = jnp.pi * a * jnp.cos(jnp.pi * f) * jnp.sin(jnp.pi * x[1]) * df
    return jnp.stack([u, v, jnp.ones_like(u)])


def double_gyre_pathlines(n: int = 64, steps: int = 300, h: float = 0.05, time_scale: float = 0.1, radius: float = 0.01, seed: int = 0) -> Polylines:
    """Pathlines of the double gyre as (x, y, time_scale * t) curves; value = speed."""
    rng = np.random.default_rng(seed)
    seeds = np.stack([rng.uniform(0.05, 1.95, n), rng.uniform(0.05, 0.95, n), np.zeros(n)], axis=1)
    xs = np.asarray(rk4(lambda x, t: double_gyre(x, t), seeds, h, steps), np.float64)
    vel = np.asarray(jax.vmap(jax.vmap(lambda x: double_gyre(x, x[2])))(jnp.asarray(xs)))
    speed = np.linalg.norm(vel[..., :2], axis=-1)
    xs[..., 2] *= time_scale
    return Polylines(tuple(xs), tuple(np.full(xs.shape[1], radius) for _ in range(n)), tuple(speed))


ROOM = (4.0, 3.0, 2.5)
HEATER = (1.0, 1.5)


def hotroom_flow(x, t=0.0):
    """Two convection rolls across x (stream function sin(2 pi x / Lx) sin(pi z / Lz)) plus a
    cross-flow along y that reverses with height; divergence-free in (x, z)."""
    lx, ly, lz = ROOM
    kx, kz = 2 * jnp.pi / lx, jnp.pi / lz
    u = 0.6 * kz * jnp.sin(kx * x[0]) * jnp.cos(kz * x[2])
    w = -0.6 * kx * jnp.cos(kx * x[0]) * jnp.sin(kz * x[2])
    v = 0.25 * jnp.cos(2 * kz * x[2]) * jnp.sin(jnp.pi * x[1] / ly) + 0.05
    return jnp.stack([u, v, w])


def hotroom_temperature(x):
    """An analytic heater plume above `HEATER` on the floor, cooling with height and distance."""
    r2 = (x[..., 0] - HEATER[0]) ** 2 + (x[..., 1] - HEATER[1]) ** 2
    return 18.0 + 12.0 * np.exp(-r2 / 0.6) * np.exp(-x[..., 2] / 1.5) + 1.5 * x[..., 2] / ROOM[2]


def hotroom(n_tubes: int = HOTROOM_SIZE[0], n_segments: int = HOTROOM_SIZE[1], h: float = 0.05, radius=(0.01, 0.03), seed: int = 0) -> Polylines:
    """HotRoom-like streamlines (see the module docstring); exactly `n_segments` segments."""
    rng = np.random.default_rng(seed)
    counts = _split_counts(n_segments, n_tubes, rng)
    lo = np.array([0.1, 0.1, 0.1])
    hi = np.array(ROOM) - 0.1
    seeds = rng.uniform(lo, hi, (n_tubes, 3))
    xs = np.asarray(rk4(hotroom_flow, seeds, h, int(counts.max())), np.float64)
    xs = np.clip(xs, 0.0, np.array(ROOM))  # the walls hold the flow in (a few lines slide along them)
    pts = tuple(xs[k, : counts[k] + 1] for k in range(n_tubes))
    speed = [np.linalg.norm(np.asarray(jax.vmap(hotroom_flow)(jnp.asarray(p))), axis=-1) for p in pts]
    smax = max(float(s.max()) for s in speed)
    rad = tuple(radius[0] + (radius[1] - radius[0]) * s / smax for s in speed)
    return Polylines(pts, rad, tuple(hotroom_temperature(p) for p in pts))


def _bundle_axes():
    """Centre curves c(s), s in [0, 1], of five bundles (mm, brain-sized)."""
    return [
        lambda s: np.stack([-60 + 120 * s, 5 + 0 * s, 15 + 30 * np.sin(np.pi * s)], -1),  # callosal arc
        lambda s: np.stack([12 + 3 * np.sin(2 * s), -55 + 105 * s, 28 + 10 * np.sin(np.pi * s)], -1),  # cingulum-like
        lambda s: np.stack([-42 + 4 * np.sin(3 * s), 10 - 45 * np.cos(np.pi * s), 10 + 35 * np.sin(np.pi * s)], -1),  # arcuate C
        lambda s: np.stack([22 + 8 * s**2, -10 + 6 * np.sin(2 * s), -45 + 95 * s], -1),  # projection fibres
        lambda s: np.stack([-30 + 10 * np.cos(1.6 * np.pi * s), 15 + 25 * np.sin(1.6 * np.pi * s), -10 + 10 * s], -1),  # hooked
    ]


def tractography(n_streamlines: int = TRACTOGRAPHY_SIZE[0], n_points: int = TRACTOGRAPHY_SIZE[1], noise: float = 0.05, seed: int = 0) -> Polylines:
    """Tractography-like streamlines (see the module docstring); exactly `n_points` points.

    Each streamline follows one bundle's centre curve over a random sub-range, offset in the
    bundle's cross-section (radius ~4 mm, slowly twisting), with a smooth per-streamline
    wobble and white tracking noise of `noise` mm per coordinate.
    """
    rng = np.random.default_rng(seed)
    counts = _split_counts(n_points - n_streamlines, n_streamlines, rng) + 1
    axes = _bundle_axes()
    pts, vals = [], []
    for k in range(n_streamlines):
        axis = axes[k % len(axes)]
        s0, s1 = rng.uniform(0.0, 0.15), rng.uniform(0.85, 1.0)
        s = np.linspace(s0, s1, counts[k])
        c = axis(s)
        d = np.gradient(c, axis=0)
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        ref = np.array([0.3, 0.5, 0.8]) / np.linalg.norm([0.3, 0.5, 0.8])
        e1 = np.cross(d, ref)
        e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
        e2 = np.cross(d, e1)
        rho, phi = 4.0 * np.sqrt(rng.uniform()), rng.uniform(0, 2 * np.pi)
        ang = phi + 0.8 * s
        fan = 1.0 + 0.4 * np.sin(np.pi * s)
        wob = rng.uniform(0.3, 1.0) * np.sin(rng.uniform(3, 8) * np.pi * s + rng.uniform(0, 2 * np.pi))
        off = (rho * fan * np.cos(ang) + wob)[:, None] * e1 + (rho * fan * np.sin(ang))[:, None] * e2
        p = c + off + rng.normal(0.0, noise, c.shape)
        pts.append(p)
        vals.append(0.35 + 0.25 * np.sin(np.pi * s) * (1 - rho / 8) + rng.normal(0, 0.01, len(s)))
    return Polylines(tuple(pts), None, tuple(vals))


def _frames(axis, s: np.ndarray, eps: float = 1e-4):
    """Unit tangent and two normals of a bundle axis at parameters `s` (finite differences)."""
    d = axis(np.minimum(s + eps, 1.0)) - axis(np.maximum(s - eps, 0.0))
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    ref = np.array([0.3, 0.5, 0.8]) / np.linalg.norm([0.3, 0.5, 0.8])
    e1 = np.cross(d, ref)
    e1 /= np.linalg.norm(e1, axis=-1, keepdims=True)
    return d, e1, np.cross(d, e1)


def _axis_lengths(samples: int = 2001) -> np.ndarray:
    s = np.linspace(0.0, 1.0, samples)
    return np.array([float(np.linalg.norm(np.diff(a(s), axis=0), axis=1).sum()) for a in _bundle_axes()])


def tractogram_chunk(index: int, size: int, *, seed: int = 0, length=(30.0, 90.0), step: float = 2.0, noise: float = 0.05) -> Polylines:
    """Chunk `index` (of `size` streamlines) of the synthetic tractogram (module docstring).

    Streamline k of the chunk follows bundle `k % 5` over a random stretch of
    `uniform(*length)` mm, sampled every `step` mm; value = an FA-like scalar."""
    rng = np.random.default_rng([seed, index])
    axes = _bundle_axes()
    lengths = _axis_lengths()
    bundle = np.arange(size) % len(axes)
    span = rng.uniform(length[0], length[1], size)
    counts = np.maximum(2, np.round(span / step).astype(int) + 1)
    ds = np.minimum(span / lengths[bundle], 1.0)
    s0 = rng.uniform(0.0, 1.0, size) * (1.0 - ds)
    rho, phi = 4.0 * np.sqrt(rng.uniform(size=size)), rng.uniform(0, 2 * np.pi, size)
    amp, freq, ph = rng.uniform(0.3, 1.0, size), rng.uniform(3, 8, size), rng.uniform(0, 2 * np.pi, size)
    owner = np.repeat(np.arange(size), counts)
    local = np.arange(int(counts.sum())) - np.repeat(np.cumsum(counts) - counts, counts)
    s = s0[owner] + ds[owner] * local / (counts[owner] - 1)
    pts = np.empty((len(s), 3))
    d_all = np.empty_like(pts)
    e1_all = np.empty_like(pts)
    e2_all = np.empty_like(pts)
    for b, axis in enumerate(axes):
        m = bundle[owner] == b
        pts[m] = axis(s[m])
        d_all[m], e1_all[m], e2_all[m] = _frames(axis, s[m])
    o = owner
    ang = phi[o] + 0.8 * s
    fan = 1.0 + 0.4 * np.sin(np.pi * s)
    wob = amp[o] * np.sin(freq[o] * np.pi * s + ph[o])
    pts += (rho[o] * fan * np.cos(ang) + wob)[:, None] * e1_all + (rho[o] * fan * np.sin(ang))[:, None] * e2_all
    pts += rng.normal(0.0, noise, pts.shape)
    val = 0.35 + 0.25 * np.sin(np.pi * s) * (1 - rho[o] / 8) + rng.normal(0, 0.01, len(s))
    cut = np.cumsum(counts)[:-1]
    return Polylines(tuple(np.split(pts, cut)), None, tuple(np.split(val, cut)))


def tractogram_chunks(n_streamlines: int, *, chunk: int = 10_000, seed: int = 0, **kw):
    """`tractogram_chunk(i, ...)` for i = 0, 1, ... covering `n_streamlines` streamlines."""
    for i, first in enumerate(range(0, n_streamlines, chunk)):
        yield tractogram_chunk(i, min(chunk, n_streamlines - first), seed=seed, **kw)


def write_tractogram(path, n_streamlines: int, *, chunk: int = 10_000, seed: int = 0, **kw) -> int:
    """Write `tractogram_chunks(n_streamlines, ...)` to a `.trk` or `.tck` file (float32,
    identity affine), streaming chunk by chunk (bounded memory), atomically. Returns the
    number of points written."""
    from pathlib import Path

    import nibabel as nib
    from nibabel.streamlines import LazyTractogram

    from .io import atomic_write

    path = Path(path)
    ext = path.suffix.lower()
    if ext not in (".trk", ".tck"):
        raise ValueError(f"cannot write {path}: streamline formats are .trk and .tck")
    written = [0]

    def streamlines():
        for pl in tractogram_chunks(n_streamlines, chunk=chunk, seed=seed, **kw):
            for p in pl.points:
                written[0] += len(p)
                yield p.astype(np.float32)

    tract = LazyTractogram(streamlines, affine_to_rasmm=np.eye(4))
    fmt = nib.streamlines.TrkFile if ext == ".trk" else nib.streamlines.TckFile
    with atomic_write(path) as fh:
        fmt(tract).save(fh)
    return written[0]
