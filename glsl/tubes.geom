// Geometry shader: split the segment into two quadratics (one invocation each) and emit the
// tight oriented box of each as one 14-vertex triangle strip, with the sub-segment's control
// points as flat attributes for the fragment shader's ray cast.
#include "split.glsl"
#include "obb.glsl"

layout(lines, invocations = 2) in;
layout(triangle_strip, max_vertices = 14) out;

in VertexData {
    vec4 position_radius;
    vec4 tangent_radius;
    vec3 color;
    vec3 color_tangent;
} vs_in[];

flat out vec3 gs_control[3];
flat out vec3 gs_radius;
flat out vec3 gs_color[3];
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
    SubSegment subs[2];
    split(node(0), node(1), u_split_constant, u_has_color, subs);
    SubSegment s = subs[gl_InvocationID];
    mat4 to_world = obb_matrix(obb(s.control, s.control_radius));
    for (int v = 0; v < 14; ++v) {
        int c = STRIP[v];
        vec4 corner = vec4(float(c & 1), float((c >> 1) & 1), float((c >> 2) & 1), 1.0);
        gl_Position = u_view_projection * (to_world * corner);
        gs_control = s.control;
        gs_radius = s.control_radius;
        gs_color = s.control_color;
        gs_segment = gl_PrimitiveIDIn;
        gs_half = s.half_index;
        EmitVertex();
    }
    EndPrimitive();
}
