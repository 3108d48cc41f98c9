// Ray / tube piece intersection: one body for quadratic and cubic pieces that cannot miss a
// minimum of f (after the paper, Sect. 3.2).
//
// The twin of tubejax/_intersect.py (read its docstring for the outline and the guarantee):
// the same functions, in the same order, with the same names; the constants (FAR,
// SCALE_FLOOR, POLISH_STEPS, ...) are the #defines that tubejax._constants.glsl_defines()
// prepends. Sizes follow CONTROL_POINTS (3: quadratic sub-segments, 4: whole cubic segments;
// tubejax.methods.glsl_method_defines sets it with METHOD). Differences forced by GLSL:
// - A piece is `vec4 q[CONTROL_POINTS]` (position xyz, radius w: JAX's q and r), scalar
//   polynomials `float[POLY_SIZE]` with their degree (poly.glsl).
// - Where JAX computes every slot and masks (`jnp.where`), this file may skip the work whose
//   value is not selected; the selected values are the same.
// - The stages' parameters are #defines: `find_root` (roots.glsl) dispatches on METHOD,
//   `g_roots` uses quartic.glsl's closed form under METHOD_QUARTIC, and the strategy is
//   `chord_extremes` (JAX's `paper_extremes` is for the study, JAX only).
// - JAX's optional control_color is always given here: pass ones for none.
// METHOD_SPHERE_TRACING replaces `intersect` by sphere_tracing.glsl's.
#include "frame.glsl"
#include "roots.glsl"
#include "quartic.glsl"

#define G_DEGREE (2 * CONTROL_POINTS - 2)
#define P1_DEGREE (4 * CONTROL_POINTS - 6)
#define INTERVALS CONTROL_POINTS
// stationary_points: the roots of P1 and of P1', and the 2 of h'
#define CANDIDATES (2 * P1_DEGREE + 1)

struct Hit {
    bool hit;
    float distance;
    float t;
    vec3 normal;
    vec3 color;
};

// The piece in normalised ray space: world point
// p = origin + (offset + scale * q.x) d + scale * (q.y y + q.z z), radius scale * q.w.
void ray_space(vec3 origin, vec3 direction, vec3 control[CONTROL_POINTS], Radii control_radius,
               out vec4 q[CONTROL_POINTS], out vec3 frame[3], out float offset, out float scale) {
    ray_frame(direction, frame);
    vec3 d = frame[0];
    vec3 centre = vec3(0.0);
    for (int k = 0; k < CONTROL_POINTS; ++k) centre += control[k];
    centre = centre / float(CONTROL_POINTS);
    vec3 rel = centre - origin;
    offset = dot(rel, d);
    // Centre's ray-space coordinates with x measured from the foot point (x = 0 there).
    vec3 centre_rs = vec3(0.0, dot(rel, frame[1]), dot(rel, frame[2]));
    float m = 0.0;
    for (int k = 0; k < CONTROL_POINTS; ++k) {
        vec3 c = control[k] - centre;
        vec3 p = vec3(dot(c, frame[0]), dot(c, frame[1]), dot(c, frame[2])) + centre_rs;
        q[k] = vec4(p, control_radius[k]);
        m = max(m, max(abs(p.x), max(abs(p.y), abs(p.z))));
    }
    for (int k = 0; k < CONTROL_POINTS; ++k) m = max(m, abs(control_radius[k]));
    scale = max(m, SCALE_FLOOR);
    for (int k = 0; k < CONTROL_POINTS; ++k) q[k] = q[k] / scale;
}

// h(t) = x(t) (degree CONTROL_POINTS - 1) and g(t) = r^2 - y^2 - z^2 (degree G_DEGREE), ascending.
void g_coefficients(vec4 q[CONTROL_POINTS], out float h[POLY_SIZE], out float g[POLY_SIZE]) {
    vec4 m[CONTROL_POINTS];
    bezier_to_monomial(q, m);
    float y[POLY_SIZE], z[POLY_SIZE], r[POLY_SIZE];
    for (int k = 0; k < POLY_SIZE; ++k) {
        bool on = k < CONTROL_POINTS;
        h[k] = on ? m[min(k, CONTROL_POINTS - 1)].x : 0.0;
        y[k] = on ? m[min(k, CONTROL_POINTS - 1)].y : 0.0;
        z[k] = on ? m[min(k, CONTROL_POINTS - 1)].z : 0.0;
        r[k] = on ? m[min(k, CONTROL_POINTS - 1)].w : 0.0;
    }
    int n = CONTROL_POINTS - 1;
    float rr[POLY_SIZE] = poly_mul(r, n, r, n), yy[POLY_SIZE] = poly_mul(y, n, y, n), zz[POLY_SIZE] = poly_mul(z, n, z, n);
    for (int k = 0; k < POLY_SIZE; ++k) g[k] = rr[k] - yy[k] - zz[k];
}

// P1 = 4 h'^2 g - g'^2 (degree P1_DEGREE): 4 g f' e' on g > 0.
float[POLY_SIZE] p1_coefficients(float h[POLY_SIZE], float g[POLY_SIZE]) {
    float dh[POLY_SIZE] = poly_derivative(h), dg[POLY_SIZE] = poly_derivative(g);
    int n = CONTROL_POINTS - 1;
    float dh2[POLY_SIZE] = poly_mul(dh, n - 1, dh, n - 1);
    float a[POLY_SIZE] = poly_mul(dh2, 2 * n - 2, g, 2 * n), b[POLY_SIZE] = poly_mul(dg, 2 * n - 1, dg, 2 * n - 1);
    float p[POLY_SIZE];
    for (int k = 0; k < POLY_SIZE; ++k) p[k] = 4.0 * a[k] - b[k];
    return p;
}

// Roots of g in [0, 1] (G_DEGREE slots, ascending) and which slots hold one: the derivative
// cascade with g itself from the curve qm (JAX's `value`, `g_value`), or under METHOD_QUARTIC
// quartic.glsl's closed form (JAX's `g_solver`).
void g_roots(float g[POLY_SIZE], int iterations, vec4 qm[CONTROL_POINTS], out float roots[G_DEGREE], out bool valid[G_DEGREE]) {
#if METHOD == METHOD_QUARTIC
    closed_form_g_roots(g, iterations, roots, valid);
#else
    float r[2 * POLY_SIZE - 3];
    bool v[2 * POLY_SIZE - 3];
    poly_roots(g, G_DEGREE, iterations, 1, FUN_G, qm, r, v);
    for (int k = 0; k < G_DEGREE; ++k) {
        roots[k] = r[k];
        valid[k] = v[k];
    }
#endif
}

// The (at most INTERVALS) intervals of [0, 1] where g > 0: ends [0 if g(0) > 0] + roots +
// [1 if g(1) > 0] (g from the curve qm, JAX's `value`), consecutive pairs (stable compaction of the used ends to the front, then
// the unused ones, as the JAX argsort does).
void real_intervals(float g[POLY_SIZE], float roots[G_DEGREE], bool valid[G_DEGREE], vec4 qm[CONTROL_POINTS],
                    out float a[INTERVALS], out float b[INTERVALS], out bool a_open[INTERVALS], out bool b_open[INTERVALS], out bool ok[INTERVALS]) {
    float ends[G_DEGREE + 2];
    bool is_root[G_DEGREE + 2], use[G_DEGREE + 2];
    ends[0] = 0.0;
    is_root[0] = false;
    use[0] = g_value(qm, 0.0) > 0.0;
    for (int k = 0; k < G_DEGREE; ++k) {
        ends[k + 1] = roots[k];
        is_root[k + 1] = true;
        use[k + 1] = valid[k];
    }
    ends[G_DEGREE + 1] = 1.0;
    is_root[G_DEGREE + 1] = false;
    use[G_DEGREE + 1] = g_value(qm, 1.0) > 0.0;
    float e[G_DEGREE + 2];
    bool r[G_DEGREE + 2], u[G_DEGREE + 2];
    int n = 0;
    for (int pass = 0; pass < 2; ++pass) {
        for (int i = 0; i < G_DEGREE + 2; ++i) {
            if (use[i] == (pass == 0)) {
                e[n] = ends[i];
                r[n] = is_root[i];
                u[n] = use[i];
                ++n;
            }
        }
    }
    for (int k = 0; k < INTERVALS; ++k) {
        a[k] = e[2 * k];
        b[k] = e[2 * k + 1];
        a_open[k] = r[2 * k];
        b_open[k] = r[2 * k + 1];
        ok[k] = u[2 * k + 1];
    }
}

// Candidate parameters holding every stationary point of f and e: the slots of the roots of
// P1 (itself from the curve qm: JAX's `value`, `p1_value`) and of P1' (poly_roots, 2 levels),
// then the roots of h' (closed form; 1.0 where missing).
void stationary_points(float h[POLY_SIZE], float g[POLY_SIZE], int iterations, vec4 qm[CONTROL_POINTS], out float ts[CANDIDATES]) {
    float r[2 * POLY_SIZE - 3];
    bool v[2 * POLY_SIZE - 3];
    poly_roots(p1_coefficients(h, g), P1_DEGREE, iterations, 2, FUN_P1, qm, r, v);
    for (int k = 0; k < 2 * P1_DEGREE - 1; ++k) ts[k] = r[k];
    float dh[POLY_SIZE] = poly_derivative(h);
    quadratic_roots(dh[2], dh[1], dh[0], ts[2 * P1_DEGREE - 1], ts[2 * P1_DEGREE]);
}

// The chord of the sphere at t: entry f = x - sqrt(g), exit e = x + sqrt(g), g = r^2 - y^2 - z^2
// from the curve's monomial coefficients qm (f = e = x where g <= 0).
void chord(vec4 qm[CONTROL_POINTS], float t, out float f, out float e, out float gv) {
    float x = poly_eval(qm, t).x;
    gv = g_value(qm, t);
    float s = sqrt(max(gv, 0.0));
    f = x - s;
    e = x + s;
}

// The kernel's strategy: lo = min f, hi = max e per interval over its ends and the candidates
// inside it (g floored at 0: JAX's docstring), the first smallest in JAX's order (ends a, b,
// then the candidates, so an end hit has t = a or b exactly); lo = FAR, hi = -FAR for unused slots.
void chord_extremes(float h[POLY_SIZE], float g[POLY_SIZE], vec4 qm[CONTROL_POINTS], float a[INTERVALS], float b[INTERVALS], bool ok[INTERVALS],
                    int iterations, out float lo[INTERVALS], out float t_lo[INTERVALS], out float hi[INTERVALS], out float t_hi[INTERVALS]) {
    for (int i = 0; i < INTERVALS; ++i) {
        float ga, gb;
        chord(qm, a[i], lo[i], hi[i], ga);
        t_lo[i] = a[i];
        t_hi[i] = a[i];
        float fb, eb;
        chord(qm, b[i], fb, eb, gb);
        if (fb < lo[i]) { lo[i] = fb; t_lo[i] = b[i]; }
        if (eb > hi[i]) { hi[i] = eb; t_hi[i] = b[i]; }
    }
    // Each candidate to the interval holding it (the intervals are disjoint, so at most one;
    // ties to the first, as JAX's argmin over the candidates in order).
    float ts[CANDIDATES];
    stationary_points(h, g, iterations, qm, ts);
    for (int c = 0; c < CANDIDATES; ++c) {
        float f, e, gv;
        chord(qm, ts[c], f, e, gv);
        for (int i = 0; i < INTERVALS; ++i) {
            bool in_interval = ts[c] >= a[i] && ts[c] <= b[i];
            if (in_interval && f < lo[i]) { lo[i] = f; t_lo[i] = ts[c]; }
            if (in_interval && e > hi[i]) { hi[i] = e; t_hi[i] = ts[c]; }
        }
    }
    for (int i = 0; i < INTERVALS; ++i) {
        if (!ok[i]) {
            lo[i] = FAR;
            hi[i] = -FAR;
        }
    }
}

// First boundary beyond near_n of the union of the intervals [lo_i, hi_i]: the exit of the
// piece of the union that holds near_n (lo_i <= near_n < hi_i; one merging pass per interval),
// else the nearest entry lo_i > near_n; x = FAR on a miss, k the interval giving the hit.
void union_hit(float lo[INTERVALS], float t_lo[INTERVALS], float hi[INTERVALS], float t_hi[INTERVALS], float near_n,
               out float x, out float t, out int k, out bool exits) {
    float reach = near_n, t_reach = 0.0;
    int k_reach = 0;
    for (int pass = 0; pass < INTERVALS; ++pass) {
        int best = -1;
        for (int i = 0; i < INTERVALS; ++i)
            if (lo[i] <= reach && hi[i] > reach && (best < 0 || hi[i] > hi[best])) best = i;
        if (best >= 0) {
            reach = hi[best];
            t_reach = t_hi[best];
            k_reach = best;
        }
    }
    k = 0;
    for (int i = 1; i < INTERVALS; ++i)
        if ((lo[i] > near_n ? lo[i] : FAR) < (lo[k] > near_n ? lo[k] : FAR)) k = i;
    exits = reach > near_n;
    x = exits ? reach : (lo[k] > near_n ? lo[k] : FAR);
    t = exits ? t_reach : t_lo[k];
    k = exits ? k_reach : k;
}

// One Newton step on the curve parameter of a chord end at a stationary point (JAX's
// docstring): F(t) = (x - p_x) p_x' - p_y p_y' - p_z p_z' + r r' at fixed x; the new chord end
// on the same side (entry, or exit where `exits`) and g there (-1 where F' = 0).
void polish(vec4 qm[CONTROL_POINTS], float x, float t, bool exits, out float x1, out float t1, out float g1) {
    vec4 d1[CONTROL_POINTS], d2[CONTROL_POINTS];
    poly_derivative(qm, d1);
    poly_derivative(d1, d2);
    vec4 p = poly_eval(qm, t), dp = poly_eval(d1, t), ddp = poly_eval(d2, t);
    vec3 u = vec3(x - p.x, -p.y, -p.z);  // X - p(t)
    float fun = dot(u, dp.xyz) + p.w * dp.w;
    float slope = -dot(dp.xyz, dp.xyz) + dot(u, ddp.xyz) + dp.w * dp.w + p.w * ddp.w;
    t1 = t - fun / (slope != 0.0 ? slope : 1.0);
    float f1, e1;
    chord(qm, t1, f1, e1, g1);
    x1 = exits ? e1 : f1;
    g1 = slope != 0.0 ? g1 : -1.0;
}

// The hit after POLISH_STEPS `polish` steps, each kept where it stays in the hit's interval
// [a, b], lands on g > 0 and does not worsen the value beyond POLISH_SLACK ulps (an entry
// stays beyond near_n), unless
// the hit was not on the tube (g <= 0 there); a closed-end hit (t = 0 or 1) is left alone.
void polish_hit(vec4 qm[CONTROL_POINTS], inout float x, inout float t, bool exits, float a, float b, float near_n) {
    if (!(t > 0.0 && t < 1.0 && x < FAR)) return;
    for (int i = 0; i < POLISH_STEPS; ++i) {
        float x1, t1, g1;
        polish(qm, x, t, exits, x1, t1, g1);
        float slack = float(POLISH_SLACK) * EPS32 * (1.0 + abs(x));  // rounding of x at a flat extremum
        bool better = (exits ? x1 >= x - slack : (x1 <= x + slack && x1 > near_n)) || g_value(qm, t) <= 0.0;
        if (t1 >= a && t1 <= b && g1 > 0.0 && better) {
            x = x1;
            t = t1;
        }
    }
}

// The Hit from the normalised ray parameter x and curve parameter t: normal = ray point
// (x, 0, 0) minus curve point in ray space, rotated back to world; colour from its spline.
Hit hit_record(vec4 qm[CONTROL_POINTS], vec3 frame[3], float offset, float scale, float x, float t, bool hit, vec3 control_color[CONTROL_POINTS]) {
    vec4 pc = poly_eval(qm, t);
    vec3 n_rs = vec3(x - pc.x, -pc.y, -pc.z);
    float n_len = length(n_rs);
    // A hit on the centre curve itself (a tube thinner than float32 resolves there) has no
    // radial direction: its normal faces the ray.
    vec3 nn = n_len > 0.0 ? n_rs / n_len : vec3(-1.0, 0.0, 0.0);
    vec3 normal = hit ? nn.x * frame[0] + nn.y * frame[1] + nn.z * frame[2] : vec3(0.0);
    vec4 cb[CONTROL_POINTS], cm[CONTROL_POINTS];
    for (int k = 0; k < CONTROL_POINTS; ++k) cb[k] = vec4(control_color[k], 0.0);
    bezier_to_monomial(cb, cm);
    vec3 color = poly_eval(cm, t).xyz;
    return Hit(hit, hit ? offset + scale * x : FAR, hit ? t : 0.0, normal, hit ? color : vec3(0.0));
}

// Nearest intersection beyond `near` of one ray with one tube piece (CONTROL_POINTS Bezier
// control points); `distance` along the unit direction; a ray whose point at `near` lies
// inside the piece hits where it leaves the union of the piece's chords.
#if METHOD != METHOD_SPHERE_TRACING  // sphere_tracing.glsl has its own
Hit intersect(vec3 origin, vec3 direction, vec3 control[CONTROL_POINTS], Radii control_radius, vec3 control_color[CONTROL_POINTS],
              int iterations, float near) {
    vec4 q[CONTROL_POINTS], qm[CONTROL_POINTS];
    vec3 frame[3];
    float offset, scale;
    ray_space(origin, direction, control, control_radius, q, frame, offset, scale);
    bezier_to_monomial(q, qm);
    float h[POLY_SIZE], g[POLY_SIZE];
    g_coefficients(q, h, g);
    float roots[G_DEGREE];
    bool valid[G_DEGREE];
    g_roots(g, iterations, qm, roots, valid);
    float a[INTERVALS], b[INTERVALS];
    bool a_open[INTERVALS], b_open[INTERVALS], ok[INTERVALS];
    real_intervals(g, roots, valid, qm, a, b, a_open, b_open, ok);
    // No interval (they are compacted to the front): the miss that the rest would return,
    // without its searches (JAX computes them and gets the same record).
    if (!ok[0]) return Hit(false, FAR, 0.0, vec3(0.0), vec3(0.0));
    float lo[INTERVALS], t_lo[INTERVALS], hi[INTERVALS], t_hi[INTERVALS];
    chord_extremes(h, g, qm, a, b, ok, iterations, lo, t_lo, hi, t_hi);
    float near_n = (near - offset) / scale;
    float x, t;
    int k;
    bool exits;
    union_hit(lo, t_lo, hi, t_hi, near_n, x, t, k, exits);
    polish_hit(qm, x, t, exits, a[k], b[k], near_n);
    return hit_record(qm, frame, offset, scale, x, t, x < FAR, control_color);
}
#endif
