# %% [markdown]
# # Rendering tubes with the GLSL pipeline
#
# `tubejax.gl.render_gl` draws a tube set with the paper's pipeline (a proxy per
# sub-segment, the ray/tube intersection in the fragment shader) in a headless OpenGL
# context; `tubejax.render.render_trace` renders the same camera with the JAX kernel. Both
# run the same algorithm, so their images agree; the sliders move the camera.

# %%
import time

import ipywidgets as widgets
import matplotlib.pyplot as plt
import numpy as np

import tubejax
from tubejax import gl
from tubejax.methods import DEFAULT_METHOD, GLSL_METHODS
from tubejax.render import render_trace

tubes = tubejax.datasets.bundle(150, 6000, length=12.0, seed=1)
print(f"{tubes.num_segments} segments in {tubes.num_nodes} nodes")

# %% [markdown]
# One frame, and its depth buffer (ray distance; misses are inf).

# %%
cam = tubejax.orbit_camera(tubes, angle=30, elevation=20, width=320, height=320)
t0 = time.perf_counter()
img = gl.render_gl(tubes, cam)
print(f"GLSL frame 320x320: {time.perf_counter() - t0:.2f} s, {img.hit.mean():.1%} of the pixels hit")
fig, ax = plt.subplots(1, 2, figsize=(8, 4))
ax[0].imshow(img.color)
ax[1].imshow(np.where(img.hit, img.depth, np.nan), cmap="magma")
for a in ax:
    a.axis("off")
fig.tight_layout()

# %% [markdown]
# Move the camera: orbit angle, elevation, the paper's far and close views, and the
# intersection method.

# %%
def show(angle=30.0, elevation=20.0, view="far", method=DEFAULT_METHOD):
    c = tubejax.orbit_camera(tubes, angle=angle, elevation=elevation, view=view, width=256, height=256)
    im = gl.render_gl(tubes, c, method=method)
    plt.figure(figsize=(4, 4))
    plt.imshow(im.color)
    plt.axis("off")
    plt.show()


widgets.interact(
    show,
    angle=widgets.FloatSlider(value=30, min=0, max=360, step=5),
    elevation=widgets.FloatSlider(value=20, min=-89, max=89, step=1),
    view=["far", "close"],
    method=list(GLSL_METHODS),
)

# %% [markdown]
# The GLSL twin against the JAX kernel on the same camera (a smaller image: the JAX path
# traces every pixel on the CPU).

# %%
small = tubejax.orbit_camera(tubes, angle=30, elevation=20, width=96, height=96)
a, b = gl.render_gl(tubes, small), render_trace(tubes, small)
both = a.hit & b.hit
rel = np.abs(a.depth[both] - b.depth[both]) / np.median(b.depth[both])
print(f"hit masks agree on {(a.hit == b.hit).mean():.2%} of the pixels; depth differs by at most {rel.max():.1e} of the median depth")
fig, ax = plt.subplots(1, 3, figsize=(9, 3))
for x, im, title in zip(ax, (a.color, b.color, np.abs(a.color - b.color).max(-1)), ("GLSL", "JAX", "|difference|")):
    x.imshow(im)
    x.set_title(title)
    x.axis("off")
fig.tight_layout()

# %% [markdown]
# ## Inverse rendering
#
# The JAX renderer is differentiable (`tubejax.render_diff`: depth, normal, colour and a soft
# silhouette coverage). Here a helix's radius is recovered from two GLSL depth images: the
# radius starts 20% too thin and optimistix's Levenberg-Marquardt fits the log of its scale
# to the depth of the pixels both images hit (`experiments/inverse_render.py` recovers every
# node's position and radius this way).

# %%
import equinox as eqx
import jax
import jax.numpy as jnp
import optimistix as optx

jax.config.update("jax_enable_x64", True)
helix = tubejax.datasets.helix(n_segments=8, dtype=np.float64)
scaled = lambda s: eqx.tree_at(lambda tb: (tb.radius, tb.radius_tangent), helix, (helix.radius * jnp.exp(s), helix.radius_tangent * jnp.exp(s)))  # noqa: E731
views = [tubejax.orbit_camera(helix, angle=a, elevation=20, width=40, height=40) for a in (0, 90)]
truth = scaled(jnp.log(1.0))
targets = [gl.render_gl(truth, c) for c in views]  # float32 in the shaders


def residuals(s, _):
    out = []
    for cam, tgt in zip(views, targets):
        im = tubejax.render_diff(scaled(s), cam, coverage_width=None)
        both = im.hit & tgt.hit
        out.append(jnp.where(both, im.depth - np.where(tgt.hit, tgt.depth, 0.0), 0.0).ravel())
    return jnp.concatenate(out)


start = jnp.log(0.8)
t0 = time.perf_counter()
sol = optx.least_squares(residuals, optx.LevenbergMarquardt(rtol=1e-10, atol=1e-10), start, max_steps=20, throw=False)
print(f"radius scale: start 0.800, recovered {float(jnp.exp(sol.value)):.6f} (truth 1), {int(sol.stats['num_steps'])} steps, {time.perf_counter() - t0:.1f} s")
fig, ax = plt.subplots(1, 3, figsize=(9, 3))
for x, tb, title in zip(ax, (truth, scaled(start), scaled(sol.value)), ("target (GLSL)", "start (r x 0.8)", "recovered")):
    im = targets[0] if title.startswith("target") else tubejax.render_diff(tb, views[0], coverage_width=None)
    x.imshow(np.where(np.asarray(im.hit), np.asarray(im.depth), np.nan), cmap="viridis")
    x.set_title(title)
    x.axis("off")
fig.tight_layout()
