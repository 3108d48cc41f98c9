"""Host-side packing of tubes and rays into GPU buffers (float32, std430 / vertex layouts)."""

from __future__ import annotations

import numpy as np

from .._model import Tubes, validate


def pack_nodes(tubes: Tubes) -> np.ndarray:
    """Node buffer `(N, 16)` float32: position, radius | tangent, radius tangent | colour, 0 |
    colour tangent, 0 (zeros without a colour spline). Validates the tubes first."""
    validate(tubes)
    n = tubes.num_nodes
    out = np.zeros((n, 16), np.float32)
    out[:, 0:3] = np.asarray(tubes.position)
    out[:, 3] = np.asarray(tubes.radius)
    out[:, 4:7] = np.asarray(tubes.tangent)
    out[:, 7] = np.asarray(tubes.radius_tangent)
    if tubes.color is not None:
        out[:, 8:11] = np.asarray(tubes.color)
        out[:, 12:15] = np.asarray(tubes.color_tangent)
    return out


def pack_segments(tubes: Tubes) -> np.ndarray:
    """Segment index buffer `(M, 2)` int32 (the line list)."""
    return np.ascontiguousarray(np.asarray(tubes.segments), dtype=np.int32)


def read_array(buffer, dtype, shape) -> np.ndarray:
    """A buffer's contents as a numpy array of the given shape (a copy)."""
    return np.frombuffer(buffer.read(), dtype=dtype).reshape(shape).copy()


def read_image(color_texture, data_texture, width: int, height: int):
    """A `tubejax.render.Image` from the two float targets both GL renderers write: colour,
    and (distance, t, segment id + 1, 1) with alpha 0 where nothing was hit; rows flipped
    once (GL's row 0 is the bottom)."""
    from ..render import Image

    col = np.frombuffer(color_texture.read(), np.float32).reshape(height, width, 4)[::-1]
    data = np.frombuffer(data_texture.read(), np.float32).reshape(height, width, 4)[::-1]
    hit = data[..., 3] > 0.5
    return Image(
        color=np.ascontiguousarray(col[..., :3]),
        depth=np.where(hit, data[..., 0], np.inf).astype(np.float32),
        t=np.where(hit, data[..., 1], 0.0).astype(np.float32),
        segment=np.where(hit, np.rint(data[..., 2]) - 1, -1).astype(np.int32),
    )
