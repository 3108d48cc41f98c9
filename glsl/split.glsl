// Hermite segment -> two quadratic Bezier sub-segments (paper Sect. 3.2).
// The twin of tubejax/_split.py: same functions, same order, same names; SPLIT_CONSTANT
// comes from the prepended #defines (the renderer passes it as a uniform so it can vary).

// One node of the vertex buffer (the paper's node: position, radius, colour and derivatives).
struct Node {
    vec3 position;
    float radius;
    vec3 tangent;
    float radius_tangent;
    vec3 color;
    vec3 color_tangent;
};

// Quadratic Bezier sub-segment k of a segment: `half` 0 is the first half.
struct SubSegment {
    vec3 control[3];
    vec3 control_radius;
    vec3 control_color[3];
    int half_index;
};

// Control points of the two quadratics for one attribute:
// a1 = n_i, a2 = n_i + c t_i, b2 = n_j - c t_j, b3 = n_j and a3 = b1 = (a2 + b2)/2 (C1 joint).
void split_attribute(vec3 n_i, vec3 t_i, vec3 n_j, vec3 t_j, float c, out vec3 first[3], out vec3 second[3]) {
    vec3 a2 = n_i + c * t_i;
    vec3 b2 = n_j - c * t_j;
    vec3 m = 0.5 * (a2 + b2);
    first = vec3[3](n_i, a2, m);
    second = vec3[3](m, b2, n_j);
}
void split_attribute(float n_i, float t_i, float n_j, float t_j, float c, out vec3 first, out vec3 second) {
    float a2 = n_i + c * t_i;
    float b2 = n_j - c * t_j;
    float m = 0.5 * (a2 + b2);
    first = vec3(n_i, a2, m);
    second = vec3(m, b2, n_j);
}

// Split one segment (nodes i -> j) into its two sub-segments with constant c. Without a
// colour spline the colour control points are ones, as in JAX.
void split(Node ni, Node nj, float c, bool has_color, out SubSegment subs[2]) {
    split_attribute(ni.position, ni.tangent, nj.position, nj.tangent, c, subs[0].control, subs[1].control);
    split_attribute(ni.radius, ni.radius_tangent, nj.radius, nj.radius_tangent, c, subs[0].control_radius, subs[1].control_radius);
    if (has_color) {
        split_attribute(ni.color, ni.color_tangent, nj.color, nj.color_tangent, c, subs[0].control_color, subs[1].control_color);
    } else {
        subs[0].control_color = vec3[3](vec3(1.0), vec3(1.0), vec3(1.0));
        subs[1].control_color = vec3[3](vec3(1.0), vec3(1.0), vec3(1.0));
    }
    subs[0].half_index = 0;
    subs[1].half_index = 1;
}

// The cubic Hermite curve itself at parameter t (for references and tests).
vec3 hermite_eval(vec3 n_i, vec3 t_i, vec3 n_j, vec3 t_j, float t) {
    float t2 = t * t, t3 = t * t * t;
    float h00 = 2.0 * t3 - 3.0 * t2 + 1.0;
    float h10 = t3 - 2.0 * t2 + t;
    float h01 = -2.0 * t3 + 3.0 * t2;
    float h11 = t3 - t2;
    return h00 * n_i + h10 * t_i + h01 * n_j + h11 * t_j;
}

// Quadratic Bezier with control points `control` at t.
vec3 bezier2_eval(vec3 control[3], float t) {
    float s = 1.0 - t;
    return s * s * control[0] + 2.0 * s * t * control[1] + t * t * control[2];
}
