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

#: Names of the intersection methods (`tubejax.methods.METHODS`), in the order of their GLSL
#: codes: `glsl_defines()` emits `#define METHOD_<NAME> <index>`, and a shader is built for
#: one method with `#define METHOD METHOD_<NAME>`.
METHOD_NAMES: tuple = ("bisection", "newton", "itp", "quartic", "cubic", "sphere_tracing")

#: The method `tubejax.trace`, both renderers and the CLI use unless told otherwise: the exact
#: cubic tube (no split). On the speed/accuracy chart (experiments/speed_accuracy.py, this
#: CPU, float32) it is on the Pareto front: at CUBIC_ITERATIONS = 8 halvings p99 distance error
#: 4e-5 r, no misses or false hits in 2,000 rays, 1.5e5 segment tests/s, against >= 0.15 r for
#: every split method (the split's own error) and 1.0e5 tests/s for bisection at 8.
#: `bisection` (the paper's scheme) stays selectable everywhere.
DEFAULT_METHOD: str = "cubic"

#: Halvings per root search of the `cubic` method when none are given (see DEFAULT_METHOD).
CUBIC_ITERATIONS: int = 8

#: ITP hyper-parameters (`tubejax.methods.itp`, glsl/intersect.glsl): k1 = ITP_K1 / (initial
#: width), k2 = ITP_K2, and the slack ITP_N0 over bisection.
ITP_K1: float = 0.2
ITP_K2: int = 2
ITP_N0: int = 1

#: `quartic` (tubejax.methods.quartic, glsl/quartic.glsl): Newton steps that polish each
#: closed-form root (on g, and the resolvent's on the resolvent cubic); the leading
#: coefficient, relative to the largest, below which g's degree is taken as lower; the
#: resolvent's root sqrt(2 m), relative to 1 + |p|, below which the quartic is biquadratic;
#: the largest polishing step (in t) accepted.
QUARTIC_POLISH: int = 2
QUARTIC_DEGREE_DROP: float = 1e-4
QUARTIC_BIQUADRATIC: float = 1e-6
QUARTIC_POLISH_STEP: float = 0.25

#: `sphere_tracing` (tubejax.methods.sphere_tracing, glsl/sphere_tracing.glsl): hit threshold
#: on |D| relative to the piece's largest radius; leading coefficient of the closest-point
#: cubic, relative to the largest, below which it is solved as a quadratic.
SPHERE_TRACING_TOLERANCE: float = 1e-3
SPHERE_TRACING_CUBIC: float = 1e-6

#: Adaptive iteration counts (tubejax.methods._adaptive, glsl/adaptive.glsl): the depth of a
#: piece seen from inside its bounding sphere is floored at this fraction of the sphere's radius.
ADAPTIVE_DEPTH_FLOOR: float = 1e-6

#: Floor for g(t) (in the segment's normalised units) where f's derivatives divide by
#: powers of sqrt(g): keeps their signs right next to a root of g without inf or NaN,
#: and g**2.5 stays a normal float32 (1e-30 > 1.2e-38). For float32 (and GLSL).
G_FLOOR: float = 1e-12

#: The same floor for float64 (`_intersect.g_floor`): g**2.5 = 1e-250 stays a normal float64
#: (> 2.2e-308). The float32 floor is far too coarse there: next to two roots of g 3e-8 apart
#: (a ray almost tangent to a sphere of the sweep) g < 1e-12 over a stretch much wider than
#: float64 resolution, f's derivative signs there come out wrong and the minimum is missed
#: (tests/data/root_claims_g_near_double_root.npz).
G_FLOOR_FLOAT64: float = 1e-100

#: Newton steps on the curve parameter of the hit (`_intersect.polish_hit`, `polish`). The
#: root searches leave t within ~2^-iterations, or further where P1 is ill-conditioned in
#: float32 (flat minima; for cubic pieces its expanded coefficients can lose a pair of roots
#: of a derivative, leaving the nearest candidate 0.03 away in t); each step squares the
#: error once close. Measured (tests/test_gl_methods.py's pairs, float32): with 2 steps t is
#: still 4e-3 off on such a cubic case (GLSL and JAX land apart), with 4 within 2e-5.
POLISH_STEPS: int = 4

#: A polishing step may raise an entry (lower an exit) by this many ulps of 1 + |x| (x in the
#: piece's normalised units): at a flat extremum the better t can round to a slightly worse
#: value, and refusing it would leave t and the normal first-order off.
POLISH_SLACK: int = 16

#: `newton` (tubejax.methods.newton, glsl/newton.glsl): an iterate whose Newton correction
#: is at most this many ulps (of float32 in GLSL, of the dtype in JAX) is converged and stays.
#: Without it a sign of f read from rounding noise next to the root could shrink the bracket
#: past the root (seen in float32: the root of g at 0.18852 left the bracket, and 8 steps
#: ended at 0.2015).
NEWTON_CONVERGED: int = 4

#: float32 machine epsilon (2^-23), for GLSL, whose floats are float32.
EPS32: float = 2.0**-23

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

# Derivatives (tubejax._diff, JAX only: the GLSL renderer is not differentiated).
#: Safeguarded Newton steps on phi'(t) = 0 that polish the kernel's t* before the implicit
#: function theorem is applied there (for the derivative only; forward values stay the
#: kernel's): 8 halvings leave t* within ~2e-3, three quadratic steps reach float64 rounding.
GRAD_NEWTON_STEPS: int = 4
#: Floor of g (relative to the piece's scale squared) under the square root of the
#: re-evaluation, float32 / float64. Below it (the ray within ~floor/2 radii of the silhouette,
#: where the exact derivative of the distance is unbounded) the derivative is that of the
#: floored g: finite, capped at ~1 / sqrt(floor).
GRAD_G_FLOOR: float = 3.0e-13
GRAD_G_FLOOR_FLOAT64: float = 3.0e-29
#: Floor of phi''(t*) (relative to the piece's scale) in dt/dtheta = -phi'_theta / phi''; below it
#: (two minima of phi merging, an inflection) t is held fixed: the distance keeps its exact
#: envelope derivative, t, normal and colour lose the part through t.
GRAD_CURVATURE_FLOOR: float = 3.0e-9
#: The clearance min_t |u(t)| - |r(t)| (tubejax._diff.clearance): samples, then golden-section
#: steps in the best sample's two cells (2/16 x 0.618^40 ~ 5e-10 in t).
CLEARANCE_SAMPLES: int = 16
CLEARANCE_GOLDEN: int = 40
#: Dilation of the tubes for the coverage selection (tubejax.render_diff), in units of the
#: largest half-width of the coverage ramp in the image: rays farther from every tube than
#: that have coverage exactly 0.
COVERAGE_MARGIN: float = 1.5

# Shading (`tubejax.render.shade` and glsl/shade.glsl): Blinn-Phong with a headlight.
#: Colour of pixels no tube covers.
BACKGROUND: tuple = (1.0, 1.0, 1.0)
#: Albedo of tubes without a colour spline.
DEFAULT_ALBEDO: float = 0.8
AMBIENT: float = 0.15
DIFFUSE: float = 0.75
SPECULAR: float = 0.35
SHININESS: float = 40.0

# Image options (`tubejax.Style`, tubejax/_post.py; the host finishes every backend's
# buffers, so these never reach a shader: HOST_ONLY).
#: Sample positions of 4x MSAA within a pixel, (x, y) from its top-left corner: the
#: standard rotated grid (Direct3D's, which Mesa and NVIDIA use; GL reports them bottom-up
#: as (0.375, 0.125), (0.875, 0.375), (0.125, 0.625), (0.625, 0.875)), listed by the 2 x 2
#: cell of the pixel each lies in (top-left, top-right, bottom-left, bottom-right).
#: `tests/test_images.py` checks the driver's against them.
MSAA4_OFFSETS: tuple = ((0.125, 0.375), (0.625, 0.125), (0.375, 0.875), (0.875, 0.625))
#: Depth darkening (unsharp masking of the depth buffer, Luft et al. 2006): a sample whose
#: depth lies behind the Gaussian-weighted mean depth of the hits around it (sigma
#: `darkening_radius` pixels) by the kernel's own world size (sigma x pixel size at that
#: depth) times DARKENING_SCALE gets the full darkening; less, proportionally less.
DARKENING_SCALE: float = 1.0
#: Silhouette outlines: a sample with a hit of another segment within the line width that
#: lies nearer by more than OUTLINE_GAP pixel sizes (at that hit's depth) is drawn in the
#: outline colour (so the line lies behind the silhouette, and a tube bending away from
#: itself within a segment, or touching its neighbour segment, gets none).
OUTLINE_GAP: float = 4.0
#: Constants no shader uses (the test that no GLSL file spells a constant skips them).
HOST_ONLY: tuple = ("MSAA4_OFFSETS", "DARKENING_SCALE", "OUTLINE_GAP")


#: The fragment shader of the billboard proxies (glsl/tubes.frag, PIECES) casts a pixel's
#: ray only where it enters the piece's box, widened by this fraction of the box's largest
#: extent so that float32 rounding of the slab test cannot cut off a hit on the box's face.
PROXY_BOX_TOLERANCE: float = 1e-4

#: Level of detail of the billboard renderer (glsl/lod.glsl): a piece whose polyline of at
#: most this many chords stays within the requested fraction of a pixel of the curve is drawn
#: as that many round cones (closed form) instead of being intersected exactly.
LOD_MAX_CONES: int = 4

# Bounding volume hierarchy (tubejax._bvh, tubejax._trace, glsl/bvh.glsl).
#: Children per BVH node: 4 boxes are tested per node visit (one gather in JAX, one loop in
#: GLSL), which halves the depth of a binary tree.
BVH_WIDTH: int = 4
#: Bins per axis of the binned surface-area heuristic (Wald 2007 uses 8 to 32).
BVH_BINS: int = 16
#: Nodes of at most this many pieces are split at Morton bits instead of by SAH: below it the
#: SAH's binning costs more (per level, bins x nodes) than its better splits save.
BVH_SAH_MIN: int = 32
#: Pieces per node whose bins the SAH counts (evenly spaced in the node's order): the
#: split planes chosen from a sample are about as good, and the build of the 787,327-segment
#: furball takes a fraction of the time.
BVH_SAH_SAMPLES: int = 1024
#: Bounding spheres of pieces are enlarged by this fraction of their radius in every test
#: (brute-force culling, BVH candidates, "the ray starts inside"), plus 64 float32 ulps of
#: the squared distance: the margin covers float32 cancellation in |w|^2 - (w.d)^2.
SPHERE_MARGIN: float = 1e-3
#: Chord capsules per piece (`tubejax._bvh.piece_capsules`): the piece is cut at equal
#: parameter steps and each part bounded by the capsule around its chord; a candidate whose
#: ray misses them all skips the kernel. Two halve the kernel calls on the furballs.
CAPSULES_PER_PIECE: int = 2
#: Direction components smaller than this are replaced by it (with their sign) before the
#: slab test divides by them: the products stay finite (no inf * 0).
SLAB_FLOOR: float = 1e-20
#: Child code of an empty slot (pieces are -1 - piece, inner nodes >= 0).
BVH_EMPTY: int = -(2**31)


def glsl_defines() -> str:
    """The constants above as GLSL `#define` lines (floats with a decimal point)."""
    lines = [
        f"#define SPLIT_CONSTANT {SPLIT_CONSTANT!r}",
        f"#define ITERATIONS {ITERATIONS:d}",
        *(f"#define METHOD_{name.upper()} {k:d}" for k, name in enumerate(METHOD_NAMES)),
        f"#define ITP_K1 {ITP_K1:.9e}",
        f"#define ITP_K2 {float(ITP_K2):.9e}",
        f"#define ITP_N0 {ITP_N0:d}",
        f"#define QUARTIC_POLISH {QUARTIC_POLISH:d}",
        f"#define QUARTIC_DEGREE_DROP {QUARTIC_DEGREE_DROP:.9e}",
        f"#define QUARTIC_BIQUADRATIC {QUARTIC_BIQUADRATIC:.9e}",
        f"#define QUARTIC_POLISH_STEP {QUARTIC_POLISH_STEP:.9e}",
        f"#define SPHERE_TRACING_TOLERANCE {SPHERE_TRACING_TOLERANCE:.9e}",
        f"#define SPHERE_TRACING_CUBIC {SPHERE_TRACING_CUBIC:.9e}",
        f"#define ADAPTIVE_DEPTH_FLOOR {ADAPTIVE_DEPTH_FLOOR:.9e}",
        f"#define G_FLOOR {G_FLOOR:.9e}",
        f"#define POLISH_STEPS {POLISH_STEPS:d}",
        f"#define POLISH_SLACK {POLISH_SLACK:d}",
        f"#define NEWTON_CONVERGED {NEWTON_CONVERGED:d}",
        f"#define EPS32 {EPS32:.9e}",
        f"#define BVH_WIDTH {BVH_WIDTH:d}",
        f"#define SPHERE_MARGIN {SPHERE_MARGIN:.9e}",
        f"#define CAPSULES_PER_PIECE {CAPSULES_PER_PIECE:d}",
        f"#define SLAB_FLOOR {SLAB_FLOOR:.9e}",
        f"#define BVH_EMPTY ({BVH_EMPTY + 1:d} - 1)",  # -2^31 itself is no GLSL literal
        f"#define SCALE_FLOOR {SCALE_FLOOR:.9e}",
        f"#define LINEAR_EPS {LINEAR_EPS:.9e}",
        f"#define OBB_DEGENERATE {OBB_DEGENERATE:.9e}",
        f"#define FAR {FAR:.9e}",
        f"#define FRAME_HELPER_THRESHOLD {FRAME_HELPER_THRESHOLD:.9e}",
        f"#define OBB_LENGTH_FLOOR {OBB_LENGTH_FLOOR:.9e}",
        f"#define PROXY_BOX_TOLERANCE {PROXY_BOX_TOLERANCE:.9e}",
        f"#define LOD_MAX_CONES {LOD_MAX_CONES:d}",
        "#define BACKGROUND vec3({:.9e}, {:.9e}, {:.9e})".format(*BACKGROUND),
        f"#define DEFAULT_ALBEDO {DEFAULT_ALBEDO:.9e}",
        f"#define AMBIENT {AMBIENT:.9e}",
        f"#define DIFFUSE {DIFFUSE:.9e}",
        f"#define SPECULAR {SPECULAR:.9e}",
        f"#define SHININESS {SHININESS:.9e}",
    ]
    return "\n".join(lines) + "\n"
