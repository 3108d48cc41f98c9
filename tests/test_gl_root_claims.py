"""The GLSL kernels on the study's counterexamples to the paper's root-count claims.

The same cases as tests/test_kernel_repair.py (every one has an interval closed at both ends
where claim (a) or (c) fails), through `tubejax.gl.intersect_pairs` (float32): `bisection`
(glsl/intersect.glsl) on the quadratic pieces and `cubic` (glsl/intersect.glsl, CONTROL_POINTS 4) on the same
geometry as cubic Bezier segments. Both are checked against the independent float64
reference (`tubejax.reference`), with the float32 tolerance of that file (5e-5 of the piece's
size at the renderer's 10 halvings; the paper's scheme alone is off by 4e-4 and 1.5e-2 on the
kernel-miss cases), and against the float32 JAX twin (distances within the same bound).
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

from test_kernel_repair import CLAIM_FILES, TOL32, cases, elevate, errors, run, size, truth

pytestmark = pytest.mark.gl

ITERATIONS = 10


@pytest.mark.parametrize("method", ["bisection", "cubic"])
def test_glsl_finds_every_counterexample_hit(gl, method):
    o, d, c, r = cases(*CLAIM_FILES)
    if method == "cubic":
        cc, rr = elevate(c), elevate(r[..., None])[..., 0]
    else:
        cc, rr = c, r
    g = gl.intersect_pairs(o, d, cc, rr, iterations=ITERATIONS, method=method)
    scale = size(c, r)
    err = errors(g.hit, g.distance, truth(CLAIM_FILES), scale)
    assert np.all(err < TOL32), err
    j = run(method, jnp.float32, ITERATIONS, o, d, cc, rr)
    assert np.array_equal(np.asarray(j.hit), g.hit)
    assert np.all(np.abs(np.asarray(j.distance, np.float64) - g.distance) / scale < TOL32)


def test_glsl_cubic_finds_the_truly_cubic_hits(gl):
    """glsl/intersect.glsl (cubic pieces) at the default 8 halvings on truly cubic segments where the paper's
    scheme alone misses (tests/data/root_claims_cubic_miss.npz)."""
    from test_kernel_repair import cubic_cases

    (o, d, c, r), scale, ref = cubic_cases()
    g = gl.intersect_pairs(o, d, c, r, iterations=8, method="cubic")
    err = errors(g.hit, g.distance, ref, scale)
    assert np.all(err < TOL32), err
