// Fragment shader: cast the pixel's ray against the box's sub-segment (the same `intersect`
// as tubejax/_intersect.py), discard misses, write depth, shaded colour and the hit data.
#include "intersect.glsl"
#include "shade.glsl"

flat in vec3 gs_control[3];
flat in vec3 gs_radius;
flat in vec3 gs_color[3];
flat in int gs_segment;
flat in int gs_half;

// The camera as tubejax.camera.Camera.rays builds pixel rays (same formula, float32).
uniform vec3 u_eye;
uniform vec3 u_right;
uniform vec3 u_up;
uniform vec3 u_forward;
uniform float u_tan_half;
uniform float u_aspect;
uniform vec2 u_viewport;
uniform float u_near;
uniform float u_far;
uniform int u_iterations;
uniform bool u_has_color;

layout(location = 0) out vec4 out_color;
// distance, curve parameter of the cubic segment, segment id + 1, 1
layout(location = 1) out vec4 out_data;

void main() {
    vec2 ndc = gl_FragCoord.xy / u_viewport * 2.0 - 1.0;
    vec3 d = u_forward + (ndc.x * u_tan_half * u_aspect) * u_right + (ndc.y * u_tan_half) * u_up;
    d = d / length(d);
    Hit hit = intersect(u_eye, d, gs_control, gs_radius, gs_color, u_iterations, u_near);
    if (!hit.hit || hit.distance >= u_far) discard;
    // Linear depth: the depth buffer is 24-bit fixed point, where distance / far keeps a
    // resolution of 6e-8 far, while projective depth (near/far = 1/4000) would lose ~1e-4
    // of the distance. Boxes are only a proxy, so nothing else depends on projective depth.
    gl_FragDepth = hit.distance / u_far;
    vec3 albedo = u_has_color ? hit.color : vec3(DEFAULT_ALBEDO);
    out_color = vec4(shade(albedo, hit.normal, d), 1.0);
    out_data = vec4(hit.distance, 0.5 * (float(gs_half) + hit.t), float(gs_segment + 1), 1.0);
}
