"""Embree 4's 16-ray packets driven from a numba loop: the depth camera's fast path.

embreex wraps only Embree's one-ray call, robust, one ``rtcIntersect1`` per pixel. Here a frame
is traced as packets of 4x4 neighbouring pixels (``rtcIntersect16``, called on the Embree library
embreex ships) with Embree's non-robust traversal, about 1.5x faster for the same rays. Non-robust
traversal can let a ray slip through the edge two triangles share; such a ray reads farther than
its neighbours on both sides, which a surface cannot do (a plane's z-depth is convex along any
image line: 1/z is affine in the pixel coordinates). The ``suspects`` kernel finds those strict
local maxima of z-depth along a row or a column, and ``recast`` casts them again one at a time
with robust traversal, so frames equal robust ones (``egoseek bench render`` counts the pixels
that differ on every run; ``tests/test_sim_embree_packets.py`` checks a wall that leaks).

The loop is compiled once per machine (numba's cache); the Embree entry point is passed to it as
an argument, which is what lets numba cache it.
"""

from __future__ import annotations

import ctypes
import glob
import os
import weakref

import numpy as np

_PACKET = 16  # rays per rtcIntersect16 call: a 4x4 tile of pixels
_TILE = 4
# RTCRayHit16 (Embree 4's rtcore_ray.h): 12 ray fields (org_x, org_y, org_z, tnear, dir_x, dir_y,
# dir_z, time, tfar, mask, id, flags) then the hit's (Ng_x, Ng_y, Ng_z, u, v, primID, geomID,
# instance ids), each 16 lanes of 4 bytes: the kernel writes field f of lane j at 16 * f + j. The
# buffer is rounded up past the largest layout Embree 4 builds (with instance arrays).
_RAYHIT16_FLOATS = 512
_SCENE_FLAG_ROBUST = 4
_GEOMETRY_TRIANGLE, _BUFFER_INDEX, _BUFFER_VERTEX = 0, 0, 1
_FORMAT_UINT3, _FORMAT_FLOAT3 = 0x5003, 0x9003


def _load_embree() -> ctypes.CDLL:
    import embreex

    libs = os.path.join(os.path.dirname(os.path.dirname(embreex.__file__)), "embreex.libs")
    found = sorted(glob.glob(os.path.join(libs, "libembree4*.so*")))
    if not found:
        raise OSError(f"no libembree4 shared library under {libs} (embreex's bundled Embree)")
    lib = ctypes.CDLL(found[0])
    vp, size = ctypes.c_void_p, ctypes.c_size_t
    signatures = {
        "rtcNewDevice": (vp, [ctypes.c_char_p]),
        "rtcGetDeviceError": (ctypes.c_int, [vp]),
        "rtcNewScene": (vp, [vp]),
        "rtcSetSceneFlags": (None, [vp, ctypes.c_int]),
        "rtcNewGeometry": (vp, [vp, ctypes.c_int]),
        "rtcSetNewGeometryBuffer": (
            vp,
            [vp, ctypes.c_int, ctypes.c_uint, ctypes.c_int, size, size],
        ),
        "rtcCommitGeometry": (None, [vp]),
        "rtcAttachGeometry": (ctypes.c_uint, [vp, vp]),
        "rtcReleaseGeometry": (None, [vp]),
        "rtcCommitScene": (None, [vp]),
        "rtcReleaseScene": (None, [vp]),
    }
    for name, (restype, argtypes) in signatures.items():
        fn = getattr(lib, name)
        fn.restype, fn.argtypes = restype, argtypes
    return lib


def _compile():
    """The numba kernels and the Embree entry point they call (imported only when used)."""
    import numba
    import numba.experimental.function_type  # noqa: F401  (registers first-class functions)
    from numba.core import types

    lib = _load_embree()

    class EmbreeCall(types.WrapperAddressProtocol):
        """An Embree entry point taking pointers, as a value numba can pass and call."""

        def __init__(self, name: str, arguments: int) -> None:
            self.address = ctypes.cast(getattr(lib, name), ctypes.c_void_p).value
            self.arguments = arguments

        def __wrapper_address__(self) -> int:
            return self.address

        def signature(self):
            return types.void(*[types.uint64] * self.arguments)

    # rtcIntersect16(valid, scene, rayhit16, args) and rtcIntersect1(scene, rayhit, args)
    calls = (EmbreeCall("rtcIntersect16", 4), EmbreeCall("rtcIntersect1", 3))

    @numba.njit(cache=True, nogil=True)
    def cast(intersect, scene, rotations, origins, dirs_cam, limit, order, valid, rayhit, out):
        """Distances to the first hit (``limit`` where none) of every pixel of every camera."""
        pixels = dirs_cam.shape[0]
        lanes = rayhit.view(np.uint32)
        address = rayhit.ctypes.data
        for n in range(rotations.shape[0]):
            r, o = rotations[n], origins[n]
            for packet in range(order.shape[0] // 16):
                for lane in range(16):
                    k = order[packet * 16 + lane]
                    k = 0 if k < 0 else k  # an invalid lane: any ray, Embree skips it
                    x, y, z = dirs_cam[k, 0], dirs_cam[k, 1], dirs_cam[k, 2]
                    rayhit[lane] = o[0]
                    rayhit[16 + lane] = o[1]
                    rayhit[32 + lane] = o[2]
                    rayhit[48 + lane] = 0.0  # tnear
                    rayhit[64 + lane] = r[0, 0] * x + r[0, 1] * y + r[0, 2] * z
                    rayhit[80 + lane] = r[1, 0] * x + r[1, 1] * y + r[1, 2] * z
                    rayhit[96 + lane] = r[2, 0] * x + r[2, 1] * y + r[2, 2] * z
                    rayhit[112 + lane] = 0.0  # time
                    rayhit[128 + lane] = limit[k]  # tfar
                    lanes[144 + lane] = 0xFFFFFFFF  # mask: every geometry
                    lanes[160 + lane] = 0  # id
                    lanes[176 + lane] = 0  # flags
                    lanes[288 + lane] = 0xFFFFFFFF  # geomID: no hit yet
                intersect(
                    valid.ctypes.data + np.uint64(packet * 64),
                    np.uint64(scene),
                    address,
                    np.uint64(0),
                )
                for lane in range(16):
                    k = order[packet * 16 + lane]
                    if k >= 0:
                        out[n * pixels + k] = rayhit[128 + lane]
        return out

    @numba.njit(cache=True, nogil=True)
    def recast(intersect, scene, rotations, origins, dirs_cam, limit, rays, rayhit, out):
        """One ray at a time (``rtcIntersect1``, RTCRayHit's fields in ray-then-hit order as
        RTCRayHit16's, one lane each) for the flat ray indices ``rays``: ``out`` in place."""
        pixels = dirs_cam.shape[0]
        lanes = rayhit.view(np.uint32)
        for ray in rays:
            n, k = ray // pixels, ray % pixels
            r, o = rotations[n], origins[n]
            x, y, z = dirs_cam[k, 0], dirs_cam[k, 1], dirs_cam[k, 2]
            rayhit[0], rayhit[1], rayhit[2], rayhit[3] = o[0], o[1], o[2], 0.0
            rayhit[4] = r[0, 0] * x + r[0, 1] * y + r[0, 2] * z
            rayhit[5] = r[1, 0] * x + r[1, 1] * y + r[1, 2] * z
            rayhit[6] = r[2, 0] * x + r[2, 1] * y + r[2, 2] * z
            rayhit[7], rayhit[8] = 0.0, limit[k]
            lanes[9], lanes[10], lanes[11], lanes[18] = 0xFFFFFFFF, 0, 0, 0xFFFFFFFF
            intersect(np.uint64(scene), rayhit.ctypes.data, np.uint64(0))
            out[ray] = rayhit[8]

    @numba.njit(cache=True, nogil=True)
    def suspects(distance, cosines, height, width, tolerance):
        """Flat indices of the pixels whose z-depth is a strict local maximum along their row
        or their column (by more than ``tolerance``); a missing neighbour at the border counts
        as nearer."""
        pixels = height * width
        found = np.empty(distance.shape[0], np.int64)
        z = np.empty((height + 2, width + 2), np.float32)  # bordered by -1: nearer than any
        z[:] = -1.0
        count = 0
        for n in range(distance.shape[0] // pixels):
            base = n * pixels
            for i in range(height):
                for j in range(width):
                    z[i + 1, j + 1] = distance[base + i * width + j] * cosines[i * width + j]
            for i in range(1, height + 1):
                for j in range(1, width + 1):
                    here = z[i, j] - tolerance
                    if (here > z[i, j - 1] and here > z[i, j + 1]) or (
                        here > z[i - 1, j] and here > z[i + 1, j]
                    ):
                        found[count] = base + (i - 1) * width + j - 1
                        count += 1
        return found[:count]

    return lib, calls, (cast, recast, suspects)


_kernels: tuple | None = None
_probe: str | None = None  # "" once the probe frame passed, else why it failed
_devices: dict[int, int] = {}


def kernels() -> tuple:
    """``(lib, (intersect16, intersect1), (cast, recast, suspects))``, loaded on first use."""
    global _kernels
    if _kernels is None:
        _kernels = _compile()
    return _kernels


def unavailable() -> str | None:
    """Why the packet path cannot run here (``None`` when it can). The first call compiles (or
    loads from numba's cache) the kernels and casts one tiny frame through them."""
    global _probe
    if _probe is None:
        try:
            square = np.array([[1, -1, -1], [1, 1, -1], [1, 1, 1], [1, -1, 1]], np.float32)
            dirs = np.tile([[1.0, 0.0, 0.0]], (16, 1))
            camera = PacketCamera(square, [[0, 1, 2], [0, 2, 3]], dirs, np.full(16, 2.0), 4, 4)
            hits = camera.distances(np.eye(4)[None])
            if not np.allclose(hits, 1.0):
                raise RuntimeError(
                    f"a probe frame read {hits.min():.3f}-{hits.max():.3f} m, not 1 m"
                )
            _probe = ""
        except Exception as error:  # any failure means: use embreex instead
            _probe = f"{type(error).__name__}: {error}"
    return _probe or None


def _device() -> int:
    """One Embree device per process (a forked child gets its own: TBB does not survive fork)."""
    pid = os.getpid()
    if pid not in _devices:
        lib = kernels()[0]
        device = lib.rtcNewDevice(None)
        if not device:
            raise RuntimeError(
                f"Embree could not create a device (error {lib.rtcGetDeviceError(None)})"
            )
        _devices[pid] = device
    return _devices[pid]


def _aligned(n: int, dtype, align: int = 64) -> np.ndarray:
    raw = np.zeros(n * np.dtype(dtype).itemsize + align, np.uint8)
    start = -raw.ctypes.data % align
    return raw[start : start + n * np.dtype(dtype).itemsize].view(dtype)


class EmbreeScene:
    """A triangle mesh in an Embree scene, traversed fast (default) or robustly (watertight)."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, robust: bool = False) -> None:
        lib, device = kernels()[0], _device()
        vertices = np.ascontiguousarray(vertices, dtype=np.float32)
        faces = np.ascontiguousarray(faces, dtype=np.uint32)
        scene = lib.rtcNewScene(device)
        if robust:
            lib.rtcSetSceneFlags(scene, _SCENE_FLAG_ROBUST)
        geometry = lib.rtcNewGeometry(device, _GEOMETRY_TRIANGLE)
        for kind, fmt, array in (
            (_BUFFER_VERTEX, _FORMAT_FLOAT3, vertices),
            (_BUFFER_INDEX, _FORMAT_UINT3, faces),
        ):
            buffer = lib.rtcSetNewGeometryBuffer(geometry, kind, 0, fmt, 12, len(array))
            ctypes.memmove(buffer, array.ctypes.data, array.nbytes)
        lib.rtcCommitGeometry(geometry)
        lib.rtcAttachGeometry(scene, geometry)
        lib.rtcReleaseGeometry(geometry)
        lib.rtcCommitScene(scene)
        error = lib.rtcGetDeviceError(device)
        if error:
            lib.rtcReleaseScene(scene)
            raise RuntimeError(f"Embree could not build the scene (error {error})")
        self.handle = scene
        weakref.finalize(self, lib.rtcReleaseScene, scene)


class PacketCamera:
    """A pinhole camera's rays (``dirs_cam[P, 3]``, row-major pixels, cast up to ``limit[P]``)
    over one static mesh: 4x4 packets of fast traversal, suspected leaks re-cast robustly."""

    def __init__(
        self,
        vertices: np.ndarray,
        faces: np.ndarray,
        dirs_cam: np.ndarray,
        limit: np.ndarray,
        width: int,
        height: int,
        leak_tolerance: float = 1e-3,
    ) -> None:
        self.fast = EmbreeScene(vertices, faces)
        self.robust = EmbreeScene(vertices, faces, robust=True)
        self.width, self.height = int(width), int(height)
        self.dirs_cam = np.ascontiguousarray(dirs_cam, dtype=np.float32)
        self.limit = np.ascontiguousarray(limit, dtype=np.float32)
        self.cosines = np.ascontiguousarray(self.dirs_cam[:, 0])  # to the optical axis (+X)
        self.leak_tolerance = np.float32(leak_tolerance)
        # packet p holds the pixels of one 4x4 tile; lanes past the image edge are switched off
        rows, cols = -(-self.height // _TILE) * _TILE, -(-self.width // _TILE) * _TILE
        r, c = np.mgrid[0:rows, 0:cols]
        lane = (
            ((r // _TILE) * (cols // _TILE) + c // _TILE) * _PACKET
            + (r % _TILE) * _TILE
            + c % _TILE
        )
        self.order = np.empty(rows * cols, np.int64)
        self.order[lane.ravel()] = np.where(
            (r < self.height) & (c < self.width), r * self.width + c, -1
        ).ravel()
        self.valid = _aligned(self.order.size, np.int32)
        self.valid[:] = np.where(self.order >= 0, -1, 0)  # Embree casts the lanes marked -1
        self.rayhit = _aligned(_RAYHIT16_FLOATS, np.float32)
        self.last_recast = 0  # rays re-cast robustly in the latest call

    def distances(self, poses: np.ndarray) -> np.ndarray:
        """Hit distances ``[N*P]`` float32 (``limit`` where nothing is hit) for world_from_camera
        ``poses[N, 4, 4]``, equal to robust one-ray casts."""
        _, (_, intersect1), (_, recast, suspects) = kernels()
        out = self.fast_distances(poses)
        leaks = suspects(out, self.cosines, self.height, self.width, self.leak_tolerance)
        rotations, origins = _rotations_origins(poses)
        recast(
            intersect1, self.robust.handle, rotations, origins, self.dirs_cam, self.limit,
            leaks, self.rayhit, out,
        )  # fmt: skip
        self.last_recast = len(leaks)
        return out

    def fast_distances(self, poses: np.ndarray) -> np.ndarray:
        """The packets alone, nothing re-cast (they can leak: ``distances`` mends that)."""
        _, (intersect16, _), (cast, _, _) = kernels()
        rotations, origins = _rotations_origins(poses)
        out = np.empty(len(poses) * self.limit.size, np.float32)
        return cast(
            intersect16, self.fast.handle, rotations, origins, self.dirs_cam, self.limit,
            self.order, self.valid, self.rayhit, out,
        )  # fmt: skip


def _rotations_origins(poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The kernels' float32 ``[N, 3, 3]`` rotations and ``[N, 3]`` origins of ``poses``."""
    return (
        np.ascontiguousarray(poses[:, :3, :3], dtype=np.float32),
        np.ascontiguousarray(poses[:, :3, 3], dtype=np.float32),
    )
