// Renderer set-up pass (once per tube set): every piece the fragment shader intersects, with
// its tight oriented box, into storage buffers that the per-frame proxy pass and the fragment
// shader read by piece index. A piece is a whole cubic segment (METHOD_CUBIC, as tubes.geom
// draws it) or one of the two quadratic halves of the split. Pieces are written in the order
// `order` gives (segments sorted along a space-filling curve), so consecutive pieces are
// close in space and a run of them (a chunk) has a small bounding box for culling.
#include "split.glsl"
#include "obb.glsl"

#ifndef CONTROL_POINTS
#define CONTROL_POINTS 3
#endif

layout(local_size_x = 64) in;

struct GpuNode {
    vec4 position_radius;
    vec4 tangent_radius;
    vec4 color;
    vec4 color_tangent;
};
layout(std430, binding = 0) readonly buffer Nodes { GpuNode nodes[]; };
layout(std430, binding = 1) readonly buffer Segments { ivec2 segments[]; };
layout(std430, binding = 2) readonly buffer Order { int order[]; };
// Per piece: CONTROL_POINTS x (control point, radius) | CONTROL_POINTS colours |
// box: axes[3] (w 0), lower (w: segment id), upper (w: half index).
layout(std430, binding = 3) writeonly buffer Shape { vec4 shape[]; };
layout(std430, binding = 4) writeonly buffer Colour { vec4 colour[]; };
layout(std430, binding = 5) writeonly buffer Boxes { vec4 boxes[]; };

uniform uint u_offset;
uniform uint u_count;
uniform float u_split_constant;
uniform bool u_has_color;

Node node(int k) {
    GpuNode n = nodes[k];
    return Node(n.position_radius.xyz, n.position_radius.w, n.tangent_radius.xyz, n.tangent_radius.w, n.color.xyz, n.color_tangent.xyz);
}

void main() {
    uint i = u_offset + gl_GlobalInvocationID.x;
    if (i >= u_count) return;
#if METHOD == METHOD_CUBIC
    int segment = order[i];
    ivec2 ij = segments[segment];
    Node ni = node(ij.x), nj = node(ij.y);
    // tubejax.methods.cubic.hermite_to_bezier (as tubes.geom); colour ones without a colour spline.
    vec3 control[4] = vec3[4](ni.position, ni.position + ni.tangent / 3.0, nj.position - nj.tangent / 3.0, nj.position);
    vec4 radius = vec4(ni.radius, ni.radius + ni.radius_tangent / 3.0, nj.radius - nj.radius_tangent / 3.0, nj.radius);
    vec3 color[4] = vec3[4](vec3(1.0), vec3(1.0), vec3(1.0), vec3(1.0));
    if (u_has_color) color = vec3[4](ni.color, ni.color + ni.color_tangent / 3.0, nj.color - nj.color_tangent / 3.0, nj.color);
    OBB box = obb_cubic(control, radius);
    int half_index = 0;
#else
    int segment = order[i >> 1];
    ivec2 ij = segments[segment];
    SubSegment subs[2];
    split(node(ij.x), node(ij.y), u_split_constant, u_has_color, subs);
    SubSegment s = subs[i & 1u];
    vec3 control[3] = s.control, color[3] = s.control_color;
    vec3 radius = s.control_radius;
    OBB box = obb(s.control, s.control_radius);
    int half_index = s.half_index;
#endif
    uint base = i * uint(CONTROL_POINTS);
    for (int k = 0; k < CONTROL_POINTS; ++k) {
        shape[base + uint(k)] = vec4(control[k], radius[k]);
        colour[base + uint(k)] = vec4(color[k], 0.0);
    }
    for (int a = 0; a < 3; ++a) boxes[5u * i + uint(a)] = vec4(box.axes[a], 0.0);
    boxes[5u * i + 3u] = vec4(box.lower, intBitsToFloat(segment));
    boxes[5u * i + 4u] = vec4(box.upper, float(half_index));
}
