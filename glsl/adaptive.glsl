// No more halvings than the pixel needs: an iteration count from the projected size.
//
// The twin of tubejax/methods/_adaptive.py's `adaptive_iterations` (read its docstring for
// the bound): the same formula, constants ADAPTIVE_DEPTH_FLOOR and SCALE_FLOOR from
// tubejax._constants (glsl_defines()). One overload per piece size (3 control points:
// quadratic sub-segments, 4: cubic segments). JAX's `normal_tolerance=None` is a tolerance
// <= 0 here. Shaders built with `#define ADAPTIVE 1` (tubejax.methods.glsl_method_defines of
// an `adaptive(...)` method) call it per fragment / pair with the uniforms u_pixel_angle,
// u_fraction, u_min_iterations, u_normal_tolerance, and u_iterations as the upper limit.

// ceil(log2(max(pixels / (2 fraction), 1))) and the optional normal term, clipped.
int _adaptive_count(float speed, float depth, float r_min, float pixel_angle, float fraction,
                    int min_iterations, int max_iterations, float normal_tolerance) {
    float pixels = speed / (depth * pixel_angle);  // pixels per unit of t, at most
    float need = ceil(log2(max(pixels / (2.0 * fraction), 1.0)));
    if (normal_tolerance > 0.0) {
        need = max(need, ceil(log2(max(speed / (2.0 * normal_tolerance * max(r_min, SCALE_FLOOR)), 1.0))));
    }
    return int(clamp(need, float(min_iterations), float(max_iterations)));
}

// Halvings for one ray (from `origin`) and one quadratic piece.
int adaptive_iterations(vec3 origin, vec3 control[3], vec3 control_radius, float pixel_angle, float fraction,
                        int min_iterations, int max_iterations, float normal_tolerance) {
    vec3 dr = abs(vec3(control_radius[1] - control_radius[0], control_radius[2] - control_radius[1], 0.0));
    float speed = 2.0 * (max(length(control[1] - control[0]), length(control[2] - control[1])) + max(dr.x, dr.y));
    vec3 centre = (control[0] + control[1] + control[2]) / 3.0;
    vec3 ar = abs(control_radius);
    float bound = max(max(length(control[0] - centre), length(control[1] - centre)), length(control[2] - centre)) + max(ar.x, max(ar.y, ar.z));
    float depth = max(length(centre - origin) - bound, ADAPTIVE_DEPTH_FLOOR * bound);
    float r_min = min(ar.x, min(ar.y, ar.z));
    return _adaptive_count(speed, depth, r_min, pixel_angle, fraction, min_iterations, max_iterations, normal_tolerance);
}

// Halvings for one ray (from `origin`) and one cubic piece.
int adaptive_iterations(vec3 origin, vec3 control[4], vec4 control_radius, float pixel_angle, float fraction,
                        int min_iterations, int max_iterations, float normal_tolerance) {
    float step = max(max(length(control[1] - control[0]), length(control[2] - control[1])), length(control[3] - control[2]));
    vec3 dr = abs(vec3(control_radius[1] - control_radius[0], control_radius[2] - control_radius[1], control_radius[3] - control_radius[2]));
    float speed = 3.0 * (step + max(dr.x, max(dr.y, dr.z)));
    vec3 centre = (control[0] + control[1] + control[2] + control[3]) / 4.0;
    vec4 ar = abs(control_radius);
    float reach = max(max(length(control[0] - centre), length(control[1] - centre)), max(length(control[2] - centre), length(control[3] - centre)));
    float bound = reach + max(max(ar.x, ar.y), max(ar.z, ar.w));
    float depth = max(length(centre - origin) - bound, ADAPTIVE_DEPTH_FLOOR * bound);
    float r_min = min(min(ar.x, ar.y), min(ar.z, ar.w));
    return _adaptive_count(speed, depth, r_min, pixel_angle, fraction, min_iterations, max_iterations, normal_tolerance);
}
