// Oriented bounding boxes of tube pieces (paper Sect. 3.2, Fig. 2).
// The twin of tubejax/_obb.py: same functions, same order, same names; OBB_DEGENERATE and
// OBB_LENGTH_FLOOR come from the prepended #defines. One body for CONTROL_POINTS 3 (`obb`,
// quadratic sub-segments) and 4 (`obb_cubic`, the `cubic` method's whole segments).
#include "frame.glsl"
#include "roots.glsl"

// Box {R^T u : lower <= u <= upper}: rows of `axes` are the box's x, y, z directions.
struct OBB {
    vec3 axes[3];
    vec3 lower;
    vec3 upper;
};

// The paper's M (OBB.matrix): maps the unit cube [0, 1]^3 (homogeneous) onto the box.
mat4 obb_matrix(OBB box) {
    vec3 ext = box.upper - box.lower;
    vec3 trans = box.axes[0] * box.lower.x + box.axes[1] * box.lower.y + box.axes[2] * box.lower.z;
    // GLSL matrices are built column by column: column a is axis a scaled by its extent.
    return mat4(vec4(box.axes[0] * ext.x, 0.0), vec4(box.axes[1] * ext.y, 0.0), vec4(box.axes[2] * ext.z, 0.0), vec4(trans, 1.0));
}

// Whether a world point lies inside the box (OBB.contains).
bool obb_contains(OBB box, vec3 p, float tol) {
    vec3 u = vec3(dot(box.axes[0], p), dot(box.axes[1], p), dot(box.axes[2], p));
    return all(greaterThanEqual(u, box.lower - tol)) && all(lessThanEqual(u, box.upper + tol));
}

vec3 _unit_or(vec3 v, vec3 fallback) {
    float n = length(v);
    return n > 0.0 ? v / n : fallback;
}

// Box frame: x along the chord (last - first control point), y the start tangent
// (control[1] - control[0]) made orthogonal to x, z = x cross y. Degenerate cases as in JAX:
// a chord shorter than OBB_DEGENERATE (relative to the piece's size) uses the start tangent;
// if that is short too, world x. A tangent collinear with x takes any unit vector orthogonal
// to x.
void obb_axes(vec3 control[CONTROL_POINTS], Radii control_radius, out vec3 axes[3]) {
    vec3 b0 = control[0];
    float size = 0.0;
    for (int k = 0; k < CONTROL_POINTS; ++k) {
        vec3 dk = abs(control[k] - b0);  // zero for k = 0, so it does not change the maximum
        size = max(size, max(max(dk.x, dk.y), max(dk.z, abs(control_radius[k]))));
    }
    float eps = OBB_DEGENERATE * max(size, OBB_LENGTH_FLOOR);
    vec3 chord = control[CONTROL_POINTS - 1] - b0, tan = control[1] - b0;
    vec3 ex = vec3(1.0, 0.0, 0.0);
    vec3 x = length(chord) > eps ? chord / max(length(chord), OBB_LENGTH_FLOOR)
           : (length(tan) > eps ? tan / max(length(tan), OBB_LENGTH_FLOOR) : ex);
    vec3 v = tan - x * dot(tan, x);
    vec3 frame[3];
    ray_frame(x, frame);
    vec3 any_orth = frame[1];
    vec3 y = length(v) > eps ? _unit_or(v, any_orth) : any_orth;
    vec3 z = cross(x, y);
    axes = vec3[3](x, y, z);
}

// Tight oriented box of one piece's tube. Extents are the exact extrema of q_axis(t) -/+ r(t)
// over [0, 1], from t = 0, 1 and the roots of the derivative (linear or quadratic); both signs
// bound each side so a radius curve dipping below zero stays covered.
OBB obb(vec3 control[CONTROL_POINTS], Radii control_radius) {
    OBB box;
    obb_axes(control, control_radius, box.axes);
    vec3 lows[2], highs[2];
    for (int side = 0; side < 2; ++side) {
        float s = side == 0 ? -1.0 : 1.0;
        vec4 shifted[CONTROL_POINTS], u[CONTROL_POINTS], du[CONTROL_POINTS];
        for (int k = 0; k < CONTROL_POINTS; ++k) {
            shifted[k] = vec4(dot(control[k], box.axes[0]), dot(control[k], box.axes[1]), dot(control[k], box.axes[2]), 0.0) + s * control_radius[k];
        }
        bezier_to_monomial(shifted, u);
        poly_derivative(u, du);
        for (int a = 0; a < 3; ++a) {
            float t1, t2;
            quadratic_roots(du[2][a], du[1][a], du[0][a], t1, t2);  // a missing root is 1.0
            float v0 = u[0][a], v1 = poly_eval(u, 1.0)[a], v2 = poly_eval(u, t1)[a], v3 = poly_eval(u, t2)[a];
            lows[side][a] = min(min(v0, v1), min(v2, v3));
            highs[side][a] = max(max(v0, v1), max(v2, v3));
        }
    }
    box.lower = min(lows[0], lows[1]);
    box.upper = max(highs[0], highs[1]);
    return box;
}

#if CONTROL_POINTS == 4
// `obb` of one cubic Bezier tube segment (the `cubic` method's piece).
OBB obb_cubic(vec3 control[4], vec4 control_radius) { return obb(control, control_radius); }
#endif
