"""Test and study cases: realistic Hermite segments and rays aimed at them (numpy, float64).

`realistic_segments` follows the authors' furball generator (random walk, step 1, direction
noise N(0, sigma) per component, tangents 0.75 * step along the averaged direction) and
takes the middle segment of 4 walk nodes; `rays_at` aims rays from a few segment lengths
away at points near the tube, so about half hit. `bezier_pieces` gives the inputs of the
kernels: quadratic sub-segments (split constant c) or the cubic Bezier segment.
"""

from __future__ import annotations

import numpy as np

from ..reference import Segments


def realistic_segments(n: int, seed: int = 0, sigma: float = 1.0 / 3.0, radius=(0.05, 0.3), radius_slope: float = 0.3) -> Segments:
    """`n` segments of unit step: furball-like bends (`sigma`), radii in `radius` (of the step),
    radius tangents up to `radius_slope` times the radius."""
    rng = np.random.default_rng(seed)
    u = rng.normal(0, 1, (n, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    pts = [np.zeros((n, 3))]
    dirs = []
    for _ in range(3):
        u = u + rng.normal(0, sigma, (n, 3))
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        dirs.append(u)
        pts.append(pts[-1] + u)
    tan = lambda a, b: 0.75 * (a + b) / np.linalg.norm(a + b, axis=1, keepdims=True)  # noqa: E731
    p0, p1 = pts[1], pts[2]
    m0, m1 = tan(dirs[0], dirs[1]), tan(dirs[1], dirs[2])
    r0, r1 = rng.uniform(*radius, n), rng.uniform(*radius, n)
    dr0 = rng.uniform(-radius_slope, radius_slope, n) * r0
    dr1 = rng.uniform(-radius_slope, radius_slope, n) * r1
    return Segments(p0, m0, p1, m1, r0, dr0, r1, dr1)


def rays_at(seg: Segments, seed: int = 0, distance=(3.0, 8.0), spread: float = 1.5):
    """One ray per segment from `distance` away, aimed at a point within `spread` radii of
    a random point of the centre curve: `(origins (n,3), unit directions (n,3))`."""
    rng = np.random.default_rng(seed)
    n = len(seg)
    t = rng.uniform(0, 1, n)
    c = seg.position(t[:, None])[:, 0]
    r = seg.radius(t[:, None])[:, 0]
    target = c + rng.normal(0, 1, (n, 3)) * (spread * r / np.sqrt(3.0))[:, None]
    d = rng.normal(0, 1, (n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return target - rng.uniform(*distance, n)[:, None] * d, d


def bezier_pieces(seg: Segments, control_points: int, c: float = 0.25):
    """Kernel inputs for each segment: `(control (n,P,K,3), radius (n,P,K), t0 (P,), dt)` with
    P = 2 quadratic halves (K = 3, split constant `c`) or P = 1 cubic (K = 4); the segment's
    parameter is t0[piece] + dt * t_local."""
    if control_points == 4:
        ctrl = np.stack([seg.p0, seg.p0 + seg.m0 / 3, seg.p1 - seg.m1 / 3, seg.p1], axis=1)[:, None]
        rad = np.stack([seg.r0, seg.r0 + seg.dr0 / 3, seg.r1 - seg.dr1 / 3, seg.r1], axis=1)[:, None]
        return ctrl, rad, np.zeros(1), 1.0

    def halves(n_i, t_i, n_j, t_j):
        a2, b2 = n_i + c * t_i, n_j - c * t_j
        m = 0.5 * (a2 + b2)
        return np.stack([np.stack([n_i, a2, m], axis=1), np.stack([m, b2, n_j], axis=1)], axis=1)

    return halves(seg.p0, seg.m0, seg.p1, seg.m1), halves(seg.r0, seg.dr0, seg.r1, seg.dr1), np.array([0.0, 0.5]), 0.5
