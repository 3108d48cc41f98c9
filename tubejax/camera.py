"""Pinhole camera, and cameras framed on a tube set.

- `Camera`: look-at pinhole camera; `rays` through pixel centres or through the sample
  positions of an anti-aliasing pattern (`sample_rays`).
- `bounding_sphere`: a sphere holding every tube (the convex hull of each segment's Bezier
  control points, with the segment's largest control radius).
- `frame_camera`: eye on a given side of the set, at the distance where the bounding sphere
  fits *both* axes of the view ("far"), or 1/3 of it ("close", the paper's benchmarks).
- `orbit_camera`: `frame_camera` on an orbit (angle, elevation about +z).
- `standard_camera` and `STANDARD_VIEWS`: front/back/left/right/top/bottom and the
  radiological axial/coronal/sagittal views of a RAS+ tractogram.
- `look_at_camera`: an explicit eye, target and up (`check_look_at`), near and far planes
  from the set.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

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
        return self._rays((np.arange(self.width) + 0.5)[None, :], (np.arange(self.height) + 0.5)[:, None], dtype)

    def _rays(self, cols, rows, dtype):
        """Rays through the points (col, row) of the pixel grid (in pixels from the top left;
        broadcast against each other), flattened in row-major order."""
        right, up, fwd = self.basis()
        tan = np.tan(np.radians(self.fov_y) / 2)
        aspect = self.width / self.height
        xs = (np.asarray(cols, np.float64) / self.width * 2 - 1) * tan * aspect
        ys = (1 - np.asarray(rows, np.float64) / self.height * 2) * tan
        d = fwd + xs[..., None] * right + ys[..., None] * up
        d = d.reshape(-1, 3)
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        o = np.broadcast_to(np.asarray(self.eye, np.float64), d.shape)
        return o.astype(dtype), d.astype(dtype)

    def scaled(self, k: int) -> "Camera":
        """The same view with k x k pixels per pixel (the grid a supersampled image is drawn on)."""
        return replace(self, width=self.width * k, height=self.height * k)

    def sample_rays(self, offsets, dtype=np.float32):
        """Rays of the sample image: pixel (r, c) becomes a k x k block (k = sqrt(len(offsets)))
        whose cell (i, j) holds the ray through the pixel's sample at `offsets[i * k + j]`
        (x, y in pixels from the pixel's top-left corner). Row-major over the kH x kW grid,
        like `self.scaled(k).rays()`, which they equal for the regular grid of offsets."""
        offsets = np.asarray(offsets, np.float64)
        k = int(round(np.sqrt(len(offsets))))
        if k * k != len(offsets):
            raise ValueError(f"need k*k sample offsets, got {len(offsets)}")
        off = offsets.reshape(k, k, 2)
        cols = np.arange(self.width)[None, None, :, None] + off[None, :, None, :, 0]  # (1, k, W, k)
        rows = np.arange(self.height)[:, None, None, None] + off[None, :, None, :, 1]  # (H, k, 1, k)
        cols, rows = np.broadcast_arrays(cols, rows)
        return self._rays(cols.reshape(-1), rows.reshape(-1), dtype)

    def pixel_angle(self) -> float:
        """Height of a pixel per unit of view depth (on the optical axis)."""
        return float(2 * np.tan(np.radians(self.fov_y) / 2) / self.height)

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
    """Centre and radius of a sphere holding every tube.

    A segment's centre curve lies in the convex hull of its cubic Bezier control points
    (p_i, p_i + t_i/3, p_j - t_j/3, p_j) and its radius is at most the largest Bezier control
    radius, so the spheres of that radius at the four control points hold the segment's tube.
    The centre is the middle of their bounding box."""
    p = np.asarray(tubes.position, np.float64)
    r = np.asarray(tubes.radius, np.float64)
    if tubes.num_segments == 0:
        lo, hi = (p - r[:, None]).min(0), (p + r[:, None]).max(0)
        c = 0.5 * (lo + hi)
        return c, float(np.max(np.linalg.norm(p - c, axis=1) + r))
    t = np.asarray(tubes.tangent, np.float64)
    rt = np.asarray(tubes.radius_tangent, np.float64)
    i, j = np.asarray(tubes.segments).T
    ctrl = np.stack([p[i], p[i] + t[i] / 3, p[j] - t[j] / 3, p[j]], 1)  # (M, 4, 3)
    rad = np.stack([r[i], r[i] + rt[i] / 3, r[j] - rt[j] / 3, r[j]], 1).max(1)  # (M,)
    lo, hi = (ctrl - rad[:, None, None]).min((0, 1)), (ctrl + rad[:, None, None]).max((0, 1))
    c = 0.5 * (lo + hi)
    return c, float(np.max(np.linalg.norm(ctrl - c, axis=2).max(1) + rad))


def fit_distance(radius: float, fov_y: float, width: int, height: int) -> float:
    """Distance from a sphere's centre at which it just fits the view: its tangent cone's
    half-angle asin(radius / distance) equals the smaller of the two half fields of view."""
    half_y = np.radians(fov_y) / 2
    half_x = np.arctan(np.tan(half_y) * width / height)
    return float(radius / np.sin(min(half_y, half_x)))


VIEWS = ("far", "close")


def frame_camera(tubes: Tubes, direction, up=(0.0, 0.0, 1.0), view: str = "far", width=512, height=512, fov_y=45.0) -> Camera:
    """Camera looking at the set's bounding sphere from `direction` (from the centre towards
    the eye); "far": at the distance where the sphere fits both axes of the view, "close":
    1/3 of that distance, as in the paper's benchmarks."""
    if view not in VIEWS:
        raise ValueError(f"view must be 'far' or 'close', got {view!r}")
    direction = np.asarray(direction, np.float64)
    if not (direction.shape == (3,) and np.all(np.isfinite(direction)) and np.linalg.norm(direction) > 0):
        raise ValueError(f"direction must be a finite non-zero 3-vector, got {direction.tolist()}")
    c, rad = bounding_sphere(tubes)
    dist = fit_distance(rad, fov_y, width, height)
    if view == "close":
        dist /= 3.0
    eye = c + dist * direction / np.linalg.norm(direction)
    return Camera(eye=tuple(eye), target=tuple(c), up=tuple(float(u) for u in up), fov_y=fov_y, width=width, height=height, near=dist * 1e-3, far=dist * 4 + rad)


def orbit_direction(angle: float, elevation: float) -> np.ndarray:
    """Unit vector from the centre to an orbit eye (degrees; angle about +z from +x)."""
    a, e = np.radians(angle), np.radians(elevation)
    return np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])


def orbit_camera(tubes: Tubes, angle: float = 0.0, view: str = "far", elevation: float = 20.0, width=512, height=512, fov_y=45.0) -> Camera:
    """Camera on an orbit around the set's centre (angles in degrees, up +z); `frame_camera`."""
    return frame_camera(tubes, orbit_direction(angle, elevation), view=view, width=width, height=height, fov_y=fov_y)


#: Standard views: name -> (direction from the centre to the eye, up). World axes read as
#: RAS+ (x right, y anterior, z superior; tractograms in nibabel's RAS mm): `right` looks
#: from +x, `front` from +y, `top` from +z. The radiological views show the patient's right
#: on the image's left: `axial` from below (feet) with anterior up, `coronal` from the front
#: with superior up, `sagittal` from the patient's left with superior up (anterior on the left).
STANDARD_VIEWS: dict = {
    "right": ((1.0, 0.0, 0.0), (0.0, 0.0, 1.0)),
    "left": ((-1.0, 0.0, 0.0), (0.0, 0.0, 1.0)),
    "front": ((0.0, 1.0, 0.0), (0.0, 0.0, 1.0)),
    "back": ((0.0, -1.0, 0.0), (0.0, 0.0, 1.0)),
    "top": ((0.0, 0.0, 1.0), (0.0, 1.0, 0.0)),
    "bottom": ((0.0, 0.0, -1.0), (0.0, 1.0, 0.0)),
    "axial": ((0.0, 0.0, -1.0), (0.0, 1.0, 0.0)),
    "coronal": ((0.0, 1.0, 0.0), (0.0, 0.0, 1.0)),
    "sagittal": ((-1.0, 0.0, 0.0), (0.0, 0.0, 1.0)),
}


def standard_camera(tubes: Tubes, name: str, view: str = "far", width=512, height=512, fov_y=45.0) -> Camera:
    """`frame_camera` from one of `STANDARD_VIEWS`."""
    if name not in STANDARD_VIEWS:
        raise ValueError(f"unknown standard view {name!r}; known: {', '.join(STANDARD_VIEWS)}")
    direction, up = STANDARD_VIEWS[name]
    return frame_camera(tubes, direction, up, view=view, width=width, height=height, fov_y=fov_y)


def check_look_at(eye, target=None, up=(0.0, 0.0, 1.0)) -> None:
    """ValueError for an eye, target (None: not known yet) or up that make no view: not 3
    finite numbers, eye on the target, up zero or along the view direction."""
    for name, v in (("eye", eye), ("target", target), ("up", up)):
        if v is not None and (np.shape(v) != (3,) or not np.all(np.isfinite(np.asarray(v, np.float64)))):
            raise ValueError(f"{name} must be 3 finite numbers, got {np.asarray(v).tolist()}")
    up = np.asarray(up, np.float64)
    if np.linalg.norm(up) == 0:
        raise ValueError("up is the zero vector")
    if target is None:
        return
    fwd = np.asarray(target, np.float64) - np.asarray(eye, np.float64)
    if np.linalg.norm(fwd) == 0:
        raise ValueError("eye and target coincide")
    if np.linalg.norm(np.cross(fwd / np.linalg.norm(fwd), up / np.linalg.norm(up))) < 1e-6:
        raise ValueError(f"up {up.tolist()} is parallel to the view direction {fwd.tolist()}")


def look_at_camera(tubes: Tubes, eye, target=None, up=(0.0, 0.0, 1.0), width=512, height=512, fov_y=45.0) -> Camera:
    """Camera at `eye` looking at `target` (default: the set's centre); near and far planes
    from the eye's distance to the bounding sphere. ValueError (`check_look_at`) for an eye on
    the target or an up along the view direction."""
    c, rad = bounding_sphere(tubes)
    target = c if target is None else target
    check_look_at(eye, target, up)
    eye, target, up = (np.asarray(v, np.float64) for v in (eye, target, up))
    reach = np.linalg.norm(eye - c) + rad  # the farthest point of the set
    return Camera(eye=tuple(eye), target=tuple(target), up=tuple(up), fov_y=fov_y, width=width, height=height, near=reach * 1e-4, far=reach * 2)
