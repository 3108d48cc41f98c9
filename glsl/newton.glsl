// The `newton` method's root finder: safeguarded Newton on the kernel's brackets.
//
// The twin of tubejax/methods/newton.py (read its docstring; its `intersect` is
// intersect.glsl's with METHOD_NEWTON, which makes roots.glsl's `find_root` call this).
// Included by roots.glsl, after `Fun` and `bisect`.

// `iterations` safeguarded Newton steps from the midpoint; a step that leaves the bracket (or
// is not finite) is replaced by the bracket's midpoint, and the bracket shrinks with the sign
// of every evaluation, except at an iterate whose correction is below NEWTON_CONVERGED ulps
// (converged: it stays). Only interior points are evaluated.
float newton_root(Fun fun, float lo, float hi, bool lo_positive, int iterations) {
    float x = 0.5 * (lo + hi);
    float tiny = float(NEWTON_CONVERGED) * EPS32;
    for (int i = 0; i < iterations; ++i) {
        float fx = fun_eval(fun, x);
        float dfx = fun_slope(fun, x);
        bool done = abs(fx) <= tiny * abs(x * dfx);
        bool same = (fx > 0.0) == lo_positive;
        lo = (same && !done) ? x : lo;
        hi = (same || done) ? hi : x;
        float step = x - fx / (dfx == 0.0 ? 1.0 : dfx);
        bool ok = (dfx != 0.0) && !isnan(step) && !isinf(step) && (step >= lo) && (step <= hi);
        x = done ? x : (ok ? step : 0.5 * (lo + hi));
    }
    return x;
}
