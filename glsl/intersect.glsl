// Ray / quadratic tube sub-segment intersection, as in the paper (Sect. 3.2).
//
// The twin of tubejax/_intersect.py: the same functions, in the same order, with the same
// names; the constants (G_FLOOR, CLOSED_SAMPLES, SCALE_FLOOR, LINEAR_EPS, FAR, FRAME_HELPER_THRESHOLD, ITERATIONS)
// are the #defines that tubejax._constants.glsl_defines() prepends, never spelled here.
// Read the Python module's docstring for the outline. Differences forced by GLSL:
// - Polynomials are float arrays (ascending coefficients), one overload per length; the three
//   axes of a curve are vec3 coefficients.
// - JAX passes a function to `bisect`; GLSL has no closures, so the function is the value `Fun`
//   (a polynomial or f^(order), see `fun_eval`), placed right before `bisect`.
// - Where JAX computes both branches and selects (`jnp.where`), this file may skip the branch
//   whose value is not selected; the selected values are the same.
// - The kernel is scalar per interval: `interval_minimum` is called once per interval.
//
// Methods: `#define METHOD METHOD_<NAME>` (codes from tubejax._constants.METHOD_NAMES, names
// of tubejax.methods) picks the root finder behind every search `bisect(Fun, lo, hi,
// lo_positive, iterations)`: METHOD_BISECTION (default; tubejax.methods.bisection),
// METHOD_NEWTON (`newton_root`, tubejax.methods.newton) or METHOD_ITP (`itp_root`,
// tubejax.methods.itp). METHOD_CUBIC uses the whole-segment kernel of cubic.glsl, which
// includes this file for its shared helpers; METHOD_QUARTIC this file's kernel with the
// closed-form `g_roots` of quartic.glsl (included below), METHOD_SPHERE_TRACING the
// `intersect` of sphere_tracing.glsl (included where this file's `intersect` is used).

#ifndef METHOD
#define METHOD METHOD_BISECTION
#endif

struct Hit {
    bool hit;
    float distance;
    float t;
    vec3 normal;
    vec3 color;
};

// Rows: unit ray direction and two unit vectors completing a right-handed frame.
void ray_frame(vec3 direction, out vec3 frame[3]) {
    vec3 d = direction / length(direction);
    // Helper axis: the world axis least aligned with d (never parallel to it).
    vec3 helper = abs(d.x) < FRAME_HELPER_THRESHOLD ? vec3(1.0, 0.0, 0.0) : vec3(0.0, 1.0, 0.0);
    vec3 y = cross(d, helper);
    y = y / length(y);
    vec3 z = cross(d, y);
    frame[0] = d;
    frame[1] = y;
    frame[2] = z;
}

// Control points in normalised ray space: world point
// p = origin + (offset + scale * q.x) d + scale * (q.y y + q.z z), radius scale * r.
void ray_space(vec3 origin, vec3 direction, vec3 control[3], vec3 control_radius,
               out vec3 q[3], out vec3 r, out vec3 frame[3], out float offset, out float scale) {
    ray_frame(direction, frame);
    vec3 d = frame[0];
    vec3 centre = (control[0] + control[1] + control[2]) / 3.0;
    vec3 rel = centre - origin;
    offset = dot(rel, d);
    // Centre's ray-space coordinates with x measured from the foot point (x = 0 there).
    vec3 centre_rs = vec3(0.0, dot(rel, frame[1]), dot(rel, frame[2]));
    float m = 0.0;
    for (int k = 0; k < 3; ++k) {
        vec3 c = control[k] - centre;
        q[k] = vec3(dot(c, frame[0]), dot(c, frame[1]), dot(c, frame[2])) + centre_rs;
        vec3 aq = abs(q[k]);
        m = max(m, max(aq.x, max(aq.y, aq.z)));
    }
    vec3 ar = abs(control_radius);
    scale = max(max(m, max(ar.x, max(ar.y, ar.z))), SCALE_FLOOR);
    for (int k = 0; k < 3; ++k) q[k] = q[k] / scale;
    r = control_radius / scale;
}

// Quadratic Bezier control points -> ascending monomial coefficients (per axis, and scalar).
void bezier_to_monomial(vec3 b[3], out vec3 m[3]) {
    m[0] = b[0];
    m[1] = 2.0 * (b[1] - b[0]);
    m[2] = b[0] - 2.0 * b[1] + b[2];
}
vec3 bezier_to_monomial(vec3 b) {
    return vec3(b[0], 2.0 * (b[1] - b[0]), b[0] - 2.0 * b[1] + b[2]);
}

// Product of two quadratics (ascending coefficients) -> degree 4.
float[5] poly_mul2(vec3 a, vec3 b) {
    return float[5](
        a[0] * b[0],
        a[0] * b[1] + a[1] * b[0],
        a[0] * b[2] + a[1] * b[1] + a[2] * b[0],
        a[1] * b[2] + a[2] * b[1],
        a[2] * b[2]);
}

// h(t) (3 coefficients) and g(t) = r^2 - y^2 - z^2 (5 coefficients), ascending.
void g_coefficients(vec3 q[3], vec3 r, out float h[3], out float g[5]) {
    vec3 m[3];
    bezier_to_monomial(q, m);
    vec3 rm = bezier_to_monomial(r);
    h = float[3](m[0].x, m[1].x, m[2].x);
    float[5] rr = poly_mul2(rm, rm);
    float[5] yy = poly_mul2(vec3(m[0].y, m[1].y, m[2].y), vec3(m[0].y, m[1].y, m[2].y));
    float[5] zz = poly_mul2(vec3(m[0].z, m[1].z, m[2].z), vec3(m[0].z, m[1].z, m[2].z));
    for (int k = 0; k < 5; ++k) g[k] = rr[k] - yy[k] - zz[k];
}

// Horner evaluation of ascending coefficients at t (one overload per length).
float poly_eval(float c[2], float t) { return c[1] * t + c[0]; }
float poly_eval(float c[3], float t) { return (c[2] * t + c[1]) * t + c[0]; }
float poly_eval(float c[4], float t) { return ((c[3] * t + c[2]) * t + c[1]) * t + c[0]; }
float poly_eval(float c[5], float t) { return (((c[4] * t + c[3]) * t + c[2]) * t + c[1]) * t + c[0]; }
vec3 poly_eval(vec3 c[3], float t) { return (c[2] * t + c[1]) * t + c[0]; }

// Ascending coefficients of the derivative.
float[4] poly_derivative(float c[5]) { return float[4](c[1], 2.0 * c[2], 3.0 * c[3], 4.0 * c[4]); }
float[3] poly_derivative(float c[4]) { return float[3](c[1], 2.0 * c[2], 3.0 * c[3]); }
float[2] poly_derivative(float c[3]) { return float[2](c[1], 2.0 * c[2]); }

// The floor of g where f's derivatives divide by it: GLSL is float32, so G_FLOOR (the JAX
// twin returns G_FLOOR_FLOAT64 in float64).
float g_floor() { return G_FLOOR; }

// k-th derivative of f = hsign * h - sqrt(g) at t, k in 0..3 (4 for Newton), g floored (g_floor).
float f_derivative(float h[3], float g[5], float t, int order, float hsign) {
    float g0 = max(poly_eval(g, t), g_floor());
    if (order == 0) return hsign * poly_eval(h, t) - sqrt(g0);
    float dg[4] = poly_derivative(g);
    float g1 = poly_eval(dg, t);
    float s = sqrt(g0);
    if (order == 1) return hsign * poly_eval(poly_derivative(h), t) - g1 / (2.0 * s);
    float d2g[3] = poly_derivative(dg);
    float g2 = poly_eval(d2g, t);
    if (order == 2) return hsign * 2.0 * h[2] - g2 / (2.0 * s) + g1 * g1 / (4.0 * g0 * s);
    float g3 = poly_eval(poly_derivative(d2g), t);
    if (order == 3) return -g3 / (2.0 * s) + 3.0 * g1 * g2 / (4.0 * g0 * s) - 3.0 * g1 * g1 * g1 / (8.0 * g0 * g0 * s);
    // order 4, for Newton's slope of f''' (JAX differentiates f''' with jax.jvp instead).
    float g4 = 24.0 * g[4];
    return -g4 / (2.0 * s) + (4.0 * g1 * g3 + 3.0 * g2 * g2) / (4.0 * g0 * s) - 18.0 * g1 * g1 * g2 / (8.0 * g0 * g0 * s)
           + 15.0 * g1 * g1 * g1 * g1 / (16.0 * g0 * g0 * g0 * s);
}

// The function a root search runs on (GLSL's stand-in for the closures JAX passes to `bisect`):
// order < 0: the polynomial c (degree <= 4, zero-padded; Horner on the padded array gives the
// same value); order 0..3: f_derivative(h, c, t, order, hsign) with c = g.
struct Fun {
    int order;
    float c[5];
    float h[3];
    float hsign;
};
Fun fun_poly(float c[5]) { return Fun(-1, c, float[3](0.0, 0.0, 0.0), 1.0); }
Fun fun_poly(float c[4]) { return fun_poly(float[5](c[0], c[1], c[2], c[3], 0.0)); }
Fun fun_f(float h[3], float g[5], int order, float hsign) { return Fun(order, g, h, hsign); }
float fun_eval(Fun fun, float t) {
    return fun.order < 0 ? poly_eval(fun.c, t) : f_derivative(fun.h, fun.c, t, fun.order, fun.hsign);
}

// The slope of `fun` at t (what jax.jvp gives tubejax.methods.newton).
float fun_slope(Fun fun, float t) {
    if (fun.order < 0) return poly_eval(poly_derivative(fun.c), t);
    return f_derivative(fun.h, fun.c, t, fun.order + 1, fun.hsign);
}

// Bisection on [lo, hi] given the sign at `lo` only; returns the final midpoint.
// Only midpoints are evaluated, so `fun` may be singular at the ends.
float bisection_root(Fun fun, float lo, float hi, bool lo_positive, int iterations) {
    for (int i = 0; i < iterations; ++i) {
        float mid = 0.5 * (lo + hi);
        bool same = (fun_eval(fun, mid) > 0.0) == lo_positive;
        lo = same ? mid : lo;
        hi = same ? hi : mid;
    }
    return 0.5 * (lo + hi);
}

// tubejax.methods.newton.root: `iterations` safeguarded Newton steps from the midpoint; a step
// that leaves the bracket (or is not finite) is replaced by the bracket's midpoint, and the
// bracket shrinks with the sign of every evaluation. Only interior points are evaluated.
float newton_root(Fun fun, float lo, float hi, bool lo_positive, int iterations) {
    float x = 0.5 * (lo + hi);
    for (int i = 0; i < iterations; ++i) {
        float fx = fun_eval(fun, x);
        float dfx = fun_slope(fun, x);
        bool same = (fx > 0.0) == lo_positive;
        lo = same ? x : lo;
        hi = same ? hi : x;
        float step = x - fx / (dfx == 0.0 ? 1.0 : dfx);
        bool ok = (dfx != 0.0) && !isnan(step) && !isinf(step) && (step >= lo) && (step <= hi);
        x = ok ? step : 0.5 * (lo + hi);
    }
    return x;
}

// Regula falsi point of [a, b] where ya < 0 < yb (both finite), else the midpoint.
float itp_secant(float a, float b, float ya, float yb) {
    bool good = (ya < 0.0) && (yb > 0.0) && !isinf(ya) && !isinf(yb) && !isnan(ya) && !isnan(yb);
    float xf = (yb * a - ya * b) / (good ? yb - ya : 1.0);
    return (good && xf >= a && xf <= b) ? xf : 0.5 * (a + b);
}

// tubejax.methods.itp.root: `iterations` ITP steps (interpolate, truncate, project); returns
// the regula falsi point of the final bracket. The end values are evaluated (g floored).
float itp_root(Fun fun, float lo, float hi, bool lo_positive, int iterations) {
    float flip = lo_positive ? -1.0 : 1.0;  // makes y(lo) < 0 < y(hi)
    float width0 = hi - lo;
    float n = float(iterations);
    float eps = width0 * exp2(-(n - float(ITP_N0) + 1.0));
    float k1 = ITP_K1 / (width0 > 0.0 ? width0 : 1.0);
    float a = lo, b = hi;
    float ya = flip * fun_eval(fun, lo), yb = flip * fun_eval(fun, hi);
    for (int j = 0; j < iterations; ++j) {
        float xh = 0.5 * (a + b);
        float rad = eps * exp2(n - float(j)) - 0.5 * (b - a);
        float delta = k1 * pow(max(b - a, 0.0), ITP_K2);
        float xf = itp_secant(a, b, ya, yb);
        float sigma = sign(xh - xf);
        float xt = (delta <= abs(xh - xf)) ? xf + sigma * delta : xh;
        float x = (abs(xt - xh) <= rad) ? xt : xh - sigma * rad;
        float y = flip * fun_eval(fun, x);
        float a2 = y < 0.0 ? x : (y > 0.0 ? a : x);
        float b2 = y > 0.0 ? x : (y < 0.0 ? b : x);
        float ya2 = y < 0.0 ? y : (y > 0.0 ? ya : y);
        float yb2 = y > 0.0 ? y : (y < 0.0 ? yb : y);
        a = a2;
        b = b2;
        ya = ya2;
        yb = yb2;
    }
    return b > a ? itp_secant(a, b, ya, yb) : a;
}

// Every root search of the kernel: the method's root finder (see the head of this file).
float bisect(Fun fun, float lo, float hi, bool lo_positive, int iterations) {
#if METHOD == METHOD_NEWTON
    return newton_root(fun, lo, hi, lo_positive, iterations);
#elif METHOD == METHOD_ITP
    return itp_root(fun, lo, hi, lo_positive, iterations);
#else
    return bisection_root(fun, lo, hi, lo_positive, iterations);
#endif
}

// Real roots of a t^2 + b t + c inside (0, 1), sorted; a missing root is 1.0.
void quadratic_roots(float a, float b, float c, out float root_lo, out float root_hi) {
    float disc = b * b - 4.0 * a * c;
    bool linear = abs(a) <= LINEAR_EPS * (abs(b) + abs(c));
    float sq = sqrt(max(disc, 0.0));
    float qq = -0.5 * (b + (b >= 0.0 ? sq : -sq));
    float safe_a = linear ? 1.0 : a;
    float safe_q = qq == 0.0 ? 1.0 : qq;
    float r1 = linear ? -c / (b == 0.0 ? 1.0 : b) : qq / safe_a;
    float r2 = linear ? 1.0 : c / safe_q;
    bool ok1 = linear ? b != 0.0 : disc >= 0.0;
    bool ok2 = !linear && (disc >= 0.0) && (qq != 0.0);
    r1 = (ok1 && (r1 > 0.0) && (r1 < 1.0)) ? r1 : 1.0;
    r2 = (ok2 && (r2 > 0.0) && (r2 < 1.0)) ? r2 : 1.0;
    root_lo = min(r1, r2);
    root_hi = max(r1, r2);
}

// The `quartic` method's closed forms; under METHOD_QUARTIC its `g_roots` replaces this one.
#include "quartic.glsl"
#if METHOD != METHOD_QUARTIC
// Roots of g in [0, 1] (4 slots, ascending) and which slots hold a root.
// g'' in closed form bounds the pieces where g' is monotone; g' bisected there bounds the
// pieces where g is monotone; g is bisected on each that changes sign. A slot without an
// extremum repeats its piece's right end. A slot without a root holds its piece's right end
// here (JAX keeps the unused bisection result): `real_intervals` never uses such a slot.
void g_roots(float g[5], int iterations, out float roots[4], out bool valid[4]) {
    float dg[4] = poly_derivative(g);
    float d2g[3] = poly_derivative(dg);
    float s1, s2;
    quadratic_roots(d2g[2], d2g[1], d2g[0], s1, s2);
    float knots[4] = float[4](0.0, s1, s2, 1.0);
    float ext[5];
    ext[0] = 0.0;
    for (int k = 0; k < 3; ++k) {
        float a = knots[k], b = knots[k + 1];
        bool pa = poly_eval(dg, a) > 0.0;
        bool change = pa != (poly_eval(dg, b) > 0.0);
        ext[k + 1] = (change && b > a) ? bisect(fun_poly(dg), a, b, pa, iterations) : b;
    }
    ext[4] = 1.0;
    for (int k = 0; k < 4; ++k) {
        float a = ext[k], b = ext[k + 1];
        bool pa = poly_eval(g, a) > 0.0;
        bool change = pa != (poly_eval(g, b) > 0.0);
        valid[k] = change && (b > a);
        roots[k] = valid[k] ? bisect(fun_poly(g), a, b, pa, iterations) : b;
    }
}
#endif

// The (at most 3) intervals of [0, 1] where g > 0: ends [0 if g(0) > 0] + roots + [1 if
// g(1) > 0], consecutive pairs (stable compaction of the used ends to the front, then the
// unused ones, as the JAX argsort does).
void real_intervals(float g[5], float roots[4], bool valid[4],
                    out float a[3], out float b[3], out bool a_open[3], out bool b_open[3], out bool ok[3]) {
    float ends[6] = float[6](0.0, roots[0], roots[1], roots[2], roots[3], 1.0);
    bool is_root[6] = bool[6](false, true, true, true, true, false);
    bool use[6] = bool[6](poly_eval(g, 0.0) > 0.0, valid[0], valid[1], valid[2], valid[3], poly_eval(g, 1.0) > 0.0);
    float e[6];
    bool r[6], u[6];
    int n = 0;
    for (int pass = 0; pass < 2; ++pass) {
        for (int i = 0; i < 6; ++i) {
            if (use[i] == (pass == 0)) {
                e[n] = ends[i];
                r[n] = is_root[i];
                u[n] = use[i];
                ++n;
            }
        }
    }
    for (int k = 0; k < 3; ++k) {
        a[k] = e[2 * k];
        b[k] = e[2 * k + 1];
        a_open[k] = r[2 * k];
        b_open[k] = r[2 * k + 1];
        ok[k] = u[2 * k + 1];
    }
}

// Sign of f^(order) at an interval end: the limit at a root of g, else evaluated.
// At a root of g the -sqrt(g) term dominates: at a left end (g rising) f', f'', f''' tend
// to -inf, +inf, -inf; at a right end (g falling) all three tend to +inf.
bool _end_positive(float h[3], float g[5], float t, bool is_open, int order, bool left, float hsign) {
    bool limit = left ? (order == 2) : true;
    return is_open ? limit : (f_derivative(h, g, t, order, hsign) > 0.0);
}

// Minimum of f = hsign*h - sqrt(g) over [a, b] by the paper's scheme alone: `value`, `t`.
// f''' has at most one root on the interval (the paper's claim (a)); it bounds two pieces
// where f'' is monotone, whose f'' roots bound three pieces where f' is monotone. Only the
// first and the last piece where f' rises through zero are searched (claim (c): the middle
// one of three is a maximum). Closed ends are candidates too (the end sphere).
void paper_minimum(float h[3], float g[5], float a, float b, bool a_open, bool b_open, int iterations,
                   float hsign, out float value, out float t) {
    // f''': one root splits [a, b]; without a sign change there is none (use b).
    bool p3a = _end_positive(h, g, a, a_open, 3, true, hsign);
    bool p3b = _end_positive(h, g, b, b_open, 3, false, hsign);
    float t3 = (p3a != p3b) ? bisect(fun_f(h, g, 3, hsign), a, b, p3a, iterations) : b;
    bool t3_open = (p3a != p3b) ? false : b_open;

    // f'': a root in each monotone piece [a, t3], [t3, b] where it changes sign.
    bool p2a = _end_positive(h, g, a, a_open, 2, true, hsign);
    bool p2m = _end_positive(h, g, t3, t3_open, 2, false, hsign);
    bool p2b = _end_positive(h, g, b, b_open, 2, false, hsign);
    float r1 = (p2a != p2m) ? bisect(fun_f(h, g, 2, hsign), a, t3, p2a, iterations) : a;
    float r2 = (p2m != p2b) ? bisect(fun_f(h, g, 2, hsign), t3, b, p2m, iterations) : b;

    // f': pieces [a, r1], [r1, r2], [r2, b]; keep those where f' goes from - to +.
    float knots[4] = float[4](a, r1, r2, b);
    bool is_open[4] = bool[4](a_open, false, false, b_open);
    bool p1[4];
    for (int k = 0; k < 4; ++k) p1[k] = _end_positive(h, g, knots[k], is_open[k], 1, k == 0, hsign);
    bool rising[3];
    for (int k = 0; k < 3; ++k) rising[k] = !p1[k] && p1[k + 1] && (knots[k + 1] > knots[k]);
    int first = rising[0] ? 0 : (rising[1] ? 1 : 2);
    int last = rising[2] ? 2 : (rising[1] ? 1 : 0);
    // A piece that does not rise has f = FAR below, so its t is not searched.
    float cand_t[4];
    bool cand_ok[4];
    cand_t[0] = rising[first] ? bisect(fun_f(h, g, 1, hsign), knots[first], knots[first + 1], false, iterations) : knots[first];
    cand_ok[0] = rising[first];
    cand_t[1] = (last == first) ? cand_t[0]
              : (rising[last] ? bisect(fun_f(h, g, 1, hsign), knots[last], knots[last + 1], false, iterations) : knots[last]);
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

// Minimum of f = hsign*h - sqrt(g) over [a, b] without the root-count claims: `value`, `t`.
// f' at CLOSED_SAMPLES + 1 equally spaced points (ends included); the first and the last cell
// where it rises through zero are searched, and every sample is a candidate too (JAX's order:
// the two searches, then the samples; the first smallest wins). For intervals closed at both
// ends, where claims (a) and (c) fail (every sample finite there).
void sampled_minimum(float h[3], float g[5], float a, float b, int iterations, float hsign, out float value, out float t) {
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
        t = bisect(fun_f(h, g, 1, hsign), ts[first], ts[first + 1], false, iterations);
        value = f_derivative(h, g, t, 0, hsign);
        float t2 = (last == first) ? t : bisect(fun_f(h, g, 1, hsign), ts[last], ts[last + 1], false, iterations);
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

// Minimum of f = hsign*h - sqrt(g) over [a, b]: `value` and its `t`. `paper_minimum`, and on an
// interval closed at both ends (g > 0 on all of [0, 1], where the paper's claims (a), (c) fail;
// README, "Root-count claims") the smaller of it and `sampled_minimum`, which only runs there.
void interval_minimum(float h[3], float g[5], float a, float b, bool a_open, bool b_open, int iterations,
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

// Nearest intersection beyond `near` of one ray with one quadratic tube sub-segment.
// The tube is the union of spheres of radius |r(t)| centred on the quadratic Bezier curve
// of `control`, t in [0, 1]; `distance` is measured along the unit direction. For a ray
// starting inside the tube the hit is where it leaves the sub-segment. (JAX's optional
// control_color is always given here: pass ones for none.)
#if METHOD != METHOD_SPHERE_TRACING  // sphere_tracing.glsl has its own
Hit intersect(vec3 origin, vec3 direction, vec3 control[3], vec3 control_radius, vec3 control_color[3],
              int iterations, float near) {
    vec3 q[3], r, frame[3];
    float offset, scale;
    ray_space(origin, direction, control, control_radius, q, r, frame, offset, scale);
    float h[3], g[5];
    g_coefficients(q, r, h, g);
    float roots[4];
    bool valid[4];
    g_roots(g, iterations, roots, valid);
    float a[3], b[3];
    bool a_open[3], b_open[3], ok[3];
    real_intervals(g, roots, valid, a, b, a_open, b_open, ok);

    float near_n = (near - offset) / scale;
    float front[3], t_front[3], x[3];
    bool behind[3];
    for (int i = 0; i < 3; ++i) {
        front[i] = FAR;  // intervals that are not `ok` are never used (JAX computes and drops them)
        t_front[i] = 0.0;
        if (ok[i]) interval_minimum(h, g, a[i], b[i], a_open[i], b_open[i], iterations, 1.0, front[i], t_front[i]);
        bool use_front = ok[i] && (front[i] > near_n);
        x[i] = use_front ? front[i] : FAR;
        behind[i] = ok[i] && !use_front;
    }
    // Entry behind `near`: the ray may start inside the tube. Search the exit of one interval,
    // the one whose entry lies closest behind (see the JAX docstring for the limitation).
    int j = 0;
    float best_behind = behind[0] ? front[0] : -FAR;
    for (int i = 1; i < 3; ++i) {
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
    for (int i = 1; i < 3; ++i) if (x[i] < x[k]) k = i;
    bool take_back = use_back && (back < x[k]);
    float xx = take_back ? back : x[k];
    float tt = take_back ? t_back : t_front[k];
    bool hit = xx < FAR;

    // Normal in ray space (ray point (x,0,0) minus curve point), rotated back to world.
    vec3 qm[3];
    bezier_to_monomial(q, qm);
    vec3 pc = poly_eval(qm, tt);
    vec3 n_rs = vec3(xx - pc.x, -pc.y, -pc.z);
    float n_len = length(n_rs);
    vec3 nn = n_rs / (n_len > 0.0 ? n_len : 1.0);
    vec3 normal = (hit && n_len > 0.0) ? nn.x * frame[0] + nn.y * frame[1] + nn.z * frame[2] : vec3(0.0);
    vec3 cm[3];
    bezier_to_monomial(control_color, cm);
    vec3 color = poly_eval(cm, tt);
    return Hit(hit, hit ? offset + scale * xx : FAR, hit ? tt : 0.0, normal, hit ? color : vec3(0.0));
}
#endif
