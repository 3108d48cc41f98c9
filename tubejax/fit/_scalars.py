"""Per-point data carried onto fitted tubes: colours, named scalars and the source header.

The geometry fit chooses the nodes; every other per-point quantity is then fitted at those
nodes, as its own Hermite spline, by linear least squares at the parameters the points
project to (`_measure`: the nearest curve point of each input point). For scalar k with
per-point data `s_i` this minimises `sum_i (S_k(t_i) - s_i)^2` over the node values and
tangents of `S_k` (`_linear.fit_attribute`; a tiny ridge keeps spans without interior
points determined). The nodes are chosen for the geometry alone, so a scalar's error is
not bounded by the tolerance: `value_errors` measures it (the largest `|S_k(t_i) - s_i|`
over the points, on the values as stored) and the fit reports it per scalar
(`Reduction.info["value_max_error"]`).
"""

from __future__ import annotations

import dataclasses
from types import SimpleNamespace

import numpy as np

from .._polylines import Polylines
from ._linear import basis, fit_attribute
from ._result import Reduction

#: Ridge of the attribute fits, relative to the mean data weight.
RIDGE = 1e-6


def _layout(counts: np.ndarray, point_counts: np.ndarray, meas: dict) -> tuple[SimpleNamespace, np.ndarray]:
    """The `fit_attribute` layout of chains with `counts` nodes fitted to polylines of
    `point_counts` points, and the points' parameters `t`, from the measurement `meas`
    (flat per-point `segment` and `t`, the polylines' points in order)."""
    node_start = np.r_[0, np.cumsum(counts)[:-1]]
    tube = np.repeat(np.arange(len(counts)), point_counts)
    span = node_start[tube] + meas["segment"]
    lay = SimpleNamespace(span=span, tube=tube, node_tube=np.repeat(np.arange(len(counts)), counts), node_start=node_start, node_count=counts)
    return lay, meas["t"]


def fit_node_attribute(counts: np.ndarray, point_counts: np.ndarray, meas: dict, data: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares Hermite spline values and tangents `(nodes, C)` of per-point `data
    (points, C)` on chains of `counts` nodes, at the points' measured parameters."""
    lay, t = _layout(counts, point_counts, meas)
    n = int(np.sum(counts))
    zero = np.zeros((n, data.shape[1]))
    return fit_attribute(lay, t, data, np.ones(len(t)), zero, zero, ridge=RIDGE)


def value_errors(values, tangents, counts, point_counts, meas, data) -> np.ndarray:
    """Per column the largest `|S(t_i) - data_i|` over the points (`(C,)`)."""
    lay, t = _layout(counts, point_counts, meas)
    v, d = np.asarray(values, np.float64), np.asarray(tangents, np.float64)
    s = lay.span
    h = basis(t)[:, :, None]  # (4, P, 1)
    fitted = h[0] * v[s] + h[1] * d[s] + h[2] * v[s + 1] + h[3] * d[s + 1]
    return np.abs(fitted - data).max(axis=0)


def carry(result: Reduction, polylines: Polylines, meas: dict) -> Reduction:
    """`result` with its tubes given the polylines' scalars (fitted as splines at the
    points' measured parameters `meas`) and header; `info["value_max_error"]` per scalar."""
    tubes = with_header(result.tubes, polylines.header)
    if polylines.scalars:
        data = np.concatenate(polylines.scalar_table())
        counts = np.asarray(result.nodes_per_tube)
        value, tangent = fit_node_attribute(counts, polylines.counts, meas, data)
        dtype = np.asarray(tubes.position).dtype
        value, tangent = value.astype(dtype), tangent.astype(dtype)
        err = value_errors(value, tangent, counts, polylines.counts, meas, data)
        tubes = type(tubes).from_arrays(
            tubes.position, tubes.radius, tubes.tangent, tubes.radius_tangent, tubes.segments, tubes.color, tubes.color_tangent,
            values=value, value_tangent=tangent, value_names=polylines.scalar_names, header=tubes.header, dtype=dtype,
        )
        result.info["value_max_error"] = {name: float(e) for name, e in zip(polylines.scalar_names, err)}
    result.tubes = tubes
    return result


def with_header(tubes, header):
    """`tubes` with the static `header` set (None keeps them as they are)."""
    return tubes if header is None else dataclasses.replace(tubes, header=header)
