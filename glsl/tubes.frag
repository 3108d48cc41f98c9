// Fragment shader: cast the pixel's ray against the box's sub-segment (the same `intersect`
// as tubejax/_intersect.py, or the METHOD's: see intersect.glsl), discard misses, write
// depth, shaded colour and the hit data. METHOD_CUBIC: whole cubic pieces (CONTROL_POINTS 4).
// MSAA: one ray per sample. The colour is premultiplied (alpha 1 on hits, the target is
// cleared to 0), so averaging samples gives colour and coverage (tubejax/_post.py).
#ifdef PIECES
// Where the driver has it (Mesa), the depth this pixel holds so far (early rejection).
#extension GL_ARM_shader_framebuffer_fetch_depth_stencil : enable
#endif
#include "intersect.glsl"
#include "sphere_tracing.glsl"
#include "adaptive.glsl"
#include "shade.glsl"
#ifdef PIECES
#include "lod.glsl"
#endif

#ifndef CONTROL_POINTS
#define CONTROL_POINTS 3
#endif

#ifdef PIECES
// Billboard proxies (proxy.vert): the piece's data from the buffers pieces.comp filled.
flat in int v_piece;
layout(std430, binding = 3) readonly buffer Shape { vec4 shape[]; };
layout(std430, binding = 4) readonly buffer Colour { vec4 colour[]; };
layout(std430, binding = 5) readonly buffer Boxes { vec4 boxes[]; };
// The written depth is never nearer than the proxy's (the eye's distance to the box).
layout(depth_greater) out float gl_FragDepth;
#else
flat in vec3 gs_control[CONTROL_POINTS];
#if CONTROL_POINTS == 4
flat in vec4 gs_radius;
#else
flat in vec3 gs_radius;
#endif
flat in vec3 gs_color[CONTROL_POINTS];
flat in int gs_segment;
flat in int gs_half;
#endif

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

#ifdef COUNT_FRAGMENTS
// Profiling (experiments/render_profile.py): fragments, in the box, ray casts, hits.
layout(std430, binding = 9) buffer Counters { uint counters[4]; };
#define COUNT(k) atomicAdd(counters[k], 1u)
#else
#define COUNT(k)
#endif

layout(location = 0) out vec4 out_color;
// distance, curve parameter of the cubic segment, segment id + 1, 1
layout(location = 1) out vec4 out_data;

#ifdef PIECES
uniform bool u_early_reject;

// Entry distance of the ray into the piece's box (slab test, widened by PROXY_BOX_TOLERANCE
// of its size so rounding cannot cut a hit on its surface); FAR if the ray misses it.
float box_entry(vec3 axes[3], vec3 lower, vec3 upper, vec3 o, vec3 d) {
    vec3 ol = vec3(dot(axes[0], o), dot(axes[1], o), dot(axes[2], o));
    vec3 dl = vec3(dot(axes[0], d), dot(axes[1], d), dot(axes[2], d));
    vec3 pad = vec3(PROXY_BOX_TOLERANCE * max(max(upper.x - lower.x, upper.y - lower.y), upper.z - lower.z));
    vec3 inv = 1.0 / mix(dl, vec3(1.0 / FAR), equal(dl, vec3(0.0)));
    vec3 t0 = (lower - pad - ol) * inv, t1 = (upper + pad - ol) * inv;
    vec3 tn = min(t0, t1), tf = max(t0, t1);
    float entry = max(max(tn.x, tn.y), tn.z), exit_ = min(min(tf.x, tf.y), tf.z);
    return entry <= exit_ && exit_ > 0.0 ? max(entry, 0.0) : FAR;
}
#endif

void main() {
#ifdef MSAA
    // Multisampling: the ray through this sample. Reading gl_SamplePosition makes the
    // driver run the shader once per covered sample, each with its own depth and colour
    // (a ray-cast surface has no triangle edges for plain MSAA to smooth).
    vec2 ndc = (floor(gl_FragCoord.xy) + gl_SamplePosition) / u_viewport * 2.0 - 1.0;
#else
    vec2 ndc = gl_FragCoord.xy / u_viewport * 2.0 - 1.0;
#endif
    vec3 d = u_forward + (ndc.x * u_tan_half * u_aspect) * u_right + (ndc.y * u_tan_half) * u_up;
    d = d / length(d);
#ifdef PIECES
    // proxy.comp's code: the piece, and in bits 28..30 its round-cone count (0: exact).
    int piece = v_piece & 0x0FFFFFFF, cones = (v_piece >> 28) & 7;
    uint base = uint(piece) * uint(CONTROL_POINTS);
    vec3 gs_control[CONTROL_POINTS], gs_color[CONTROL_POINTS];
#if CONTROL_POINTS == 4
    vec4 gs_radius;
#else
    vec3 gs_radius;
#endif
    vec4 lower = boxes[5u * uint(piece) + 3u], upper = boxes[5u * uint(piece) + 4u];
    vec3 axes[3] = vec3[3](boxes[5u * uint(piece)].xyz, boxes[5u * uint(piece) + 1u].xyz, boxes[5u * uint(piece) + 2u].xyz);
    COUNT(0);
    float entry = box_entry(axes, lower.xyz, upper.xyz, u_eye, d);
    bool in_box = entry < u_far;  // in the billboard, but is it in the box?
    if (in_box) COUNT(1);
    bool cast_ray = in_box;
#ifdef GL_ARM_shader_framebuffer_fetch_depth_stencil
    // Hidden behind what this pixel already holds: the depth test would fail (docs/rendering.md).
    cast_ray = cast_ray && !(u_early_reject && entry / u_far >= gl_LastFragDepthARM);
#endif
    // One discard at the end, none before the ray cast: with an early one, llvmpipe (Mesa
    // 22.3) returned misses from the round-cone loops of lod.glsl on lanes that stayed alive.
    for (int k = 0; k < CONTROL_POINTS; ++k) {
        vec4 cr = shape[base + uint(k)];
        gs_control[k] = cr.xyz;
        gs_radius[k] = cr.w;
        gs_color[k] = colour[base + uint(k)].xyz;
    }
    int gs_segment = floatBitsToInt(lower.w), gs_half = int(upper.w);
#else
    COUNT(0);  // the box's fragments are all ray casts
    COUNT(1);
    COUNT(2);
#endif
#ifdef ADAPTIVE
    // Per fragment: the count follows the box's projected size (u_iterations: the upper limit).
    int iterations = adaptive_iterations(u_eye, gs_control, gs_radius, u_pixel_angle, u_fraction, u_min_iterations, u_iterations, u_normal_tolerance);
#else
    int iterations = u_iterations;
#endif
#ifdef PIECES
    Hit hit = Hit(false, FAR, 0.0, vec3(0.0), vec3(0.0));
    if (cast_ray) {
        COUNT(2);
        if (cones > 0) hit = lod_intersect(u_eye, d, gs_control, gs_radius, gs_color, cones, u_near);
        else hit = intersect(u_eye, d, gs_control, gs_radius, gs_color, iterations, u_near);
    }
#else
    Hit hit = intersect(u_eye, d, gs_control, gs_radius, gs_color, iterations, u_near);
#endif
    if (!hit.hit || hit.distance >= u_far) discard;
    COUNT(3);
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
