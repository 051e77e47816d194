"""Our camera against trimesh's RayMeshIntersector on the default home: the same frames.

The reference is the bench's baseline (``egoseek bench render``): trimesh's first hits on one
combined mesh (home + target), turned into z-depth and a mask of the target's triangles in numpy.
A faster renderer must keep passing this, with the target in view, hidden and behind the camera.
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from trimesh.ray.ray_pyembree import RayMeshIntersector

from egoseek.sim.home import make_home
from egoseek.sim.render import DepthCamera, camera_pose_from_state
from egoseek.sim_cli import _bench_target, _bench_target_position, _trimesh_frame


@pytest.fixture(scope="module")
def home_and_target():
    home = make_home(0)
    target = _bench_target()
    where = np.eye(4)
    where[:3, 3] = _bench_target_position(home)
    return home, target, where


def poses_around(home, centre: np.ndarray, n: int) -> list[np.ndarray]:
    """Cameras at the ``n`` of 20 n free-space points nearest ``centre``: even ones look at it,
    odd ones away from it."""
    rng = np.random.default_rng(0)
    points = home.free_space.sample_free(rng, 0.27, 20 * n)
    nearest = points[np.argsort(np.hypot(*(points - centre[:2]).T))[:n]]
    poses = []
    for k, (x, y) in enumerate(nearest):
        height = rng.uniform(1.0, 1.8)
        dx, dy, dz = centre - [x, y, height]
        yaw = np.arctan2(dy, dx) + (np.pi if k % 2 else 0.0)
        tilt = np.arctan2(dz, np.hypot(dx, dy))
        poses.append(camera_pose_from_state([x, y, yaw, height, tilt, rng.uniform(-0.2, 0.2)]))
    return poses


def test_frames_match_trimesh_with_the_target_in_and_out_of_view(home_and_target):
    home, target, where = home_and_target
    cam = DepthCamera(home.mesh, target)
    cam.set_target(target, where)
    combined = trimesh.util.concatenate([home.mesh, target.copy().apply_transform(where)])
    intersector = RayMeshIntersector(combined)
    seen = []
    for pose in poses_around(home, where[:3, 3] + [0.0, 0.0, 0.1], 24):
        depth, mask = cam.render(pose)
        ref_depth, ref_mask = _trimesh_frame(intersector, cam, pose, len(home.mesh.faces))
        np.testing.assert_allclose(depth, ref_depth, atol=1e-4)  # 0.5 mm
        np.testing.assert_array_equal(mask, ref_mask)
        seen.append(int(mask.sum()))
    assert sum(px > 0 for px in seen[0::2]) >= 8  # most cameras facing it see it (12-52 px here)
    assert not any(seen[1::2])  # the ones facing away never do


def test_batched_frames_match_trimesh_without_a_target(home_and_target):
    home, _, _ = home_and_target
    cam = DepthCamera(home.mesh)
    intersector = RayMeshIntersector(home.mesh)
    poses = np.stack(poses_around(home, np.array([5.0, 4.0, 1.0]), 8))
    depths, masks = cam.render_batch(poses)
    assert not masks.any()
    for pose, depth in zip(poses, depths, strict=True):
        ref_depth, _ = _trimesh_frame(intersector, cam, pose, len(home.mesh.faces))
        np.testing.assert_allclose(depth, ref_depth, atol=1e-4)
