# %% [markdown]
# # A tour of the ray / tube intersection
#
# The tube is the union of spheres of radius r(t) along a cubic Hermite curve. For one ray
# and one quadratic sub-segment, f(t) = h(t) - sqrt(g(t)) is the distance at which the ray
# enters the sphere at t; its smallest minimum over [0, 1] is the hit (paper Sect. 3.2).

# %%
import jax
import jax.numpy as jnp
import matplotlib.pyplot as plt
import numpy as np

import tubejax
from tubejax._intersect import f_derivative, g_coefficients, ray_space

jax.config.update("jax_enable_x64", True)

# %% [markdown]
# A curved sub-segment and a ray crossing it twice (two intervals where g > 0).

# %%
control = jnp.array([[-1.0, 0.0, 0.0], [0.0, 2.0, 0.0], [1.0, 0.0, 0.0]])
radius = jnp.array([0.25, 0.3, 0.25])
origin, direction = jnp.array([-3.0, 0.8, 0.05]), jnp.array([1.0, 0.0, 0.0])
q, r, frame, offset, scale = ray_space(origin, direction, control, radius)
h, g = g_coefficients(q, r)
t = jnp.linspace(0, 1, 801)
gt = np.asarray(jnp.polyval(g[::-1], t))
f = np.where(gt > 0, np.asarray(offset + scale * f_derivative(h, g, t, 0)), np.nan)
f1 = np.where(gt > 0, np.asarray(f_derivative(h, g, t, 1)), np.nan)
hit = tubejax.intersect(origin, direction, control, radius)
print("hit", bool(hit.hit), "distance", float(hit.distance), "t", float(hit.t))

# %%
fig, ax = plt.subplots(3, 1, sharex=True, figsize=(6, 6))
ax[0].plot(t, f)
ax[0].axhline(float(hit.distance), ls=":", c="k")
ax[0].set_ylabel("f(t)")
ax[1].plot(t, gt)
ax[1].axhline(0, c="k", lw=0.5)
ax[1].set_ylabel("g(t)")
ax[2].plot(t, np.clip(f1, -20, 20))
ax[2].axhline(0, c="k", lw=0.5)
ax[2].set_ylabel("f'(t) (clipped)")
ax[2].set_xlabel("t")
fig.tight_layout()

# %% [markdown]
# The same kernel, vmapped over a camera's rays and all sub-segments, renders a picture.

# %%
from tubejax.render import render_trace

tubes = tubejax.datasets.default_scene()
cam = tubejax.orbit_camera(tubes, width=160, height=160)
img = render_trace(tubes, cam)
plt.figure(figsize=(4, 4))
plt.imshow(img.color)
plt.axis("off")
print("pixels hit:", img.hit.mean())

# %% [markdown]
# ## Derivatives of the hit
#
# Autodiff straight through the kernel differentiates the bisection loop: t gets no
# derivative and the normal a wrong one. `tubejax.differentiable` runs the same kernel
# without derivatives and puts back those of the exact hit (implicit function theorem at t*,
# `docs/gradients.md`). Moving the middle control point, against central differences of the
# kernel at 40 halvings:

# %%
def outputs(kernel, c1, **kw):
    h = kernel(origin, direction, control.at[1].set(c1), radius, **kw)
    return jnp.concatenate([h.distance[None], h.t[None], h.normal])


def exact(c1):
    return outputs(tubejax.intersect, c1, iterations=40)


eps = 1e-6
fd = jnp.stack([(exact(control[1] + eps * e) - exact(control[1] - eps * e)) / (2 * eps) for e in jnp.eye(3)], axis=1)
naive = jax.jacfwd(lambda c1: outputs(tubejax.intersect, c1))(control[1])
exact_grad = jax.jacfwd(lambda c1: outputs(tubejax.differentiable("bisection"), c1))(control[1])
for name, row in (("distance", 0), ("t", 1), ("normal y", 3)):
    print(f"{name:9s} through the loop {np.asarray(naive[row]).round(4)}   differentiable {np.asarray(exact_grad[row]).round(4)}   differences {np.asarray(fd[row]).round(4)}")
