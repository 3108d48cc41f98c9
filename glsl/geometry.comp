// Compute harness for the geometry stage's code: split every segment (split.glsl) and box
// both halves (obb.glsl), to validate them against tubejax.split and tubejax.obb.
#include "split.glsl"
#include "obb.glsl"

layout(local_size_x = 64) in;

struct GpuNode {
    vec4 position_radius;
    vec4 tangent_radius;
    vec4 color;
    vec4 color_tangent;
};
layout(std430, binding = 0) readonly buffer Nodes { GpuNode nodes[]; };
layout(std430, binding = 1) readonly buffer Segments { ivec2 segments[]; };
// Per sub-segment, 11 vec4: control[3] (w: radius), color[3], axes[3], lower, upper.
layout(std430, binding = 2) writeonly buffer Results { vec4 results[]; };

uniform uint u_count;
uniform float u_split_constant;
uniform bool u_has_color;

Node node(int k) {
    GpuNode n = nodes[k];
    return Node(n.position_radius.xyz, n.position_radius.w, n.tangent_radius.xyz, n.tangent_radius.w, n.color.xyz, n.color_tangent.xyz);
}

void main() {
    uint s = gl_GlobalInvocationID.x;
    if (s >= u_count) return;
    ivec2 ij = segments[s];
    SubSegment subs[2];
    split(node(ij.x), node(ij.y), u_split_constant, u_has_color, subs);
    for (int k = 0; k < 2; ++k) {
        uint base = (2u * s + uint(k)) * 11u;
        OBB box = obb(subs[k].control, subs[k].control_radius);
        for (int c = 0; c < 3; ++c) {
            results[base + uint(c)] = vec4(subs[k].control[c], subs[k].control_radius[c]);
            results[base + 3u + uint(c)] = vec4(subs[k].control_color[c], 0.0);
            results[base + 6u + uint(c)] = vec4(box.axes[c], 0.0);
        }
        results[base + 9u] = vec4(box.lower, 0.0);
        results[base + 10u] = vec4(box.upper, 0.0);
    }
}
