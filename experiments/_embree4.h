/* The few Embree 4 calls and constants the C drivers use (_embree_render.c, embree_trace.c),
 * declared here because the embreex wheel ships libembree4 without its headers. */
#include <stddef.h>

typedef void *RTCDevice, *RTCScene, *RTCGeometry;
RTCDevice rtcNewDevice(const char *config);
void rtcReleaseDevice(RTCDevice);
int rtcGetDeviceError(RTCDevice);
RTCScene rtcNewScene(RTCDevice);
void rtcCommitScene(RTCScene);
void rtcReleaseScene(RTCScene);
RTCGeometry rtcNewGeometry(RTCDevice, int type);
void *rtcSetNewGeometryBuffer(RTCGeometry, int type, unsigned slot, int format, size_t stride, size_t count);
void rtcCommitGeometry(RTCGeometry);
unsigned rtcAttachGeometry(RTCScene, RTCGeometry);
void rtcReleaseGeometry(RTCGeometry);
void rtcIntersect1(RTCScene, void *rayhit, void *args);

enum { ROUND_HERMITE = 40, SPHERE_POINT = 50, BUF_INDEX = 0, BUF_VERTEX = 1, BUF_TANGENT = 4, FMT_UINT = 0x5001, FMT_FLOAT4 = 0x9004 };
#define INVALID 0xFFFFFFFFu
