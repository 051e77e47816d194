"""The packet caster (Embree 4 packets from numba) against embreex's robust one-ray path.

Real Embree on both sides: the packets' fast traversal must leak where robust traversal does not
(a wall seen head-on), the leak check must find every such pixel, and whole frames of the default
home, at the default and at an odd image size, must equal the embreex camera's.
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from egoseek.sim import embree_packets
from egoseek.sim.home import make_home
from egoseek.sim.render import DepthCamera, camera_pose_from_state

pytestmark = pytest.mark.skipif(
    embree_packets.unavailable() is not None, reason=f"{embree_packets.unavailable()}"
)


def head_on_wall() -> trimesh.Trimesh:
    wall = trimesh.creation.box(extents=[0.2, 40, 40])
    wall.apply_translation([2.1, 0, 0])
    return wall


def test_fast_packets_leak_through_a_wall_and_the_leak_check_re_casts_them():
    pose = camera_pose_from_state([0, 0, 0, 1.0, 0, 0])[None]
    cam = DepthCamera(head_on_wall(), caster="packets")
    fast = cam._packets.fast_distances(pose) * cam._packets.cosines
    # a few rays slip through the shared diagonals and read the wall's back face, 0.2 m behind
    leaked = np.flatnonzero(fast > 2.0 + 1e-3)
    assert 0 < leaked.size < 20 and np.allclose(fast[leaked], 2.2, atol=1e-3)
    depth, _ = cam.render(pose[0])
    np.testing.assert_allclose(depth, 2.0 / cam.max_depth, atol=1e-5)
    assert cam._packets.last_recast >= leaked.size


@pytest.mark.parametrize("size", [(84, 84, 90.0), (37, 23, 70.0)])
def test_home_frames_equal_the_robust_embreex_camera(size):
    width, height, fov = size
    home = make_home(0)
    target = trimesh.creation.box(extents=[0.3, 0.3, 0.3])
    where = np.eye(4)
    where[:3, 3] = [*home.free_space.sample_free(np.random.default_rng(5), 0.3, 1)[0], 0.5]
    cams = [
        DepthCamera(home.mesh, target, width=width, height=height, fov_deg=fov, caster=caster)
        for caster in ("packets", "embreex")
    ]
    for cam in cams:
        cam.set_target(target, where)
    rng = np.random.default_rng(1)
    xy = home.free_space.sample_free(rng, 0.27, 60)
    poses = np.stack(
        [
            camera_pose_from_state(
                [x, y, rng.uniform(-np.pi, np.pi), rng.uniform(1.0, 1.8), rng.uniform(-0.8, 0.4), 0]
            )
            for x, y in xy
        ]
    )
    (depth, mask), (ref_depth, ref_mask) = (cam.render_batch(poses) for cam in cams)
    np.testing.assert_allclose(depth, ref_depth, atol=2e-6)  # 10 micrometres of 5 m
    np.testing.assert_array_equal(mask, ref_mask)
    assert (depth < 1.0).mean() > 0.5  # the frames see the home, not the void


def test_a_caster_that_does_not_exist_is_named():
    with pytest.raises(ValueError, match="caster must be"):
        DepthCamera(head_on_wall(), caster="optix")


def test_where_packets_cannot_run_auto_falls_back_to_embreex_and_says_why(monkeypatch):
    monkeypatch.setattr(embree_packets, "_probe", "OSError: no libembree4 (a test's reason)")
    with pytest.warns(UserWarning, match="a test's reason"):
        cam = DepthCamera(head_on_wall())
    assert cam.caster == "embreex"
    depth, _ = cam.render(camera_pose_from_state([0, 0, 0, 1.0, 0, 0]))
    np.testing.assert_allclose(depth, 2.0 / cam.max_depth, atol=1e-5)
    with pytest.raises(RuntimeError, match="a test's reason.*caster='embreex'"):
        DepthCamera(head_on_wall(), caster="packets")
