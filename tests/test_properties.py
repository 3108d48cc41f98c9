"""Property tests: valid input never gives NaN; outputs keep their invariants."""

import jax
import jax.numpy as jnp
import numpy as np
from hypothesis import example, given, settings, strategies as st
from hypothesis.extra.numpy import arrays

from tubejax import intersect, obb

coord = st.floats(-5, 5, allow_nan=False, width=32)
radius = st.floats(0, 2, allow_nan=False, width=32)

_kernel = jax.jit(lambda o, d, c, r: intersect(o, d, c, r))
_box = jax.jit(obb)


@settings(max_examples=300, deadline=None)
@given(
    ctrl=arrays(np.float32, (3, 3), elements=coord),
    rad=arrays(np.float32, (3,), elements=radius),
    origin=arrays(np.float32, (3,), elements=st.floats(-20, 20, allow_nan=False, width=32)),
    direction=arrays(np.float32, (3,), elements=st.floats(-1, 1, allow_nan=False, width=32)),
)
# Found by hypothesis: the ray starts on the curve of a tube of radius 8e-20, so the hit
# point is the curve point and the radial direction is zero (the normal then faces the ray).
@example(
    ctrl=np.array([[0, 0, 1], [0, 0, 0], [0, 0, 0]], np.float32),
    rad=np.full(3, 8.294669e-20, np.float32),
    origin=np.zeros(3, np.float32),
    direction=np.zeros(3, np.float32),
)
def test_no_nan_on_valid_input(ctrl, rad, origin, direction):
    if np.linalg.norm(direction) < 1e-3:
        direction = np.array([0, 0, 1], np.float32)
    h = _kernel(jnp.asarray(origin), jnp.asarray(direction), jnp.asarray(ctrl), jnp.asarray(rad))
    for leaf in (h.distance, h.t, h.normal, h.color):
        assert np.all(np.isfinite(np.asarray(leaf)))
    if bool(h.hit):
        assert 0.0 <= float(h.t) <= 1.0
        np.testing.assert_allclose(np.linalg.norm(np.asarray(h.normal)), 1.0, atol=1e-4)
        # The hit point lies on the sphere of radius |r(t)| around p(t) (float32 tolerance).
        d = direction / np.linalg.norm(direction)
        x = origin + float(h.distance) * d
        t = float(h.t)
        p = (1 - t) ** 2 * ctrl[0] + 2 * t * (1 - t) * ctrl[1] + t * t * ctrl[2]
        r = abs((1 - t) ** 2 * rad[0] + 2 * t * (1 - t) * rad[1] + t * t * rad[2])
        scale = max(np.abs(ctrl).max(), rad.max(), np.abs(origin).max(), 1.0)
        assert abs(np.linalg.norm(x - p) - r) < 2e-2 * scale
    box = _box(jnp.asarray(ctrl), jnp.asarray(rad))
    for leaf in jax.tree_util.tree_leaves(box):
        assert np.all(np.isfinite(np.asarray(leaf)))
