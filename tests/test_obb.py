"""Oriented bounding boxes hold every point of their sub-segment's tube."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from helpers import bezier2, random_quadratics
from tubejax import obb


def surface_points(ctrl, rad, n_t=101, n_dir=64, seed=0):
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 1, n_t)
    p = bezier2(ctrl, t)
    r = np.abs(bezier2(rad, t))
    u = rng.normal(size=(n_dir, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    # Sphere extremes along the box axes are included by adding +-axis directions later.
    return (p[:, None, :] + r[:, None, None] * u[None]).reshape(-1, 3), p, r


def assert_contains(box, ctrl, rad, tol):
    pts, p, r = surface_points(ctrl, rad)
    axes = np.asarray(box.axes)
    # Add the sphere points farthest along each box axis: the tightest test of the extents.
    extra = np.concatenate([p + s * r[:, None] * axes[k] for k in range(3) for s in (-1, 1)])
    allp = np.concatenate([pts, extra])
    assert bool(np.all(box.contains(jnp.asarray(allp), tol=tol)))


def test_random_subsegments_contained_and_tight():
    rng = np.random.default_rng(3)
    ctrl, rad = random_quadratics(rng, 50)
    boxes = jax.vmap(obb)(jnp.asarray(ctrl), jnp.asarray(rad))
    for k in range(50):
        box = jax.tree_util.tree_map(lambda a: a[k], boxes)
        assert_contains(box, ctrl[k], rad[k], tol=1e-9)
        # Tight: each face is touched by some sphere (within 1e-3 of the extent).
        axes = np.asarray(box.axes)
        t = np.linspace(0, 1, 2001)
        p, r = bezier2(ctrl[k], t) @ axes.T, np.abs(bezier2(rad[k], t))
        np.testing.assert_allclose((p - r[:, None]).min(0), np.asarray(box.lower), atol=1e-3)
        np.testing.assert_allclose((p + r[:, None]).max(0), np.asarray(box.upper), atol=1e-3)
    # Axes are orthonormal and right-handed.
    ax = np.asarray(boxes.axes)
    np.testing.assert_allclose(ax @ np.swapaxes(ax, 1, 2), np.broadcast_to(np.eye(3), ax.shape), atol=1e-9)
    np.testing.assert_allclose(np.linalg.det(ax), 1.0, atol=1e-9)


@pytest.mark.parametrize(
    "ctrl",
    [
        [[0, 0, 0], [1, 1, 0], [0, 0, 0]],  # zero chord (start == end)
        [[0, 0, 0], [0.5, 0, 0], [1, 0, 0]],  # tangent collinear with the chord
        [[0, 0, 0], [2, 0, 0], [1, 0, 0]],  # collinear, overshooting
        [[1, 2, 3], [1, 2, 3], [1, 2, 3]],  # zero-length segment (a sphere)
    ],
)
def test_degenerate_cases(ctrl):
    ctrl = np.asarray(ctrl, np.float64)
    rad = np.array([0.2, 0.3, 0.25])
    box = obb(jnp.asarray(ctrl), jnp.asarray(rad))
    for leaf in jax.tree_util.tree_leaves(box):
        assert np.all(np.isfinite(np.asarray(leaf)))
    ax = np.asarray(box.axes)
    np.testing.assert_allclose(ax @ ax.T, np.eye(3), atol=1e-12)
    assert_contains(box, ctrl, rad, tol=1e-9)


def test_matrix_maps_unit_cube_onto_box():
    rng = np.random.default_rng(5)
    ctrl, rad = random_quadratics(rng, 1)
    box = obb(jnp.asarray(ctrl[0]), jnp.asarray(rad[0]))
    m = np.asarray(box.matrix)
    corners = np.array([[i, j, k, 1.0] for i in (0, 1) for j in (0, 1) for k in (0, 1)])
    world = (m @ corners.T).T[:, :3]
    assert bool(np.all(box.contains(jnp.asarray(world), tol=1e-9)))
    u = world @ np.asarray(box.axes).T
    np.testing.assert_allclose(u.min(0), box.lower, atol=1e-9)
    np.testing.assert_allclose(u.max(0), box.upper, atol=1e-9)
    assert np.allclose(m[3], [0, 0, 0, 1])
