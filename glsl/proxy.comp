// Per-frame proxy pass: for every piece of the chunks the host kept (frustum, occlusion,
// front-to-back order), a view-aligned billboard of 2 triangles in place of the paper's
// 12-triangle box: the rectangle, oriented along the projected chord, that holds the
// projection of the piece's oriented box. Parts of the box behind the near plane are cut
// off at it (its edges clipped), and such a box gets the screen-aligned rectangle of what is
// left. Its depth is constant, the eye's distance to the box over `u_far`: never behind the
// tube, so a driver that honours `depth_greater` can reject hidden fragments early.
// A piece outside the view gets four equal vertices outside the clip volume (no triangle).

layout(local_size_x = 64) in;

#ifndef CONTROL_POINTS
#define CONTROL_POINTS 3
#endif
layout(std430, binding = 3) readonly buffer Shape { vec4 shape[]; };
layout(std430, binding = 5) readonly buffer Boxes { vec4 boxes[]; };
layout(std430, binding = 6) readonly buffer Chunks { int chunk_list[]; };
layout(std430, binding = 7) writeonly buffer Quads { vec4 quads[]; };
layout(std430, binding = 8) writeonly buffer SlotPiece { int slot_piece[]; };

uniform mat4 u_view_projection;
uniform vec3 u_eye;
uniform vec2 u_viewport;
uniform float u_far;
uniform uint u_first_slot;
uniform uint u_last_slot;
uniform uint u_chunk;
uniform uint u_num_pieces;
// Level of detail: the largest error allowed, in pixels (0: exact pieces everywhere), and
// the pixel footprint per unit distance (2 tan(fov / 2) / height).
uniform float u_lod;
uniform float u_pixel_scale;

// Round cones for the piece (lod.glsl), 0 for the exact intersection: the fewest chords K
// whose polyline stays within u_lod pixels at the box's distance, if K <= LOD_MAX_CONES.
int lod_cones(uint piece, float distance) {
    if (u_lod <= 0.0) return 0;
    float dev = 0.0;
    for (int k = 0; k + 2 < CONTROL_POINTS; ++k) {
        vec4 b0 = shape[piece * uint(CONTROL_POINTS) + uint(k)], b1 = shape[piece * uint(CONTROL_POINTS) + uint(k) + 1u], b2 = shape[piece * uint(CONTROL_POINTS) + uint(k) + 2u];
        vec4 second = b0 - 2.0 * b1 + b2;
        dev = max(dev, length(second.xyz) + abs(second.w));
    }
    dev *= float(CONTROL_POINTS - 1) * float(CONTROL_POINTS - 2) / 8.0;  // n (n - 1) / 8
    float allowed = u_lod * u_pixel_scale * distance;
    if (allowed <= 0.0) return 0;
    int cones = max(1, int(ceil(sqrt(dev / allowed))));
    return cones <= LOD_MAX_CONES ? cones : 0;
}

const vec4 CULLED = vec4(-2.0, -2.0, 0.0, 1.0);

// Box corner c (bit 0: x, bit 1: y, bit 2: z) in world space.
vec3 corner(vec3 axes[3], vec3 lower, vec3 upper, int c) {
    vec3 u = vec3((c & 1) != 0 ? upper.x : lower.x, (c & 2) != 0 ? upper.y : lower.y, (c & 4) != 0 ? upper.z : lower.z);
    return axes[0] * u.x + axes[1] * u.y + axes[2] * u.z;
}

void cull(uint slot) {
    for (uint v = 0u; v < 4u; ++v) quads[4u * slot + v] = CULLED;
}

void main() {
    uint slot = u_first_slot + gl_GlobalInvocationID.x;
    if (slot >= u_last_slot) return;
    uint piece = uint(chunk_list[slot / u_chunk]) * u_chunk + slot % u_chunk;
    if (piece >= u_num_pieces) {
        slot_piece[slot] = int(piece);
        cull(slot);
        return;
    }
    vec3 axes[3] = vec3[3](boxes[5u * piece].xyz, boxes[5u * piece + 1u].xyz, boxes[5u * piece + 2u].xyz);
    vec3 lower = boxes[5u * piece + 3u].xyz, upper = boxes[5u * piece + 4u].xyz;
    vec4 clip[8];
    bool front[8];
    bool all_front = true, any_front = false;
    for (int c = 0; c < 8; ++c) {
        clip[c] = u_view_projection * vec4(corner(axes, lower, upper, c), 1.0);
        front[c] = clip[c].z > -clip[c].w;  // in front of the near plane
        all_front = all_front && front[c];
        any_front = any_front || front[c];
    }
    if (!any_front) {
        slot_piece[slot] = int(piece);
        cull(slot);
        return;
    }
    vec2 half_vp = 0.5 * u_viewport;
    // Rectangle axes in pixels: along the projected chord (the box's x axis) if the box is
    // wholly in front, else the screen's.
    vec2 du = vec2(1.0, 0.0);
    if (all_front) {
        vec3 mid = 0.5 * (lower + upper);
        vec4 a = u_view_projection * vec4(axes[0] * lower.x + axes[1] * mid.y + axes[2] * mid.z, 1.0);
        vec4 b = u_view_projection * vec4(axes[0] * upper.x + axes[1] * mid.y + axes[2] * mid.z, 1.0);
        vec2 chord = (b.xy / b.w - a.xy / a.w) * half_vp;
        if (length(chord) > 0.0) du = chord / length(chord);
    }
    vec2 dv = vec2(-du.y, du.x);
    vec2 lo = vec2(FAR), hi = vec2(-FAR);
    for (int c = 0; c < 8; ++c) {
        if (!front[c]) continue;
        vec2 px = clip[c].xy / clip[c].w * half_vp;
        vec2 uv = vec2(dot(px, du), dot(px, dv));
        lo = min(lo, uv);
        hi = max(hi, uv);
    }
    if (!all_front) {
        // Where the box's 12 edges cross the near plane (z = -w).
        for (int c = 0; c < 8; ++c) {
            for (int bit = 1; bit < 8; bit <<= 1) {
                int e = c | bit;
                if (e == c || front[c] == front[e]) continue;
                float s0 = clip[c].z + clip[c].w, s1 = clip[e].z + clip[e].w;
                vec4 p = mix(clip[c], clip[e], s0 / (s0 - s1));
                vec2 px = p.xy / p.w * half_vp;
                lo = min(lo, px);
                hi = max(hi, px);
            }
        }
        // Screen-aligned here: clamp to the viewport (plus a pixel) to keep the numbers small.
        lo = clamp(lo, -half_vp - 1.0, half_vp + 1.0);
        hi = clamp(hi, -half_vp - 1.0, half_vp + 1.0);
    }
    vec2 q[4] = vec2[4](lo.x * du + lo.y * dv, hi.x * du + lo.y * dv, lo.x * du + hi.y * dv, hi.x * du + hi.y * dv);
    vec2 bmin = min(min(q[0], q[1]), min(q[2], q[3])), bmax = max(max(q[0], q[1]), max(q[2], q[3]));
    if (any(greaterThan(bmin, half_vp)) || any(lessThan(bmax, -half_vp))) {
        slot_piece[slot] = int(piece);
        cull(slot);
        return;
    }
    // The eye's distance to the box: a lower bound of every hit distance on the piece.
    vec3 e = vec3(dot(axes[0], u_eye), dot(axes[1], u_eye), dot(axes[2], u_eye));
    float dist = length(e - clamp(e, lower, upper));
    float depth = clamp(dist / u_far, 0.0, 1.0);
    slot_piece[slot] = int(piece) | (lod_cones(piece, dist) << 28);
    for (uint v = 0u; v < 4u; ++v) quads[4u * slot + v] = vec4(q[v] / half_vp, 2.0 * depth - 1.0, 1.0);
}
