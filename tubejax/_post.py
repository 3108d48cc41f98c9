"""Finishing a sample image into the picture: the host side of `tubejax.Style`, shared by
every renderer (numpy and scipy.ndimage on the read-back buffers).

1. `darken`: depth darkening by unsharp masking of the depth buffer (Luft, Colditz,
   Deussen, "Image enhancement by unsharp masking the depth buffer", SIGGRAPH 2006), with
   the Gaussian mean taken over hit samples only (normalised convolution), so the
   background neither darkens nor lightens the tubes beside it;
2. `outlines`: lines on the far side of depth discontinuities (around every tube);
3. `resolve`: k x k samples -> one pixel (mean premultiplied colour, coverage, and the data
   of the nearest hit sample);
4. `composite`: over the background, or straight colour with alpha.

`finish` runs them in that order on the sample image, so lines and darkening are
anti-aliased with the tubes' edges.
"""

from __future__ import annotations

import numpy as np
from jaxtyping import Bool, Float, Int

from ._constants import DARKENING_SCALE, OUTLINE_GAP
from ._style import Style


def _shift(a: np.ndarray, dy: int, dx: int, fill) -> np.ndarray:
    """`out[r, c] = a[r + dy, c + dx]`, `fill` beyond the edges (leading axes: rows, cols)."""
    out = np.full_like(a, fill)
    h, w = a.shape[:2]
    out[max(0, -dy) : h - max(0, dy), max(0, -dx) : w - max(0, dx)] = a[max(0, dy) : h - max(0, -dy), max(0, dx) : w - max(0, -dx)]
    return out


def darken(color: Float[np.ndarray, "H W 3"], hit: Bool[np.ndarray, "H W"], depth: Float[np.ndarray, "H W"], strength: float, sigma: float, pixel_angle: float) -> Float[np.ndarray, "H W 3"]:
    """`color (H,W,3)` darkened where a hit lies behind the Gaussian mean depth (sigma in
    samples) of the hits around it: factor 1 - strength * min(1, dD / (DARKENING_SCALE * w)),
    dD = depth - mean, w = sigma * pixel_angle * depth (the kernel's world size there)."""
    from scipy.ndimage import gaussian_filter

    h = hit.astype(np.float64)
    z = np.where(hit, depth, 0.0).astype(np.float64)
    num = gaussian_filter(z * h, sigma, mode="constant")
    den = gaussian_filter(h, sigma, mode="constant")
    mean = np.where(den > 1e-12, num / np.maximum(den, 1e-12), z)
    behind = np.maximum(z - mean, 0.0)
    scale = DARKENING_SCALE * sigma * pixel_angle * np.maximum(z, 1e-30)
    factor = 1.0 - strength * np.minimum(behind / scale, 1.0)
    return np.where(hit[..., None], color * factor[..., None], color)


def outlines(hit: Bool[np.ndarray, "H W"], depth: Float[np.ndarray, "H W"], segment: Int[np.ndarray, "H W"], width: int, pixel_angle: float) -> Bool[np.ndarray, "H W"]:
    """Mask `(H,W)` of the samples just behind a silhouette: those with, within `width`
    samples along a row or column, a hit of another segment nearer by more than OUTLINE_GAP
    pixel sizes (`pixel_angle` x depth per pixel, at the nearer depth); misses count as
    infinitely far. So the lines fall on the background and on the tubes behind, around
    each tube, as the halos of line drawings (Everts et al. 2009), and a tube thinner than
    the line keeps its colour."""
    z = np.where(hit, depth, np.inf)
    mask = np.zeros(hit.shape, bool)
    for step in range(1, width + 1):
        for dy, dx in ((step, 0), (-step, 0), (0, step), (0, -step)):
            zq = _shift(z, dy, dx, np.inf)  # beyond the frame: nothing in front
            sq = _shift(segment, dy, dx, -1)
            gap = OUTLINE_GAP * pixel_angle * np.where(np.isfinite(zq), zq, 0.0)
            with np.errstate(invalid="ignore"):  # inf - inf between two misses
                mask |= np.isfinite(zq) & (sq != segment) & (z - zq > gap)
    return mask


def resolve(color: Float[np.ndarray, "kH kW 3"], alpha: Float[np.ndarray, "kH kW"], depth: Float[np.ndarray, "kH kW"], t: Float[np.ndarray, "kH kW"], segment: Int[np.ndarray, "kH kW"], k: int):
    """Sample image (kH, kW) -> pixels (H, W): mean premultiplied colour and coverage; depth,
    t, segment of the nearest hit sample (inf, 0, -1 where none hits)."""
    hk, wk = alpha.shape
    h, w = hk // k, wk // k

    def blocks(a):  # (H, W, k*k, ...)
        return a.reshape(h, k, w, k, *a.shape[2:]).swapaxes(1, 2).reshape(h, w, k * k, *a.shape[2:])

    if k == 1:
        return color, alpha, depth, t, segment
    z = blocks(np.where(segment >= 0, depth, np.inf))
    near = np.argmin(z, axis=2)[..., None]
    pick = lambda a: np.take_along_axis(blocks(a), near, axis=2)[..., 0]  # noqa: E731
    return blocks(color).mean(2), blocks(alpha).mean(2), pick(depth), pick(t), pick(segment)


def composite(color: Float[np.ndarray, "H W 3"], alpha: Float[np.ndarray, "H W"], background, transparent: bool) -> Float[np.ndarray, "H W 3"]:
    """Premultiplied colour -> over `background`, or (transparent) straight colour, with the
    background colour where nothing is covered."""
    bg = np.asarray(background, np.float64)
    if transparent:
        straight = color / np.maximum(alpha, 1e-12)[..., None]
        return np.where(alpha[..., None] > 0, straight, bg)
    return color + (1.0 - alpha[..., None]) * bg


def finish(color: Float[np.ndarray, "kH kW 3"], alpha: Float[np.ndarray, "kH kW"], depth: Float[np.ndarray, "kH kW"], t: Float[np.ndarray, "kH kW"], segment: Int[np.ndarray, "kH kW"], style: Style, pixel_angle: float):
    """The picture from a sample image of `style.factor` x the size: premultiplied `color
    (kH,kW,3)` (0 where missed), `alpha (kH,kW)` (sample coverage), `depth` (inf on misses),
    `t`, `segment` (-1); `pixel_angle`: a pixel's size per unit of depth (`Camera.pixel_angle`).
    Returns the `Image` fields color, alpha (float32), depth, t (their dtype), segment (int32)."""
    k = style.factor
    hit = segment >= 0
    sample_angle = pixel_angle / k
    color = np.asarray(color, np.float64)
    if style.darkening > 0:
        color = darken(color, hit, depth, style.darkening, style.darkening_radius * k, sample_angle)
    if style.outline > 0:
        line = outlines(hit, depth, segment, max(1, int(round(style.outline * k))), pixel_angle)
        color = np.where(line[..., None], np.asarray(style.outline_color), color)
        alpha = np.where(line, 1.0, alpha)  # a line covers what it is drawn on
    dtype = np.result_type(depth.dtype, np.float32)
    color, alpha, depth, t, segment = resolve(color, np.asarray(alpha, np.float64), depth, t, segment, k)
    color = composite(color, alpha, style.background, style.transparent)
    return (
        np.clip(color, 0, 1).astype(np.float32),
        alpha.astype(np.float32),
        np.where(segment >= 0, depth, np.inf).astype(dtype),
        np.where(segment >= 0, t, 0.0).astype(dtype),
        segment.astype(np.int32),
    )
