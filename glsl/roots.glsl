// Real roots on [0, 1]: bisection, the closed-form quadratic, the derivative cascade.
//
// The twin of tubejax/_roots.py (read its docstring): the same functions, in the same order,
// with the same names; LINEAR_EPS from tubejax._constants (glsl_defines()). Differences
// forced by GLSL:
// - JAX passes a function to a root finder; GLSL has no closures, so the function is the
//   value `Fun` (a polynomial and its degree; every search of the kernel is on one).
// - JAX's `find_root` parameter is the function `find_root` here, which dispatches on
//   `#define METHOD` (codes from tubejax._constants.METHOD_NAMES): `newton_root`
//   (glsl/newton.glsl, tubejax.methods.newton), `itp_root` (glsl/itp.glsl,
//   tubejax.methods.itp), else `bisect`.
// - `poly_roots` searches only the pieces that change sign (JAX searches all and keeps the
//   piece's right end where none does: the same slots).
#include "poly.glsl"

#ifndef METHOD
#define METHOD METHOD_BISECTION
#endif

// The function a root search runs on: the polynomial c of degree `degree` (FUN_POLY), or,
// with the same roots, the curve's g (FUN_G) or P1 (FUN_P1) from its coordinates (JAX's
// `value` argument of `poly_roots`; poly.glsl's `g_value`, `p1_value`).
#define FUN_POLY 0
#define FUN_G 1
#define FUN_P1 2
struct Fun {
    int kind;
    float c[POLY_SIZE];
    int degree;
    vec4 curve[CONTROL_POINTS];
};
float fun_eval(Fun fun, float t) {
    if (fun.kind == FUN_G) return g_value(fun.curve, t);
    if (fun.kind == FUN_P1) return p1_value(fun.curve, t);
    return poly_eval(fun.c, fun.degree, t);
}
// Its slope at t (what jax.jvp gives tubejax.methods.newton): with s = g'/2 = r r' - y y' - z z'
// and s' = r'^2 + r r'' - y'^2 - y y'' - z'^2 - z z'', g' = 2 s and P1' = 8 (x' x'' g + x'^2 s - s s').
float fun_slope(Fun fun, float t) {
    if (fun.kind == FUN_POLY) return poly_eval(poly_derivative(fun.c), max(fun.degree - 1, 0), t);
    vec4 d1[CONTROL_POINTS], d2[CONTROL_POINTS];
    poly_derivative(fun.curve, d1);
    poly_derivative(d1, d2);
    vec4 p = poly_eval(fun.curve, t), dp = poly_eval(d1, t), ddp = poly_eval(d2, t);
    float g = p.w * p.w - p.y * p.y - p.z * p.z;
    float s = p.w * dp.w - p.y * dp.y - p.z * dp.z;
    if (fun.kind == FUN_G) return 2.0 * s;
    float ds = dp.w * dp.w + p.w * ddp.w - dp.y * dp.y - p.y * ddp.y - dp.z * dp.z - p.z * ddp.z;
    return 8.0 * (dp.x * ddp.x * g + dp.x * dp.x * s - s * ds);
}

// Bisection on [lo, hi] given the sign at `lo` only; returns the final midpoint.
float bisect(Fun fun, float lo, float hi, bool lo_positive, int iterations) {
    for (int i = 0; i < iterations; ++i) {
        float mid = 0.5 * (lo + hi);
        bool same = (fun_eval(fun, mid) > 0.0) == lo_positive;
        lo = same ? mid : lo;
        hi = same ? hi : mid;
    }
    return 0.5 * (lo + hi);
}

#include "newton.glsl"
#include "itp.glsl"

// Every root search of the kernel: the method's root finder (JAX: the `find_root` parameter).
float find_root(Fun fun, float lo, float hi, bool lo_positive, int iterations) {
#if METHOD == METHOD_NEWTON
    return newton_root(fun, lo, hi, lo_positive, iterations);
#elif METHOD == METHOD_ITP
    return itp_root(fun, lo, hi, lo_positive, iterations);
#else
    return bisect(fun, lo, hi, lo_positive, iterations);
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

// Sign-changing roots in [0, 1] of c (degree `degree` >= 3) and, with levels = 2, of c':
// slots 0..degree-1 hold c's, slots degree..2 degree - 2 c''s, each ascending; a slot
// without a root holds its piece's right end (valid false). The quadratic derivative
// c^(degree-2) in closed form, then each lower derivative searched between consecutive
// roots of the one above (JAX's docstring: by Rolle's theorem no sign change is skipped);
// c itself evaluated as `kind` (FUN_POLY, or FUN_G / FUN_P1 of `curve`: JAX's `value`).
void poly_roots(float c[POLY_SIZE], int degree, int iterations, int levels, int kind, vec4 curve[CONTROL_POINTS],
                out float roots[2 * POLY_SIZE - 3], out bool valid[2 * POLY_SIZE - 3]) {
    float d[POLY_SIZE - 2][POLY_SIZE];  // d[k] = c^(k), k = 0 .. degree - 2
    d[0] = c;
    for (int k = 1; k <= degree - 2; ++k) d[k] = poly_derivative(d[k - 1]);
    float q[POLY_SIZE] = d[degree - 2];
    float knots[POLY_SIZE + 1];
    knots[0] = 0.0;
    quadratic_roots(q[2], q[1], q[0], knots[1], knots[2]);
    knots[3] = 1.0;
    for (int level = degree - 3; level >= 0; --level) {
        int pieces = degree - level;  // c^(level) has degree `pieces`, between pieces + 1 knots
        Fun fun = Fun(level == 0 ? kind : FUN_POLY, d[level], pieces, curve);
        float next[POLY_SIZE + 1];
        next[0] = 0.0;
        for (int k = 0; k < pieces; ++k) {
            float a = knots[k], b = knots[k + 1];
            bool pa = fun_eval(fun, a) > 0.0;
            bool ok = (pa != (fun_eval(fun, b) > 0.0)) && (b > a);
            next[k + 1] = ok ? find_root(fun, a, b, pa, iterations) : b;
            int slot = level == 0 ? k : (level == 1 ? degree + k : -1);
            if (slot >= 0 && level < levels) {
                roots[slot] = next[k + 1];
                valid[slot] = ok;
            }
        }
        next[pieces + 1] = 1.0;
        knots = next;
    }
}
