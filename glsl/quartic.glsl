// The `quartic` method: the roots of g (degree 4) in closed form.
//
// The twin of tubejax/methods/quartic.py: the same functions, names and order; constants
// QUARTIC_POLISH, QUARTIC_DEGREE_DROP, QUARTIC_BIQUADRATIC, QUARTIC_POLISH_STEP, LINEAR_EPS
// from tubejax._constants (glsl_defines()). Roots by Ferrari's resolvent cubic (Cardano /
// Viete), the degree dropping to a cubic or a quadratic where the leading coefficient
// vanishes, each root polished by Newton steps on g; spurious and double roots removed by
// the signs of g between them. Under METHOD_QUARTIC intersect.glsl's `g_roots` calls
// `closed_form_g_roots` (JAX: the pipeline's `g_solver`); sphere_tracing.glsl uses
// `cubic_roots` and `_quadratic_any`. Differences forced by GLSL: arrays of fixed length with
// a `valid` flag per slot (as JAX); g is poly.glsl's padded array of degree 4; cbrt is
// sign * pow(|x|, 1/3); jnp.sort is an insertion sort of 4 values.
#include "poly.glsl"

// Real roots of the monic cubic x^3 + a x^2 + b x + c: three by Viete's trigonometric form,
// else the one real root by Cardano (in all three slots, only the first valid).
void cubic_roots(float a, float b, float c, out float x[3], out bool valid[3]) {
    float third = 1.0 / 3.0;
    float qq = (a * a - 3.0 * b) / 9.0;
    float rr = (2.0 * a * a * a - 9.0 * a * b + 27.0 * c) / 54.0;
    float q3 = qq * qq * qq;
    bool three = (rr * rr < q3) && (qq > 0.0);
    float sq = sqrt(max(qq, 0.0));
    float shift = a * third;
    if (three) {
        float theta = acos(clamp(rr / (sq * sq * sq), -1.0, 1.0));
        float two_pi = 6.283185307179586;
        x[0] = -2.0 * sq * cos(theta * third) - shift;
        x[1] = -2.0 * sq * cos((theta + two_pi) * third) - shift;
        x[2] = -2.0 * sq * cos((theta - two_pi) * third) - shift;
    } else {
        float arg = abs(rr) + sqrt(max(rr * rr - q3, 0.0));
        float big = -sign(rr) * (arg > 0.0 ? pow(arg, third) : 0.0);
        float single = big + (big == 0.0 ? 0.0 : qq / big) - shift;
        x[0] = single;
        x[1] = single;
        x[2] = single;
    }
    valid[0] = true;
    valid[1] = three;
    valid[2] = three;
}

// Real roots of the monic x^2 + b x + c (not restricted to (0, 1)).
void _quadratic_all(float b, float c, out float x[2], out bool valid[2]) {
    float disc = b * b - 4.0 * c;
    float sq = sqrt(max(disc, 0.0));
    float qq = -0.5 * (b + (b >= 0.0 ? sq : -sq));
    x[0] = qq;
    x[1] = qq == 0.0 ? 0.0 : c / qq;
    valid[0] = disc >= 0.0;
    valid[1] = disc >= 0.0;
}

// Real roots of the quartic with ascending coefficients c, by Ferrari: unsorted, not
// restricted to [0, 1].
void quartic_roots(float c[5], out float x[4], out bool valid[4]) {
    float a4 = c[4];
    float safe = a4 == 0.0 ? 1.0 : a4;
    float bb = c[3] / safe, cc = c[2] / safe, dd = c[1] / safe, ee = c[0] / safe;
    // Depressed quartic y^4 + p y^2 + q y + r, x = y - bb/4.
    float p = cc - 0.375 * bb * bb;
    float q = dd - 0.5 * bb * cc + 0.125 * bb * bb * bb;
    float r = ee - bb * dd / 4.0 + 0.0625 * bb * bb * cc - 0.01171875 * bb * bb * bb * bb;
    // Resolvent m^3 + p m^2 + (p^2/4 - r) m - q^2/8 = 0; its largest real root.
    float ms[3];
    bool mv[3];
    cubic_roots(p, p * p / 4.0 - r, -0.125 * q * q, ms, mv);
    float m = ms[0];
    for (int k = 1; k < 3; ++k) m = mv[k] ? max(m, ms[k]) : m;
    // Cardano loses the small root to cancellation in float32: polish it on the resolvent.
    float k2 = p, k1 = p * p / 4.0 - r, k0 = -0.125 * q * q;
    for (int i = 0; i < QUARTIC_POLISH; ++i) {
        float val = ((m + k2) * m + k1) * m + k0;
        float slope = (3.0 * m + 2.0 * k2) * m + k1;
        m = slope != 0.0 ? m - val / slope : m;
    }
    float s = sqrt(max(2.0 * m, 0.0));
    bool biquad = s <= QUARTIC_BIQUADRATIC * (1.0 + abs(p));
    float y[4];
    bool v[4];
    if (biquad) {
        // q ~ 0: y^4 + p y^2 + r = 0, y = +-sqrt(z).
        float z[2];
        bool vz[2];
        _quadratic_all(p, r, z, vz);
        for (int k = 0; k < 2; ++k) {
            float zr = sqrt(max(z[k], 0.0));
            y[k] = zr;
            y[k + 2] = -zr;
            v[k] = vz[k] && (z[k] >= 0.0);
            v[k + 2] = v[k];
        }
    } else {
        float y1[2], y2[2];
        bool v1[2], v2[2];
        _quadratic_all(-s, 0.5 * p + m + q / (2.0 * s), y1, v1);
        _quadratic_all(s, 0.5 * p + m - q / (2.0 * s), y2, v2);
        y = float[4](y1[0], y1[1], y2[0], y2[1]);
        v = bool[4](v1[0], v1[1], v2[0], v2[1]);
    }
    for (int k = 0; k < 4; ++k) {
        x[k] = y[k] - bb / 4.0;
        valid[k] = v[k] && (a4 != 0.0);
    }
}

// Real roots of the cubic with ascending coefficients c: 3 slots.
void _cubic_all(float c[4], out float x[3], out bool valid[3]) {
    float safe = c[3] == 0.0 ? 1.0 : c[3];
    cubic_roots(c[2] / safe, c[1] / safe, c[0] / safe, x, valid);
    for (int k = 0; k < 3; ++k) valid[k] = valid[k] && (c[3] != 0.0);
}

// Real roots of c2 x^2 + c1 x + c0 (any c2, linear fallback): 2 slots.
void _quadratic_any(float c[3], out float x[2], out bool valid[2]) {
    bool linear = abs(c[2]) <= LINEAR_EPS * (abs(c[1]) + abs(c[0]));
    if (linear) {
        float lin = -c[0] / (c[1] == 0.0 ? 1.0 : c[1]);
        x[0] = lin;
        x[1] = lin;
        valid[0] = c[1] != 0.0;
        valid[1] = false;
    } else {
        _quadratic_all(c[1] / c[2], c[0] / c[2], x, valid);
    }
}

// Sorted roots in (0, 1) where g changes sign: candidates sorted (invalid ones moved to 1),
// g's sign read in the middle of each piece between consecutive candidates (an empty piece
// inherits its left neighbour's); a candidate is a root where the sign differs on its sides.
void sign_change_roots(float g[POLY_SIZE], float x[4], bool valid[4], out float roots[4], out bool changes[4]) {
    for (int k = 0; k < 4; ++k) {
        bool inside = valid[k] && (x[k] > 0.0) && (x[k] < 1.0) && !isnan(x[k]) && !isinf(x[k]);
        roots[k] = inside ? x[k] : 1.0;
    }
    for (int i = 1; i < 4; ++i) {
        float v = roots[i];
        int j = i - 1;
        while (j >= 0 && roots[j] > v) {
            roots[j + 1] = roots[j];
            --j;
        }
        roots[j + 1] = v;
    }
    float knots[6] = float[6](0.0, roots[0], roots[1], roots[2], roots[3], 1.0);
    bool signs[5];
    for (int k = 0; k < 5; ++k) {
        bool s = poly_eval(g, 4, 0.5 * (knots[k] + knots[k + 1])) > 0.0;
        signs[k] = (k == 0 || knots[k + 1] > knots[k]) ? s : signs[k - 1];
    }
    for (int k = 0; k < 4; ++k) changes[k] = (signs[k] != signs[k + 1]) && (roots[k] < 1.0);
}

// Roots of g (degree <= 4) in closed form, polished (METHOD_QUARTIC's `g_roots`).
void closed_form_g_roots(float g[POLY_SIZE], int iterations, out float roots[4], out bool valid[4]) {
    float big = 0.0;
    for (int k = 0; k < 5; ++k) big = max(big, abs(g[k]));
    big = big > 0.0 ? big : 1.0;
    float x[4];
    bool v[4];
    if (abs(g[4]) > QUARTIC_DEGREE_DROP * big) {
        quartic_roots(float[5](g[0], g[1], g[2], g[3], g[4]), x, v);
    } else if (abs(g[3]) > QUARTIC_DEGREE_DROP * big) {
        float x3[3];
        bool v3[3];
        _cubic_all(float[4](g[0], g[1], g[2], g[3]), x3, v3);
        x = float[4](x3[0], x3[1], x3[2], x3[0]);
        v = bool[4](v3[0], v3[1], v3[2], false);
    } else {
        float x2[2];
        bool v2[2];
        _quadratic_any(float[3](g[0], g[1], g[2]), x2, v2);
        x = float[4](x2[0], x2[1], x2[0], x2[1]);
        v = bool[4](v2[0], v2[1], false, false);
    }
    float dg[POLY_SIZE] = poly_derivative(g);
    for (int i = 0; i < QUARTIC_POLISH; ++i) {
        for (int k = 0; k < 4; ++k) {
            float gx = poly_eval(g, 4, x[k]), dgx = poly_eval(dg, 3, x[k]);
            float step = x[k] - gx / (dgx == 0.0 ? 1.0 : dgx);
            bool better = (dgx != 0.0) && !isnan(step) && !isinf(step) && (abs(step - x[k]) < QUARTIC_POLISH_STEP);
            x[k] = better ? step : x[k];
        }
    }
    sign_change_roots(g, x, v, roots, valid);
}
