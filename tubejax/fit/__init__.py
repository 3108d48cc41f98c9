"""Fitting Hermite tubes to polylines, with few nodes for an error bound.

- `fit(polylines, tol, relative=False)`: split-and-refit plus pruning under a per-point
  tolerance (`_reduce`), on the least-squares chain fit (`_lsq`, optimistix Gauss-Newton
  on tangent-distance residuals, vmapped over tubes of equal padded node count).
- `Reduction`: the result (tubes, node and segment counts, per-point errors, summary).
- `measure`: per-point errors of any tube set against polylines (`_measure` definitions).
- Baselines: `catmull_rom_all`, `catmull_rom_stride`, `rdp`, `catmull_rom_rdp`, `spline_fit`
  (`scipy.interpolate.splprep`).
"""




from ._chain import Chain as Chain
from ._lsq import FitConfig as FitConfig, fit_chain as fit_chain
from ._reduce import fit as fit, tolerances as tolerances
from ._result import Reduction as Reduction
