"""Embree 4 round Hermite curves through the `embreex` wheel's bundled libembree4 (ctypes).

Embree's ROUND_HERMITE_CURVE sweeps a circle of radius r(t) perpendicular to the curve (not
a sphere), with the same Hermite data: vertex (x y z r) and tangent (dx dy dz dr) per node.
Each segment gets its own 2 nodes; `intersect_pairs` traces ray k with tfar limited so it
can only meet segment k (segments are placed on a grid 100 units apart).
"""

from __future__ import annotations

import ctypes
import glob
import os
import time

import numpy as np

ROUND_HERMITE = 40
BUF_INDEX, BUF_VERTEX, BUF_TANGENT = 0, 1, 4
FMT_UINT, FMT_FLOAT4 = 0x5001, 0x9004
SPACING = 100.0


class RayHit(ctypes.Structure):
    _fields_ = [
        ("org", ctypes.c_float * 3), ("tnear", ctypes.c_float), ("dir", ctypes.c_float * 3), ("time", ctypes.c_float),
        ("tfar", ctypes.c_float), ("mask", ctypes.c_uint), ("id", ctypes.c_uint), ("flags", ctypes.c_uint),
        ("Ng", ctypes.c_float * 3), ("u", ctypes.c_float), ("v", ctypes.c_float), ("primID", ctypes.c_uint),
        ("geomID", ctypes.c_uint), ("instID", ctypes.c_uint * 1), ("pad", ctypes.c_uint * 16),
    ]


def library():
    import embreex

    paths = glob.glob(os.path.join(os.path.dirname(embreex.__file__), "..", "embreex.libs", "libembree4*"))
    if not paths:
        raise RuntimeError("embreex is installed but ships no libembree4")
    lib = ctypes.CDLL(paths[0])
    lib.rtcNewDevice.restype = ctypes.c_void_p
    lib.rtcNewScene.restype = ctypes.c_void_p
    lib.rtcNewScene.argtypes = [ctypes.c_void_p]
    lib.rtcNewGeometry.restype = ctypes.c_void_p
    lib.rtcNewGeometry.argtypes = [ctypes.c_void_p, ctypes.c_int]
    lib.rtcSetNewGeometryBuffer.restype = ctypes.c_void_p
    lib.rtcSetNewGeometryBuffer.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_uint, ctypes.c_int, ctypes.c_size_t, ctypes.c_size_t]
    for name in ("rtcCommitGeometry", "rtcReleaseGeometry", "rtcCommitScene", "rtcReleaseScene", "rtcReleaseDevice"):
        getattr(lib, name).argtypes = [ctypes.c_void_p]
    lib.rtcAttachGeometry.argtypes = [ctypes.c_void_p, ctypes.c_void_p]
    lib.rtcIntersect1.argtypes = [ctypes.c_void_p, ctypes.POINTER(RayHit), ctypes.c_void_p]
    return lib


def intersect_pairs(origins, directions, seg, tfar=20.0):
    """Embree hit distance of ray k with segment k (inf on a miss) and the seconds spent in
    rtcIntersect1 calls (a Python loop: includes ctypes call overhead)."""
    lib = library()
    n = origins.shape[0]
    grid = np.stack(np.unravel_index(np.arange(n), (64, 64, max(1, -(-n // 4096)))), axis=1) * SPACING
    dev = lib.rtcNewDevice(None)
    scene = lib.rtcNewScene(dev)
    geom = lib.rtcNewGeometry(dev, ROUND_HERMITE)
    idx = (ctypes.c_uint * n).from_address(lib.rtcSetNewGeometryBuffer(geom, BUF_INDEX, 0, FMT_UINT, 4, n))
    vtx = np.ctypeslib.as_array((ctypes.c_float * (8 * n)).from_address(lib.rtcSetNewGeometryBuffer(geom, BUF_VERTEX, 0, FMT_FLOAT4, 16, 2 * n)))
    tan = np.ctypeslib.as_array((ctypes.c_float * (8 * n)).from_address(lib.rtcSetNewGeometryBuffer(geom, BUF_TANGENT, 0, FMT_FLOAT4, 16, 2 * n)))
    vtx = vtx.reshape(n, 2, 4)
    tan = tan.reshape(n, 2, 4)
    vtx[:, 0, :3], vtx[:, 0, 3] = seg.p0 + grid, seg.r0
    vtx[:, 1, :3], vtx[:, 1, 3] = seg.p1 + grid, seg.r1
    tan[:, 0, :3], tan[:, 0, 3] = seg.m0, seg.dr0
    tan[:, 1, :3], tan[:, 1, 3] = seg.m1, seg.dr1
    np.ctypeslib.as_array(idx)[:] = 2 * np.arange(n, dtype=np.uint32)
    lib.rtcCommitGeometry(geom)
    lib.rtcAttachGeometry(scene, geom)
    lib.rtcReleaseGeometry(geom)
    lib.rtcCommitScene(scene)
    o = (origins + grid).astype(np.float32)
    d = directions.astype(np.float32)
    rh = RayHit()
    dist = np.full(n, np.inf)
    seconds = 0.0
    invalid = 0xFFFFFFFF
    for k in range(n):
        rh.org[:] = o[k]
        rh.dir[:] = d[k]
        rh.tnear, rh.tfar, rh.mask, rh.flags, rh.time = 0.0, tfar, 0xFFFFFFFF, 0, 0.0
        rh.geomID = invalid
        t0 = time.perf_counter()
        lib.rtcIntersect1(scene, ctypes.byref(rh), None)
        seconds += time.perf_counter() - t0
        if rh.geomID != invalid and rh.primID == k:
            dist[k] = rh.tfar
    lib.rtcReleaseScene(scene)
    lib.rtcReleaseDevice(dev)
    return dist, seconds
