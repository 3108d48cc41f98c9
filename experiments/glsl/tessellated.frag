// Smooth shading of the tessellated tubes with the ray caster's Blinn-Phong (shade.glsl).
#include "shade.glsl"
in vec3 v_position;
in vec3 v_normal;
in vec3 v_color;
uniform vec3 u_eye;
layout(location = 0) out vec4 out_color;

void main() {
    vec3 d = normalize(v_position - u_eye);
    out_color = vec4(shade(v_color, normalize(v_normal), d), 1.0);
}
