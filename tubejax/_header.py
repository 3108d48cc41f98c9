"""The spatial header of a streamline file, kept with the tubes fitted from it.

Tractography files place streamlines in a scanner's world space. As in DIPY's
`StatefulTractogram`, tubejax keeps the streamlines themselves in RAS+ millimetres and the
file's spatial attributes beside them, so that output goes back into the input's space:

- `affine (4, 4)`: voxel indices -> RAS+ mm (nibabel's `voxel_to_rasmm`, DIPY's `affine`);
- `dimensions (3,)`: the reference volume's size in voxels;
- `voxel_sizes (3,)`: millimetres per voxel;
- `voxel_order`: the voxel axes' anatomical directions, e.g. ``"RAS"`` or ``"LPS"``;
- `fields`: the source format and the header fields it has beyond those (a `.tck`'s
  key-value lines such as ``step_size`` or ``method``) as a JSON object, written back to
  a file of the same format.

A `Header` is immutable and hashable (tuples and a string), so it can be a static field of
the `Tubes` pytree. `.tck` files have no affine: their header is the identity in 1 mm
voxels of size 1, as nibabel reads it.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np

#: Header fields of nibabel's `.tck` reader that describe the file itself (rewritten on every
#: save), not the data: not carried.
TCK_INTERNAL = ("magic_number", "count", "datatype", "file", "endianness", "_offset_data", "_dtype", "nb_streamlines", "voxel_to_rasmm", "dimensions", "voxel_sizes", "voxel_order")

_AXES = {"L": 0, "R": 0, "P": 1, "A": 1, "I": 2, "S": 2}


@dataclass(frozen=True)
class Header:
    """Spatial attributes of the file tubes came from (module docstring)."""

    affine: tuple = tuple(tuple(float(v) for v in row) for row in np.eye(4))
    dimensions: tuple = (1, 1, 1)
    voxel_sizes: tuple = (1.0, 1.0, 1.0)
    voxel_order: str = "RAS"
    fields: str = "{}"

    def __post_init__(self):
        a = np.asarray(self.affine, np.float64)
        if a.shape != (4, 4) or not np.all(np.isfinite(a)):
            raise ValueError(f"header affine must be a finite 4x4 matrix, got {a.tolist()}")
        if not np.allclose(a[3], [0, 0, 0, 1]) or abs(np.linalg.det(a[:3, :3])) < 1e-12:
            raise ValueError(f"header affine must be invertible with last row [0, 0, 0, 1], got {a.tolist()}")
        dims = np.asarray(self.dimensions)
        if dims.shape != (3,) or not np.all(dims == np.round(dims)) or np.any(dims < 1):
            raise ValueError(f"header dimensions must be 3 positive integers, got {list(self.dimensions)}")
        vs = np.asarray(self.voxel_sizes, np.float64)
        if vs.shape != (3,) or not np.all(np.isfinite(vs)) or np.any(vs <= 0):
            raise ValueError(f"header voxel sizes must be 3 positive numbers, got {list(self.voxel_sizes)}")
        order = str(self.voxel_order).upper()
        if len(order) != 3 or sorted(_AXES.get(c, -1) for c in order) != [0, 1, 2]:
            raise ValueError(f"header voxel order must name one of L/R, P/A, I/S each, like 'RAS', got {self.voxel_order!r}")
        fields = json.loads(self.fields) if isinstance(self.fields, str) else dict(self.fields)
        if not isinstance(fields, dict):
            raise ValueError(f"header fields must be a JSON object, got {self.fields!r}")
        object.__setattr__(self, "affine", tuple(tuple(float(v) for v in row) for row in a))
        object.__setattr__(self, "dimensions", tuple(int(v) for v in dims))
        object.__setattr__(self, "voxel_sizes", tuple(float(v) for v in vs))
        object.__setattr__(self, "voxel_order", order)
        object.__setattr__(self, "fields", json.dumps(fields, sort_keys=True))

    @property
    def matrix(self) -> np.ndarray:
        """The affine as a `(4, 4)` float64 array."""
        return np.array(self.affine, np.float64)

    @property
    def extra(self) -> dict:
        """`fields` as a dict (``format`` names the source format)."""
        return json.loads(self.fields)

    # ------------------------------------------------------------ nibabel headers

    @classmethod
    def from_nibabel(cls, header: dict, fmt: str) -> "Header":
        """From the `header` dict of a nibabel `TrkFile` / `TckFile` (`fmt` ".trk" / ".tck")."""
        from nibabel.streamlines import Field

        fields = {"format": fmt.lstrip(".")}
        if fmt == ".tck":
            fields.update({k: str(v) for k, v in header.items() if k not in TCK_INTERNAL and isinstance(v, (str, int, float))})
            return cls(fields=json.dumps(fields))
        order = header.get(Field.VOXEL_ORDER, b"RAS")
        order = order.decode("latin-1") if isinstance(order, bytes) else str(order)
        return cls(
            affine=np.asarray(header[Field.VOXEL_TO_RASMM], np.float64),
            dimensions=tuple(int(v) for v in header[Field.DIMENSIONS]),
            voxel_sizes=tuple(float(v) for v in header[Field.VOXEL_SIZES]),
            voxel_order=order,
            fields=json.dumps(fields),
        )

    def to_nibabel(self, fmt: str) -> dict:
        """The header dict nibabel's writer of `fmt` takes (spatial fields; a `.tck` also
        gets the carried fields of a `.tck` source)."""
        from nibabel.streamlines import Field

        if fmt == ".tck":
            extra = self.extra
            return {k: v for k, v in extra.items() if k != "format"} if extra.get("format") == "tck" else {}
        return {
            Field.VOXEL_TO_RASMM: self.matrix.astype(np.float32),
            Field.DIMENSIONS: np.array(self.dimensions, np.int16),
            Field.VOXEL_SIZES: np.array(self.voxel_sizes, np.float32),
            Field.VOXEL_ORDER: self.voxel_order.encode("latin-1"),
        }

    # ------------------------------------------------------------ .npz keys

    NPZ_KEYS = ("affine", "dimensions", "voxel_sizes", "voxel_order", "header_fields")

    def to_arrays(self) -> dict:
        """The `.npz` arrays (keys `NPZ_KEYS`; strings as numpy unicode scalars, no pickles)."""
        return dict(affine=self.matrix, dimensions=np.array(self.dimensions, np.int64), voxel_sizes=np.array(self.voxel_sizes), voxel_order=np.array(self.voxel_order), header_fields=np.array(self.fields))

    @classmethod
    def from_arrays(cls, arrays: dict) -> "Header | None":
        """The header stored in `.npz` `arrays`, None when there is none; all keys or none."""
        have = [k for k in cls.NPZ_KEYS if k in arrays]
        if not have:
            return None
        if len(have) != len(cls.NPZ_KEYS):
            missing = [k for k in cls.NPZ_KEYS if k not in arrays]
            raise ValueError(f"incomplete header: has {', '.join(have)} but lacks {', '.join(missing)}")
        return cls(
            affine=arrays["affine"],
            dimensions=tuple(np.asarray(arrays["dimensions"]).tolist()),
            voxel_sizes=tuple(np.asarray(arrays["voxel_sizes"]).tolist()),
            voxel_order=str(arrays["voxel_order"]),
            fields=str(arrays["header_fields"]),
        )
