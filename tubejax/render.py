"""Whole-image rendering through the JAX reference, and Blinn-Phong shading."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ._constants import AMBIENT, BACKGROUND, DEFAULT_ALBEDO, DIFFUSE, ITERATIONS, SHININESS, SPECULAR, SPLIT_CONSTANT
from ._model import Tubes
from ._trace import trace
from .camera import Camera
from .io import atomic_write



@dataclass
class Image:
    """Render buffers, row 0 at the top: `color (H,W,3)` in [0,1], `depth (H,W)` (ray distance,
    inf on misses), `t (H,W)` (curve parameter), `segment (H,W)` (-1 on misses)."""

    color: np.ndarray
    depth: np.ndarray
    t: np.ndarray
    segment: np.ndarray

    @property
    def hit(self) -> np.ndarray:
        return self.segment >= 0


def shade(albedo, normal, view_dir):
    """Blinn-Phong with a headlight, two-sided; `view_dir` points from the eye into the scene."""
    n = normal * np.where(np.sum(normal * view_dir, -1, keepdims=True) > 0, -1.0, 1.0)
    light = -view_dir
    half = light  # headlight: light and view coincide
    diff = np.clip(np.sum(n * light, -1, keepdims=True), 0, 1)
    spec = np.clip(np.sum(n * half, -1, keepdims=True), 0, 1) ** SHININESS
    return np.clip(albedo * (AMBIENT + DIFFUSE * diff) + SPECULAR * spec, 0, 1)


def render_trace(tubes: Tubes, camera: Camera, *, iterations=ITERATIONS, split_constant=SPLIT_CONSTANT, progress=False) -> Image:
    """Render by tracing every pixel's ray against every segment (brute force, exact order)."""
    o, d = camera.rays(np.dtype(tubes.position.dtype))
    res = trace(o, d, tubes, iterations=iterations, split_constant=split_constant, near=camera.near, progress=progress)
    h, w = camera.height, camera.width
    albedo = np.asarray(res.color) if tubes.color is not None else np.full((len(d), 3), 0.8)
    col = np.where(res.hit[:, None], shade(albedo, np.asarray(res.normal, np.float64), d.astype(np.float64)), BACKGROUND)
    return Image(
        color=col.reshape(h, w, 3).astype(np.float32),
        depth=np.where(res.hit, res.distance, np.inf).reshape(h, w),
        t=res.t.reshape(h, w),
        segment=res.segment.reshape(h, w),
    )


def save_png(path, color) -> Path:
    """Write an `(H,W,3)` float image in [0,1] as PNG, atomically."""
    from PIL import Image as PILImage

    path = Path(path)
    arr = (np.clip(np.asarray(color), 0, 1) * 255 + 0.5).astype(np.uint8)
    with atomic_write(path) as fh:
        PILImage.fromarray(arr).save(fh, format="PNG")
    return path
