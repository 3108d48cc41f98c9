"""Pinhole camera: look-at, vertical field of view, and the paper's far / close orbits."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._model import Tubes


@dataclass(frozen=True)
class Camera:
    """Look-at pinhole camera; `fov_y` in degrees. Pixel (row 0, col 0) is the top left."""

    eye: tuple
    target: tuple
    up: tuple = (0.0, 0.0, 1.0)
    fov_y: float = 45.0
    width: int = 512
    height: int = 512
    near: float = 1e-2
    far: float = 1e4

    def basis(self):
        """Unit (right, up, forward) of the view."""
        eye, target, up = (np.asarray(v, np.float64) for v in (self.eye, self.target, self.up))
        fwd = target - eye
        if np.linalg.norm(fwd) == 0:
            raise ValueError("camera eye and target coincide")
        fwd /= np.linalg.norm(fwd)
        right = np.cross(fwd, up)
        if np.linalg.norm(right) < 1e-9:  # looking along `up`: pick another up
            right = np.cross(fwd, [1.0, 0.0, 0.0] if abs(fwd[0]) < 0.9 else [0.0, 1.0, 0.0])
        right /= np.linalg.norm(right)
        return right, np.cross(right, fwd), fwd

    def rays(self, dtype=np.float32):
        """Origins and unit directions `(H*W, 3)` through pixel centres, row-major from the top."""
        right, up, fwd = self.basis()
        tan = np.tan(np.radians(self.fov_y) / 2)
        aspect = self.width / self.height
        xs = ((np.arange(self.width) + 0.5) / self.width * 2 - 1) * tan * aspect
        ys = (1 - (np.arange(self.height) + 0.5) / self.height * 2) * tan
        d = fwd[None, None] + xs[None, :, None] * right[None, None] + ys[:, None, None] * up[None, None]
        d = d.reshape(-1, 3)
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        o = np.broadcast_to(np.asarray(self.eye, np.float64), d.shape)
        return o.astype(dtype), d.astype(dtype)

    def view_matrix(self) -> np.ndarray:
        right, up, fwd = self.basis()
        m = np.eye(4)
        m[0, :3], m[1, :3], m[2, :3] = right, up, -fwd
        m[:3, 3] = -m[:3, :3] @ np.asarray(self.eye, np.float64)
        return m

    def projection_matrix(self) -> np.ndarray:
        f = 1.0 / np.tan(np.radians(self.fov_y) / 2)
        n, fa = self.near, self.far
        m = np.zeros((4, 4))
        m[0, 0] = f * self.height / self.width
        m[1, 1] = f
        m[2, 2] = (fa + n) / (n - fa)
        m[2, 3] = 2 * fa * n / (n - fa)
        m[3, 2] = -1.0
        return m


def bounding_sphere(tubes: Tubes):
    """Centre and radius of a sphere holding every node's sphere (centre of the node box)."""
    p = np.asarray(tubes.position, np.float64)
    r = np.asarray(tubes.radius, np.float64)
    lo, hi = (p - r[:, None]).min(0), (p + r[:, None]).max(0)
    c = 0.5 * (lo + hi)
    return c, float(np.max(np.linalg.norm(p - c, axis=1) + r))


def orbit_camera(tubes: Tubes, angle: float = 0.0, view: str = "far", elevation: float = 20.0, width=512, height=512, fov_y=45.0) -> Camera:
    """Camera on an orbit around the set's centre (angles in degrees).

    "far": the bounding sphere just fits the vertical field of view; "close": 1/3 of that
    distance, as in the paper's benchmarks.
    """
    if view not in ("far", "close"):
        raise ValueError(f"view must be 'far' or 'close', got {view!r}")
    c, rad = bounding_sphere(tubes)
    dist = rad / np.sin(np.radians(fov_y) / 2)
    if view == "close":
        dist /= 3.0
    a, e = np.radians(angle), np.radians(elevation)
    eye = c + dist * np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])
    return Camera(eye=tuple(eye), target=tuple(c), fov_y=fov_y, width=width, height=height, near=dist * 1e-3, far=dist * 4 + rad)
