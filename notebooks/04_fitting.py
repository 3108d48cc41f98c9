# %% [markdown]
# # Fitting compact Hermite tubes to polylines
#
# Streamlines and trajectories come with far more points than their shape needs.
# `tubejax.fit.fit` finds few Hermite nodes such that every input point lies within a
# tolerance of the fitted centre curve and radius (span counts from a density guess,
# linear least squares for the tangents, spans split until every point is within). Here: tractography-like streamlines (`tubejax.flows.tractography`, in
# mm, 50 points each), against the baselines (Catmull-Rom through every point,
# Ramer-Douglas-Peucker + Catmull-Rom, scipy's smoothing spline).

# %%
import ipywidgets as widgets
import matplotlib.pyplot as plt
import numpy as np

import tubejax
from tubejax import fit as F
from tubejax import flows, hermite_eval

lines = flows.tractography(n_streamlines=20, n_points=1000, seed=0)
print(len(lines), "streamlines,", lines.num_points, "points")

# %% [markdown]
# One absolute tolerance: every point within 0.25 mm of the fitted centre curve, and its
# radius within 0.25 mm of the fitted radius.

# %%
tol = 0.25
results = [F.fit(lines, tol)] + [b(lines, tol) for b in (F.catmull_rom_all, F.catmull_rom_rdp, F.spline_fit)]
for r in results:
    worst = max(float(np.max(d / t)) for d, t in zip(r.distance, r.tolerance))
    print(f"{r.method:28s} segments {int(np.sum(r.segments_per_tube)):6d}  worst distance / tolerance {worst:.2f}  ({r.seconds:.2f} s)")

# %% [markdown]
# The fitted centre curve of one streamline over its input points, nodes marked; the
# slider sets the tolerance (the fit reruns on that streamline).

# %%
def show_fit(tol=0.25, k=0):
    one = F.fit(lines.subset([k]), tol)
    tb = one.tubes
    pos, tan = np.asarray(tb.position), np.asarray(tb.tangent)
    t = np.linspace(0, 1, 40)[:, None]
    curve = np.concatenate([hermite_eval(pos[i], tan[i], pos[j], tan[j], t) for i, j in np.asarray(tb.segments)])
    pts = lines.points[k]
    fig = plt.figure(figsize=(5, 5))
    ax = fig.add_subplot(projection="3d")
    ax.plot(*pts.T, ".", ms=2, c="0.6", label=f"input ({len(pts)} points)")
    ax.plot(*curve.T, c="C0", label="fitted curve")
    ax.plot(*pos.T, "o", c="C3", ms=4, label=f"nodes ({len(pos)}), worst {float(np.max(one.distance[0] / one.tolerance[0])):.2f} x tol")
    ax.set_box_aspect(np.ptp(pts, axis=0))  # true proportions
    ax.legend()
    plt.show()


widgets.interact(show_fit, tol=widgets.FloatLogSlider(value=0.25, base=10, min=-2, max=0.5, step=0.1), k=widgets.IntSlider(value=0, min=0, max=len(lines) - 1))

# %% [markdown]
# Segments needed against the tolerance, fitter and baselines.

# %%
tols = [0.1, 0.25, 0.5, 1.0]
fig, ax = plt.subplots(figsize=(5, 3.5))
for name, fn in [("fit", F.fit), ("RDP + Catmull-Rom", F.catmull_rom_rdp), ("splprep", F.spline_fit)]:
    ax.plot(tols, [int(np.sum(fn(lines, x).segments_per_tube)) for x in tols], "o-", label=name)
ax.axhline(int(np.sum(results[1].segments_per_tube)), c="k", ls=":", label="Catmull-Rom, every point")
ax.set_xscale("log")
ax.set_yscale("log")
ax.set_xlabel("tolerance (mm)")
ax.set_ylabel("segments")
ax.legend()
fig.tight_layout()

# %% [markdown]
# The fitted tubes render like any other (JAX reference renderer, small image).

# %%
from tubejax.render import render_trace

fitted = results[0].tubes
cam = tubejax.orbit_camera(fitted, width=128, height=128)
img = render_trace(fitted, cam)
plt.figure(figsize=(3, 3))
plt.imshow(img.color)
plt.axis("off")
