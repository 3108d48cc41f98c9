"""Colouring tubes: by any per-node scalar through a matplotlib colour map, by direction
(the tractography convention), and the colour bar that says what the colours mean.

The tube model's colour is an RGB Hermite spline (`Tubes.color`, `Tubes.color_tangent`), so
colouring is a host-side change of that spline, the same for every renderer: the colour map
is applied *at the nodes*, and the colour between two nodes is the RGB spline through them
(tangents by central differences along the segments, `node_tangents`). It is exact at the
nodes; between them it is the RGB interpolation, not the map of the interpolated scalar
(the two differ where a map bends in RGB within one segment, and shading clamps any
overshoot to [0, 1]).
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Float

from ._model import Tubes


def node_tangents(tubes: Tubes, values: Float[np.ndarray, "N ..."]) -> Float[np.ndarray, "N ..."]:
    """Per-node derivatives `(N, ...)` of node `values` along the segments: the mean of
    (value at the end - value at the start) over the segments at each node, i.e. central
    differences inside a chain, one-sided at its ends (`catmull_rom_tangents` for chains)."""
    v = np.asarray(values, np.float64)
    seg = np.asarray(tubes.segments)
    diff = v[seg[:, 1]] - v[seg[:, 0]]
    total = np.zeros_like(v)
    np.add.at(total, seg[:, 0], diff)
    np.add.at(total, seg[:, 1], diff)
    count = np.bincount(seg.ravel(), minlength=len(v)).astype(np.float64)
    return total / np.maximum(count, 1).reshape((-1,) + (1,) * (v.ndim - 1))


def with_colors(tubes: Tubes, rgb: Float[np.ndarray, "N 3"]) -> Tubes:
    """`tubes` with the colour spline through node colours `rgb (N, 3)` (`node_tangents`)."""
    rgb = np.asarray(rgb, np.float64)
    if rgb.shape != (tubes.num_nodes, 3):
        raise ValueError(f"node colours must have shape ({tubes.num_nodes}, 3), got {rgb.shape}")
    dtype = np.asarray(tubes.position).dtype
    color, tangent = (jnp.asarray(a.astype(dtype)) for a in (rgb, node_tangents(tubes, rgb)))
    return eqx.tree_at(lambda t: (t.color, t.color_tangent), tubes, (color, tangent), is_leaf=lambda x: x is None)


def color_range(values, vmin=None, vmax=None) -> tuple:
    """(vmin, vmax): the values' range where not given; ValueError for an empty or reversed one."""
    v = np.asarray(values, np.float64)
    lo = float(np.min(v)) if vmin is None else float(vmin)
    hi = float(np.max(v)) if vmax is None else float(vmax)
    if not (np.isfinite(lo) and np.isfinite(hi)) or lo > hi:
        raise ValueError(f"colour range must be finite with vmin <= vmax, got [{lo}, {hi}]")
    return lo, hi


def colormap(name: str):
    """The matplotlib colour map `name`; ValueError naming a few known ones otherwise."""
    import matplotlib

    try:
        return matplotlib.colormaps[name]
    except KeyError:
        raise ValueError(f"unknown colour map {name!r} (matplotlib's, e.g. viridis, magma, coolwarm, turbo)") from None


def color_by(tubes: Tubes, values: Float[np.ndarray, " N"], cmap: str = "viridis", vmin=None, vmax=None) -> Tubes:
    """`tubes` coloured by one scalar per node `values (N,)` through the matplotlib map `cmap`
    over [vmin, vmax] (default: the values' range; values outside are clamped)."""
    v = np.asarray(values, np.float64)
    if v.shape != (tubes.num_nodes,):
        raise ValueError(f"values must have one number per node, shape ({tubes.num_nodes},), got {v.shape}")
    if not np.all(np.isfinite(v)):
        raise ValueError(f"values must be finite; node {int(np.flatnonzero(~np.isfinite(v))[0])} is {v[~np.isfinite(v)][0]}")
    lo, hi = color_range(v, vmin, vmax)
    u = np.clip((v - lo) / (hi - lo), 0, 1) if hi > lo else np.full_like(v, 0.5)
    return with_colors(tubes, np.asarray(colormap(cmap)(u))[:, :3])


def direction_colors(tubes: Tubes) -> Tubes:
    """`tubes` in direction-encoded colour: RGB = |unit tangent| per node (x red, y green,
    z blue, the tractography convention). A node with a zero tangent takes the mean chord
    direction of its segments (grey where that is zero too)."""
    t = np.asarray(tubes.tangent, np.float64)
    p = np.asarray(tubes.position, np.float64)
    chords = node_tangents(tubes, p)
    d = np.where((np.linalg.norm(t, axis=1) > 0)[:, None], t, chords)
    n = np.linalg.norm(d, axis=1, keepdims=True)
    rgb = np.where(n > 0, np.abs(d) / np.where(n > 0, n, 1.0), np.sqrt(1 / 3))
    return with_colors(tubes, rgb)


#: Built-in per-node scalars (`node_scalar`): name -> how it is read off the tubes.
NODE_SCALARS = ("radius", "x", "y", "z")


def node_scalar(tubes: Tubes, name: str) -> Float[np.ndarray, " N"]:
    """A per-node scalar of the tubes themselves: one of `NODE_SCALARS`."""
    if name == "radius":
        return np.asarray(tubes.radius, np.float64)
    if name in ("x", "y", "z"):
        return np.asarray(tubes.position, np.float64)[:, "xyz".index(name)]
    raise ValueError(f"unknown node scalar {name!r}; known: {', '.join(NODE_SCALARS)}")


def colorbar(cmap: str, vmin: float, vmax: float, height: int, label: str = "", background=(1.0, 1.0, 1.0), transparent: bool = False) -> Float[np.ndarray, "H w 4"]:
    """An RGBA image `(height, w, 4)` in [0, 1] of a vertical colour bar with ticks and
    `label`, drawn by matplotlib, to put beside a render of the same height (`beside`)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg  # no pyplot: the user's backend is left alone
    from matplotlib.colorbar import ColorbarBase
    from matplotlib.colors import Normalize
    from matplotlib.figure import Figure

    dpi = 100.0
    font = float(np.clip(height / 40, 6, 14))
    width = int(round(font * 16))  # room for any tick label; cropped below
    fig = Figure(figsize=(width / dpi, height / dpi), dpi=dpi)
    fig.patch.set_alpha(0.0)
    ax = fig.add_axes([font * 0.8 / width, 0.06, font * 1.2 / width, 0.88])
    cb = ColorbarBase(ax, cmap=colormap(cmap), norm=Normalize(vmin, vmax if vmax > vmin else vmin + 1), orientation="vertical")
    ink = "white" if np.dot(background, (0.2126, 0.7152, 0.0722)) < 0.5 else "black"  # readable on the background
    cb.ax.tick_params(labelsize=font, colors=ink)
    cb.outline.set_edgecolor(ink)
    if label:
        cb.set_label(label, fontsize=font, color=ink)
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    rgba = np.asarray(canvas.buffer_rgba(), np.float64) / 255.0
    used = np.flatnonzero(rgba[..., 3].max(0) > 0)
    rgba = rgba[:, : min(width, used.max() + 1 + int(font)) if used.size else width]
    if not transparent:  # over the background, opaque
        a = rgba[..., 3:]
        rgba = np.concatenate([rgba[..., :3] * a + (1 - a) * np.asarray(background, np.float64), np.ones_like(a)], -1)
    return rgba


def beside(image, bar) -> np.ndarray:
    """An `(H, W, 3 or 4)` image with an `(H, w, 4)` bar (`colorbar`) to its right: RGBA if
    the image is, else RGB (the bar drawn opaque on the image's background colour)."""
    image = np.asarray(image, np.float64)
    bar = np.asarray(bar, np.float64)
    if bar.shape[0] != image.shape[0]:
        raise ValueError(f"the bar is {bar.shape[0]} pixels high, the image {image.shape[0]}")
    if image.shape[-1] == 4:
        return np.concatenate([image, bar], 1)
    return np.concatenate([image, bar[..., :3]], 1)
