// Whole-frame ray caster: one invocation per pixel casts the same ray as tubes.frag (the
// camera as tubejax.camera.Camera.rays builds it), finds the nearest hit through the BVH
// (bvh.glsl) and writes what the raster path writes: shaded colour (shade.glsl) and
// (distance, t of the segment, segment id + 1, 1); alpha 0 where nothing is hit.
// Anti-aliasing: the targets hold the sample image (u_factor x the pixels, as
// glsl/samples.frag lays out the raster path's samples): texel px casts the ray through its
// pixel's sample u_cell_offset[cell] (from the pixel's bottom-left corner), cells row-major
// from the top (tubejax/_style.py); the host finishes it (tubejax/_post.py).
// A sample whose search ran out of the driver's loop budget (loop_budget_left) is appended
// to `spent`; the host traces those rays again in piece ranges (trace.comp's brute force)
// and this shader built with FINISH stores their records (tubejax/gl/_raycast.py).
layout(local_size_x = 8, local_size_y = 8) in;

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
uniform float u_split_constant;
uniform bool u_has_color;
uniform int u_factor;
uniform vec2 u_cell_offset[16];
#ifdef ADAPTIVE
uniform float u_pixel_angle;
uniform float u_fraction;
uniform int u_min_iterations;
uniform float u_normal_tolerance;
#define PIECE_ITERATIONS(control, radius) adaptive_iterations(u_eye, control, radius, u_pixel_angle, u_fraction, u_min_iterations, u_iterations, u_normal_tolerance)
#else
#define PIECE_ITERATIONS(control, radius) u_iterations
#endif
#include "bvh.glsl"
#include "shade.glsl"

layout(rgba32f, binding = 0) uniform writeonly image2D u_color;
layout(rgba32f, binding = 1) uniform writeonly image2D u_data;

// The spent samples: texel (x + y * width of the sample image) and ray direction. Entries past
// u_spent_capacity are not written, but the count goes on (the host grows the list, redraws).
struct SpentSample {
    vec3 direction;
    int texel;
};
layout(std430, binding = 8) buffer Spent {
    uint spent_count;
    SpentSample spent[];
};
uniform uint u_spent_capacity;
#ifdef FINISH
// trace.comp's records of the spent samples, in their order: (hit, distance, t of the
// segment, segment), (normal, -), (colour, -).
layout(std430, binding = 3) readonly buffer Records { vec4 records[]; };
uniform uint u_count;
#endif

// Unit direction of the ray of sample texel `px`.
vec3 sample_direction(ivec2 px) {
    int cell = (u_factor - 1 - px.y % u_factor) * u_factor + px.x % u_factor;
    // The sample's position in the frame (gl_FragCoord of a pixel when u_factor is 1).
    vec2 ndc = (vec2(px / u_factor) + u_cell_offset[cell]) / u_viewport * 2.0 - 1.0;
    vec3 d = u_forward + (ndc.x * u_tan_half * u_aspect) * u_right + (ndc.y * u_tan_half) * u_up;
    return d / length(d);
}

// Write sample `px`: the hit's shaded colour and (distance, t, segment + 1, 1), or background.
void store_sample(ivec2 px, vec3 d, Hit hit, int segment, float t_segment) {
    if (!hit.hit || hit.distance >= u_far) {
        imageStore(u_color, px, vec4(BACKGROUND, 0.0));
        imageStore(u_data, px, vec4(BACKGROUND, 0.0));
        return;
    }
    vec3 albedo = u_has_color ? hit.color : vec3(DEFAULT_ALBEDO);
    imageStore(u_color, px, vec4(shade(albedo, hit.normal, d), 1.0));
    imageStore(u_data, px, vec4(hit.distance, t_segment, float(segment + 1), 1.0));
}

void main() {
    int width = int(u_viewport.x) * u_factor;
#ifdef FINISH
    uint i = gl_WorkGroupID.x * 64u + gl_LocalInvocationIndex;
    if (i >= u_count) return;
    ivec2 px = ivec2(spent[i].texel % width, spent[i].texel / width);
    vec4 record = records[3 * i];
    Hit hit = Hit(record.x > 0.5, record.y, record.z, records[3 * i + 1].xyz, records[3 * i + 2].xyz);
    store_sample(px, spent[i].direction, hit, int(record.w), record.z);
#else
    ivec2 px = ivec2(gl_GlobalInvocationID.xy);  // a texel of the sample image
    if (px.x >= width || px.y >= int(u_viewport.y) * u_factor) return;
    vec3 d = sample_direction(px);
    int piece;
    float t_segment;
    Hit hit = bvh_nearest(u_eye, d, u_near, piece, t_segment);
    if (!loop_budget_left()) {
        uint k = atomicAdd(spent_count, 1u);
        if (k < u_spent_capacity) spent[k] = SpentSample(d, px.x + px.y * width);
    }
    store_sample(px, d, hit, METHOD == METHOD_CUBIC ? piece : piece >> 1, t_segment);
#endif
}
