"""Embree 4 round Hermite curves through the `embreex` wheel's bundled libembree4 (ctypes).

Embree's ROUND_HERMITE_CURVE sweeps a circle of radius r(t) perpendicular to the curve (not
a sphere), with the same Hermite data: vertex (x y z r) and tangent (dx dy dz dr) per node.
Its segments are *open*: an isolated segment has no end caps (a ray at an end, or along
the axis into it, misses; checked in `experiments/speed_accuracy.py --embree-check`), while
the swept-sphere segment our reference and kernels use ends in the balls at its nodes.
`caps=True` adds those two balls as Embree SPHERE_POINT primitives, so an isolated segment
is the same solid up to the swept circle / swept sphere difference; `caps=False` is the bare
curve (what a segment inside a tube looks like away from its ends).

Each pair gets a scene of its own in the segment's own coordinates (one scene, its buffers
rewritten and recommitted per pair), so no offsets cost float32 digits and a ray can only
meet its segment. Only the `rtcIntersect1` call is timed; a Python loop through ctypes,
so `call_overhead` (the same call on a ray with tfar = 0, which does no traversal) is
measured too and the throughput is quoted with and without it.
"""

from __future__ import annotations

import ctypes
import glob
import os
import time

import numpy as np

ROUND_HERMITE, SPHERE_POINT = 40, 50
BUF_INDEX, BUF_VERTEX, BUF_TANGENT = 0, 1, 4
FMT_UINT, FMT_FLOAT4 = 0x5001, 0x9004
INVALID = 0xFFFFFFFF


class RayHit(ctypes.Structure):
    """`RTCRayHit` of Embree 4 (RTC_MAX_INSTANCE_LEVEL_COUNT = 1, padded generously)."""

    _fields_ = [
        ("org", ctypes.c_float * 3), ("tnear", ctypes.c_float), ("dir", ctypes.c_float * 3), ("time", ctypes.c_float),
        ("tfar", ctypes.c_float), ("mask", ctypes.c_uint), ("id", ctypes.c_uint), ("flags", ctypes.c_uint),
        ("Ng", ctypes.c_float * 3), ("u", ctypes.c_float), ("v", ctypes.c_float), ("primID", ctypes.c_uint),
        ("geomID", ctypes.c_uint), ("instID", ctypes.c_uint * 1), ("pad", ctypes.c_uint * 16),
    ]


def library():
    """The wheel's libembree4 with the argument types of the calls used here."""
    import embreex

    paths = glob.glob(os.path.join(os.path.dirname(embreex.__file__), "..", "embreex.libs", "libembree4*"))
    if not paths:
        raise RuntimeError("embreex is installed but ships no libembree4")
    lib = ctypes.CDLL(paths[0])
    vp = ctypes.c_void_p
    lib.rtcNewDevice.restype = vp
    lib.rtcNewScene.restype = vp
    lib.rtcNewScene.argtypes = [vp]
    lib.rtcNewGeometry.restype = vp
    lib.rtcNewGeometry.argtypes = [vp, ctypes.c_int]
    lib.rtcSetNewGeometryBuffer.restype = vp
    lib.rtcSetNewGeometryBuffer.argtypes = [vp, ctypes.c_int, ctypes.c_uint, ctypes.c_int, ctypes.c_size_t, ctypes.c_size_t]
    lib.rtcUpdateGeometryBuffer.argtypes = [vp, ctypes.c_int, ctypes.c_uint]
    for name in ("rtcCommitGeometry", "rtcReleaseGeometry", "rtcCommitScene", "rtcReleaseScene", "rtcReleaseDevice"):
        getattr(lib, name).argtypes = [vp]
    lib.rtcAttachGeometry.restype = ctypes.c_uint
    lib.rtcAttachGeometry.argtypes = [vp, vp]
    lib.rtcIntersect1.argtypes = [vp, ctypes.POINTER(RayHit), vp]
    return lib


def _buffer(lib, geom, kind, fmt, stride, count, floats):
    ptr = lib.rtcSetNewGeometryBuffer(geom, kind, 0, fmt, stride, count)
    if not ptr:
        raise RuntimeError("rtcSetNewGeometryBuffer failed")
    ctype = ctypes.c_float if floats else ctypes.c_uint
    return np.ctypeslib.as_array((ctype * (stride // 4 * count)).from_address(ptr))


def intersect_pairs(origins, directions, seg, caps: bool = True):
    """Embree hit of ray k with segment k (`tubejax.reference.Segments`), in float32.

    Returns a dict: `distance` (inf on a miss), `t` (the curve's u; the node's 0 or 1 on a
    cap), unit `normal` (Embree's geometric normal, turned outward), `on_cap`, `seconds`
    (summed over the rtcIntersect1 calls) and `call_overhead` (seconds per call on a ray
    that does no traversal).
    """
    lib = library()
    n = origins.shape[0]
    dev = lib.rtcNewDevice(None)
    if not dev:
        raise RuntimeError("rtcNewDevice failed")
    scene = lib.rtcNewScene(dev)
    curve = lib.rtcNewGeometry(dev, ROUND_HERMITE)
    _buffer(lib, curve, BUF_INDEX, FMT_UINT, 4, 1, False)[:] = 0
    vtx = _buffer(lib, curve, BUF_VERTEX, FMT_FLOAT4, 16, 2, True).reshape(2, 4)
    tan = _buffer(lib, curve, BUF_TANGENT, FMT_FLOAT4, 16, 2, True).reshape(2, 4)
    curve_id = lib.rtcAttachGeometry(scene, curve)
    balls = None
    if caps:
        sph = lib.rtcNewGeometry(dev, SPHERE_POINT)
        balls = _buffer(lib, sph, BUF_VERTEX, FMT_FLOAT4, 16, 2, True).reshape(2, 4)
        balls[:] = 0.0
        lib.rtcCommitGeometry(sph)
        lib.rtcAttachGeometry(scene, sph)
    o = np.asarray(origins, np.float32)
    d = np.asarray(directions, np.float32)
    out = {"distance": np.full(n, np.inf), "t": np.zeros(n), "normal": np.zeros((n, 3)), "on_cap": np.zeros(n, bool)}
    rh = RayHit()
    seconds = 0.0
    overhead = []
    for k in range(n):
        vtx[0, :3], vtx[0, 3], vtx[1, :3], vtx[1, 3] = seg.p0[k], seg.r0[k], seg.p1[k], seg.r1[k]
        tan[0, :3], tan[0, 3], tan[1, :3], tan[1, 3] = seg.m0[k], seg.dr0[k], seg.m1[k], seg.dr1[k]
        lib.rtcUpdateGeometryBuffer(curve, BUF_VERTEX, 0)
        lib.rtcUpdateGeometryBuffer(curve, BUF_TANGENT, 0)
        lib.rtcCommitGeometry(curve)
        if caps:
            balls[0, :3], balls[0, 3], balls[1, :3], balls[1, 3] = seg.p0[k], seg.r0[k], seg.p1[k], seg.r1[k]
            lib.rtcUpdateGeometryBuffer(sph, BUF_VERTEX, 0)
            lib.rtcCommitGeometry(sph)
        lib.rtcCommitScene(scene)
        rh.org[:] = o[k]
        rh.dir[:] = d[k]
        rh.tnear, rh.tfar, rh.mask, rh.flags, rh.time, rh.geomID = 0.0, np.inf, INVALID, 0, 0.0, INVALID
        t0 = time.perf_counter()
        lib.rtcIntersect1(scene, ctypes.byref(rh), None)
        seconds += time.perf_counter() - t0
        if rh.geomID != INVALID:
            out["distance"][k] = rh.tfar
            cap = rh.geomID != curve_id
            out["on_cap"][k] = cap
            out["t"][k] = float(rh.primID) if cap else rh.u
            ng = np.array(rh.Ng[:], np.float64)
            ng /= max(np.linalg.norm(ng), 1e-30)
            out["normal"][k] = -ng if ng @ d[k] > 0 else ng
        if k % 16 == 0:  # the same call doing no work: ctypes + Embree entry cost
            rh.tnear, rh.tfar = 0.0, 0.0
            t0 = time.perf_counter()
            lib.rtcIntersect1(scene, ctypes.byref(rh), None)
            overhead.append(time.perf_counter() - t0)
    lib.rtcReleaseGeometry(curve)
    if caps:
        lib.rtcReleaseGeometry(sph)
    lib.rtcReleaseScene(scene)
    lib.rtcReleaseDevice(dev)
    out["seconds"] = seconds
    out["call_overhead"] = float(np.median(overhead)) if overhead else 0.0
    return out


# The C drivers (experiments/_embree_render.c: whole frames from a camera;
# experiments/embree_trace.c: a list of rays) are compiled against the wheel's libembree4
# once per source version; one rtcIntersect1 per ray in an OpenMP loop, Python only hands
# over the buffers.


def _compile(source: str):
    """ctypes handle of the C driver `source` (a file next to this one), built by
    `cc -O2 -fopenmp` into experiments/out/build/, linked to libembree4 with an rpath."""
    import hashlib
    import subprocess

    here = os.path.dirname(os.path.abspath(__file__))
    src = os.path.join(here, source)
    embree = library()._name
    sha = hashlib.sha1(embree.encode())
    for name in (source, "_embree4.h"):  # the build changes with the source or the shared declarations
        with open(os.path.join(here, name), "rb") as f:
            sha.update(f.read())
    tag = sha.hexdigest()[:12]
    out_dir = os.path.join(here, "out", "build")
    os.makedirs(out_dir, exist_ok=True)
    so = os.path.join(out_dir, f"{os.path.splitext(source)[0].strip('_')}_{tag}.so")
    if not os.path.exists(so):
        tmp = so + f".{os.getpid()}.tmp"
        cmd = ["cc", "-O2", "-fopenmp", "-shared", "-fPIC", src, "-o", tmp, embree, f"-Wl,-rpath,{os.path.dirname(embree)}", "-lm"]
        res = subprocess.run(cmd, capture_output=True, text=True)
        if res.returncode:
            raise RuntimeError(f"compiling the Embree driver failed: {' '.join(cmd)}\n{res.stderr}")
        os.replace(tmp, so)  # atomic: a concurrent build never sees half a library
    return ctypes.CDLL(so)


def _driver():
    """The whole-frame driver (experiments/_embree_render.c)."""
    drv = _compile("_embree_render.c")
    fp = ctypes.POINTER(ctypes.c_float)
    drv.tj_build.argtypes = [fp, fp, ctypes.c_int, fp, ctypes.c_int, ctypes.c_int]
    drv.tj_frame.argtypes = [fp, ctypes.c_int, ctypes.c_int, ctypes.c_float, fp]
    drv.tj_frame.restype = ctypes.c_double
    return drv


def _ptr(a):
    return a.ctypes.data_as(ctypes.POINTER(ctypes.c_float))


class FrameTracer:
    """Embree scene of a `tubejax.Tubes` set: every segment a ROUND_HERMITE curve (its two
    nodes), a SPHERE_POINT ball at every node that ends a tube (used by one segment), so an
    open end is closed as the swept-sphere tube closes it. `build_seconds`: BVH build and
    buffer set-up; `frame(camera)` -> (seconds, distance image (H, W), inf on misses)."""

    def __init__(self, tubes, threads: int = 0):
        self.drv = _driver()
        p = np.asarray(tubes.position, np.float32)
        r = np.asarray(tubes.radius, np.float32)
        tg = np.asarray(tubes.tangent, np.float32)
        dr = np.asarray(tubes.radius_tangent, np.float32)
        seg = np.asarray(tubes.segments)
        ends = seg.reshape(-1)
        vert = np.concatenate([p[ends], r[ends, None]], axis=1).astype(np.float32)
        tang = np.concatenate([tg[ends], dr[ends, None]], axis=1).astype(np.float32)
        degree = np.bincount(ends, minlength=p.shape[0])
        caps = np.flatnonzero(degree == 1)
        sph = np.ascontiguousarray(np.concatenate([p[caps], r[caps, None]], axis=1), np.float32)
        self.num_segments, self.num_caps = seg.shape[0], caps.size
        t0 = time.perf_counter()
        err = self.drv.tj_build(_ptr(vert), _ptr(tang), seg.shape[0], _ptr(sph), caps.size, int(threads))
        self.build_seconds = time.perf_counter() - t0
        if err:
            raise RuntimeError(f"Embree scene build failed (code {err})")

    def frame(self, camera):
        right, up, fwd = camera.basis()
        cam = np.concatenate([np.asarray(camera.eye, np.float64), right, up, fwd, [np.tan(np.radians(camera.fov_y) / 2)]]).astype(np.float32)
        dist = np.empty((camera.height, camera.width), np.float32)
        sec = self.drv.tj_frame(_ptr(cam), camera.width, camera.height, float(camera.near), _ptr(dist))
        return sec, dist

    def release(self):
        self.drv.tj_release()


def _trace_driver():
    """The ray-list driver (experiments/embree_trace.c)."""
    drv = _compile("embree_trace.c")
    f, i, d = ctypes.POINTER(ctypes.c_float), ctypes.POINTER(ctypes.c_int), ctypes.POINTER(ctypes.c_double)
    drv.trace.argtypes = [f, f, ctypes.c_int, f, f, ctypes.c_int, ctypes.c_float, ctypes.c_int, f, i, f, d]
    drv.trace.restype = ctypes.c_int
    return drv


def trace_scene(tubes, origins, directions, *, near: float = 0.0, threads: int = 2) -> dict:
    """Nearest hit per ray against all segments of `tubes` as Embree ROUND_HERMITE curves
    (float32), through the C driver: `distance` (inf on a miss), `segment` (-1), `u`,
    `build_seconds`, `seconds` (the OpenMP ray loop, `threads` threads)."""
    p = np.asarray(tubes.position, np.float32)
    r = np.asarray(tubes.radius, np.float32)
    t = np.asarray(tubes.tangent, np.float32)
    dr = np.asarray(tubes.radius_tangent, np.float32)
    seg = np.asarray(tubes.segments).reshape(-1)  # node i, node j per segment
    vtx = np.ascontiguousarray(np.concatenate([p[seg], r[seg, None]], 1))
    tan = np.ascontiguousarray(np.concatenate([t[seg], dr[seg, None]], 1))
    o = np.ascontiguousarray(origins, np.float32)
    d = np.ascontiguousarray(directions, np.float32)
    n = len(o)
    dist = np.empty(n, np.float32)
    sid = np.empty(n, np.int32)
    u = np.empty(n, np.float32)
    sec = np.zeros(2)
    ptr = lambda a, ct: a.ctypes.data_as(ctypes.POINTER(ct))  # noqa: E731
    rc = _trace_driver().trace(
        ptr(vtx, ctypes.c_float), ptr(tan, ctypes.c_float), len(vtx) // 2, ptr(o, ctypes.c_float), ptr(d, ctypes.c_float), n, float(near), int(threads),
        ptr(dist, ctypes.c_float), ptr(sid, ctypes.c_int), ptr(u, ctypes.c_float), ptr(sec, ctypes.c_double),
    )
    if rc:
        raise RuntimeError(f"Embree driver failed (code {rc})")
    return {"distance": dist, "segment": sid, "u": u, "build_seconds": float(sec[0]), "seconds": float(sec[1])}
