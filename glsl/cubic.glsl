// The `cubic` method: ray / whole cubic Bezier tube segment, without the quadratic split.
//
// The twin of tubejax/methods/cubic.py, i.e. tubejax/methods/_poly.py at degree 3: the same
// functions and names as intersect.glsl (overloads for 4 control points), h cubic and g of
// degree 6, so the paper's derivative chain runs one level deeper: g'''' in closed form, then
// g''', g'', g', g by bisection between consecutive roots of the one above, up to 4 intervals
// where g > 0, each minimised as in the paper (f''' -> f'' -> f'; on an interval closed at
// both ends also by sampling f', `sampled_minimum`, as in intersect.glsl). Root searches are
// bisections (the JAX method's default root finder). Differences forced by GLSL as in
// intersect.glsl; the polynomials of the chain are zero-padded to 7 coefficients (Horner on
// the padded array gives the same value) so one loop searches every level.
#include "intersect.glsl"

// Cubic Bezier control points -> ascending monomial coefficients (per axis, and scalar).
void bezier_to_monomial(vec3 b[4], out vec3 m[4]) {
    m[0] = b[0];
    m[1] = 3.0 * (b[1] - b[0]);
    m[2] = 3.0 * (b[0] - 2.0 * b[1] + b[2]);
    m[3] = b[3] - b[0] + 3.0 * (b[1] - b[2]);
}
vec4 bezier_to_monomial(vec4 b) {
    return vec4(b[0], 3.0 * (b[1] - b[0]), 3.0 * (b[0] - 2.0 * b[1] + b[2]), b[3] - b[0] + 3.0 * (b[1] - b[2]));
}

// Control points in normalised ray space (see intersect.glsl's `ray_space`), 4 control points.
void ray_space(vec3 origin, vec3 direction, vec3 control[4], vec4 control_radius,
               out vec3 q[4], out vec4 r, out vec3 frame[3], out float offset, out float scale) {
    ray_frame(direction, frame);
    vec3 d = frame[0];
    vec3 centre = (control[0] + control[1] + control[2] + control[3]) / 4.0;
    vec3 rel = centre - origin;
    offset = dot(rel, d);
    vec3 centre_rs = vec3(0.0, dot(rel, frame[1]), dot(rel, frame[2]));
    float m = 0.0;
    for (int k = 0; k < 4; ++k) {
        vec3 c = control[k] - centre;
        q[k] = vec3(dot(c, frame[0]), dot(c, frame[1]), dot(c, frame[2])) + centre_rs;
        vec3 aq = abs(q[k]);
        m = max(m, max(aq.x, max(aq.y, aq.z)));
    }
    vec4 ar = abs(control_radius);
    scale = max(max(m, max(max(ar.x, ar.y), max(ar.z, ar.w))), SCALE_FLOOR);
    for (int k = 0; k < 4; ++k) q[k] = q[k] / scale;
    r = control_radius / scale;
}

// Product of two cubics (ascending coefficients) -> degree 6.
float[7] poly_mul(vec4 a, vec4 b) {
    float c[7];
    for (int k = 0; k < 7; ++k) c[k] = 0.0;
    for (int i = 0; i < 4; ++i)
        for (int j = 0; j < 4; ++j) c[i + j] += a[i] * b[j];
    return c;
}

// h(t) = x(t) (4 coefficients) and g(t) = r^2 - y^2 - z^2 (7 coefficients), ascending.
void g_coefficients(vec3 q[4], vec4 r, out float h[4], out float g[7]) {
    vec3 m[4];
    bezier_to_monomial(q, m);
    vec4 rm = bezier_to_monomial(r);
    h = float[4](m[0].x, m[1].x, m[2].x, m[3].x);
    vec4 y = vec4(m[0].y, m[1].y, m[2].y, m[3].y);
    vec4 z = vec4(m[0].z, m[1].z, m[2].z, m[3].z);
    float[7] rr = poly_mul(rm, rm);
    float[7] yy = poly_mul(y, y);
    float[7] zz = poly_mul(z, z);
    for (int k = 0; k < 7; ++k) g[k] = rr[k] - yy[k] - zz[k];
}

float poly_eval(float c[6], float t) { return ((((c[5] * t + c[4]) * t + c[3]) * t + c[2]) * t + c[1]) * t + c[0]; }
float poly_eval(float c[7], float t) { return (((((c[6] * t + c[5]) * t + c[4]) * t + c[3]) * t + c[2]) * t + c[1]) * t + c[0]; }
vec3 poly_eval(vec3 c[4], float t) { return ((c[3] * t + c[2]) * t + c[1]) * t + c[0]; }
float[6] poly_derivative(float c[7]) { return float[6](c[1], 2.0 * c[2], 3.0 * c[3], 4.0 * c[4], 5.0 * c[5], 6.0 * c[6]); }
float[5] poly_derivative(float c[6]) { return float[5](c[1], 2.0 * c[2], 3.0 * c[3], 4.0 * c[4], 5.0 * c[5]); }

// k-th derivative (k <= 3) of f = hsign * h - sqrt(g) at t, g floored (g_floor); h cubic.
float f_derivative(float h[4], float g[7], float t, int order, float hsign) {
    float g0 = max(poly_eval(g, t), g_floor());
    float s = sqrt(g0);
    float dh[3] = poly_derivative(h);
    float dg[6] = poly_derivative(g);
    if (order == 0) return hsign * poly_eval(h, t) - s;
    float g1 = poly_eval(dg, t);
    if (order == 1) return hsign * poly_eval(dh, t) - g1 / (2.0 * s);
    float d2h[2] = poly_derivative(dh);
    float d2g[5] = poly_derivative(dg);
    float g2 = poly_eval(d2g, t);
    if (order == 2) return hsign * poly_eval(d2h, t) - g2 / (2.0 * s) + g1 * g1 / (4.0 * g0 * s);
    float g3 = poly_eval(poly_derivative(d2g), t);
    float h3 = d2h[1];
    return hsign * h3 - g3 / (2.0 * s) + 3.0 * g1 * g2 / (4.0 * g0 * s) - 3.0 * g1 * g1 * g1 / (8.0 * g0 * g0 * s);
}

// The function a root search runs on (as intersect.glsl's `Fun`, one degree up): order < 0:
// the polynomial c (zero-padded to 7 coefficients); order 0..3: f_derivative(h, c, t, order, hsign).
struct Fun3 {
    int order;
    float c[7];
    float h[4];
    float hsign;
};
Fun3 fun3_poly(float c[7]) { return Fun3(-1, c, float[4](0.0, 0.0, 0.0, 0.0), 1.0); }
Fun3 fun3_f(float h[4], float g[7], int order, float hsign) { return Fun3(order, g, h, hsign); }
float fun_eval(Fun3 fun, float t) {
    return fun.order < 0 ? poly_eval(fun.c, t) : f_derivative(fun.h, fun.c, t, fun.order, fun.hsign);
}

// Bisection (as intersect.glsl's `bisection_root`) on a `Fun3`.
float bisect(Fun3 fun, float lo, float hi, bool lo_positive, int iterations) {
    for (int i = 0; i < iterations; ++i) {
        float mid = 0.5 * (lo + hi);
        bool same = (fun_eval(fun, mid) > 0.0) == lo_positive;
        lo = same ? mid : lo;
        hi = same ? hi : mid;
    }
    return 0.5 * (lo + hi);
}

// Roots in [0, 1] of g (degree 6; 6 slots, ascending) and which slots hold a root: the
// quadratic g'''' in closed form, then each lower derivative searched between consecutive
// roots of the one above. A slot without a root holds its piece's right end, so the knots
// stay sorted.
void poly_roots(float g[7], int iterations, out float roots[6], out bool valid[6]) {
    float d1[6] = poly_derivative(g);
    float d2[5] = poly_derivative(d1);
    float d3[4] = poly_derivative(d2);
    float d4[3] = poly_derivative(d3);
    // The levels above the quadratic, lowest degree first, zero-padded to 7 coefficients.
    float levels[4][7];
    levels[0] = float[7](d3[0], d3[1], d3[2], d3[3], 0.0, 0.0, 0.0);
    levels[1] = float[7](d2[0], d2[1], d2[2], d2[3], d2[4], 0.0, 0.0);
    levels[2] = float[7](d1[0], d1[1], d1[2], d1[3], d1[4], d1[5], 0.0);
    levels[3] = g;
    float s1, s2;
    quadratic_roots(d4[2], d4[1], d4[0], s1, s2);
    float knots[7];
    knots[0] = 0.0;
    knots[1] = s1;
    knots[2] = s2;
    knots[3] = 1.0;
    for (int depth = 0; depth < 4; ++depth) {
        int pieces = depth + 3;  // level of degree depth + 3 between depth + 4 knots
        float p[7] = levels[depth];
        float next[7];
        next[0] = 0.0;
        for (int k = 0; k < pieces; ++k) {
            float a = knots[k], b = knots[k + 1];
            bool pa = poly_eval(p, a) > 0.0;
            bool change = pa != (poly_eval(p, b) > 0.0);
            bool ok = change && (b > a);
            float found = ok ? bisect(fun3_poly(p), a, b, pa, iterations) : b;
            next[k + 1] = found;
            if (depth == 3) {
                roots[k] = found;
                valid[k] = ok;
            }
        }
        next[pieces + 1] = 1.0;
        knots = next;
    }
}

// The (at most 4) intervals of [0, 1] where g > 0 (as intersect.glsl's `real_intervals`).
void real_intervals(float g[7], float roots[6], bool valid[6],
                    out float a[4], out float b[4], out bool a_open[4], out bool b_open[4], out bool ok[4]) {
    float ends[8] = float[8](0.0, roots[0], roots[1], roots[2], roots[3], roots[4], roots[5], 1.0);
    bool is_root[8] = bool[8](false, true, true, true, true, true, true, false);
    bool use[8] = bool[8](poly_eval(g, 0.0) > 0.0, valid[0], valid[1], valid[2], valid[3], valid[4], valid[5], poly_eval(g, 1.0) > 0.0);
    float e[8];
    bool r[8], u[8];
    int n = 0;
    for (int pass = 0; pass < 2; ++pass) {
        for (int i = 0; i < 8; ++i) {
            if (use[i] == (pass == 0)) {
                e[n] = ends[i];
                r[n] = is_root[i];
                u[n] = use[i];
                ++n;
            }
        }
    }
    for (int k = 0; k < 4; ++k) {
        a[k] = e[2 * k];
        b[k] = e[2 * k + 1];
        a_open[k] = r[2 * k];
        b_open[k] = r[2 * k + 1];
        ok[k] = u[2 * k + 1];
    }
}

bool _end_positive(float h[4], float g[7], float t, bool is_open, int order, bool left, float hsign) {
    bool limit = left ? (order == 2) : true;
    return is_open ? limit : (f_derivative(h, g, t, order, hsign) > 0.0);
}

// The paper's scheme alone (intersect.glsl's `paper_minimum`, h cubic).
void paper_minimum(float h[4], float g[7], float a, float b, bool a_open, bool b_open, int iterations,
                   float hsign, out float value, out float t) {
    bool p3a = _end_positive(h, g, a, a_open, 3, true, hsign);
    bool p3b = _end_positive(h, g, b, b_open, 3, false, hsign);
    float t3 = (p3a != p3b) ? bisect(fun3_f(h, g, 3, hsign), a, b, p3a, iterations) : b;
    bool t3_open = (p3a != p3b) ? false : b_open;

    bool p2a = _end_positive(h, g, a, a_open, 2, true, hsign);
    bool p2m = _end_positive(h, g, t3, t3_open, 2, false, hsign);
    bool p2b = _end_positive(h, g, b, b_open, 2, false, hsign);
    float r1 = (p2a != p2m) ? bisect(fun3_f(h, g, 2, hsign), a, t3, p2a, iterations) : a;
    float r2 = (p2m != p2b) ? bisect(fun3_f(h, g, 2, hsign), t3, b, p2m, iterations) : b;

    float knots[4] = float[4](a, r1, r2, b);
    bool is_open[4] = bool[4](a_open, false, false, b_open);
    bool p1[4];
    for (int k = 0; k < 4; ++k) p1[k] = _end_positive(h, g, knots[k], is_open[k], 1, k == 0, hsign);
    bool rising[3];
    for (int k = 0; k < 3; ++k) rising[k] = !p1[k] && p1[k + 1] && (knots[k + 1] > knots[k]);
    int first = rising[0] ? 0 : (rising[1] ? 1 : 2);
    int last = rising[2] ? 2 : (rising[1] ? 1 : 0);
    float cand_t[4];
    bool cand_ok[4];
    cand_t[0] = rising[first] ? bisect(fun3_f(h, g, 1, hsign), knots[first], knots[first + 1], false, iterations) : knots[first];
    cand_ok[0] = rising[first];
    cand_t[1] = (last == first) ? cand_t[0]
              : (rising[last] ? bisect(fun3_f(h, g, 1, hsign), knots[last], knots[last + 1], false, iterations) : knots[last]);
    cand_ok[1] = rising[last];
    cand_t[2] = a;
    cand_ok[2] = !a_open;
    cand_t[3] = b;
    cand_ok[3] = !b_open;
    value = FAR;
    t = cand_t[0];
    for (int k = 0; k < 4; ++k) {
        float f = cand_ok[k] ? f_derivative(h, g, cand_t[k], 0, hsign) : FAR;
        if (k == 0 || f < value) {
            value = f;
            t = cand_t[k];
        }
    }
}

// Without the root-count claims (intersect.glsl's `sampled_minimum`, h cubic).
void sampled_minimum(float h[4], float g[7], float a, float b, int iterations, float hsign, out float value, out float t) {
    float ts[CLOSED_SAMPLES + 1];
    bool up[CLOSED_SAMPLES + 1];
    for (int k = 0; k <= CLOSED_SAMPLES; ++k) {
        ts[k] = a + (b - a) * (float(k) / float(CLOSED_SAMPLES));
        up[k] = f_derivative(h, g, ts[k], 1, hsign) > 0.0;
    }
    int first = CLOSED_SAMPLES - 1, last = 0;
    bool any_rise = false;
    for (int k = CLOSED_SAMPLES - 1; k >= 0; --k) if (!up[k] && up[k + 1]) first = k;
    for (int k = 0; k < CLOSED_SAMPLES; ++k) if (!up[k] && up[k + 1]) { last = k; any_rise = true; }
    value = FAR;
    t = ts[first];
    if (any_rise) {
        t = bisect(fun3_f(h, g, 1, hsign), ts[first], ts[first + 1], false, iterations);
        value = f_derivative(h, g, t, 0, hsign);
        float t2 = (last == first) ? t : bisect(fun3_f(h, g, 1, hsign), ts[last], ts[last + 1], false, iterations);
        float f2 = f_derivative(h, g, t2, 0, hsign);
        if (f2 < value) {
            value = f2;
            t = t2;
        }
    }
    for (int k = 0; k <= CLOSED_SAMPLES; ++k) {
        float f = f_derivative(h, g, ts[k], 0, hsign);
        if (f < value) {
            value = f;
            t = ts[k];
        }
    }
}

// Minimum of f = hsign*h - sqrt(g) over [a, b] (intersect.glsl's `interval_minimum`, h cubic):
// `paper_minimum`, and on an interval closed at both ends the smaller of it and `sampled_minimum`.
void interval_minimum(float h[4], float g[7], float a, float b, bool a_open, bool b_open, int iterations,
                      float hsign, out float value, out float t) {
    paper_minimum(h, g, a, b, a_open, b_open, iterations, hsign, value, t);
    if (!a_open && !b_open) {
        float s_value, s_t;
        sampled_minimum(h, g, a, b, iterations, hsign, s_value, s_t);
        if (s_value < value) {
            value = s_value;
            t = s_t;
        }
    }
}

// The ray parameter of the hit at curve parameter tt from g in factored form (_poly.py's
// `refine_distance`): r(t)^2 - y(t)^2 - z(t)^2 does not cancel like g's degree-6 coefficients,
// and x = h -/+ sqrt(g) is stationary in t at the hit; the sign of the entry or exit found.
float refine_distance(vec3 q[4], vec4 r, float x, float tt) {
    vec3 qm[4];
    bezier_to_monomial(q, qm);
    vec4 rm = bezier_to_monomial(r);
    vec3 p = poly_eval(qm, tt);
    float rr = poly_eval(float[4](rm[0], rm[1], rm[2], rm[3]), tt);
    float gv = rr * rr - p.y * p.y - p.z * p.z;
    float s = sqrt(max(gv, 0.0));
    float entry = p.x - s, exit_ = p.x + s;
    float refined = abs(entry - x) <= abs(exit_ - x) ? entry : exit_;
    return gv > 0.0 ? refined : x;  // t rounded out of the tube: keep the search's value
}

// Nearest intersection beyond `near` of one ray with one cubic Bezier tube segment
// (tubejax.methods.cubic.intersect); `t` is the segment's own parameter.
Hit intersect(vec3 origin, vec3 direction, vec3 control[4], vec4 control_radius, vec3 control_color[4],
              int iterations, float near) {
    vec3 q[4], frame[3];
    vec4 r;
    float offset, scale;
    ray_space(origin, direction, control, control_radius, q, r, frame, offset, scale);
    float h[4], g[7];
    g_coefficients(q, r, h, g);
    float roots[6];
    bool valid[6];
    poly_roots(g, iterations, roots, valid);
    float a[4], b[4];
    bool a_open[4], b_open[4], ok[4];
    real_intervals(g, roots, valid, a, b, a_open, b_open, ok);

    // `nearest` of _poly.py.
    float near_n = (near - offset) / scale;
    float front[4], t_front[4], x[4];
    bool behind[4];
    for (int i = 0; i < 4; ++i) {
        front[i] = FAR;
        t_front[i] = 0.0;
        if (ok[i]) interval_minimum(h, g, a[i], b[i], a_open[i], b_open[i], iterations, 1.0, front[i], t_front[i]);
        bool use_front = ok[i] && (front[i] > near_n);
        x[i] = use_front ? front[i] : FAR;
        behind[i] = ok[i] && !use_front;
    }
    int j = 0;
    float best_behind = behind[0] ? front[0] : -FAR;
    for (int i = 1; i < 4; ++i) {
        float v = behind[i] ? front[i] : -FAR;
        if (v > best_behind) {
            best_behind = v;
            j = i;
        }
    }
    float back = -FAR, t_back = 0.0;
    if (behind[j]) {
        interval_minimum(h, g, a[j], b[j], a_open[j], b_open[j], iterations, -1.0, back, t_back);
        back = -back;
    }
    bool use_back = behind[j] && (back > near_n);
    int k = 0;
    for (int i = 1; i < 4; ++i) if (x[i] < x[k]) k = i;
    bool take_back = use_back && (back < x[k]);
    float xx = take_back ? back : x[k];
    float tt = take_back ? t_back : t_front[k];
    bool hit = xx < FAR;
    if (hit) xx = refine_distance(q, r, xx, tt);

    // `finish` of _poly.py: normal in ray space, rotated back to world; colour on the cubic.
    vec3 qm[4];
    bezier_to_monomial(q, qm);
    vec3 pc = poly_eval(qm, tt);
    vec3 n_rs = vec3(xx - pc.x, -pc.y, -pc.z);
    float n_len = length(n_rs);
    vec3 nn = n_rs / (n_len > 0.0 ? n_len : 1.0);
    vec3 normal = (hit && n_len > 0.0) ? nn.x * frame[0] + nn.y * frame[1] + nn.z * frame[2] : vec3(0.0);
    vec3 cm[4];
    bezier_to_monomial(control_color, cm);
    vec3 color = poly_eval(cm, tt);
    return Hit(hit, hit ? offset + scale * xx : FAR, hit ? tt : 0.0, normal, hit ? color : vec3(0.0));
}
