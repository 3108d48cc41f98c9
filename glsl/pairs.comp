// Compute harness: `intersect` on arbitrary (ray, piece) pairs, one invocation each.
// Validates the GLSL twin number for number against tubejax.methods (METHOD, see
// intersect.glsl). A piece has CONTROL_POINTS control points: 3 (quadratic sub-segment) or
// 4 (whole cubic segment, METHOD_CUBIC).
#include "intersect.glsl"
#include "sphere_tracing.glsl"
#include "adaptive.glsl"

#ifndef CONTROL_POINTS
#define CONTROL_POINTS 3
#endif
#if (METHOD == METHOD_CUBIC) != (CONTROL_POINTS == 4)
#error "METHOD_CUBIC takes 4 control points per piece, the other methods 3"
#endif

layout(local_size_x = 64) in;

struct Pair {
    vec4 origin;                   // xyz
    vec4 direction;                // xyz
    vec4 control[CONTROL_POINTS];  // xyz: control point, w: radius control value
    vec4 color[CONTROL_POINTS];    // xyz: colour control point
};
struct PairResult {
    vec4 result;  // hit (0/1), distance, t, iterations used
    vec4 normal;
    vec4 color;
};
layout(std430, binding = 0) readonly buffer Pairs { Pair pairs[]; };
layout(std430, binding = 1) writeonly buffer Results { PairResult results[]; };

uniform uint u_offset;
uniform uint u_count;
uniform int u_iterations;
uniform float u_near;
#ifdef ADAPTIVE
uniform float u_pixel_angle;
uniform float u_fraction;
uniform int u_min_iterations;
uniform float u_normal_tolerance;
#endif

void main() {
    uint i = u_offset + gl_GlobalInvocationID.x;
    if (i >= u_count) return;
    Pair p = pairs[i];
#if CONTROL_POINTS == 4
    vec3 control[4] = vec3[4](p.control[0].xyz, p.control[1].xyz, p.control[2].xyz, p.control[3].xyz);
    vec4 radius = vec4(p.control[0].w, p.control[1].w, p.control[2].w, p.control[3].w);
    vec3 color[4] = vec3[4](p.color[0].xyz, p.color[1].xyz, p.color[2].xyz, p.color[3].xyz);
#else
    vec3 control[3] = vec3[3](p.control[0].xyz, p.control[1].xyz, p.control[2].xyz);
    vec3 radius = vec3(p.control[0].w, p.control[1].w, p.control[2].w);
    vec3 color[3] = vec3[3](p.color[0].xyz, p.color[1].xyz, p.color[2].xyz);
#endif
#ifdef ADAPTIVE
    int iterations = adaptive_iterations(p.origin.xyz, control, radius, u_pixel_angle, u_fraction, u_min_iterations, u_iterations, u_normal_tolerance);
#else
    int iterations = u_iterations;
#endif
    Hit h = intersect(p.origin.xyz, p.direction.xyz, control, radius, color, iterations, u_near);
    results[i].result = vec4(h.hit ? 1.0 : 0.0, h.distance, h.t, float(iterations));
    results[i].normal = vec4(h.normal, 0.0);
    results[i].color = vec4(h.color, 0.0);
}
