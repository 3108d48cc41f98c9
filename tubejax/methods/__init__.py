"""Interchangeable ray / tube intersection methods, selectable by name.

Every method has the signature of `tubejax.intersect`:
`intersect(origin (3,), direction (3,), control (K,3), control_radius (K,),
control_color (K,3) | None, *, iterations, near) -> Hit`, is jit-able and vmappable, and
`iterations` may be traced. `K = 3` (quadratic sub-segments of the paper's split) for all
but `cubic`, which takes whole cubic segments (`K = 4`, Bezier form). `tubejax.trace(...,
method=NAME)` dispatches on `Method.control_points`.

| name | what | iterations mean |
| --- | --- | --- |
| `bisection` | the kernel (`tubejax.intersect`) with bisection | halvings per root search |
| `newton` | safeguarded Newton on the same brackets | Newton steps per search |
| `itp` | ITP (interpolate-truncate-project) on the same brackets | steps per search |
| `quartic` | g's roots in closed form (Ferrari), then bisection | halvings per search |
| `cubic` | exact cubic tube (g of degree 6), no split | halvings per search |
| `sphere_tracing` | Hart 1996 against the distance to the tube | marching steps |

All but `sphere_tracing` are the one pipeline of `tubejax._intersect` (`tubejax.kernel`) with
their root finder or g solver as its parameter.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

from .._constants import CUBIC_ITERATIONS, DEFAULT_METHOD as DEFAULT_METHOD, ITERATIONS, METHOD_NAMES
from . import bisection, cubic, itp, newton, quartic, sphere_tracing
from ._adaptive import AdaptiveCount as AdaptiveCount, adaptive as adaptive, adaptive_iterations as adaptive_iterations, group_by_count as group_by_count, min_iterations_for as min_iterations_for


@dataclass(frozen=True)
class Method:
    """A named intersection kernel. `control_points`: 3 = quadratic sub-segments (split with
    the split constant), 4 = whole cubic segments. `iterations`: the counts charted;
    `default_iterations`: the count used where none is given. `base`, `adaptive`: for a
    method made by `adaptive(...)`, the method it wraps and its `AdaptiveCount` (what the
    GLSL twin needs to build and feed the same count)."""

    name: str
    intersect: Callable
    control_points: int
    iterations: tuple[int, ...]
    summary: str
    default_iterations: int = ITERATIONS
    base: str | None = None
    adaptive: "AdaptiveCount | None" = None



METHODS: dict[str, Method] = {
    m.name: m
    for m in (
        Method("bisection", bisection.intersect, 3, tuple(range(4, 31, 2)), "paper's bisection"),
        Method("newton", newton.intersect, 3, (2, 3, 4, 5, 6, 8, 10, 12), "safeguarded Newton on the brackets"),
        Method("itp", itp.intersect, 3, (2, 3, 4, 5, 6, 8, 10, 12, 16), "ITP on the brackets"),
        Method("quartic", quartic.intersect, 3, (4, 6, 8, 10, 12, 16, 20, 24), "closed-form quartic g, bisection f'"),
        Method("cubic", cubic.intersect, 4, (4, 6, 8, 10, 12, 16, 20, 24), "exact cubic tube, no split", CUBIC_ITERATIONS),
        Method("sphere_tracing", sphere_tracing.intersect, 3, (8, 16, 24, 32, 48, 64, 96), "sphere tracing (Hart 1996)"),
    )
}

if tuple(METHODS) != METHOD_NAMES:  # the GLSL codes are indices into METHOD_NAMES
    raise ImportError(f"tubejax.methods.METHODS {tuple(METHODS)} out of step with _constants.METHOD_NAMES {METHOD_NAMES}")

#: Methods the GLSL twin implements (`#define METHOD METHOD_<NAME>`, `glsl_method_defines`).
GLSL_METHODS: tuple = ("bisection", "newton", "itp", "quartic", "cubic", "sphere_tracing")


def glsl_method_defines(method) -> dict:
    """The extra `#define`s that build a shader for `method` (name or `Method`); `ValueError`
    naming the choices for a method without a GLSL twin. An `adaptive(...)` method builds its
    base method with `ADAPTIVE 1` (glsl/adaptive.glsl; uniforms from `AdaptiveCount.uniforms`)."""
    m = get_method(method)
    name = m.base or m.name
    if name not in GLSL_METHODS:
        raise ValueError(f"method {m.name!r} has no GLSL implementation; the GLSL backend supports {', '.join(GLSL_METHODS)}")
    defines = {"METHOD": f"METHOD_{name.upper()}", "CONTROL_POINTS": m.control_points}
    if m.adaptive is not None:
        defines["ADAPTIVE"] = 1
    return defines


def get_method(method) -> Method:
    """A `Method` from its name (or the `Method` itself); `ValueError` naming the choices."""
    if isinstance(method, Method):
        return method
    try:
        return METHODS[method]
    except (KeyError, TypeError):
        raise ValueError(f"unknown intersection method {method!r}; choose one of {', '.join(METHODS)}") from None


__all__ = ["AdaptiveCount", "DEFAULT_METHOD", "GLSL_METHODS", "METHODS", "glsl_method_defines", "Method", "get_method", "adaptive", "adaptive_iterations", "min_iterations_for"]
