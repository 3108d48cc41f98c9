/* Whole frames through Embree 4 (ROUND_HERMITE curves + SPHERE_POINT end caps), for
 * experiments/render_bench.py. The Embree calls it needs are declared in _embree4.h (the
 * embreex wheel ships the library, not the headers). One rtcIntersect1 per pixel ray in an OpenMP
 * loop over rows; the rays are tubejax.camera.Camera.rays' (same formula, float32).
 * Build: cc -O2 -fopenmp -shared -fPIC _embree_render.c -o X.so LIBEMBREE -Wl,-rpath,DIR */
#include <math.h>
#include <omp.h>
#include <stddef.h>
#include <stdio.h>
#include <string.h>

#include "_embree4.h"

typedef struct __attribute__((aligned(16))) {
    float org[3], tnear, dir[3], time, tfar;
    unsigned mask, id, flags;
    float ng[3], u, v;
    unsigned prim, geom, inst[1], pad[16]; /* generous: builds with instance arrays add fields */
} RayHit;

static RTCDevice device;
static RTCScene scene;

/* Scene of `nseg` curves (vertex/tangent: 2 nodes per segment, x y z r / dx dy dz dr) and
 * `nsph` spheres (x y z r). Returns 0 on success. */
int tj_build(const float *vertex, const float *tangent, int nseg, const float *spheres, int nsph, int threads) {
    char config[64];
    snprintf(config, sizeof config, threads > 0 ? "threads=%d" : "", threads);
    device = rtcNewDevice(config);
    if (!device) return 1;
    scene = rtcNewScene(device);
    RTCGeometry curve = rtcNewGeometry(device, ROUND_HERMITE);
    unsigned *idx = rtcSetNewGeometryBuffer(curve, BUF_INDEX, 0, FMT_UINT, 4, nseg);
    float *v = rtcSetNewGeometryBuffer(curve, BUF_VERTEX, 0, FMT_FLOAT4, 16, 2 * (size_t)nseg);
    float *t = rtcSetNewGeometryBuffer(curve, BUF_TANGENT, 0, FMT_FLOAT4, 16, 2 * (size_t)nseg);
    if (!idx || !v || !t) return 2;
    for (int k = 0; k < nseg; ++k) idx[k] = 2u * (unsigned)k;
    memcpy(v, vertex, 32 * (size_t)nseg);
    memcpy(t, tangent, 32 * (size_t)nseg);
    rtcCommitGeometry(curve);
    rtcAttachGeometry(scene, curve);
    rtcReleaseGeometry(curve);
    if (nsph > 0) {
        RTCGeometry sph = rtcNewGeometry(device, SPHERE_POINT);
        float *s = rtcSetNewGeometryBuffer(sph, BUF_VERTEX, 0, FMT_FLOAT4, 16, nsph);
        if (!s) return 3;
        memcpy(s, spheres, 16 * (size_t)nsph);
        rtcCommitGeometry(sph);
        rtcAttachGeometry(scene, sph);
        rtcReleaseGeometry(sph);
    }
    rtcCommitScene(scene);
    return rtcGetDeviceError(device);
}

/* One frame: camera = eye[3], right[3], up[3], forward[3], tan_half; distance (w*h, row 0
 * at the top; INFINITY on a miss) and geometry id per pixel. Returns seconds. */
double tj_frame(const float *camera, int width, int height, float near, float *distance) {
    const float *eye = camera, *right = camera + 3, *up = camera + 6, *fwd = camera + 9;
    float tan_half = camera[12], aspect = (float)width / (float)height;
    double t0 = omp_get_wtime();
#pragma omp parallel for schedule(dynamic, 4)
    for (int row = 0; row < height; ++row) {
        RayHit rh;
        float ys = (1.0f - (row + 0.5f) / height * 2.0f) * tan_half;
        for (int col = 0; col < width; ++col) {
            float xs = ((col + 0.5f) / width * 2.0f - 1.0f) * tan_half * aspect;
            float d[3], n = 0.0f;
            for (int a = 0; a < 3; ++a) {
                d[a] = fwd[a] + xs * right[a] + ys * up[a];
                n += d[a] * d[a];
            }
            n = sqrtf(n);
            for (int a = 0; a < 3; ++a) {
                rh.org[a] = eye[a];
                rh.dir[a] = d[a] / n;
            }
            rh.tnear = near;
            rh.tfar = INFINITY;
            rh.time = 0.0f;
            rh.mask = INVALID;
            rh.flags = 0;
            rh.geom = INVALID;
            rtcIntersect1(scene, &rh, NULL);
            distance[(size_t)row * width + col] = rh.geom == INVALID ? INFINITY : rh.tfar;
        }
    }
    return omp_get_wtime() - t0;
}

void tj_release(void) {
    if (scene) rtcReleaseScene(scene);
    if (device) rtcReleaseDevice(device);
    scene = device = NULL;
}
