// Compute harness: nearest hit of each ray over a whole tube set (the twin of tubejax.trace):
// every segment is split on the fly (split.glsl) and both halves intersected, in segment
// order; on equal distances the lower sub-segment wins, as in JAX. With METHOD_CUBIC each
// segment is one cubic Bezier piece instead (tubejax.methods.cubic.hermite_to_bezier). With
// ADAPTIVE the count per piece is glsl/adaptive.glsl's (u_iterations the upper limit).
#include "split.glsl"
#include "intersect.glsl"
#include "sphere_tracing.glsl"
#include "adaptive.glsl"

layout(local_size_x = 64) in;

struct GpuNode {
    vec4 position_radius;
    vec4 tangent_radius;
    vec4 color;
    vec4 color_tangent;
};
layout(std430, binding = 0) readonly buffer Nodes { GpuNode nodes[]; };
layout(std430, binding = 1) readonly buffer Segments { ivec2 segments[]; };
layout(std430, binding = 2) readonly buffer Rays { vec4 rays[]; };  // origin, direction per ray
// Per ray: (hit, distance, t of the cubic segment, segment id), normal, colour.
layout(std430, binding = 3) writeonly buffer Results { vec4 results[]; };

uniform uint u_offset;
uniform uint u_count;
uniform uint u_num_segments;
uniform int u_iterations;
uniform float u_near;
uniform float u_split_constant;
uniform bool u_has_color;
#ifdef ADAPTIVE
uniform float u_pixel_angle;
uniform float u_fraction;
uniform int u_min_iterations;
uniform float u_normal_tolerance;
#define PIECE_ITERATIONS(control, radius) adaptive_iterations(origin, control, radius, u_pixel_angle, u_fraction, u_min_iterations, u_iterations, u_normal_tolerance)
#else
#define PIECE_ITERATIONS(control, radius) u_iterations
#endif

Node node(int k) {
    GpuNode n = nodes[k];
    return Node(n.position_radius.xyz, n.position_radius.w, n.tangent_radius.xyz, n.tangent_radius.w, n.color.xyz, n.color_tangent.xyz);
}

void main() {
    uint i = u_offset + gl_GlobalInvocationID.x;
    if (i >= u_count) return;
    vec3 origin = rays[2 * i].xyz, direction = rays[2 * i + 1].xyz;
    float best = FAR, best_t = 0.0;
    int best_segment = -1;
    vec3 best_normal = vec3(0.0), best_color = vec3(0.0);
    for (uint s = 0u; s < u_num_segments; ++s) {
        ivec2 ij = segments[s];
#if METHOD == METHOD_CUBIC
        Node ni = node(ij.x), nj = node(ij.y);
        vec3 control[4] = vec3[4](ni.position, ni.position + ni.tangent / 3.0, nj.position - nj.tangent / 3.0, nj.position);
        vec4 radius = vec4(ni.radius, ni.radius + ni.radius_tangent / 3.0, nj.radius - nj.radius_tangent / 3.0, nj.radius);
        vec3 color[4] = vec3[4](vec3(1.0), vec3(1.0), vec3(1.0), vec3(1.0));
        if (u_has_color) color = vec3[4](ni.color, ni.color + ni.color_tangent / 3.0, nj.color - nj.color_tangent / 3.0, nj.color);
        Hit h = intersect(origin, direction, control, radius, color, PIECE_ITERATIONS(control, radius), u_near);
        if (h.hit && h.distance < best) {
            best = h.distance;
            best_t = h.t;
            best_segment = int(s);
            best_normal = h.normal;
            best_color = h.color;
        }
#else
        SubSegment subs[2];
        split(node(ij.x), node(ij.y), u_split_constant, u_has_color, subs);
        for (int k = 0; k < 2; ++k) {
            int iterations = PIECE_ITERATIONS(subs[k].control, subs[k].control_radius);
            Hit h = intersect(origin, direction, subs[k].control, subs[k].control_radius, subs[k].control_color, iterations, u_near);
            if (h.hit && h.distance < best) {
                best = h.distance;
                best_t = 0.5 * (float(subs[k].half_index) + h.t);
                best_segment = int(s);
                best_normal = h.normal;
                best_color = h.color;
            }
        }
#endif
    }
    bool hit = best < FAR;
    results[3 * i] = vec4(hit ? 1.0 : 0.0, best, hit ? best_t : 0.0, float(best_segment));
    results[3 * i + 1] = vec4(best_normal, 0.0);
    results[3 * i + 2] = vec4(best_color, 0.0);
}
