"""tubejax: ray casting of Hermite spline tubes (Russig, Salm, Gumhold 2020) in JAX and GLSL.

Public API:

- `Tubes`, `validate`: the tube model (node buffer + segment index buffer).
- `split`, `SubSegments`: Hermite segments -> two quadratic Bezier sub-segments.
- `intersect`, `Hit`: one ray against one quadratic sub-segment (vmappable kernel).
- `trace`, `TraceResult`: nearest hit of many rays over a whole tube set (through a BVH).
- `tube_bvh`, `BVH`, `build_bvh`: the bounding volume hierarchy `trace` and the GLSL
  compute paths traverse (build once, pass as `accel=`).
- `obb`, `OBB`: oriented bounding box of a sub-segment.
- `save`, `load`: the native `.npz` layout (and other formats registered in `tubejax.io`:
  `.trk` / `.tck` in the input's space, `.csv`, `.bezdat`, meshes `.ply` / `.obj` / `.vtp`).
- `Polylines`, `Header`: raw polylines with named per-point scalars (what fitting takes) and
  the spatial header of a streamline file.
- `mesh`: closed triangle meshes of the tube surface for a chord error (`tessellate`).
- `datasets`: procedural helix, furball, bundle.
"""

from . import datasets as datasets
from ._constants import ITERATIONS as ITERATIONS, SPLIT_CONSTANT as SPLIT_CONSTANT
from ._intersect import Hit as Hit, intersect as intersect
from ._model import Tubes as Tubes, catmull_rom_tangents as catmull_rom_tangents, validate as validate
from ._obb import OBB as OBB, obb as obb
from ._split import SubSegments as SubSegments, split as split
from ._bvh import BVH as BVH, build_bvh as build_bvh
from ._trace import TraceResult as TraceResult, trace as trace, tube_bvh as tube_bvh
from .camera import Camera as Camera, orbit_camera as orbit_camera
from .io import load as load, save as save
from . import mesh as mesh
from ._header import Header as Header
from ._polylines import Polylines as Polylines

__version__ = "0.1.0"
