// Flat colour for the box wireframe overlay of the viewer.
uniform vec3 u_box_color;
layout(location = 0) out vec4 out_color;
void main() {
    out_color = vec4(u_box_color, 1.0);
}
