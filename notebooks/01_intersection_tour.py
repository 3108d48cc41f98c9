# %% [markdown]
# # A tour of the ray / tube intersection
#
# The tube is the union of spheres of radius r(t) along a cubic Hermite curve. For one ray
# and one quadratic sub-segment, f(t) = h(t) - sqrt(g(t)) is the distance at which the ray
# enters the sphere at t; its smallest minimum over [0, 1] is the hit (paper Sect. 3.2).

# %%
import ipywidgets as widgets
import jax
import jax.numpy as jnp
import matplotlib.pyplot as plt
import numpy as np

import tubejax
from tubejax.kernel import f_derivative, g_coefficients, ray_space

jax.config.update("jax_enable_x64", True)

# %% [markdown]
# A curved sub-segment and a ray crossing it twice (two intervals where g > 0).

# %%
control = jnp.array([[-1.0, 0.0, 0.0], [0.0, 2.0, 0.0], [1.0, 0.0, 0.0]])
radius = jnp.array([0.25, 0.3, 0.25])
origin, direction = jnp.array([-3.0, 0.8, 0.05]), jnp.array([1.0, 0.0, 0.0])


def plot_case(origin, direction, control, radius):
    """f, g and f' over t in the ray's space (f = nan where g <= 0), the kernel's hit dotted."""
    q, r, frame, offset, scale = ray_space(origin, direction, control, radius)
    h, g = g_coefficients(q, r)
    t = jnp.linspace(0, 1, 801)
    gt = np.asarray(jnp.polyval(g[::-1], t))
    f = np.where(gt > 0, np.asarray(offset + scale * f_derivative(h, g, t, 0)), np.nan)
    f1 = np.where(gt > 0, np.asarray(f_derivative(h, g, t, 1)), np.nan)
    hit = tubejax.intersect(origin, direction, control, radius)
    fig, ax = plt.subplots(3, 1, sharex=True, figsize=(6, 6))
    ax[0].plot(t, f)
    if hit.hit:
        ax[0].plot([float(hit.t)], [float(hit.distance)], "o", c="C3", label=f"hit: distance {float(hit.distance):.4f} at t = {float(hit.t):.4f}")
        ax[0].legend()
    ax[0].set_ylabel("f(t)")
    ax[1].plot(t, gt)
    ax[1].axhline(0, c="k", lw=0.5)
    ax[1].set_ylabel("g(t)")
    ax[2].plot(t, np.clip(f1, -20, 20))
    ax[2].axhline(0, c="k", lw=0.5)
    ax[2].set_ylabel("f'(t) (clipped)")
    ax[2].set_xlabel("t")
    fig.tight_layout()
    plt.show()
    return hit


hit = plot_case(origin, direction, control, radius)
print("hit", bool(hit.hit), "distance", float(hit.distance), "t", float(hit.t))

# %% [markdown]
# Move the ray (its height y, z above the segment's plane) and the middle control point and
# radius: the intervals where g > 0 appear, merge and vanish, and the hit follows f's
# smallest minimum.

# %%
def explore(ray_y=0.8, ray_z=0.05, middle_y=2.0, middle_z=0.0, middle_radius=0.3):
    c = control.at[1].set(jnp.array([0.0, middle_y, middle_z]))
    plot_case(jnp.array([-3.0, ray_y, ray_z]), direction, c, radius.at[1].set(middle_radius))


slider = lambda v, lo, hi: widgets.FloatSlider(value=v, min=lo, max=hi, step=0.01)  # noqa: E731
widgets.interact(explore, ray_y=slider(0.8, -1, 2.5), ray_z=slider(0.05, -1, 1), middle_y=slider(2.0, -2, 3), middle_z=slider(0.0, -2, 2), middle_radius=slider(0.3, 0.01, 1))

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
# The kernel ends with Newton steps on the hit's curve parameter (`polish_hit`), so
# autodiff straight through `tubejax.intersect` differentiates a Newton step at t*, which
# gives the implicit-function derivative at a regular hit. `tubejax.differentiable` never
# differentiates the search: it recomputes the hit from t* (any method, end spheres, exits
# from inside) with guards at degenerate points, so no gradient is NaN
# (`docs/gradients.md`). Moving the middle control point, both against central differences
# of the kernel at 40 halvings:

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
    print(f"{name:9s} autodiff {np.asarray(naive[row]).round(4)}   differentiable {np.asarray(exact_grad[row]).round(4)}   differences {np.asarray(fd[row]).round(4)}")
