"""The procedural home: reproducible, connected, and every placement surface reachable and visible."""

from __future__ import annotations

import numpy as np
import pytest
import shapely

from egoseek.sim import make_home
from egoseek.sim.dimensions import SCENE_RADIUS
from egoseek.sim.home import is_training_seed, seed_split
from egoseek.sim.scene import SUCCESS_REACH

SEEDS = (0, 7, 1234)  # two training seeds and a held-out one


@pytest.fixture(scope="module", params=SEEDS)
def home(request):
    return make_home(request.param)


def test_same_seed_same_home_and_different_seeds_differ():
    a, b, c = make_home(5), make_home(5), make_home(6)
    assert np.array_equal(a.mesh.vertices, b.mesh.vertices)
    assert np.array_equal(a.mesh.faces, b.mesh.faces)
    assert [s.to_json() for s in a.surfaces] == [s.to_json() for s in b.surfaces]
    assert a.mesh.vertices.shape != c.mesh.vertices.shape or not np.allclose(
        a.mesh.vertices, c.mesh.vertices
    )


def test_seed_split():
    assert seed_split(0) == seed_split(999) == "train"
    assert seed_split(1000) == seed_split(-1) == "test"
    assert is_training_seed(3) and not is_training_seed(2024)


def test_conventions_and_size(home):
    lo, hi = home.bounds
    assert lo[2] == pytest.approx(-0.05) and hi[2] == pytest.approx(2.5)  # floor top at z = 0
    assert 600 < len(home.mesh.faces) < 3000  # a few thousand at most: render speed
    assert {r.name for r in home.rooms} == {"kitchen", "living", "bedroom", "bathroom"}
    assert all(o.bounds[1, 2] > 0.0 for o in home.obstacles)


def test_free_space_is_one_region_reaching_every_room(home):
    free = home.free_space
    assert free.connected_components(SCENE_RADIUS) == 1
    rng = np.random.default_rng(0)
    pts = free.sample_free(rng, SCENE_RADIUS, 4000)
    for room in home.rooms:
        assert shapely.contains_xy(room.polygon, pts[:, 0], pts[:, 1]).sum() > 20, room.name


def test_cabinets_of_both_kinds(home):
    assert any(s.low_cabinet for s in home.surfaces)
    assert (
        any(s.kind == "cabinet" and not s.low_cabinet for s in home.surfaces)
        or len([s for s in home.surfaces if not s.low_cabinet]) >= 4
    )
    for s in home.surfaces:
        if s.low_cabinet:
            assert s.kind == "cabinet" and s.z < 0.6


def test_every_surface_can_be_approached_within_the_success_radius(home):
    free = home.free_space
    main = free.sample_free(np.random.default_rng(1), SCENE_RADIUS, 20000)
    rng = np.random.default_rng(2)
    for s in home.surfaces:
        pts = s.sample(rng, 5)[:, :2]
        nearest = np.min(np.linalg.norm(main[None] - pts[:, None], axis=2), axis=1)
        assert np.all(nearest < SUCCESS_REACH + 0.06), (s.name, nearest.max())


def test_every_surface_is_visible_from_some_free_pose(home):
    """A target's middle (10 cm above the surface) is in line of sight of a camera at 0.45,
    1.05 or 1.65 m over some free body position."""
    rng = np.random.default_rng(3)
    bodies = home.free_space.sample_free(rng, SCENE_RADIUS, 300)
    cams = np.vstack(
        [np.column_stack([bodies, np.full(len(bodies), h)]) for h in (0.45, 1.05, 1.65)]
    )
    for s in home.surfaces:
        target = s.sample(rng, 1, margin=0.02)[0] + [0, 0, 0.1]
        vec = target - cams
        dist = np.linalg.norm(vec, axis=1)
        near = dist < 5.0  # the camera's range
        origins, dirs = cams[near], vec[near] / dist[near, None]
        locs, idx, _ = home.mesh.ray.intersects_location(origins, dirs, multiple_hits=False)
        hit = np.full(len(origins), np.inf)
        hit[idx] = np.linalg.norm(locs - origins[idx], axis=1)
        assert np.any(hit >= dist[near] - 0.02), s.name
