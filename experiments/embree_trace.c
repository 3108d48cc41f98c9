/* Nearest hit of many rays against Embree 4 ROUND_HERMITE curves: one rtcIntersect1 per ray
 * in an OpenMP loop, so the timing is Embree's and not Python's. Compiled at run time
 * against the embreex wheel's libembree4 by experiments/_embree.py (`trace_scene`); the wheel
 * ships no headers, so the declarations used are in _embree4.h; the ray-hit layout is the
 * Embree 4 API's with RTC_MAX_INSTANCE_LEVEL_COUNT = 1. */
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <math.h>
#include <omp.h>

#include "_embree4.h"

struct RTCRayHit {
    float org_x, org_y, org_z, tnear, dir_x, dir_y, dir_z, time, tfar;
    unsigned mask, id, flags;
    float Ng_x, Ng_y, Ng_z, u, v;
    unsigned primID, geomID, instID[1], instPrimID[1];
    unsigned pad[11];  /* generous: the struct is 16-byte aligned in the real header */
} __attribute__((aligned(16)));

static double now(void) { return omp_get_wtime(); }

/* Segment s runs from vertex[2s] to vertex[2s + 1] (x y z r) with tangents (dx dy dz dr).
 * Out per ray: distance (INFINITY on a miss), segment id (-1), curve parameter u.
 * seconds[0]: scene build (buffers, commit), seconds[1]: the ray loop. Returns 0 on success. */
int trace(const float *vertex, const float *tangent, int nseg, const float *org, const float *dir, int nrays, float tnear,
          int threads, float *distance, int *segment, float *u, double *seconds) {
    char config[64];
    snprintf(config, sizeof config, "threads=%d", threads);
    double t0 = now();
    RTCDevice dev = rtcNewDevice(config);
    if (!dev) return 1;
    RTCScene scene = rtcNewScene(dev);
    RTCGeometry geom = rtcNewGeometry(dev, ROUND_HERMITE);
    unsigned *index = rtcSetNewGeometryBuffer(geom, BUF_INDEX, 0, FMT_UINT, 4, nseg);
    float *vtx = rtcSetNewGeometryBuffer(geom, BUF_VERTEX, 0, FMT_FLOAT4, 16, 2 * (size_t)nseg);
    float *tan = rtcSetNewGeometryBuffer(geom, BUF_TANGENT, 0, FMT_FLOAT4, 16, 2 * (size_t)nseg);
    if (!index || !vtx || !tan) return 2;
    for (int s = 0; s < nseg; ++s) index[s] = 2u * s;
    memcpy(vtx, vertex, sizeof(float) * 8 * (size_t)nseg);
    memcpy(tan, tangent, sizeof(float) * 8 * (size_t)nseg);
    rtcCommitGeometry(geom);
    rtcAttachGeometry(scene, geom);
    rtcReleaseGeometry(geom);
    rtcCommitScene(scene);
    double t1 = now();
#pragma omp parallel for schedule(dynamic, 256) num_threads(threads)
    for (int i = 0; i < nrays; ++i) {
        struct RTCRayHit rh;
        memset(&rh, 0, sizeof rh);
        rh.org_x = org[3 * i]; rh.org_y = org[3 * i + 1]; rh.org_z = org[3 * i + 2];
        rh.dir_x = dir[3 * i]; rh.dir_y = dir[3 * i + 1]; rh.dir_z = dir[3 * i + 2];
        rh.tnear = tnear;
        rh.tfar = INFINITY;
        rh.mask = INVALID;
        rh.geomID = INVALID;
        rh.instID[0] = INVALID;
        rtcIntersect1(scene, &rh, NULL);
        int hit = rh.geomID != INVALID;
        distance[i] = hit ? rh.tfar : INFINITY;
        segment[i] = hit ? (int)rh.primID : -1;
        u[i] = hit ? rh.u : 0.0f;
    }
    double t2 = now();
    seconds[0] = t1 - t0;
    seconds[1] = t2 - t1;
    rtcReleaseScene(scene);
    rtcReleaseDevice(dev);
    return 0;
}
