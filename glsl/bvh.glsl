// Tube set in storage buffers and its BVH (tubejax._bvh): the nearest hit of one ray over
// all pieces, nearest first with a short stack. Pieces are what METHOD intersects: whole
// cubic segments (METHOD_CUBIC, piece = segment) or the split's quadratic halves (piece =
// 2 segment + half), built on the fly from the nodes. Needs BVH_STACK (#define, from the
// BVH's depth) and the kernel includes; with CHORD_CAPSULES a leaf piece whose chord
// capsules the ray misses is skipped. The includer declares u_iterations, u_near (unused
// here), u_split_constant, u_has_color and PIECE_ITERATIONS. `loop_budget_left` tells a
// search cut short by the driver (u_budget_probe = 2).
#include "split.glsl"
#include "intersect.glsl"
#include "sphere_tracing.glsl"
#include "adaptive.glsl"

#define FLT_EPSILON (1.0 / 8388608.0)  // 2^-23, float32's machine epsilon
#define FLT_MIN 1.17549435e-38  // 2^-126, float32's smallest normal number

struct GpuNode {
    vec4 position_radius;
    vec4 tangent_radius;
    vec4 color;
    vec4 color_tangent;
};
layout(std430, binding = 0) readonly buffer Nodes { GpuNode nodes[]; };
layout(std430, binding = 1) readonly buffer Segments { ivec2 segments[]; };
// Per node, `BVH_WIDTH` child slots: box and child code (tubejax._bvh.BVH). The code is an
// int member, not float bits: a float load may flush or canonicalise those bits.
struct BvhSlot {
    vec3 lower;
    int child;
    vec3 upper;
    int pad;
};
layout(std430, binding = 4) readonly buffer BvhNodes { BvhSlot bvh_slots[]; };
// Per piece: bounding sphere (centre, radius), tubejax._trace.bounding_spheres.
layout(std430, binding = 5) readonly buffer PieceSpheres { vec4 piece_spheres[]; };
#ifdef CHORD_CAPSULES
// Per piece its CAPSULES_PER_PIECE chord capsules (tubejax._bvh.piece_capsules), two entries
// each: (start, reach), (chord, 0).
layout(std430, binding = 9) readonly buffer PieceCapsules { vec4 piece_capsules[]; };
#endif

Node node(int k) {
    GpuNode n = nodes[k];
    return Node(n.position_radius.xyz, n.position_radius.w, n.tangent_radius.xyz, n.tangent_radius.w, n.color.xyz, n.color_tangent.xyz);
}

// Twins of tubejax._traverse.safe_inverse and ray_box.
vec3 safe_inverse(vec3 d) {
    return 1.0 / mix(d, mix(vec3(SLAB_FLOOR), vec3(-SLAB_FLOOR), lessThan(d, vec3(0.0))), lessThan(abs(d), vec3(SLAB_FLOOR)));
}

vec2 ray_box(vec3 origin, vec3 inv_direction, vec3 lower, vec3 upper) {
    vec3 t0 = (lower - origin) * inv_direction, t1 = (upper - origin) * inv_direction;
    vec3 lo = min(t0, t1), hi = max(t0, t1);
    return vec2(max(max(lo.x, lo.y), lo.z), min(min(hi.x, hi.y), hi.z));
}

// Twin of tubejax._traverse.sphere_entry: (entry, exit) of the line through the slightly
// enlarged sphere, entry > exit where it misses.
vec2 sphere_entry(vec3 origin, vec3 direction, vec3 centre, float radius) {
    vec3 w = centre - origin;
    float proj = dot(w, direction);
    float reach = radius * (1.0 + SPHERE_MARGIN);
    float inside = reach * reach + 64.0 * FLT_EPSILON * dot(w, w) - (dot(w, w) - proj * proj);
    if (inside < 0.0) return vec2(1.0, -1.0);
    float half_chord = sqrt(inside);
    return vec2(proj - half_chord, proj + half_chord);
}

// Twin of tubejax._traverse.capsule_meets: whether the ray's line passes within `reach`
// (slightly enlarged) of the segment from `start` to `start + chord`, for a unit `direction`:
// the least squared distance across the line, a quadratic in the segment's parameter
// clamped to [0, 1], in dot products alone; the same margin as `sphere_entry`.
bool capsule_meets(vec3 origin, vec3 direction, vec3 start, vec3 chord, float reach) {
    vec3 w = start - origin;
    float wd = dot(w, direction), ed = dot(chord, direction), we = dot(w, chord), ww = dot(w, w);
    float wpe = we - wd * ed;
    float epe = max(dot(chord, chord) - ed * ed, FLT_MIN);
    float u = clamp(-wpe / epe, 0.0, 1.0);
    float dist2 = ww - wd * wd + u * (2.0 * wpe + u * epe);
    float r = reach * (1.0 + SPHERE_MARGIN);
    return dist2 <= r * r + 64.0 * FLT_EPSILON * ww;
}

// Whether the ray's line meets one of piece `p`'s chord capsules, which hold its tube (as
// tubejax._traverse.test_candidates tests them); always true without CHORD_CAPSULES.
bool capsules_met(int p, vec3 origin, vec3 direction) {
#ifdef CHORD_CAPSULES
    bool met = false;
    for (int c = 0; c < CAPSULES_PER_PIECE; ++c) {  // a constant bound: unrolled, no loop rounds
        int k = 2 * (CAPSULES_PER_PIECE * p + c);
        vec4 a = piece_capsules[k];
        met = met || capsule_meets(origin, direction, a.xyz, piece_capsules[k + 1].xyz, a.w);
    }
    return met;
#else
    return true;
#endif
}

// The kernel on piece `p`; `t_segment`: the hit's parameter on the whole segment.
Hit piece_intersect(int p, vec3 origin, vec3 direction, float near, out float t_segment) {
#if METHOD == METHOD_CUBIC
    ivec2 ij = segments[p];
    Node ni = node(ij.x), nj = node(ij.y);
    vec3 control[4] = vec3[4](ni.position, ni.position + ni.tangent / 3.0, nj.position - nj.tangent / 3.0, nj.position);
    vec4 radius = vec4(ni.radius, ni.radius + ni.radius_tangent / 3.0, nj.radius - nj.radius_tangent / 3.0, nj.radius);
    vec3 color[4] = vec3[4](vec3(1.0), vec3(1.0), vec3(1.0), vec3(1.0));
    if (u_has_color) color = vec3[4](ni.color, ni.color + ni.color_tangent / 3.0, nj.color - nj.color_tangent / 3.0, nj.color);
    Hit h = intersect(origin, direction, control, radius, color, PIECE_ITERATIONS(control, radius), near);
    t_segment = h.t;
#else
    ivec2 ij = segments[p >> 1];
    SubSegment subs[2];
    split(node(ij.x), node(ij.y), u_split_constant, u_has_color, subs);
    SubSegment s = subs[p & 1];
    Hit h = intersect(origin, direction, s.control, s.control_radius, s.control_color, PIECE_ITERATIONS(s.control, s.control_radius), near);
    t_segment = 0.5 * (float(s.half_index) + h.t);
#endif
    return h;
}

// Insert (k, t) into a list kept in decreasing t (the last entry is the nearest).
void insert_far_first(inout int ids[BVH_WIDTH], inout float ts[BVH_WIDTH], inout int n, int k, float t) {
    int m = n++;
    while (m > 0 && ts[m - 1] < t) {
        ids[m] = ids[m - 1];
        ts[m] = ts[m - 1];
        --m;
    }
    ids[m] = k;
    ts[m] = t;
}

// Nearest hit beyond `near` over the set; on equal distances the lower piece wins (as in
// tubejax.trace). Nodes come off a short stack nearest first and are skipped once entered
// beyond the best hit (early exit). The kernel runs at the top of the outer loop, never
// inside the traversal's branches: llvmpipe runs a SIMD group's branches masked, so a
// kernel there costs every node visit of every lane, not only the pieces met.
Hit bvh_nearest(vec3 origin, vec3 direction, float near, out int best_piece, out float best_t) {
    vec3 inv = safe_inverse(direction);
    int stack[BVH_STACK];
    float stack_t[BVH_STACK];
    int top = 1;
    stack[0] = 0;
    stack_t[0] = near;
    int pending[BVH_WIDTH];  // pieces of the last node visited, nearest last
    float pending_t[BVH_WIDTH];
    int npending = 0;
    Hit best = Hit(false, FAR, 0.0, vec3(0.0), vec3(0.0));
    best_piece = -1;
    best_t = 0.0;
    while (true) {
        int p = -1;
        while (top > 0 || npending > 0) {  // the next piece worth the kernel
            if (npending > 0) {
                --npending;
                // The capsules here rather than on insertion: the same kernel calls, no capsule
                // tests of pieces entered beyond the best hit.
                if (pending_t[npending] <= best.distance && capsules_met(pending[npending], origin, direction)) {
                    p = pending[npending];
                    break;
                }
                continue;
            }
            --top;
            if (stack_t[top] > best.distance) continue;
            int base = BVH_WIDTH * stack[top];
            int kids[BVH_WIDTH];
            float kid_t[BVH_WIDTH];
            int n = 0;
            for (int j = 0; j < BVH_WIDTH; ++j) {
                BvhSlot slot = bvh_slots[base + j];
                int k = slot.child;
                if (k == BVH_EMPTY) continue;
                vec2 t = ray_box(origin, inv, slot.lower, slot.upper);
                float t_in = max(t.x, near);
                if (t_in > t.y || t_in > best.distance) continue;
                if (k < 0) {
                    vec4 sph = piece_spheres[-1 - k];
                    vec2 ts = sphere_entry(origin, direction, sph.xyz, sph.w);
                    float enter = max(t_in, ts.x);
                    if (ts.x <= ts.y && ts.y >= near && enter <= best.distance) insert_far_first(pending, pending_t, npending, -1 - k, enter);
                } else {
                    insert_far_first(kids, kid_t, n, k, t_in);
                }
            }
            for (int j = 0; j < n; ++j) {
                stack[top] = kids[j];
                stack_t[top] = kid_t[j];
                ++top;
            }
        }
        if (p < 0) break;
        float ts;
        Hit h = piece_intersect(p, origin, direction, near, ts);
        if (h.hit && (h.distance < best.distance || (h.distance == best.distance && p < best_piece))) {
            best = h;
            best_piece = p;
            best_t = ts;
        }
    }
    return best;
}

uniform int u_budget_probe;  // 2: a loop bound the compiler cannot unroll

// False once Mesa llvmpipe's loop budget is spent (65,535 loop rounds per invocation, every
// loop together, docs/kernel.md): from then on it ends every loop at its first back edge,
// so this loop of u_budget_probe = 2 rounds runs once, and an earlier loop may have been cut
// short (a wrong answer). Always true on drivers without such a budget.
bool loop_budget_left() {
    int rounds = 0;
    for (int k = 0; k < u_budget_probe; ++k) ++rounds;
    return rounds == u_budget_probe;
}
