"""Fitting Hermite tubes to polylines, with few nodes for an error bound.

- `fit(polylines, tol, relative=False)`: span counts from a density guess, balanced,
  then spans split until every point is within a per-point tolerance (`_density`,
  `_reduce`, `_select`), on least-squares chain fits vectorised over many tubes (`_linear`:
  Gauss-Newton on tangent-distance residuals, banded Cholesky normal equations in numpy).
- `fit_file(input, output, tol)`: a `.trk` / `.tck` (or any polyline file) chunk by chunk,
  bounded memory, resumable, in worker processes (`_stream`); returns `Totals`;
  `read_chunks`: that file's polylines chunk by chunk; `default_workers()`: the CPUs available.
- `Reduction`: the result (tubes, node and segment counts, per-point errors, `summary()`).
- `measure(tubes, polylines, tol)`: per-point errors of any tube set (`_measure` definitions:
  distance of each input point to the centre curve; radius difference at that point).
- Baselines under the same tolerance: `catmull_rom_all`, `catmull_rom_stride`,
  `catmull_rom_rdp` (with `rdp`), `spline_fit` (`scipy.interpolate.splprep`),
  `dipy_compress` (DIPY's linear `compress_streamlines`).
- `noise_sigma(polylines)`: robust noise per polyline; `smooth(polylines)`: penalised
  (Whittaker) smoothing within the noise; `fit` warns (`NoiseWarning`) when the tolerance
  is below a few times the noise, and smooths first with `smooth=True`.
- `enable_compilation_cache()`: JAX's persistent cache, for command-line entry points.
"""

from ._baselines import catmull_rom_all as catmull_rom_all, catmull_rom_rdp as catmull_rom_rdp
from ._baselines import catmull_rom_stride as catmull_rom_stride, measure as measure, rdp as rdp
from ._baselines import dipy_compress as dipy_compress, spline_fit as spline_fit
from ._batch import enable_compilation_cache as enable_compilation_cache
from ._noise import noise_sigma as noise_sigma, smooth as smooth
from ._reduce import NoiseWarning as NoiseWarning, fit as fit, fit_chunk as fit_chunk, tolerances as tolerances
from ._result import Reduction as Reduction
from ._select import FitConfig as FitConfig
from ._stream import Totals as Totals, default_workers as default_workers, fit_file as fit_file, read_chunks as read_chunks
