# %% [markdown]
# # Are the paper's root-count claims true?
#
# The paper bounds its searches (7 for the roots of g, 5 per interval for f') by three
# observations (Sect. 3.2): (a) every derivative of f has fewer roots than the one before,
# (b) f' has at most 3 roots per interval where g > 0, (c) with 3 roots the middle one is a
# maximum of f. `tubejax.study` counts the roots with certificates (exact rational arithmetic
# where float64 is unsure). This notebook runs a small study and looks at a counterexample.

# %%
import tempfile
from pathlib import Path

import jax
import jax.numpy as jnp
import matplotlib.pyplot as plt
import numpy as np

import tubejax
from tubejax import study
from tubejax.kernel import f_derivative, g_coefficients, poly_eval, ray_space

jax.config.update("jax_enable_x64", True)
ROOT = Path.cwd() if (Path.cwd() / "tests").exists() else Path.cwd().parent

# %% [markdown]
# ## A small study
# 2,048 cases from each of three distributions (uniform, rays along the tube, ray origins
# inside; the full run has 1e8 over ten distributions). The report tallies certified root
# counts per interval, split by the kind of interval: both ends roots of g ("open"), one end
# at t = 0 or 1, or g > 0 on all of [0, 1] ("closed").

# %%
dists = ("uniform", "axial", "inside")
config = study.StudyConfig(cases=2048 * len(dists), distributions=dists, chunk=2048, seed=1, kernel_sample=64)
with tempfile.TemporaryDirectory() as tmp:
    report = study.run_study(config, tmp, progress=False)
for name, claim in report["claims"].items():
    print(f"{name:40s} holds: {claim['holds']}  by kind: {claim['holds_by_kind']}")
print("searches per interval, worst observed:", report["paper_searches"]["per_interval_worst_observed"])

# %%
hist = report["total"]["hist"]
fig, ax = plt.subplots(1, 3, figsize=(11, 3), sharey=True)
for a, (col, label) in zip(ax, [("front1", "f'"), ("front2", "f''"), ("front3", "f'''")]):
    for kind, colour in [("open", "#4477aa"), ("half_open", "#66ccee"), ("closed", "#ee6677")]:
        counts = np.asarray(hist[kind][col])
        k = np.nonzero(counts)[0]
        a.bar(k + {"open": -0.25, "half_open": 0, "closed": 0.25}[kind], counts[k], width=0.25, color=colour, label=kind)
    a.set_yscale("log")
    a.set_title(f"roots of {label} per interval")
    a.set_xlabel("roots")
ax[0].set_ylabel("intervals")
ax[0].legend()
fig.tight_layout()

# %% [markdown]
# ## A counterexample to claim (a)
# From the 1e8 study's case file: f''' has two roots on an interval where g > 0 on all of
# [0, 1]. The certified counter gives the exact numbers; the curves show them.

# %%
cases = study.load_cases(ROOT / "tests" / "data" / "root_claims_counterexamples.npz")
i = 0
(count,) = study.count_cases(*(np.asarray(a)[i : i + 1] for a in (cases.origin, cases.direction, cases.control, cases.control_radius)))
for iv in count.intervals:
    print(f"interval ({iv.t0:.4f}, {iv.t1:.4f}) open ends {iv.open0, iv.open1}:",
          {f"{b} f^({k})": len(r) if r is not None else None for (b, k), r in iv.roots.items()})

# %%
q, r, frame, offset, scale = ray_space(cases.origin[i], cases.direction[i], cases.control[i], cases.control_radius[i])
h, g = g_coefficients(q, r)
t = jnp.linspace(0.0, 1.0, 2001)
gt = np.asarray(poly_eval(g, t))
fig, ax = plt.subplots(4, 1, sharex=True, figsize=(6, 7))
for k, a in enumerate(ax):
    y = np.where(gt > 0, np.asarray(f_derivative(h, g, t, k)), np.nan)
    a.plot(t, y)
    a.axhline(0, c="k", lw=0.5)
    a.set_ylabel("f" + "'" * k)
ax[-1].set_xlabel("t")
fig.tight_layout()

# %% [markdown]
# The intersection kernel against the study's dense float64 reference, on these
# counterexamples and on the cases where an earlier kernel, trusting claim (a), missed the hit.

# %%
for name in ("root_claims_counterexamples.npz", "root_claims_kernel_miss.npz"):
    c = study.load_cases(ROOT / "tests" / "data" / name)
    e = study.kernel_errors(c)
    print(f"{name}: {len(c)} cases, wrong hits {int(e['wrong'].sum())}, largest distance error {float(np.nanmax(e['error'])):.2e}")
hit = tubejax.intersect(cases.origin[i], cases.direction[i], cases.control[i], cases.control_radius[i])
print("kernel on the first counterexample: hit", bool(hit.hit), "distance", float(hit.distance))
