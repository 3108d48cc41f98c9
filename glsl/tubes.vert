// Pass-through vertex shader: one vertex per node; the geometry shader sees the two nodes
// of a segment (one indexed line-list draw call for the whole set, as in the paper).
layout(location = 0) in vec4 in_position_radius;
layout(location = 1) in vec4 in_tangent_radius;
layout(location = 2) in vec3 in_color;
layout(location = 3) in vec3 in_color_tangent;

out VertexData {
    vec4 position_radius;
    vec4 tangent_radius;
    vec3 color;
    vec3 color_tangent;
} vs_out;

void main() {
    vs_out.position_radius = in_position_radius;
    vs_out.tangent_radius = in_tangent_radius;
    vs_out.color = in_color;
    vs_out.color_tangent = in_color_tangent;
    gl_Position = vec4(in_position_radius.xyz, 1.0);
}
