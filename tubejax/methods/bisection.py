"""`bisection`: the paper's kernel, N halvings per root search (`tubejax._intersect.intersect`).

The default method and the baseline of every chart. Its root finder `root` returns the
midpoint of the final bracket, so after N halvings the parameter is known to 2^-(N+1) of the
bracket it started from.
"""

from __future__ import annotations

from .._intersect import bisect as root, intersect as intersect

__all__ = ["intersect", "root"]
