"""`bisection`: the kernel with bisection in every root search, N halvings each
(`tubejax.intersect` itself).

The paper's root finder (the authors' shaders use 10 halvings). `bisect` returns the
midpoint of the final bracket, so after N halvings the parameter is known to 2^-(N+1) of the
bracket it started from. The default method is `cubic` (see `_constants.DEFAULT_METHOD`).
"""

from __future__ import annotations

from .._intersect import intersect as intersect
from .._roots import bisect as bisect

__all__ = ["bisect", "intersect"]
