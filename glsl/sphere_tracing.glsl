// The `sphere_tracing` method: Hart (1996) sphere tracing against the distance to the tube.
//
// The twin of tubejax/methods/sphere_tracing.py: the same functions, names and order;
// constants SPHERE_TRACING_TOLERANCE, SPHERE_TRACING_CUBIC, SCALE_FLOOR, FAR from
// tubejax._constants (glsl_defines()). Read the Python module's docstring for the method.
// Differences forced by GLSL: JAX differentiates psi(t) = |P - p(t)| - r(t) with jax.grad,
// here its first two derivatives are written out (`psi_derivatives`); the piece is
// intersect.glsl's `vec4 qm[3]` (position xyz, radius w). Quadratic pieces only
// (CONTROL_POINTS 3); compiled with METHOD_SPHERE_TRACING only (intersect.glsl's `intersect`
// is not); the hit record is intersect.glsl's `hit_record`.
#include "intersect.glsl"

#if METHOD == METHOD_SPHERE_TRACING
// psi(t) = |P - p(t)| - r(t) for P = (px, 0, 0) on the ray, p and r in monomial form.
float psi(vec4 qm[3], float px, float t) {
    vec4 p = poly_eval(qm, t);
    return length(p.xyz - vec3(px, 0.0, 0.0)) - p.w;
}

// psi'(t) and psi''(t) (what jax.grad gives the JAX twin): with u = p - P, L = |u|,
// L' = u.u'/L, L'' = (u'.u' + u.u'')/L - (u.u')^2/L^3, r'' = 2 qm[2].w.
void psi_derivatives(vec4 qm[3], float px, float t, out float d1, out float d2) {
    vec4 p = poly_eval(qm, t);
    vec3 u = p.xyz - vec3(px, 0.0, 0.0);
    vec4 dp = 2.0 * qm[2] * t + qm[1];
    vec4 ddp = 2.0 * qm[2];
    float len = length(u);
    float udu = dot(u, dp.xyz);
    d1 = udu / len - dp.w;
    d2 = (dot(dp.xyz, dp.xyz) + dot(u, ddp.xyz)) / len - udu * udu / (len * len * len) - ddp.w;
}

// Parameters in [0, 1] where |P - p(t)|^2 is stationary (P = (px, 0, 0)), plus 0 and 1.
void closest_candidates(vec4 qm[3], float px, out float cand[5]) {
    vec3 u0 = qm[0].xyz - vec3(px, 0.0, 0.0);
    vec3 q1 = qm[1].xyz, q2 = qm[2].xyz;
    vec3 dq0 = q1, dq1 = 2.0 * q2;
    // (p - P) . p', degree 3.
    float w[4] = float[4](dot(u0, dq0), dot(u0, dq1) + dot(q1, dq0), dot(q1, dq1) + dot(q2, dq0), dot(q2, dq1));
    float lead = w[3];
    float big = max(max(max(abs(w[0]), abs(w[1])), max(abs(w[2]), abs(w[3]))), SCALE_FLOOR);
    float x[3];
    bool v[3];
    if (abs(lead) > SPHERE_TRACING_CUBIC * big) {
        cubic_roots(w[2] / lead, w[1] / lead, w[0] / lead, x, v);
    } else {
        float x2[2];
        bool v2[2];
        _quadratic_any(float[3](w[0], w[1], w[2]), x2, v2);
        x = float[3](x2[0], x2[1], x2[0]);
        v = bool[3](v2[0], v2[1], false);
    }
    for (int k = 0; k < 3; ++k) cand[k] = (v[k] && !isnan(x[k]) && !isinf(x[k])) ? clamp(x[k], 0.0, 1.0) : 0.0;
    cand[3] = 0.0;
    cand[4] = 1.0;
}

// `(D, t)`: distance estimate from (px, 0, 0) to the tube and the parameter that gives it:
// the best candidate, refined by one Newton step on psi' where psi is convex there.
void distance(vec4 qm[3], float px, out float dist, out float t) {
    float cand[5];
    closest_candidates(qm, px, cand);
    int k = 0;
    float best = psi(qm, px, cand[0]);
    for (int i = 1; i < 5; ++i) {
        float v = psi(qm, px, cand[i]);
        if (v < best) {
            best = v;
            k = i;
        }
    }
    float t0 = cand[k];
    float d1, curv;
    psi_derivatives(qm, px, t0, d1, curv);
    float t1 = curv > 0.0 ? clamp(t0 - d1 / curv, 0.0, 1.0) : t0;
    float v1 = psi(qm, px, t1);
    bool better = v1 < best;
    dist = better ? v1 : best;
    t = better ? t1 : t0;
}

// `tubejax.intersect` by sphere tracing (same inputs/outputs; `iterations` = marching steps),
// from where the ray enters the sub-segment's bounding sphere.
Hit intersect(vec3 origin, vec3 direction, vec3 control[3], vec3 control_radius, vec3 control_color[3],
              int iterations, float near) {
    vec4 q[3], qm[3];
    vec3 frame[3];
    float offset, scale;
    ray_space(origin, direction, control, control_radius, q, frame, offset, scale);
    bezier_to_monomial(q, qm);
    // Bounding sphere (the curve lies in its control points' hull).
    vec3 c = (q[0].xyz + q[1].xyz + q[2].xyz) / 3.0;
    float big_r = max(max(length(q[0].xyz - c), length(q[1].xyz - c)), length(q[2].xyz - c)) + max(abs(q[0].w), max(abs(q[1].w), abs(q[2].w)));
    float disc = big_r * big_r - c.y * c.y - c.z * c.z;
    float half_chord = sqrt(max(disc, 0.0));
    float x_out = c.x + half_chord;
    float near_n = (near - offset) / scale;
    float x = max(c.x - half_chord, near_n);
    float d, tt;
    distance(qm, x, d, tt);
    float sgn = d < 0.0 ? -1.0 : 1.0;
    // A ray missing the sphere is a miss whatever the steps give (JAX marches and drops them).
    if (disc > 0.0) {
        for (int i = 0; i < iterations; ++i) {
            distance(qm, x, d, tt);
            x = x <= x_out ? x + sgn * d : x;
        }
    }
    distance(qm, x, d, tt);
    float tol = SPHERE_TRACING_TOLERANCE * max(abs(q[0].w), max(abs(q[1].w), abs(q[2].w)));
    bool hit = (disc > 0.0) && (near_n <= x_out) && (x <= x_out) && (abs(d) < tol);
    return hit_record(qm, frame, offset, scale, hit ? x : FAR, tt, hit, control_color);
}
#endif
