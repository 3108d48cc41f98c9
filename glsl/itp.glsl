// The `itp` method's root finder: ITP (interpolate, truncate, project) on the kernel's brackets.
//
// The twin of tubejax/methods/itp.py (read its docstring; its `intersect` is
// intersect.glsl's with METHOD_ITP, which makes roots.glsl's `find_root` call this);
// ITP_K1, ITP_K2, ITP_N0 from tubejax._constants (glsl_defines()). Included by roots.glsl,
// after `Fun` and `bisect`.

// Regula falsi point of [a, b] where ya < 0 < yb (both finite), else the midpoint.
float itp_secant(float a, float b, float ya, float yb) {
    bool good = (ya < 0.0) && (yb > 0.0) && !isinf(ya) && !isinf(yb) && !isnan(ya) && !isnan(yb);
    float xf = (yb * a - ya * b) / (good ? yb - ya : 1.0);
    return (good && xf >= a && xf <= b) ? xf : 0.5 * (a + b);
}

// `iterations` ITP steps; returns the regula falsi point of the final bracket.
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
