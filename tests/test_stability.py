"""The stability table's default-method row: the paper's bisection (the default, 10 halvings,
float32) on every hard case, against the float64 reference of its own geometry."""

import pytest

from tubejax.methods import DEFAULT_METHOD
from tubejax.testing import run_case, stability_catalogue

CASES = stability_catalogue(24, seed=0)

# Largest distance error / radius allowed per case: float32 keeps ~1e-6 r near the origin;
# at 1e4 from it the ray's own rounding (ulp(1e4) ~ 1e-3 = 1e-2 r here) dominates.
BOUND = {"far camera (1e4)": 3e-2, "offset 1e4": 5e-2}
# Pinned outcome: one of the 24 grazing rays touches the cubic tube next to a near-double
# root of the degree-6 g, which float32 does not resolve (float64 does): a miss, never a
# false hit. Every other case: no miss.
MISSES = {"grazing": 1}


@pytest.mark.parametrize("name", list(CASES))
def test_default_method_row(name):
    e = run_case(CASES[name], DEFAULT_METHOD, 10, fast=True)  # half the compile time; compared within tolerances
    assert e["nan"] == 0 and e["false_hits"] == 0, e
    assert e["missed"] <= MISSES.get(name, 0), e
    assert e["distance_rel_max"] < BOUND.get(name, 1e-4), e
