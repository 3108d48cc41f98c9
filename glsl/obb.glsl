// Oriented bounding boxes of quadratic tube sub-segments (paper Sect. 3.2, Fig. 2).
// The twin of tubejax/_obb.py: same functions, same order, same names; OBB_DEGENERATE and
// OBB_LENGTH_FLOOR come from the prepended #defines.
#include "intersect.glsl"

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

// Box frame: x along the chord, y the start tangent made orthogonal to x, z = x cross y.
// Degenerate cases as in JAX: a chord shorter than OBB_DEGENERATE (relative to the segment's
// size) uses the start tangent; if that is short too, world x. A tangent collinear with x
// takes any unit vector orthogonal to x.
void obb_axes(vec3 control[3], vec3 control_radius, out vec3 axes[3]) {
    vec3 b0 = control[0], b1 = control[1], b2 = control[2];
    vec3 d1 = abs(control[1] - b0), d2 = abs(control[2] - b0), ar = abs(control_radius);
    // control[0] - b0 is zero, so it does not change the maximum.
    float size = max(max(max(d1.x, max(d1.y, d1.z)), max(d2.x, max(d2.y, d2.z))), max(ar.x, max(ar.y, ar.z)));
    float eps = OBB_DEGENERATE * max(size, OBB_LENGTH_FLOOR);
    vec3 chord = b2 - b0, tan = b1 - b0;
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

// Tight oriented box of one quadratic sub-segment's tube. Extents are the exact extrema of
// q_axis(t) -/+ r(t) over [0, 1], from t = 0, 1 and the root of the (linear) derivative;
// both signs bound each side so a radius curve dipping below zero stays covered.
OBB obb(vec3 control[3], vec3 control_radius) {
    OBB box;
    obb_axes(control, control_radius, box.axes);
    vec3 q[3];
    for (int k = 0; k < 3; ++k) q[k] = vec3(dot(control[k], box.axes[0]), dot(control[k], box.axes[1]), dot(control[k], box.axes[2]));
    vec3 lows[2], highs[2];
    for (int side = 0; side < 2; ++side) {
        float s = side == 0 ? -1.0 : 1.0;
        vec3 shifted[3] = vec3[3](q[0] + s * control_radius[0], q[1] + s * control_radius[1], q[2] + s * control_radius[2]);
        vec3 u[3];
        bezier_to_monomial(shifted, u);
        vec3 c2 = u[2];
        bvec3 nz = notEqual(c2, vec3(0.0));
        vec3 safe = mix(vec3(1.0), c2, nz);
        vec3 tv = mix(vec3(0.0), -u[1] / (2.0 * safe), nz);
        tv = clamp(tv, 0.0, 1.0);
        vec3 v0 = u[0], v1 = u[0] + u[1] + u[2], v2 = u[0] + u[1] * tv + u[2] * tv * tv;
        lows[side] = min(min(v0, v1), v2);
        highs[side] = max(max(v0, v1), v2);
    }
    box.lower = min(lows[0], lows[1]);
    box.upper = max(highs[0], highs[1]);
    return box;
}
