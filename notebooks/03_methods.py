# %% [markdown]
# # Intersection methods against the true tube
#
# Every method in `tubejax.methods` answers the same question: where does a ray first meet
# the tube swept by a sphere along a cubic Hermite segment? The split methods (`bisection`,
# the paper's scheme, `newton`, `itp`, `quartic`, `sphere_tracing`) work on the two
# quadratic sub-segments and inherit the split's geometric error; `cubic` (the default)
# works on the cubic itself. The reference is a float64 brute force of the cubic tube
# (`tubejax.reference`). The full chart is `experiments/speed_accuracy.py`.

# %%
import time

import jax
import matplotlib.pyplot as plt
import numpy as np

import tubejax
from tubejax import reference
from tubejax.methods import METHODS

jax.config.update("jax_enable_x64", True)

# %% [markdown]
# One strongly bent segment with a varying radius, seen along -z by a grid of parallel rays.

# %%
tubes = tubejax.Tubes.from_arrays(
    position=np.array([[-1.0, 0.0, 0.0], [1.0, 0.0, 0.0]]),
    radius=np.array([0.15, 0.3]),
    tangent=np.array([[2.0, 4.0, 0.0], [2.0, -4.0, 0.0]]),
    radius_tangent=np.array([0.0, 0.0]),
)
n = 96
x, y = np.meshgrid(np.linspace(-1.4, 1.4, n), np.linspace(-0.5, 1.4, n))
origins = np.stack([x.ravel(), y.ravel(), np.full(n * n, 5.0)], axis=1)
directions = np.tile([0.0, 0.0, -1.0], (n * n, 1))
ref = reference.trace(origins, directions, tubes)
print("reference: pixels hit", float(np.mean(ref["hit"])))

# %% [markdown]
# Each method in float32 at its default iteration count: distance error relative to the
# local radius (0.15 to 0.3), and hit/miss disagreements with the reference.

# %%
o32, d32 = origins.astype(np.float32), directions.astype(np.float32)
t32 = tubejax.Tubes.from_arrays(np.asarray(tubes.position), np.asarray(tubes.radius), np.asarray(tubes.tangent), np.asarray(tubes.radius_tangent), dtype=np.float32)
errors = {}
for name in METHODS:
    t0 = time.perf_counter()
    res = tubejax.trace(o32, d32, t32, method=name)
    seconds = time.perf_counter() - t0
    both = np.asarray(res.hit) & ref["hit"]
    err = np.full(n * n, np.nan)
    err[both] = np.abs(np.asarray(res.distance)[both] - ref["distance"][both]) / 0.3
    errors[name] = err.reshape(n, n)
    missed = int(np.sum(ref["hit"] & ~np.asarray(res.hit)))
    false = int(np.sum(np.asarray(res.hit) & ~ref["hit"]))
    print(f"{name:15s} median {np.nanmedian(err):.1e}  p99 {np.nanpercentile(err, 99):.1e}  max {np.nanmax(err):.1e}  missed {missed:4d}  false hits {false:4d}  ({seconds:.1f} s incl. compile)")

# %%
fig, ax = plt.subplots(2, 3, figsize=(11, 5.5))
for a, (name, err) in zip(ax.ravel(), errors.items()):
    im = a.imshow(np.log10(err + 1e-9), origin="lower", vmin=-7, vmax=-0.5, cmap="magma", extent=(-1.4, 1.4, -0.5, 1.4))
    a.set_title(name)
    a.set_xticks([])
    a.set_yticks([])
fig.colorbar(im, ax=ax, label="log10 |distance error| / r")

# %% [markdown]
# The split methods agree with one another to the root finder's accuracy, so their error
# map is the split's: the two quadratic tubes leave the cubic tube where the segment bends
# most (the split's misses and false hits sit on that silhouette too). `cubic` removes that
# floor. Sphere tracing against a distance bound has its own disagreements at grazing
# silhouettes (its missed and false counts above), where steps along the ray run out.
