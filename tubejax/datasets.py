"""Procedural tube sets with the sizes of the paper's table (and small versions for tests).

- `helix`: one helical tube with exact analytic tangents.
- `furball`: random walks as in the authors' OnTubeVis generator (start in [-10, 10]^3,
  radius 0.25, step 2.5, direction noise N(0, 1/3) per component, tangent length
  0.75 * step along the averaged direction). Full size: 10,000 tubes / 787,327 segments.
- `bundle`: nearly parallel fibres following a common wavy, twisting axis. Full size:
  1,250 tubes / 105,640 segments. (No generator for the paper's Bundle is public.)
- `default_scene`: the small coloured scene the `tubejax render` main job draws.
"""

from __future__ import annotations

import numpy as np

from ._model import Tubes

FURBALL_SIZE = (10_000, 787_327)
BUNDLE_SIZE = (1_250, 105_640)


def _split_counts(n_segments: int, n_tubes: int, rng) -> np.ndarray:
    """Segments per tube: about equal, randomised, at least 1 each, summing exactly."""
    if n_segments < n_tubes:
        raise ValueError(f"need at least one segment per tube: {n_segments} segments for {n_tubes} tubes")
    w = rng.uniform(0.5, 1.5, n_tubes)
    counts = np.maximum(1, np.floor((n_segments - n_tubes) * w / w.sum()).astype(np.int64) + 1)
    rest = n_segments - counts.sum()
    counts[rng.choice(n_tubes, abs(int(rest)), replace=True)] += int(np.sign(rest))
    while counts.sum() != n_segments or counts.min() < 1:  # rare fix-ups after the random adjust
        counts = np.maximum(counts, 1)
        diff = n_segments - counts.sum()
        i = int(np.argmax(counts)) if diff < 0 else int(np.argmin(counts))
        counts[i] += int(np.sign(diff))
    return counts


def _chain_tubes(points, tangents, radius, radius_tangent, color, counts, dtype) -> Tubes:
    """Tubes from concatenated per-tube node arrays; tube k has counts[k] + 1 nodes."""
    nodes = counts + 1
    starts = np.concatenate([[0], np.cumsum(nodes)[:-1]])
    seg_first = np.repeat(starts, counts) + (np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts))
    segments = np.stack([seg_first, seg_first + 1], axis=1)
    return Tubes.from_arrays(
        points, radius, tangents, radius_tangent, segments, color, None if color is None else np.zeros_like(color), dtype=dtype
    )


def helix(
    n_segments: int = 64,
    turns: float = 4.0,
    helix_radius: float = 1.0,
    pitch: float = 0.5,
    radius: float = 0.05,
    radius_variation: float = 0.0,
    dtype=np.float32,
) -> Tubes:
    """A helix p(s) = (R cos s, R sin s, pitch s / 2pi), s in [0, 2 pi turns], with exact
    Hermite tangents, radius `radius * (1 + radius_variation * sin(3 s / turns))`."""
    s = np.linspace(0.0, 2 * np.pi * turns, n_segments + 1)
    ds = s[1] - s[0]
    p = np.stack([helix_radius * np.cos(s), helix_radius * np.sin(s), pitch * s / (2 * np.pi)], axis=1)
    dp = np.stack([-helix_radius * np.sin(s), helix_radius * np.cos(s), np.full_like(s, pitch / (2 * np.pi))], axis=1) * ds
    w = 3.0 / max(turns, 1e-9)
    r = radius * (1 + radius_variation * np.sin(w * s))
    dr = radius * radius_variation * w * np.cos(w * s) * ds
    hue = np.linspace(0, 1, n_segments + 1)
    color = np.stack([0.3 + 0.6 * hue, 0.5 + 0.3 * np.sin(6 * hue), 0.9 - 0.6 * hue], axis=1)
    return _chain_tubes(p, dp, r, dr, color, np.array([n_segments]), dtype)


def furball(n_tubes: int = 256, n_segments: int | None = None, seed: int = 0, dtype=np.float32) -> Tubes:
    """Random-walk furball; `n_segments` defaults to 255 per tube (256-node walks).

    `furball(*FURBALL_SIZE)` is the paper's size (10,000 tubes, 787,327 segments).
    """
    rng = np.random.default_rng(seed)
    counts = np.full(n_tubes, 255, np.int64) if n_segments is None else _split_counts(n_segments, n_tubes, rng)
    step, radius = 2.5, 0.25
    pts, tans = [], []
    for k in range(n_tubes):
        n = counts[k] + 1
        d = rng.normal(0.0, 1.0, 3)
        d /= np.linalg.norm(d)
        dirs = np.empty((n - 1, 3))
        noise = rng.normal(0.0, 1.0 / 3.0, (n - 1, 3))
        for i in range(n - 1):
            d = d + noise[i]
            d /= np.linalg.norm(d)
            dirs[i] = d
        p = np.empty((n, 3))
        p[0] = rng.uniform(-10, 10, 3)
        p[1:] = p[0] + step * np.cumsum(dirs, axis=0)
        avg = np.empty((n, 3))
        avg[0], avg[-1] = dirs[0], dirs[-1]
        avg[1:-1] = dirs[:-1] + dirs[1:]
        avg /= np.maximum(np.linalg.norm(avg, axis=1, keepdims=True), 1e-12)
        pts.append(p)
        tans.append(0.75 * step * avg)
    p = np.concatenate(pts)
    color = 0.5 + 0.5 * np.tanh(p / 15.0)
    return _chain_tubes(p, np.concatenate(tans), np.full(len(p), radius), np.zeros(len(p)), color, counts, dtype)


def bundle(n_tubes: int = 1250, n_segments: int = 105_640, seed: int = 0, length: float = 40.0, dtype=np.float32) -> Tubes:
    """Nearly parallel fibres along x around a common wavy, twisting axis.

    Fibres start on a disc of radius 2, follow axis(x) = (x, sin(x/6), 0.7 cos(x/9)) with a
    slow twist and a small per-fibre wobble; each fibre covers a random sub-range of x.
    `bundle(*BUNDLE_SIZE)` is the paper's size (1,250 tubes, 105,640 segments).
    """
    rng = np.random.default_rng(seed)
    counts = _split_counts(n_segments, n_tubes, rng)
    pts, tans, rads, cols = [], [], [], []
    for k in range(n_tubes):
        n = counts[k] + 1
        rho, phi = 2.0 * np.sqrt(rng.uniform()), rng.uniform(0, 2 * np.pi)
        x0 = rng.uniform(-0.5, -0.3) * length
        x1 = rng.uniform(0.3, 0.5) * length
        x = np.linspace(x0, x1, n)
        dx = (x1 - x0) / (n - 1)
        amp, freq, ph = rng.uniform(0.02, 0.08), rng.uniform(0.5, 1.5), rng.uniform(0, 2 * np.pi)
        ang = phi + 0.05 * x
        y = np.sin(x / 6) + rho * np.cos(ang) + amp * np.sin(freq * x + ph)
        z = 0.7 * np.cos(x / 9) + rho * np.sin(ang) + amp * np.cos(freq * x + ph)
        dy = np.cos(x / 6) / 6 - 0.05 * rho * np.sin(ang) + amp * freq * np.cos(freq * x + ph)
        dz = -0.7 * np.sin(x / 9) / 9 + 0.05 * rho * np.cos(ang) - amp * freq * np.sin(freq * x + ph)
        pts.append(np.stack([x, y, z], axis=1))
        tans.append(np.stack([np.ones_like(x), dy, dz], axis=1) * dx)
        rads.append(np.full(n, 0.06))
        cols.append(np.tile([0.9 - 0.3 * rho / 2, 0.4 + 0.2 * np.cos(phi), 0.3 + 0.3 * rho / 2], (n, 1)))
    return _chain_tubes(
        np.concatenate(pts), np.concatenate(tans), np.concatenate(rads), np.zeros(sum(len(r) for r in rads)), np.concatenate(cols), counts, dtype
    )


def default_scene(dtype=np.float32) -> Tubes:
    """Three intertwined coloured helices with varying radius (192 segments): the main job's scene."""
    parts = []
    for k in range(3):
        h = helix(n_segments=64, turns=2.5, helix_radius=0.8, pitch=1.2, radius=0.12, radius_variation=0.4, dtype=np.float64)
        ang = 2 * np.pi * k / 3
        rot = np.array([[np.cos(ang), -np.sin(ang), 0], [np.sin(ang), np.cos(ang), 0], [0, 0, 1]])
        col = np.tile(np.eye(3)[k] * 0.7 + 0.2, (h.num_nodes, 1))
        parts.append((np.asarray(h.position) @ rot.T, np.asarray(h.tangent) @ rot.T, np.asarray(h.radius), np.asarray(h.radius_tangent), col))
    counts = np.array([64, 64, 64])
    cat = lambda i: np.concatenate([p[i] for p in parts])  # noqa: E731
    pos = cat(0)
    pos[:, 2] -= pos[:, 2].mean()
    return _chain_tubes(pos, cat(1), cat(2), cat(3), cat(4), counts, dtype)
