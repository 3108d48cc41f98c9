"""The numerical constants of the intersection: the single source for JAX and GLSL.

The GLSL sources never spell these numbers; `glsl_defines()` turns this module into
`#define` lines that the shader loader prepends, so the two twins cannot drift apart.
"""

from __future__ import annotations

#: Hermite -> quadratic Bezier split constant c in a2 = n_i + c t_i, b2 = n_j - c t_j.
#: 0.25 is the one value for which the two quadratics reproduce the cubic's end tangents
#: (d/dt of the half at t = 0 is 4 c t_i) and its midpoint (n_i + n_j)/2 + (t_i - t_j)/8
#: exactly. The paper's 1/3 comes from the cubic Bezier basis and matches neither.
SPLIT_CONSTANT: float = 0.25

#: Halvings per bisection root search; what the authors' shaders use (CGV, OnTubeVis).
ITERATIONS: int = 10

#: Floor for g(t) (in the segment's normalised units) where f's derivatives divide by
#: powers of sqrt(g): keeps their signs right next to a root of g without inf or NaN,
#: and g**2.5 stays a normal float32 (1e-30 > 1.2e-38).
G_FLOOR: float = 1e-12

#: Smallest normalising length of a segment in ray space, against division by zero.
SCALE_FLOOR: float = 1e-30

#: Relative size of the quadratic's leading coefficient below which it is solved as linear.
LINEAR_EPS: float = 1e-7

#: Chord length (relative to the box scale) below which an OBB falls back to another axis.
OBB_DEGENERATE: float = 1e-6

#: Stand-in for +infinity in candidate distances; finite so GLSL and JAX compare alike.
FAR: float = 3.0e38

#: `ray_frame` takes world x as its helper axis while |d_x| is below this, else world y:
#: either way the helper is at least 35 degrees away from d (|d_y| <= 0.82 in the second case).
FRAME_HELPER_THRESHOLD: float = 0.57

#: Floor for lengths the box frame divides by (`_obb.obb_axes`), against division by zero.
OBB_LENGTH_FLOOR: float = 1e-30

# Shading (`tubejax.render.shade` and glsl/shade.glsl): Blinn-Phong with a headlight.
#: Colour of pixels no tube covers.
BACKGROUND: tuple = (1.0, 1.0, 1.0)
#: Albedo of tubes without a colour spline.
DEFAULT_ALBEDO: float = 0.8
AMBIENT: float = 0.15
DIFFUSE: float = 0.75
SPECULAR: float = 0.35
SHININESS: float = 40.0


def glsl_defines() -> str:
    """The constants above as GLSL `#define` lines (floats with a decimal point)."""
    lines = [
        f"#define SPLIT_CONSTANT {SPLIT_CONSTANT!r}",
        f"#define ITERATIONS {ITERATIONS:d}",
        f"#define G_FLOOR {G_FLOOR:.9e}",
        f"#define SCALE_FLOOR {SCALE_FLOOR:.9e}",
        f"#define LINEAR_EPS {LINEAR_EPS:.9e}",
        f"#define OBB_DEGENERATE {OBB_DEGENERATE:.9e}",
        f"#define FAR {FAR:.9e}",
        f"#define FRAME_HELPER_THRESHOLD {FRAME_HELPER_THRESHOLD:.9e}",
        f"#define OBB_LENGTH_FLOOR {OBB_LENGTH_FLOOR:.9e}",
        "#define BACKGROUND vec3({:.9e}, {:.9e}, {:.9e})".format(*BACKGROUND),
        f"#define DEFAULT_ALBEDO {DEFAULT_ALBEDO:.9e}",
        f"#define AMBIENT {AMBIENT:.9e}",
        f"#define DIFFUSE {DIFFUSE:.9e}",
        f"#define SPECULAR {SPECULAR:.9e}",
        f"#define SHININESS {SHININESS:.9e}",
    ]
    return "\n".join(lines) + "\n"
