// Tessellation baseline (experiments/_tessellation.py): a static mesh of swept-circle rings.
layout(location = 0) in vec3 in_position;
layout(location = 1) in vec4 in_normal;  // unit normal * 0.5 + 0.5, unsigned bytes
layout(location = 2) in vec4 in_color;
uniform mat4 u_view_projection;
out vec3 v_position;
out vec3 v_normal;
out vec3 v_color;

void main() {
    v_position = in_position;
    v_normal = in_normal.xyz * 2.0 - 1.0;
    v_color = in_color.rgb;
    gl_Position = u_view_projection * vec4(in_position, 1.0);
}
