"""`Reduction`: a tube set fitted to polylines, with its measured errors and counts."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .._model import Tubes


@dataclass
class Reduction:
    """Result of the fitter or of a baseline.

    - `tubes`: the tube set (one chain per input polyline, in input order).
    - `segments_per_tube`, `nodes_per_tube`: counts as stored in `tubes` (a shared node
      counts once; a node stored twice, e.g. for a corner, counts twice).
    - `distance`, `radius_error`, `tolerance`: one `(K,)` array per polyline, per input point
      (see `tubejax.fit._measure` for the definitions; measured on `tubes` as returned).
    - `method`, `seconds` (wall time of the method itself, excluding the final measurement),
      `info` (method-specific counts).
    """

    tubes: Tubes
    segments_per_tube: np.ndarray
    nodes_per_tube: np.ndarray
    distance: tuple
    radius_error: tuple
    tolerance: tuple
    method: str = "fit"
    seconds: float = 0.0
    info: dict = field(default_factory=dict)

    @classmethod
    def measured(cls, tubes: Tubes, segments_per_tube, nodes_per_tube, meas: list[dict], taus, *, method: str, seconds: float, info=None) -> "Reduction":
        """A result from per-tube measurements (dicts with `distance` and `radius_error`)."""
        return cls(
            tubes=tubes,
            segments_per_tube=np.asarray(segments_per_tube),
            nodes_per_tube=np.asarray(nodes_per_tube),
            distance=tuple(m["distance"] for m in meas),
            radius_error=tuple(m["radius_error"] for m in meas),
            tolerance=tuple(taus),
            method=method,
            seconds=seconds,
            info=info or {},
        )

    @property
    def input_points(self) -> int:
        return int(sum(len(d) for d in self.distance))

    @property
    def num_segments(self) -> int:
        return int(self.segments_per_tube.sum())

    @property
    def num_nodes(self) -> int:
        return int(self.nodes_per_tube.sum())

    def _all(self, name) -> np.ndarray:
        return np.concatenate(getattr(self, name))

    @property
    def max_distance(self) -> float:
        return float(self._all("distance").max())

    @property
    def rms_distance(self) -> float:
        return float(np.sqrt(np.mean(self._all("distance") ** 2)))

    @property
    def max_radius_error(self) -> float:
        return float(self._all("radius_error").max())

    @property
    def rms_radius_error(self) -> float:
        return float(np.sqrt(np.mean(self._all("radius_error") ** 2)))

    @property
    def ratio(self) -> np.ndarray:
        """Per point max(distance, radius error) / tolerance (inf where tolerance is 0 and the error is not)."""
        err = np.maximum(self._all("distance"), self._all("radius_error"))
        tol = self._all("tolerance")
        safe = np.where(tol > 0, tol, 1.0)
        return np.where(tol > 0, err / safe, np.where(err > 0, np.inf, 0.0))

    @property
    def points_above(self) -> int:
        """Input points whose distance or radius error exceeds their tolerance."""
        return int(sum(int(((d > t) | (e > t)).sum()) for d, e, t in zip(self.distance, self.radius_error, self.tolerance)))

    @property
    def tubes_above(self) -> int:
        return int(sum(bool(((d > t) | (e > t)).any()) for d, e, t in zip(self.distance, self.radius_error, self.tolerance)))

    @property
    def within_tolerance(self) -> bool:
        return self.points_above == 0

    def row(self) -> dict:
        """The counts and errors as a flat dict (for JSON reports and benchmark tables)."""
        return dict(
            method=self.method,
            seconds=self.seconds,
            nodes=self.num_nodes,
            segments=self.num_segments,
            input_points=self.input_points,
            max_distance=self.max_distance,
            rms_distance=self.rms_distance,
            max_radius_error=self.max_radius_error,
            points_above=self.points_above,
        )

    def summary(self) -> str:
        """One line: counts, errors, time, and whether every point is within tolerance."""
        s = (
            f"{self.method}: {len(self.distance)} tubes, {self.input_points} points -> {self.num_nodes} nodes / "
            f"{self.num_segments} segments ({self.input_points / max(self.num_nodes, 1):.1f}x fewer nodes); "
            f"distance max {self.max_distance:.4g} rms {self.rms_distance:.4g}, radius error max {self.max_radius_error:.4g}; "
            f"max error/tolerance {float(self.ratio.max()):.3f}; {self.seconds:.2f} s"
        )
        if self.within_tolerance:
            return s + "; all points within tolerance"
        return s + f"; WARNING: {self.points_above} points in {self.tubes_above} tubes ABOVE tolerance"
