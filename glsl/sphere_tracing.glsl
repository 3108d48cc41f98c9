// The `sphere_tracing` method: Hart (1996) sphere tracing against the distance to the tube.
//
// The twin of tubejax/methods/sphere_tracing.py: the same functions, names and order;
// constants SPHERE_TRACING_TOLERANCE, SPHERE_TRACING_CUBIC, SCALE_FLOOR, FAR from
// tubejax._constants (glsl_defines()). Read the Python module's docstring for the method.
// Differences forced by GLSL: JAX differentiates psi(t) = |P - p(t)| - r(t) with jax.grad,
// here its first two derivatives are written out (`psi_derivatives`); `finish` is
// _poly.py's. Compiled with METHOD_SPHERE_TRACING only (intersect.glsl's `intersect` is not).
// intersect.glsl brings quartic.glsl's `cubic_roots` and `_quadratic_any`.
#include "intersect.glsl"

#if METHOD == METHOD_SPHERE_TRACING
// psi(t) = |P - p(t)| - r(t) for P = (px, 0, 0) on the ray, p and r in monomial form.
float psi(vec3 qm[3], vec3 rm, float px, float t) {
    vec3 u = poly_eval(qm, t) - vec3(px, 0.0, 0.0);
    return length(u) - ((rm[2] * t + rm[1]) * t + rm[0]);
}

// psi'(t) and psi''(t) (what jax.grad gives the JAX twin): with u = p - P, L = |u|,
// L' = u.u'/L, L'' = (u'.u' + u.u'')/L - (u.u')^2/L^3, r'' = 2 rm[2].
void psi_derivatives(vec3 qm[3], vec3 rm, float px, float t, out float d1, out float d2) {
    vec3 u = poly_eval(qm, t) - vec3(px, 0.0, 0.0);
    vec3 du = 2.0 * qm[2] * t + qm[1];
    vec3 d2u = 2.0 * qm[2];
    float len = length(u);
    float udu = dot(u, du);
    d1 = udu / len - (2.0 * rm[2] * t + rm[1]);
    d2 = (dot(du, du) + dot(u, d2u)) / len - udu * udu / (len * len * len) - 2.0 * rm[2];
}

// Parameters in [0, 1] where |P - p(t)|^2 is stationary (P = (px, 0, 0)), plus 0 and 1.
void closest_candidates(vec3 qm[3], float px, out float cand[5]) {
    vec3 u0 = qm[0] - vec3(px, 0.0, 0.0);
    vec3 dq0 = qm[1], dq1 = 2.0 * qm[2];
    // (p - P) . p', degree 3.
    float w[4] = float[4](dot(u0, dq0), dot(u0, dq1) + dot(qm[1], dq0), dot(qm[1], dq1) + dot(qm[2], dq0), dot(qm[2], dq1));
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
void distance(vec3 qm[3], vec3 rm, float px, out float dist, out float t) {
    float cand[5];
    closest_candidates(qm, px, cand);
    int k = 0;
    float best = psi(qm, rm, px, cand[0]);
    for (int i = 1; i < 5; ++i) {
        float v = psi(qm, rm, px, cand[i]);
        if (v < best) {
            best = v;
            k = i;
        }
    }
    float t0 = cand[k];
    float d1, curv;
    psi_derivatives(qm, rm, px, t0, d1, curv);
    float t1 = curv > 0.0 ? clamp(t0 - d1 / curv, 0.0, 1.0) : t0;
    float v1 = psi(qm, rm, px, t1);
    bool better = v1 < best;
    dist = better ? v1 : best;
    t = better ? t1 : t0;
}

// Hit record from the normalised ray parameter x and curve parameter tt (_poly.py's `finish`).
Hit finish(vec3 q[3], vec3 frame[3], float offset, float scale, float x, float tt, bool hit, vec3 control_color[3]) {
    vec3 qm[3];
    bezier_to_monomial(q, qm);
    vec3 pc = poly_eval(qm, tt);
    vec3 n_rs = vec3(x - pc.x, -pc.y, -pc.z);
    float n_len = length(n_rs);
    vec3 nn = n_rs / (n_len > 0.0 ? n_len : 1.0);
    vec3 normal = (hit && n_len > 0.0) ? nn.x * frame[0] + nn.y * frame[1] + nn.z * frame[2] : vec3(0.0);
    vec3 cm[3];
    bezier_to_monomial(control_color, cm);
    vec3 color = poly_eval(cm, tt);
    return Hit(hit, hit ? offset + scale * x : FAR, hit ? tt : 0.0, normal, hit ? color : vec3(0.0));
}

// `tubejax.intersect` by sphere tracing (same inputs/outputs; `iterations` = marching steps),
// from where the ray enters the sub-segment's bounding sphere.
Hit intersect(vec3 origin, vec3 direction, vec3 control[3], vec3 control_radius, vec3 control_color[3],
              int iterations, float near) {
    vec3 q[3], r, frame[3];
    float offset, scale;
    ray_space(origin, direction, control, control_radius, q, r, frame, offset, scale);
    vec3 qm[3];
    bezier_to_monomial(q, qm);
    vec3 rm = bezier_to_monomial(r);
    // Bounding sphere (the curve lies in its control points' hull).
    vec3 c = (q[0] + q[1] + q[2]) / 3.0;
    vec3 ar = abs(r);
    float big_r = max(max(length(q[0] - c), length(q[1] - c)), length(q[2] - c)) + max(ar.x, max(ar.y, ar.z));
    float disc = big_r * big_r - c.y * c.y - c.z * c.z;
    float half_chord = sqrt(max(disc, 0.0));
    float x_out = c.x + half_chord;
    float near_n = (near - offset) / scale;
    float x = max(c.x - half_chord, near_n);
    float d, tt;
    distance(qm, rm, x, d, tt);
    float sgn = d < 0.0 ? -1.0 : 1.0;
    // A ray missing the sphere is a miss whatever the steps give (JAX marches and drops them).
    if (disc > 0.0) {
        for (int i = 0; i < iterations; ++i) {
            distance(qm, rm, x, d, tt);
            x = x <= x_out ? x + sgn * d : x;
        }
    }
    distance(qm, rm, x, d, tt);
    float tol = SPHERE_TRACING_TOLERANCE * max(ar.x, max(ar.y, ar.z));
    bool hit = (disc > 0.0) && (near_n <= x_out) && (x <= x_out) && (abs(d) < tol);
    return finish(q, frame, offset, scale, hit ? x : FAR, tt, hit, control_color);
}
#endif
