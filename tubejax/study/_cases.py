"""(ray, quadratic sub-segment) cases: the unit of the root study, and their case files.

A case file is an `.npz` with `control (M,3,3)` (three Bezier control points),
`control_radius (M,3)`, `origin (M,3)` and `direction (M,3)`; ray i goes with sub-segment
i. Quadratic sub-segments are given directly, so a count does not depend on the Hermite
split constant. Other keys (e.g. `label`, a note on where a case came from) are kept but
not needed.
"""

from __future__ import annotations

from pathlib import Path

import equinox as eqx
import numpy as np
from jaxtyping import Array, Float

from ..io import read_npz, save_npz

CASE_KEYS = ("control", "control_radius", "origin", "direction")


class Cases(eqx.Module):
    """A batch of M (ray, quadratic sub-segment) pairs; pytree, so it vmaps and shards."""

    origin: Float[Array, "M 3"]
    direction: Float[Array, "M 3"]
    control: Float[Array, "M 3 3"]
    control_radius: Float[Array, "M 3"]

    def __len__(self) -> int:
        return int(self.origin.shape[0])

    def take(self, index) -> Cases:
        """The cases at `index` (numpy), as numpy arrays."""
        return Cases(*(np.asarray(a)[index] for a in (self.origin, self.direction, self.control, self.control_radius)))


def check_cases(origin, direction, control, control_radius, tube=True):
    """Float64 numpy arrays of consistent shapes, finite, end radii >= 0, directions nonzero,
    at least one case; else `ValueError` naming the key (and the case) at fault.

    The end control radii are radii of the tube, so they must be >= 0 as node radii are
    (`tube=False` lifts that for the analysis functions, which see r only as r^2: a sweep
    of |r(t)|, as some found counterexamples are); the middle one is a Bezier control value, which the split of a valid Hermite tube with
    a steep radius tangent can make negative (the `varying_radius` distribution does so on
    purpose), and the counts see r only through r^2."""
    arrays = {"origin": origin, "direction": direction, "control": control, "control_radius": control_radius}
    try:
        o, d, c, r = (np.asarray(a, np.float64) for a in arrays.values())
    except (TypeError, ValueError) as exc:
        raise ValueError(f"case arrays must be numeric ({exc})") from None
    if o.ndim == 1:
        o, d, c, r = o[None], d[None], c[None], r[None]
    # The number of cases is the length most keys agree on, so the odd key out is named.
    lengths = [a.shape[0] if a.ndim else None for a in (o, d, c, r)]
    m = max(lengths, key=lambda n: (lengths.count(n), n == lengths[2]))
    if m is None or m == 0:
        raise ValueError("no cases (M = 0): a case file needs at least one (ray, sub-segment) pair")
    want = {"origin": (m, 3), "direction": (m, 3), "control": (m, 3, 3), "control_radius": (m, 3)}
    for name, a in zip(want, (o, d, c, r)):
        if a.shape != want[name]:
            raise ValueError(f"{name} must have shape {want[name]} for {m} cases, got {a.shape}")
        bad = ~np.isfinite(a.reshape(m, -1)).all(axis=1)
        if bad.any():
            raise ValueError(f"{name} of case {int(np.flatnonzero(bad)[0])} is not finite")
    if tube:
        neg = (r[:, [0, 2]] < 0).any(axis=1)  # the middle one may be < 0 (a split can give that)
        if neg.any():
            i = int(np.flatnonzero(neg)[0])
            raise ValueError(f"control_radius of case {i} has a negative end radius: {r[i].tolist()} (the ends are radii of the tube, >= 0)")
    zero = np.linalg.norm(d, axis=1) == 0
    if zero.any():
        raise ValueError(f"direction of case {int(np.flatnonzero(zero)[0])} is zero")
    return o, d, c, r


def load_cases(path) -> Cases:
    """Read a case file; clear errors for a missing, empty, unreadable or incomplete file."""
    path = Path(path)
    arrays = {k: v for k, v in read_npz(path).items() if k in CASE_KEYS}
    missing = [k for k in CASE_KEYS if k not in arrays]
    if missing:
        raise ValueError(f"{path}: missing key(s) {', '.join(missing)}; a case file needs {', '.join(CASE_KEYS)}")
    try:
        o, d, c, r = check_cases(arrays["origin"], arrays["direction"], arrays["control"], arrays["control_radius"])
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from exc
    return Cases(o, d, c, r)


def save_cases(path, cases: Cases, **extra) -> None:
    """Write a case file atomically (extra arrays, e.g. `label`, are stored beside)."""
    o, d, c, r = check_cases(cases.origin, cases.direction, cases.control, cases.control_radius)
    save_npz(path, {"origin": o, "direction": d, "control": c, "control_radius": r, **{k: np.asarray(v) for k, v in extra.items()}})


def concat(parts) -> Cases:
    """Concatenate several `Cases` (numpy)."""
    parts = list(parts)
    return Cases(*(np.concatenate([np.asarray(getattr(p, f)) for p in parts]) for f in ("origin", "direction", "control", "control_radius")))


def ray_space_case(q, r) -> Cases:
    """A world case whose ray space is `q` (3,3), `r` (3,): ray along +x from far in front.

    The kernel's `ray_space` maps it back to q, r up to its own shift and scale, which
    leave the root counts unchanged. Used by hand-made and adversarial cases.
    """
    q = np.asarray(q, np.float64).reshape(-1, 3, 3)
    r = np.asarray(r, np.float64).reshape(-1, 3)
    m = q.shape[0]
    origin = np.zeros((m, 3))
    origin[:, 0] = q[:, :, 0].min(axis=1) - 4.0 * (1.0 + np.abs(q).max(axis=(1, 2)) + np.abs(r).max(axis=1))
    direction = np.tile([1.0, 0.0, 0.0], (m, 1))
    return Cases(origin, direction, q, r)
