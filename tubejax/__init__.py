"""tubejax: ray casting of Hermite spline tubes (Russig, Salm, Gumhold 2020) in JAX and GLSL.

Public API:

- `Tubes`, `validate`: the tube model (node buffer + segment index buffer).
- `split`, `SubSegments`: Hermite segments -> two quadratic Bezier sub-segments;
  `hermite_eval`: the cubic Hermite curve itself at t.
- `intersect`, `Hit`: one ray against one tube piece, quadratic or cubic (vmappable kernel);
  its stages, strategies and root finders are public in `tubejax.kernel`.
- `trace`, `TraceResult`: nearest hit of many rays over a whole tube set (through a BVH;
  differentiable inside `jax.grad` / `jit`: the search chooses, `reevaluate` differentiates).
- `tube_bvh`, `BVH`, `build_bvh`: the bounding volume hierarchy `trace` and the GLSL
  compute paths traverse (build once, pass as `accel=`).
- `differentiable`, `reevaluate`, `clearance`: derivatives of hits that bypass the search.
- `render_diff`, `DiffImage`: differentiable render buffers with a soft silhouette coverage.
- `obb`, `OBB`: oriented bounding box of a sub-segment.
- `save`, `load`: the native `.npz` layout (and other formats registered in `tubejax.io`:
  `.trk` / `.tck` in the input's space, `.csv`, `.bezdat`, meshes `.ply` / `.obj` / `.vtp`).
- `Polylines`, `Header`: raw polylines with named per-point scalars (what fitting takes) and
  the spatial header of a streamline file; `chains(tubes)`: the segments grouped into
  chains; `evaluate(tubes, segment, t)`: every attribute spline at those parameters.
- `mesh`: closed triangle meshes of the tube surface for a chord error (`tessellate`).
- `datasets`: procedural helix, furball, bundle.
- `testing`: cases and a method harness for tests and experiments.
- `constants`: the numerical constants (also the source of the GLSL `#define`s).
- `Camera`, `orbit_camera`, `frame_camera`, `standard_camera`, `look_at_camera`: cameras
  framed on a set (both axes of the view), standard and radiological views, explicit eyes.
- `Style`: image options of every renderer (anti-aliasing, depth darkening, outlines,
  background, alpha, minimum footprint: `min_footprint`); `DISPLAY_STYLE`: the command line's.
- `color_by`, `direction_colors`, `colorbar`: colour by a per-node scalar through a
  matplotlib colour map, direction-encoded colour, the colour bar.
"""

from . import datasets as datasets
from ._constants import ITERATIONS as ITERATIONS, SPLIT_CONSTANT as SPLIT_CONSTANT
from ._diff import bezier_jet as bezier_jet, clearance as clearance, differentiable as differentiable, reevaluate as reevaluate
from ._difftrace import DiffImage as DiffImage, render_diff as render_diff
from ._intersect import Hit as Hit, intersect as intersect
from ._model import Tubes as Tubes, catmull_rom_tangents as catmull_rom_tangents, validate as validate
from ._obb import OBB as OBB, obb as obb
from ._split import SubSegments as SubSegments, hermite_eval as hermite_eval, split as split
from ._bvh import BVH as BVH, build_bvh as build_bvh
from ._trace import TraceResult as TraceResult, trace as trace, tube_bvh as tube_bvh
from ._colors import color_by as color_by, colorbar as colorbar, direction_colors as direction_colors
from ._footprint import min_footprint as min_footprint
from ._style import DISPLAY as DISPLAY_STYLE, Style as Style
from .camera import Camera as Camera, frame_camera as frame_camera, look_at_camera as look_at_camera, orbit_camera as orbit_camera, standard_camera as standard_camera
from .io import load as load, save as save
from . import mesh as mesh
from ._header import Header as Header
from ._polylines import Polylines as Polylines, chains as chains, evaluate as evaluate

__version__ = "0.1.0"
