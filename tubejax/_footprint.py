"""Minimum pixel footprint: tubes drawn at least a given number of pixels wide (a display
option, `Style.footprint`), so tubes thinner than a pixel do not break into dots.

The radius used for the proxies and the intersection alike is max(r, w/2 * a * z) at every
node, with z the node's depth along the view axis and a the pixel size per unit of depth
(`Camera.pixel_angle`): a node so raised gets the footprint's own radius tangent,
w/2 * a * dz/dt = w/2 * a * (tangent . forward). Where both ends of a segment are raised, the
cubic Hermite radius then *is* w/2 * a * z(t) along the whole segment (z(t) is the cubic
Hermite of the nodes' depths, and the Hermite basis reproduces cubics): the tube is w pixels
wide at every depth. Where only one end is raised the radius blends the two. Nodes at or
behind the eye keep their radius.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from ._model import Tubes
from .camera import Camera


def min_footprint(tubes: Tubes, camera: Camera, pixels: float) -> Tubes:
    """`tubes` with every node's radius at least `pixels` / 2 pixel sizes at its depth seen
    from `camera` (see the module docstring); the same tubes for `pixels` = 0."""
    if not (np.isfinite(pixels) and pixels >= 0):
        raise ValueError(f"footprint must be a number of pixels >= 0, got {pixels}")
    if pixels == 0:
        return tubes
    _, _, fwd = camera.basis()
    p = np.asarray(tubes.position, np.float64)
    z = (p - np.asarray(camera.eye, np.float64)) @ fwd
    dz = np.asarray(tubes.tangent, np.float64) @ fwd
    k = 0.5 * pixels * camera.pixel_angle()
    floor = np.where(z > 0, k * z, 0.0)
    r = np.asarray(tubes.radius, np.float64)
    raise_ = floor > r
    dtype = np.asarray(tubes.radius).dtype
    radius = np.where(raise_, floor, r).astype(dtype)
    radius_tangent = np.where(raise_, k * dz, np.asarray(tubes.radius_tangent, np.float64)).astype(dtype)
    return eqx.tree_at(lambda t: (t.radius, t.radius_tangent), tubes, (jnp.asarray(radius), jnp.asarray(radius_tangent)))
