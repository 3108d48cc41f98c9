// Compute harness: `intersect` on arbitrary (ray, sub-segment) pairs, one invocation each.
// Validates the GLSL twin number for number against tubejax.intersect.
#include "intersect.glsl"

layout(local_size_x = 64) in;

struct Pair {
    vec4 origin;      // xyz
    vec4 direction;   // xyz
    vec4 control[3];  // xyz: control point, w: radius control value
    vec4 color[3];    // xyz: colour control point
};
struct PairResult {
    vec4 result;  // hit (0/1), distance, t, unused
    vec4 normal;
    vec4 color;
};
layout(std430, binding = 0) readonly buffer Pairs { Pair pairs[]; };
layout(std430, binding = 1) writeonly buffer Results { PairResult results[]; };

uniform uint u_offset;
uniform uint u_count;
uniform int u_iterations;
uniform float u_near;

void main() {
    uint i = u_offset + gl_GlobalInvocationID.x;
    if (i >= u_count) return;
    Pair p = pairs[i];
    vec3 control[3] = vec3[3](p.control[0].xyz, p.control[1].xyz, p.control[2].xyz);
    vec3 radius = vec3(p.control[0].w, p.control[1].w, p.control[2].w);
    vec3 color[3] = vec3[3](p.color[0].xyz, p.color[1].xyz, p.color[2].xyz);
    Hit h = intersect(p.origin.xyz, p.direction.xyz, control, radius, color, u_iterations, u_near);
    results[i].result = vec4(h.hit ? 1.0 : 0.0, h.distance, h.t, 0.0);
    results[i].normal = vec4(h.normal, 0.0);
    results[i].color = vec4(h.color, 0.0);
}
