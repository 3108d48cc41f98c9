// No more halvings than the pixel needs: an iteration count from the projected size.
//
// The twin of tubejax/methods/_adaptive.py's `adaptive_iterations` (read its docstring for
// the bound): the same formula, constants ADAPTIVE_DEPTH_FLOOR and SCALE_FLOOR from
// tubejax._constants (glsl_defines()). One body for both piece sizes (CONTROL_POINTS 3:
// quadratic sub-segments, 4: cubic segments; poly.glsl's `Radii`). JAX's
// `normal_tolerance=None` is a tolerance <= 0 here. Shaders built with `#define ADAPTIVE 1` (tubejax.methods.glsl_method_defines of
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

// Halvings for one ray (from `origin`) and one piece (CONTROL_POINTS control points).
int adaptive_iterations(vec3 origin, vec3 control[CONTROL_POINTS], Radii control_radius, float pixel_angle, float fraction,
                        int min_iterations, int max_iterations, float normal_tolerance) {
    float step = 0.0, dr = 0.0;
    vec3 centre = control[0];
    for (int k = 1; k < CONTROL_POINTS; ++k) {
        step = max(step, length(control[k] - control[k - 1]));
        dr = max(dr, abs(control_radius[k] - control_radius[k - 1]));
        centre += control[k];
    }
    float speed = float(CONTROL_POINTS - 1) * (step + dr);
    centre = centre / float(CONTROL_POINTS);
    float reach = 0.0, r_max = 0.0, r_min = abs(control_radius[0]);
    for (int k = 0; k < CONTROL_POINTS; ++k) {
        reach = max(reach, length(control[k] - centre));
        r_max = max(r_max, abs(control_radius[k]));
        r_min = min(r_min, abs(control_radius[k]));
    }
    float bound = reach + r_max;
    float depth = max(length(centre - origin) - bound, ADAPTIVE_DEPTH_FLOOR * bound);
    return _adaptive_count(speed, depth, r_min, pixel_angle, fraction, min_iterations, max_iterations, normal_tolerance);
}
