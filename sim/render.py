"""Depth and target-mask camera by ray casting with Embree (``embreex``, called directly).

Camera model (docs/contracts.md):

- The camera frame is the head frame: **+X is the optical axis**, +Y left, +Z up (not OpenCV's
  x-right/y-down/z-forward). Image row 0 is the top, column 0 the left.
- Pinhole with square pixels: ``fov_deg`` is the horizontal field of view; the focal length is
  ``(width / 2) / tan(fov / 2)``, the vertical FOV follows from the height (90 deg for 84x84).
- Depth is **z-depth**: the distance along the optical axis (as Habitat and most depth sensors
  report), not the length of the ray. It is divided by ``max_depth``; anything further than
  ``max_depth`` along the axis, or nothing hit at all, reads 1.0.
- The mask is 1 where the first surface a ray meets belongs to the target, at any distance:
  depth stops at ``max_depth``, the mask does not (a segmentation camera sees a far target).

The scene and the target are two Embree scenes. The static scene's BVH is built once; a frame
casts every pixel's ray into it for its distance only, in 4x4-pixel packets of Embree's fast
traversal (``sim/embree_packets.py``; the few pixels where a ray may have slipped through an edge
are re-cast robustly, so frames equal robust one-ray casts), or with ``caster="embreex"`` one
robust ray at a time through embreex (the path where numba or Embree's library is missing). The
target's own
small scene is rebuilt by ``set_target`` (about a millisecond) and a frame casts into it
only the rays of the pixels its bounding box covers on screen, with the scene's hit distance as
their limit: a pixel belongs to the target when the target is hit nearer than the scene (beyond
the depth range, a second scene ray checks that nothing hides it). Usually the target is out of
view and costs nothing. (One Embree scene with two geometries, asking for
geometry ids, was slower: embreex's per-ray output arrays cost more than the second pass.)
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import trimesh
from embreex import rtcore_scene
from embreex.mesh_construction import TriangleMesh

from egoseek.sim import embree_packets

_F32 = np.float32
_FAR = 1e4  # m: "any distance" for target rays beyond the depth range


def camera_pose_from_state(state: np.ndarray) -> np.ndarray:
    """``world_from_camera`` (4x4) for an abstract state row ``[x, y, yaw, height, tilt, pan]``.

    The camera sits at ``(x, y, height)``; it is turned by ``yaw + pan`` about world +Z, then
    pitched up by ``tilt`` about its own +Y axis (pan left positive, tilt up positive):
    ``R = Rz(yaw + pan) @ Ry(-tilt)`` (rotating about +Y by +angle points +X down).
    """
    x, y, yaw, height, tilt, pan = (float(v) for v in state[:6])
    cz, sz = math.cos(yaw + pan), math.sin(yaw + pan)
    ct, st = math.cos(tilt), math.sin(tilt)
    return np.array(
        [
            [cz * ct, -sz, -cz * st, x],
            [sz * ct, cz, -sz * st, y],
            [st, 0.0, ct, height],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )


def camera_rays(width: int, height: int, fov_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """Unit ray directions ``[H*W, 3]`` in the camera frame (row-major) and their cosines to +X."""
    focal = (width / 2.0) / np.tan(np.radians(fov_deg) / 2.0)
    cols = np.arange(width) + 0.5 - width / 2.0  # pixel centres, right positive
    rows = np.arange(height) + 0.5 - height / 2.0  # pixel centres, down positive
    v, u = np.meshgrid(rows, cols, indexing="ij")
    dirs = np.stack([np.full_like(u, focal), -u, -v], axis=-1).reshape(-1, 3)
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    return dirs, dirs[:, 0].copy()


def _as_mesh(mesh: trimesh.Trimesh, what: str) -> trimesh.Trimesh:
    if not isinstance(mesh, trimesh.Trimesh):
        raise TypeError(
            f"{what} must be a trimesh.Trimesh, got {type(mesh).__name__}; "
            "for a trimesh.Scene use scene.to_geometry() (or scene.dump(concatenate=True))"
        )
    if len(mesh.faces) == 0:
        raise ValueError(f"{what} has no triangles")
    if not np.all(np.isfinite(mesh.vertices)):
        raise ValueError(f"{what} has non-finite vertices")
    return mesh


class DepthCamera:
    """Pinhole depth + target-mask camera over a static scene mesh and one movable target.

    >>> cam = DepthCamera(scene.mesh, load_target("mustard_bottle"))
    >>> cam.set_target(cam.target_mesh, transform)        # once per episode
    >>> depth, mask = cam.render(camera_pose_from_state(state))

    ``caster``: ``"packets"`` (16-ray packets from a numba loop, leaks re-cast robustly; about
    1.5x faster), ``"embreex"`` (one robust embreex ray per pixel, as trimesh casts), or
    ``"auto"``: packets where they can run here, else embreex with a warning saying why.
    """

    def __init__(
        self,
        scene_mesh: trimesh.Trimesh,
        target_mesh: trimesh.Trimesh | None = None,
        width: int = 84,
        height: int = 84,
        fov_deg: float = 90.0,
        max_depth: float = 5.0,
        caster: str = "auto",
    ) -> None:
        if width < 1 or height < 1:
            raise ValueError(f"image size must be positive, got {width}x{height}")
        if not 0.0 < fov_deg < 180.0:
            raise ValueError(f"fov_deg must be in (0, 180), got {fov_deg}")
        if not max_depth > 0.0:
            raise ValueError(f"max_depth must be positive, got {max_depth}")
        self.scene_mesh = _as_mesh(scene_mesh, "scene mesh")
        self.width, self.height = int(width), int(height)
        self.fov_deg, self.max_depth = float(fov_deg), float(max_depth)
        if caster not in ("auto", "packets", "embreex"):
            raise ValueError(f"caster must be 'auto', 'packets' or 'embreex', got {caster!r}")
        if caster != "embreex":
            why = embree_packets.unavailable()
            if why and caster == "packets":
                raise RuntimeError(
                    f"the packet caster cannot run here ({why}); use caster='embreex'"
                )
            if why:
                warnings.warn(
                    f"depth camera: packet caster unavailable ({why}); using embreex", stacklevel=2
                )
            caster = "embreex" if why else "packets"
        self.caster = caster
        dirs, cosines = camera_rays(self.width, self.height, self.fov_deg)
        self._dirs_cam = dirs.astype(_F32)  # [P, 3]
        # cast each ray just far enough to reach the max_depth plane (z-depth clipping), and
        # turn its hit distance into normalised z-depth by the cosine to the optical axis
        self._ray_limit = (self.max_depth / cosines).astype(_F32)
        self._depth_scale = (cosines / self.max_depth).astype(_F32)
        self._tiled: tuple = (0, None, None)
        self._focal = (self.width / 2.0) / np.tan(np.radians(self.fov_deg) / 2.0)
        # the robust embreex scene serves the embreex caster and the packets' re-casts
        self._scene = self._embree_scene(scene_mesh.vertices, scene_mesh.faces)
        self._packets = None
        if self.caster == "packets":
            self._packets = embree_packets.PacketCamera(
                scene_mesh.vertices, scene_mesh.faces, self._dirs_cam, self._ray_limit,
                self.width, self.height,
            )  # fmt: skip
        self.target_mesh: trimesh.Trimesh | None = None
        self.target_transform = np.eye(4)
        self._target_scene = None
        self._target_corners = np.zeros((8, 3))
        self._target_sphere = (np.zeros(3), 0.0)
        # unit normals' components of the four side planes of the view frustum (through the
        # camera centre), to cull the target's bounding sphere with a few scalar operations
        tan_h, tan_v = self.width / 2.0 / self._focal, self.height / 2.0 / self._focal
        self._frustum = (tan_h, math.hypot(1.0, tan_h), tan_v, math.hypot(1.0, tan_v))
        self.set_target(target_mesh, np.eye(4))

    def _embree_scene(self, vertices: np.ndarray, faces: np.ndarray):
        scene = rtcore_scene.EmbreeScene(robust=True)
        TriangleMesh(
            scene,
            np.ascontiguousarray(vertices, dtype=_F32),
            np.ascontiguousarray(faces, dtype=np.int32),
        )
        return scene

    @property
    def pixels(self) -> int:
        return self.width * self.height

    def set_target(self, mesh: trimesh.Trimesh | None, transform: np.ndarray | None = None) -> None:
        """Place the target: ``mesh`` (target frame) moved by ``transform`` (world_from_target).

        ``mesh=None`` removes the target (the mask is then all zeros).
        """
        transform = np.eye(4) if transform is None else np.asarray(transform, dtype=np.float64)
        if transform.shape != (4, 4) or not np.all(np.isfinite(transform)):
            raise ValueError(f"target transform must be a finite 4x4 matrix, got {transform!r}")
        if mesh is None:
            self.target_mesh, self.target_transform, self._target_scene = None, transform, None
            return
        mesh = _as_mesh(mesh, "target mesh")
        vertices = trimesh.transform_points(mesh.vertices, transform)
        lo, hi = vertices.min(axis=0), vertices.max(axis=0)
        self._target_corners = np.array(
            [[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]
        )
        self._target_sphere = ((lo + hi) / 2.0, float(np.linalg.norm(hi - lo)) / 2.0)
        self._target_scene = self._embree_scene(vertices, mesh.faces)
        self.target_mesh, self.target_transform = mesh, transform

    def world_rays(self, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Origins and unit directions ``[N*P, 3]`` float32 for world_from_camera ``poses[N,4,4]``."""
        rotations_t = poses[:, :3, :3].transpose(0, 2, 1).astype(_F32)
        dirs = np.matmul(self._dirs_cam, rotations_t).reshape(-1, 3)  # [N, P, 3] -> [N*P, 3]
        origins = np.repeat(poses[:, :3, 3].astype(_F32), self.pixels, axis=0)
        return origins, dirs

    def rays_at(self, poses: np.ndarray, rays: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Origins and directions ``[K, 3]`` of the flat ray indices ``rays`` (as ``world_rays``)."""
        cameras, pixels = np.divmod(rays, self.pixels)
        rotations = poses[cameras, :3, :3].astype(_F32)
        dirs = np.einsum("kij,kj->ki", rotations, self._dirs_cam[pixels])
        return poses[cameras, :3, 3].astype(_F32), dirs

    def _per_ray(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """The ray limits and depth scales for ``n`` cameras (cached: batches repeat sizes)."""
        if self._tiled[0] != n:
            self._tiled = (n, np.tile(self._ray_limit, n), np.tile(self._depth_scale, n))
        return self._tiled[1], self._tiled[2]

    def render(self, camera_pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Depth float32 ``[H, W]`` in [0, 1] and mask uint8 ``[H, W]`` for one world_from_camera."""
        depths, masks = self.render_batch(np.asarray(camera_pose, dtype=np.float64)[None])
        return depths[0], masks[0]

    def render_batch(self, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Depths float32 ``[N, H, W]`` and masks uint8 ``[N, H, W]`` for ``poses[N, 4, 4]``, one cast."""
        poses = np.asarray(poses, dtype=np.float64)
        if poses.ndim != 3 or poses.shape[1:] != (4, 4):
            raise ValueError(f"poses must be [N, 4, 4], got shape {poses.shape}")
        if not np.all(np.isfinite(poses)):
            raise ValueError("camera poses must be finite (got NaN or inf)")
        n = poses.shape[0]
        limit, scale = self._per_ray(n)
        if self._packets is not None:
            distance = self._packets.distances(poses)
        else:
            origins, dirs = self.world_rays(poses)
            distance = self._robust_cast(origins, dirs, limit)
        mask = np.zeros(n * self.pixels, np.uint8)
        if self._target_scene is not None:
            self._add_target(poses, distance, limit, mask)
        nothing = distance >= limit  # the ray reached the max_depth plane without a hit
        depth = distance * scale
        np.minimum(depth, _F32(1.0), out=depth)
        depth[nothing] = 1.0
        shape = (n, self.height, self.width)
        return depth.reshape(shape), mask.reshape(shape)

    def _robust_cast(self, origins, dirs, limit, scene=None) -> np.ndarray:
        """Hit distances (``limit`` where none) by robust embreex rays into ``scene``."""
        # embreex writes the hit distances into the limits array it is given: pass a copy
        scene = self._scene if scene is None else scene
        return scene.run(origins, dirs, dists=limit.copy(), query="DISTANCE")

    def _add_target(self, poses, distance, limit, mask) -> None:
        """Cast the target's candidate rays; write its pixels into ``mask`` and, within range,
        its distances into ``distance`` (both in place)."""
        rays = self._target_rays(poses)
        if not rays.size:
            return
        origins, dirs = self.rays_at(poses, rays)
        scene_hit, in_range = distance[rays], limit[rays]
        # where the scene has nothing within range, the target may still be seen further away
        reach = np.where(scene_hit >= in_range, _F32(_FAR), scene_hit)
        hit = self._robust_cast(origins, dirs, reach, self._target_scene)
        seen = hit < reach
        far = np.flatnonzero(seen & (hit >= in_range))
        if far.size:  # beyond range: seen only if no scene surface lies between
            blocker = self._robust_cast(origins[far], dirs[far], hit[far])
            seen[far[blocker < hit[far]]] = False
        mask[rays[seen]] = 1
        near = seen & (hit < in_range)
        distance[rays[near]] = hit[near]

    def _target_rays(self, poses: np.ndarray) -> np.ndarray:
        """Flat ray indices of the pixels the target's bounding box may cover, per camera."""
        out = []
        for k, pose in enumerate(poses):
            if not self._sphere_in_view(pose):
                continue
            # the box corners in the camera frame (x forward, y left, z up)
            local = (self._target_corners - pose[:3, 3]) @ pose[:3, :3]
            ahead = local[:, 0]
            if ahead.max() <= 0.0:
                continue  # entirely behind the camera
            if ahead.min() <= 1e-6:
                rows, cols = (0, self.height), (0, self.width)  # straddles the camera plane
            else:
                u = self.width / 2.0 - self._focal * local[:, 1] / ahead
                v = self.height / 2.0 - self._focal * local[:, 2] / ahead
                cols = (
                    max(int(np.floor(u.min())) - 1, 0),
                    min(int(np.ceil(u.max())) + 1, self.width),
                )
                rows = (
                    max(int(np.floor(v.min())) - 1, 0),
                    min(int(np.ceil(v.max())) + 1, self.height),
                )
                if cols[0] >= cols[1] or rows[0] >= rows[1]:
                    continue  # off screen
            r, c = np.mgrid[rows[0] : rows[1], cols[0] : cols[1]]
            out.append((k * self.pixels + r * self.width + c).ravel())
        return np.concatenate(out) if out else np.zeros(0, np.int64)

    def _sphere_in_view(self, pose: np.ndarray) -> bool:
        """False when the target's bounding sphere is surely outside the view frustum."""
        centre, radius = self._target_sphere
        x, y, z = ((centre - pose[:3, 3]) @ pose[:3, :3]).tolist()
        tan_h, norm_h, tan_v, norm_v = self._frustum
        # signed distances to the nearer side plane and the nearer top/bottom plane
        outside_sides = (abs(y) - x * tan_h) / norm_h > radius
        outside_rows = (abs(z) - x * tan_v) / norm_v > radius
        return x >= -radius and not outside_sides and not outside_rows

    def render_state(self, state: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Render from an abstract state row ``[x, y, yaw, height, tilt, pan]``."""
        return self.render(camera_pose_from_state(state))
