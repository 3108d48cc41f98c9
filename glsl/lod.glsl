// Level of detail for pieces that project small (tubes.frag with PIECES, proxy.comp picks the
// count): the piece's swept sphere replaced by that of its K-chord polyline (K = 1..
// LOD_MAX_CONES), i.e. K round cones, each the convex hull of the spheres at two points of
// the curve, intersected in closed form. For a Bezier piece of degree n the polyline lies
// within n (n - 1) / 8 max|second differences| / K^2 of the curve (position and radius),
// which proxy.comp keeps below a fraction of the pixel footprint.

// Entry distance (FAR if none beyond `near`) of the ray o + s d (|d| = 1) into the sphere (c, r).
float lod_sphere(vec3 o, vec3 d, vec3 c, float r, float near) {
    float s0 = dot(c - o, d);  // foot of the centre: keeps the quadratic well conditioned
    vec3 q = o + s0 * d - c;
    float disc = r * r - dot(q, q);
    float s = s0 - sqrt(max(disc, 0.0));
    return disc >= 0.0 && s > near ? s : FAR;
}

// Nearest entry beyond `near` into the round cone from sphere (a, ra) to (b, rb): distance
// (FAR on a miss), the parameter along a -> b in [0, 1], the outward normal.
float lod_round_cone(vec3 o, vec3 d, vec3 a, float ra, vec3 b, float rb, float near, out float along, out vec3 normal) {
    float best = lod_sphere(o, d, a, ra, near);
    along = 0.0;
    float sb = lod_sphere(o, d, b, rb, near);
    if (sb < best) {
        best = sb;
        along = 1.0;
    }
    vec3 ba = b - a;
    float len = length(ba);
    float dr = ra - rb;
    if (len > abs(dr)) {
        // Lateral surface y sin(phi) + rho cos(phi) = ra in the axis frame (y along w, rho
        // the distance from the axis); squared: a quadratic in s.
        vec3 w = ba / len;
        float sn = dr / len, cs2 = 1.0 - sn * sn;
        float s0 = dot(a - o, d);
        vec3 oa = o + s0 * d - a;
        float y0 = dot(oa, w), yd = dot(d, w);
        float u0 = ra - y0 * sn, u1 = yd * sn;
        float qa = cs2 * (1.0 - yd * yd) - u1 * u1;
        float qb = cs2 * (dot(oa, d) - y0 * yd) + u0 * u1;
        float qc = cs2 * (dot(oa, oa) - y0 * y0) - u0 * u0;
        float disc = qb * qb - qa * qc;
        if (disc >= 0.0 && qa != 0.0) {
            float root = sqrt(disc);
            for (int k = 0; k < 2; ++k) {
                float s = (-qb + (k == 0 ? -root : root)) / qa;
                float y = y0 + s * yd;
                float c = y - (ra - y * sn) * sn / cs2;  // where the touching sphere sits on the axis
                if (ra - y * sn >= 0.0 && c >= 0.0 && c <= len && s + s0 > near && s + s0 < best) {
                    best = s + s0;
                    along = c / len;
                }
            }
        }
    }
    if (best < FAR) {
        vec3 p = o + best * d;
        vec3 centre = mix(a, b, along);
        normal = normalize(p - centre);
    }
    return best;
}

#if CONTROL_POINTS == 4
#define LOD_RADIUS vec4
#else
#define LOD_RADIUS vec3
#endif

// Point (xyz) and radius (w) of the Bezier piece at t (de Casteljau).
vec4 lod_point(vec3 control[CONTROL_POINTS], LOD_RADIUS radius, float t) {
    vec4 b[CONTROL_POINTS];
    for (int k = 0; k < CONTROL_POINTS; ++k) b[k] = vec4(control[k], radius[k]);
    for (int n = CONTROL_POINTS - 1; n > 0; --n)
        for (int k = 0; k < n; ++k) b[k] = mix(b[k], b[k + 1], t);
    return b[0];
}

vec3 lod_color(vec3 color[CONTROL_POINTS], float t) {
    vec3 b[CONTROL_POINTS] = color;
    for (int n = CONTROL_POINTS - 1; n > 0; --n)
        for (int k = 0; k < n; ++k) b[k] = mix(b[k], b[k + 1], t);
    return b[0];
}

// The piece as `cones` round cones between its points at t = k / cones: a `Hit` as
// `intersect` returns it (t the piece's parameter, colour from the colour spline).
Hit lod_intersect(vec3 origin, vec3 direction, vec3 control[CONTROL_POINTS], LOD_RADIUS radius, vec3 color[CONTROL_POINTS], int cones, float near) {
    float best = FAR, best_t = 0.0;
    vec3 best_normal = vec3(0.0);
    vec4 p0 = lod_point(control, radius, 0.0);
    for (int k = 0; k < LOD_MAX_CONES; ++k) {
        if (k < cones) {  // no `break`: llvmpipe drops lanes after an earlier discard (see docs/rendering.md)
            vec4 p1 = lod_point(control, radius, float(k + 1) / float(cones));
            float along;
            vec3 n;
            float s = lod_round_cone(origin, direction, p0.xyz, max(p0.w, 0.0), p1.xyz, max(p1.w, 0.0), near, along, n);
            if (s < best) {
                best = s;
                best_t = (float(k) + along) / float(cones);
                best_normal = n;
            }
            p0 = p1;
        }
    }
    bool hit = best < FAR;
    return Hit(hit, best, hit ? best_t : 0.0, best_normal, hit ? lod_color(color, best_t) : vec3(0.0));
}
