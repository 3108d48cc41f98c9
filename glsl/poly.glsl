// Polynomials as ascending coefficient arrays: the algebra under the intersection kernel.
//
// The twin of tubejax/_poly.py: the same functions, in the same order, with the same names.
// Sizes come from CONTROL_POINTS (3: quadratic pieces, 4: cubic; tubejax.methods sets it per
// method), so one body serves both degrees:
// - a curve (position xyz and radius w of each control point) is `vec4 c[CONTROL_POINTS]`;
// - every scalar polynomial of the kernel (h, g, P1 and their derivatives) is a
//   `float c[POLY_SIZE]`, zero-padded, with its degree passed along (JAX's array shapes):
//   POLY_SIZE holds P1 = 4 h'^2 g - g'^2, the largest (degree 4 n - 2 for n = CONTROL_POINTS - 1).
// Horner over the degree's coefficients gives JAX's value; the padding is never read.
// `g_value`, `p1_value`: the kernel's g and P1 of a curve from its coordinates (JAX's docstrings).

#ifndef CONTROL_POINTS
#define CONTROL_POINTS 3
#endif
#define POLY_SIZE (4 * CONTROL_POINTS - 5)
#if CONTROL_POINTS == 4
#define Radii vec4
#else
#define Radii vec3
#endif

// Bezier control points (degree CONTROL_POINTS - 1) -> ascending monomial coefficients:
// coefficient k is C(n, k) sum_i (-1)^(k-i) C(k, i) b_i, summed over i in ascending order.
void bezier_to_monomial(vec4 b[CONTROL_POINTS], out vec4 m[CONTROL_POINTS]) {
    int n = CONTROL_POINTS - 1;
    float cnk = 1.0;  // C(n, k)
    for (int k = 0; k <= n; ++k) {
        float sign = (k % 2 == 0) ? 1.0 : -1.0;
        vec4 acc = sign * b[0];
        float cki = 1.0;  // C(k, i)
        for (int i = 1; i < CONTROL_POINTS; ++i) {  // i <= k; constant bounds unroll (see poly_eval)
            if (i > k) continue;
            cki = cki * float(k - i + 1) / float(i);
            sign = -sign;
            acc = acc + (sign * cki) * b[i];
        }
        m[k] = cnk * acc;
        cnk = cnk * float(n - k) / float(k + 1);
    }
}

// Horner evaluation of a polynomial of degree `degree` (coefficients 0..degree), and of a curve.
// The loop bound is a constant so that the loop unrolls: llvmpipe caps the iterations of all
// loops of an invocation together at 65535 (counted across calls, and the invocation stops
// there), which a loop over every segment (trace.comp) would otherwise exceed; constant-bound
// loops are unrolled and not counted. Above the degree acc
// stays 0, and 0 t + c[degree] = c[degree] exactly, so the value is JAX's.
float poly_eval(float c[POLY_SIZE], int degree, float t) {
    float acc = 0.0;
    for (int k = POLY_SIZE - 1; k >= 0; --k) acc = k <= degree ? acc * t + c[k] : acc;
    return acc;
}
vec4 poly_eval(vec4 c[CONTROL_POINTS], float t) {
    vec4 acc = c[CONTROL_POINTS - 1];
    for (int k = CONTROL_POINTS - 2; k >= 0; --k) acc = acc * t + c[k];
    return acc;
}

// Ascending coefficients of the derivative (degree one less; the freed top slot is zero).
float[POLY_SIZE] poly_derivative(float c[POLY_SIZE]) {
    float d[POLY_SIZE];
    for (int k = 0; k < POLY_SIZE - 1; ++k) d[k] = float(k + 1) * c[k + 1];
    d[POLY_SIZE - 1] = 0.0;
    return d;
}
void poly_derivative(vec4 c[CONTROL_POINTS], out vec4 d[CONTROL_POINTS]) {
    for (int k = 0; k < CONTROL_POINTS - 1; ++k) d[k] = float(k + 1) * c[k + 1];
    d[CONTROL_POINTS - 1] = vec4(0.0);
}

// Product of polynomials of degrees na and nb (na + nb < POLY_SIZE); terms summed in
// ascending order of the first factor's index, as JAX does.
float[POLY_SIZE] poly_mul(float a[POLY_SIZE], int na, float b[POLY_SIZE], int nb) {
    float c[POLY_SIZE];
    for (int k = 0; k < POLY_SIZE; ++k) {
        c[k] = 0.0;
        bool first = true;
        for (int i = 0; i < POLY_SIZE; ++i) {  // i <= na; constant bounds unroll (see poly_eval)
            bool term = i <= na && k - i >= 0 && k - i <= nb;
            float ab = a[i] * b[max(k - i, 0)];
            c[k] = term ? (first ? ab : c[k] + ab) : c[k];
            first = first && !term;
        }
    }
    return c;
}

// g(t) = r^2 - y^2 - z^2 of the curve (monomial coefficients qm) from its coordinates at t.
float g_value(vec4 qm[CONTROL_POINTS], float t) {
    vec4 p = poly_eval(qm, t);
    return p.w * p.w - p.y * p.y - p.z * p.z;
}

// P1(t) = 4 x'^2 g - g'^2 from the coordinates and their derivatives at t, g' = 2 (r r' - y y' - z z').
float p1_value(vec4 qm[CONTROL_POINTS], float t) {
    vec4 dq[CONTROL_POINTS];
    poly_derivative(qm, dq);
    vec4 p = poly_eval(qm, t), dp = poly_eval(dq, t);
    float g = p.w * p.w - p.y * p.y - p.z * p.z;
    float half_dg = p.w * dp.w - p.y * dp.y - p.z * dp.z;
    return 4.0 * (dp.x * dp.x * g - half_dg * half_dg);
}
