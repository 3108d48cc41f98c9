// Fragment shader: cast the pixel's ray against the box's sub-segment (the same `intersect`
// as tubejax/_intersect.py, or the METHOD's: see intersect.glsl), discard misses, write
// depth, shaded colour and the hit data. METHOD_CUBIC: whole cubic pieces (cubic.glsl).
#include "intersect.glsl"
#include "sphere_tracing.glsl"
#include "adaptive.glsl"
#include "shade.glsl"

#ifndef CONTROL_POINTS
#define CONTROL_POINTS 3
#endif

flat in vec3 gs_control[CONTROL_POINTS];
#if CONTROL_POINTS == 4
flat in vec4 gs_radius;
#else
flat in vec3 gs_radius;
#endif
flat in vec3 gs_color[CONTROL_POINTS];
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
#ifdef ADAPTIVE
uniform float u_pixel_angle;
uniform float u_fraction;
uniform int u_min_iterations;
uniform float u_normal_tolerance;
#endif

layout(location = 0) out vec4 out_color;
// distance, curve parameter of the cubic segment, segment id + 1, 1
layout(location = 1) out vec4 out_data;

void main() {
    vec2 ndc = gl_FragCoord.xy / u_viewport * 2.0 - 1.0;
    vec3 d = u_forward + (ndc.x * u_tan_half * u_aspect) * u_right + (ndc.y * u_tan_half) * u_up;
    d = d / length(d);
#ifdef ADAPTIVE
    // Per fragment: the count follows the box's projected size (u_iterations: the upper limit).
    int iterations = adaptive_iterations(u_eye, gs_control, gs_radius, u_pixel_angle, u_fraction, u_min_iterations, u_iterations, u_normal_tolerance);
#else
    int iterations = u_iterations;
#endif
    Hit hit = intersect(u_eye, d, gs_control, gs_radius, gs_color, iterations, u_near);
    if (!hit.hit || hit.distance >= u_far) discard;
    // Linear depth: the depth buffer is 24-bit fixed point, where distance / far keeps a
    // resolution of 6e-8 far, while projective depth (near/far = 1/4000) would lose ~1e-4
    // of the distance. Boxes are only a proxy, so nothing else depends on projective depth.
    gl_FragDepth = hit.distance / u_far;
    vec3 albedo = u_has_color ? hit.color : vec3(DEFAULT_ALBEDO);
    out_color = vec4(shade(albedo, hit.normal, d), 1.0);
#if METHOD == METHOD_CUBIC
    float t_segment = hit.t;
#else
    float t_segment = 0.5 * (float(gs_half) + hit.t);
#endif
    out_data = vec4(hit.distance, t_segment, float(gs_segment + 1), 1.0);
}
