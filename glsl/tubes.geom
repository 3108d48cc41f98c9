// Geometry shader: split the segment into two quadratics (one invocation each) and emit the
// tight oriented box of each as one 14-vertex triangle strip, with the sub-segment's control
// points as flat attributes for the fragment shader's ray cast. With METHOD_CUBIC: one
// invocation, the whole segment as one cubic Bezier piece (CONTROL_POINTS = 4) and its box.
#include "split.glsl"
#include "obb.glsl"

#ifndef CONTROL_POINTS
#define CONTROL_POINTS 3
#endif

#if METHOD == METHOD_CUBIC
layout(lines, invocations = 1) in;
#else
layout(lines, invocations = 2) in;
#endif
layout(triangle_strip, max_vertices = 14) out;

in VertexData {
    vec4 position_radius;
    vec4 tangent_radius;
    vec3 color;
    vec3 color_tangent;
} vs_in[];

flat out vec3 gs_control[CONTROL_POINTS];
#if CONTROL_POINTS == 4
flat out vec4 gs_radius;
#else
flat out vec3 gs_radius;
#endif
flat out vec3 gs_color[CONTROL_POINTS];
flat out int gs_segment;
flat out int gs_half;

uniform mat4 u_view_projection;
uniform float u_split_constant;
uniform bool u_has_color;

// Unit-cube corners (bit 0: x, bit 1: y, bit 2: z) of a single strip covering all six faces,
// every triangle wound clockwise seen from outside: with the default front face (CCW) and
// back-face culling only the box's far side is drawn, once per pixel, also with the eye inside.
const int STRIP[14] = int[14](6, 7, 4, 5, 1, 7, 3, 6, 2, 4, 0, 1, 2, 3);

Node node(int k) {
    return Node(vs_in[k].position_radius.xyz, vs_in[k].position_radius.w, vs_in[k].tangent_radius.xyz,
                vs_in[k].tangent_radius.w, vs_in[k].color, vs_in[k].color_tangent);
}

void main() {
#if METHOD == METHOD_CUBIC
    // tubejax.methods.cubic.hermite_to_bezier; colour ones without a colour spline.
    Node ni = node(0), nj = node(1);
    vec3 control[4] = vec3[4](ni.position, ni.position + ni.tangent / 3.0, nj.position - nj.tangent / 3.0, nj.position);
    vec4 radius = vec4(ni.radius, ni.radius + ni.radius_tangent / 3.0, nj.radius - nj.radius_tangent / 3.0, nj.radius);
    vec3 color[4] = vec3[4](vec3(1.0), vec3(1.0), vec3(1.0), vec3(1.0));
    if (u_has_color) color = vec3[4](ni.color, ni.color + ni.color_tangent / 3.0, nj.color - nj.color_tangent / 3.0, nj.color);
    mat4 to_world = obb_matrix(obb_cubic(control, radius));
    int half_index = 0;
#else
    SubSegment subs[2];
    split(node(0), node(1), u_split_constant, u_has_color, subs);
    SubSegment s = subs[gl_InvocationID];
    vec3 control[3] = s.control, color[3] = s.control_color;
    vec3 radius = s.control_radius;
    mat4 to_world = obb_matrix(obb(s.control, s.control_radius));
    int half_index = s.half_index;
#endif
    for (int v = 0; v < 14; ++v) {
        int c = STRIP[v];
        vec4 corner = vec4(float(c & 1), float((c >> 1) & 1), float((c >> 2) & 1), 1.0);
        gl_Position = u_view_projection * (to_world * corner);
        gs_control = control;
        gs_radius = radius;
        gs_color = color;
        gs_segment = gl_PrimitiveIDIn;
        gs_half = half_index;
        EmitVertex();
    }
    EndPrimitive();
}
