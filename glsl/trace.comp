// Compute harness: nearest hit of each ray over a whole tube set (the twin of tubejax.trace
// without its "start inside: follow the union" step): through the BVH (bvh.glsl) when
// BVH_STACK is defined, else over the pieces [u_piece_begin, u_piece_end) in order, folded
// into the previous dispatch's records (the host splits the pieces into ranges that fit the
// loop budget, bvh.glsl's loop_budget_left). On equal distances the lower piece wins, as in
// JAX. With METHOD_CUBIC the pieces are whole cubic segments
// (tubejax.methods.cubic.hermite_to_bezier), else the split's halves (split.glsl). With
// ADAPTIVE the count per piece is glsl/adaptive.glsl's (u_iterations the upper limit).
layout(local_size_x = 64) in;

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
#ifndef BVH_STACK
#define BVH_STACK 1
#define BRUTE_FORCE 1
uniform int u_piece_begin;
uniform int u_piece_end;
#endif
#include "bvh.glsl"

layout(std430, binding = 2) readonly buffer Rays { vec4 rays[]; };  // origin, direction per ray
// Per ray: (hit, distance, t of the cubic segment, segment id), (normal, budget spent), colour.
layout(std430, binding = 3) writeonly buffer Results { vec4 results[]; };
// The brute force's records before this dispatch's pieces (the same layout; zeros: misses).
layout(std430, binding = 6) readonly buffer Previous { vec4 previous[]; };
// Set to 1 by any invocation whose loops ran out of the budget (the host clears it).
layout(std430, binding = 7) buffer Spent { uint spent; };

void main() {
    uint i = u_offset + gl_GlobalInvocationID.x;
    if (i >= u_count) return;
    vec3 origin = rays[2 * i].xyz, direction = rays[2 * i + 1].xyz;
    int piece;
    float t_segment;
#ifdef BRUTE_FORCE
    vec4 record = previous[3 * i];
    Hit best = Hit(false, record.x > 0.5 ? record.y : FAR, 0.0, previous[3 * i + 1].xyz, previous[3 * i + 2].xyz);
    piece = -1;  // none of this range yet
    t_segment = record.z;
    for (int p = u_piece_begin; p < u_piece_end; ++p) {
        float ts;
        Hit h = piece_intersect(p, origin, direction, u_near, ts);
        if (h.hit && h.distance < best.distance) {  // ranges come in order: ties keep the lower piece
            best = h;
            piece = p;
            t_segment = ts;
        }
    }
    int segment = piece < 0 ? int(record.w) : (METHOD == METHOD_CUBIC ? piece : piece >> 1);
#else
    Hit best = bvh_nearest(origin, direction, u_near, piece, t_segment);
    int segment = METHOD == METHOD_CUBIC ? piece : piece >> 1;
#endif
    bool hit = best.distance < FAR;
    bool cut = !loop_budget_left();
    if (cut) spent = 1u;
    results[3 * i] = vec4(hit ? 1.0 : 0.0, best.distance, hit ? t_segment : 0.0, float(hit ? segment : -1));
    results[3 * i + 1] = vec4(best.normal, cut ? 1.0 : 0.0);
    results[3 * i + 2] = vec4(best.color, 0.0);
}
